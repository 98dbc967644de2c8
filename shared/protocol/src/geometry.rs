//! Grid geometry and the two views of the world.
//!
//! Coordinates: `x` grows to the right, `y` grows downwards (row 0 is the top row), so
//! [`Move::Up`] decreases `y`. Cells are `0..size` on both axes.
//!
//! The information boundary of the paper is a type: [`Observation`] (player and visible target,
//! what TD3 and the blocker see) has no field for the invisible target; only [`FullState`], which
//! only the human agent is given, carries it.

use serde::{Deserialize, Serialize};

/// One of the four moves. The discriminant is the wire encoding and the class index used by every
/// decoder, network output and posterior vector.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[repr(u8)]
pub enum Move {
    Left = 0,
    Right = 1,
    Up = 2,
    Down = 3,
}

impl Move {
    pub const ALL: [Move; 4] = [Move::Left, Move::Right, Move::Up, Move::Down];
    pub const COUNT: usize = 4;

    /// The move with wire/class index `i`, or `None` when out of range.
    pub fn from_index(i: usize) -> Option<Move> {
        Move::ALL.get(i).copied()
    }

    pub fn index(self) -> usize {
        self as usize
    }

    /// Cell offset `(dx, dy)` of this move.
    pub fn delta(self) -> (i32, i32) {
        match self {
            Move::Left => (-1, 0),
            Move::Right => (1, 0),
            Move::Up => (0, -1),
            Move::Down => (0, 1),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Move::Left => "left",
            Move::Right => "right",
            Move::Up => "up",
            Move::Down => "down",
        }
    }

    /// Index of the largest entry (first one on ties); NaN entries never win.
    pub fn argmax(v: &[f32; 4]) -> Move {
        let mut best = 0;
        for i in 1..4 {
            if v[i] > v[best] || v[best].is_nan() {
                best = i;
            }
        }
        Move::ALL[best]
    }
}

impl std::fmt::Display for Move {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A cell of the grid (signed so that a move across the boundary is representable).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Pos {
    pub x: i32,
    pub y: i32,
}

impl Pos {
    pub const fn new(x: i32, y: i32) -> Pos {
        Pos { x, y }
    }

    pub fn step(self, m: Move) -> Pos {
        let (dx, dy) = m.delta();
        Pos::new(self.x + dx, self.y + dy)
    }

    pub fn manhattan(self, o: Pos) -> i32 {
        (self.x - o.x).abs() + (self.y - o.y).abs()
    }

    pub fn inside(self, size: i32) -> bool {
        (0..size).contains(&self.x) && (0..size).contains(&self.y)
    }
}

/// What TD3 and the blocker see: the paper's 4-D state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Observation {
    pub player: Pos,
    pub target: Pos,
    /// Side length of the grid, needed to normalise and to know where the walls are.
    pub size: i32,
}

impl Observation {
    /// The normalised network input `[px, py, tx, ty]`, each in `[0, 1]`.
    pub fn features(&self) -> [f32; 4] {
        let s = (self.size - 1).max(1) as f32;
        [
            self.player.x as f32 / s,
            self.player.y as f32 / s,
            self.target.x as f32 / s,
            self.target.y as f32 / s,
        ]
    }

    /// Whether `m` would cross the boundary (the ground truth a blocker approximates).
    pub fn is_wall_move(&self, m: Move) -> bool {
        !self.player.step(m).inside(self.size)
    }
}

/// What the human sees: the observation plus the invisible target, when one exists.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct FullState {
    pub obs: Observation,
    pub invisible: Option<Pos>,
}

impl FullState {
    /// The target the human goes for: the invisible one when present (it is worth more).
    pub fn human_goal(&self) -> Pos {
        self.invisible.unwrap_or(self.obs.target)
    }
}

/// The shortest-path move from `from` towards `to`: the axis with the larger remaining distance
/// first, `x` on ties. `None` when already there.
pub fn shortest_path_move(from: Pos, to: Pos) -> Option<Move> {
    let dx = to.x - from.x;
    let dy = to.y - from.y;
    if dx == 0 && dy == 0 {
        return None;
    }
    if dx.abs() >= dy.abs() {
        Some(if dx > 0 { Move::Right } else { Move::Left })
    } else {
        Some(if dy > 0 { Move::Down } else { Move::Up })
    }
}

/// Every move that strictly reduces the Manhattan distance from `from` to `to`.
pub fn closer_moves(from: Pos, to: Pos) -> Vec<Move> {
    let d = from.manhattan(to);
    Move::ALL
        .into_iter()
        .filter(|m| from.step(*m).manhattan(to) < d)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn moves_round_trip_their_index() {
        for m in Move::ALL {
            assert_eq!(Move::from_index(m.index()), Some(m));
        }
        assert_eq!(Move::from_index(4), None);
    }

    #[test]
    fn argmax_takes_first_on_ties_and_skips_nan() {
        assert_eq!(Move::argmax(&[0.1, 0.4, 0.4, 0.1]), Move::Right);
        assert_eq!(Move::argmax(&[f32::NAN, 0.0, 0.5, 0.1]), Move::Up);
    }

    #[test]
    fn wall_moves_at_corner() {
        let o = Observation {
            player: Pos::new(0, 0),
            target: Pos::new(3, 3),
            size: 16,
        };
        assert!(o.is_wall_move(Move::Left));
        assert!(o.is_wall_move(Move::Up));
        assert!(!o.is_wall_move(Move::Right));
        assert!(!o.is_wall_move(Move::Down));
    }

    proptest! {
        #[test]
        fn shortest_path_move_always_gets_closer(ax in 0..16i32, ay in 0..16i32, bx in 0..16i32, by in 0..16i32) {
            let (a, b) = (Pos::new(ax, ay), Pos::new(bx, by));
            match shortest_path_move(a, b) {
                None => prop_assert_eq!(a, b),
                Some(m) => {
                    prop_assert_eq!(a.step(m).manhattan(b), a.manhattan(b) - 1);
                    prop_assert!(a.step(m).inside(16));
                    prop_assert!(closer_moves(a, b).contains(&m));
                }
            }
        }
    }
}
