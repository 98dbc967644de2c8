//! The grid world itself.

use crate::config::{ConfigError, EnvConfig, EnvVariant};
use copilot_protocol::geometry::{FullState, Move, Observation, Pos};
use copilot_protocol::seed::ChaCha8Rng;
pub use copilot_protocol::snapshot::EnvSnapshot;
pub use copilot_protocol::step::StepInfo;
use rand::Rng;

/// The world. Deterministic given its seed: all randomness comes from its own stream.
#[derive(Debug, Clone)]
pub struct GridEnv {
    cfg: EnvConfig,
    rng: ChaCha8Rng,
    player: Pos,
    target: Pos,
    invisible: Option<Pos>,
    episode: u64,
    steps: u64,
}

impl GridEnv {
    pub fn new(cfg: EnvConfig, seed: u64) -> Result<GridEnv, ConfigError> {
        cfg.validate()?;
        let (sx, sy) = cfg.spawn_cell();
        let mut env = GridEnv {
            rng: copilot_protocol::seed::rng(seed),
            player: Pos::new(sx, sy),
            target: Pos::new(sx, sy),
            invisible: None,
            episode: 0,
            steps: 0,
            cfg,
        };
        env.reset_episode();
        Ok(env)
    }

    pub fn config(&self) -> &EnvConfig {
        &self.cfg
    }

    /// The world between steps, for a restarted environment to resume from; `reward` and
    /// `events` are what the state frame of the current step carries.
    pub fn snapshot(&self, reward: f32, events: u32) -> EnvSnapshot {
        EnvSnapshot {
            step: self.steps,
            rng_word_pos: self.rng.get_word_pos(),
            player: self.player,
            target: self.target,
            invisible: self.invisible,
            episode: self.episode,
            reward,
            events,
        }
    }

    /// The world of `snap`, made by a grid with this configuration and seed: it continues
    /// exactly as that grid would have.
    pub fn resume(cfg: EnvConfig, seed: u64, snap: &EnvSnapshot) -> Result<GridEnv, ConfigError> {
        let mut env = GridEnv::new(cfg, seed)?;
        let n = env.cfg.size;
        let mut cells = vec![("player", snap.player), ("target", snap.target)];
        cells.extend(snap.invisible.map(|p| ("invisible target", p)));
        if let Some((what, p)) = cells.iter().find(|(_, p)| !p.inside(n)) {
            return Err(ConfigError::Invalid(format!(
                "snapshot of step {}: the {what} at ({}, {}) is outside the {n}x{n} grid",
                snap.step, p.x, p.y
            )));
        }
        if snap.episode == 0 {
            return Err(ConfigError::Invalid(format!(
                "snapshot of step {}: episode 0 (episodes count from 1)",
                snap.step
            )));
        }
        env.rng.set_word_pos(snap.rng_word_pos);
        env.player = snap.player;
        env.target = snap.target;
        env.invisible = snap.invisible;
        env.episode = snap.episode;
        env.steps = snap.step;
        Ok(env)
    }

    /// The view TD3 and the blocker get.
    pub fn observation(&self) -> Observation {
        Observation {
            player: self.player,
            target: self.target,
            size: self.cfg.size,
        }
    }

    /// The view the human gets.
    pub fn full_state(&self) -> FullState {
        FullState {
            obs: self.observation(),
            invisible: self.invisible,
        }
    }

    pub fn episode(&self) -> u64 {
        self.episode
    }

    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Start a new episode: player at the spawn cell, a new visible target, no invisible target.
    pub fn reset_episode(&mut self) {
        let (sx, sy) = self.cfg.spawn_cell();
        self.player = Pos::new(sx, sy);
        self.invisible = None;
        self.target = self.random_free_cell();
        self.episode += 1;
    }

    /// A uniformly random cell that holds neither the player nor any target.
    fn random_free_cell(&mut self) -> Pos {
        let n = self.cfg.size;
        loop {
            let p = Pos::new(self.rng.random_range(0..n), self.rng.random_range(0..n));
            let taken = p == self.player
                || (p == self.target && p != self.player && self.target_is_set())
                || Some(p) == self.invisible;
            if !taken {
                return p;
            }
        }
    }

    // During the first reset the target still equals the spawn cell and is not a real target.
    fn target_is_set(&self) -> bool {
        self.target != self.player
    }

    /// Apply one move.
    pub fn step(&mut self, m: Move) -> StepInfo {
        self.step_action(Some(m))
    }

    /// Apply one move, or hold still for a step (`None`: no reward, no event, but time passes
    /// and an invisible target may appear).
    pub fn step_action(&mut self, action: Option<Move>) -> StepInfo {
        self.steps += 1;
        let mut info = StepInfo::default();
        let Some(m) = action else {
            self.maybe_spawn_invisible(&mut info);
            return info;
        };
        let next = self.player.step(m);
        if !next.inside(self.cfg.size) {
            info.fail = true;
            info.reward = self.cfg.wall_reward;
            self.reset_episode();
            return info;
        }
        let before = self.player.manhattan(self.target);
        let after = next.manhattan(self.target);
        info.closer = after < before;
        info.away = after > before;
        self.player = next;

        if Some(next) == self.invisible {
            info.invisible_hit = true;
            info.reward += self.cfg.invisible_reward;
            self.invisible = None;
        }
        if next == self.target {
            info.visible_hit = true;
            info.reward += self.cfg.visible_reward;
            if self.cfg.shaping_on_hit {
                info.reward += self.cfg.closer_reward;
            }
            self.target = self.random_free_cell();
        } else if info.closer {
            info.reward += self.cfg.closer_reward;
        } else if info.away {
            info.reward += self.cfg.away_reward;
        }

        self.maybe_spawn_invisible(&mut info);
        info
    }

    fn maybe_spawn_invisible(&mut self, info: &mut StepInfo) {
        // The next invisible target can only appear on a later step than the one that reached
        // the last one.
        if self.cfg.variant == EnvVariant::Invisible
            && self.invisible.is_none()
            && !info.invisible_hit
            && self.rng.random_bool(self.cfg.invisible_prob)
        {
            self.invisible = Some(self.random_free_cell());
            info.invisible_spawned = true;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::{any, prop_assert, prop_assert_eq, prop_assert_ne, proptest};

    fn env(variant: EnvVariant, seed: u64) -> GridEnv {
        GridEnv::new(EnvConfig::new(variant), seed).unwrap()
    }

    #[test]
    fn a_resumed_grid_continues_as_the_original() {
        for variant in [EnvVariant::Visible, EnvVariant::Invisible] {
            let mut a = env(variant, 11);
            let mut moves = crate::RandomPolicy::new(5);
            use copilot_protocol::agent::MachineAgent;
            for k in 0..3000 {
                if k == 1234 {
                    let snap = a.snapshot(0.5, 3);
                    assert_eq!(snap.step, 1234);
                    let mut b = GridEnv::resume(EnvConfig::new(variant), 11, &snap).unwrap();
                    assert_eq!(b.snapshot(0.5, 3), snap);
                    let mut m2 = moves.clone();
                    for _ in 0..500 {
                        let m = m2.act(&b.observation()).action;
                        assert_eq!(a.step(m), b.step(m));
                        assert_eq!(a.full_state(), b.full_state());
                        assert_eq!(a.episode(), b.episode());
                    }
                    break;
                }
                let m = moves.act(&a.observation()).action;
                a.step(m);
            }
        }
    }

    #[test]
    fn a_snapshot_outside_the_grid_is_refused() {
        let mut snap = env(EnvVariant::Visible, 1).snapshot(0.0, 0);
        snap.player = Pos::new(16, 0);
        let e = GridEnv::resume(EnvConfig::new(EnvVariant::Visible), 1, &snap).unwrap_err();
        assert!(e.to_string().contains("player at (16, 0)"), "{e}");
        snap.player = Pos::new(1, 1);
        snap.episode = 0;
        assert!(GridEnv::resume(EnvConfig::new(EnvVariant::Visible), 1, &snap).is_err());
    }

    #[test]
    fn spawns_at_centre_with_target_elsewhere() {
        for seed in 0..200 {
            let e = env(EnvVariant::Visible, seed);
            let o = e.observation();
            assert_eq!(o.player, Pos::new(8, 8));
            assert_ne!(o.target, o.player);
            assert!(o.target.inside(16));
            assert_eq!(e.full_state().invisible, None);
        }
    }

    #[test]
    fn wall_is_a_fail_that_resets_the_episode() {
        let mut e = env(EnvVariant::Visible, 1);
        let mut info = StepInfo::default();
        for _ in 0..9 {
            info = e.step(Move::Left);
            if info.fail {
                break;
            }
        }
        assert!(info.fail);
        assert_eq!(info.reward, -10.0);
        assert!(!info.closer && !info.away);
        assert_eq!(e.observation().player, Pos::new(8, 8));
        assert_eq!(e.episode(), 2);
    }

    #[test]
    fn shaping_and_hit_rewards() {
        let mut e = env(EnvVariant::Visible, 3);
        for _ in 0..500 {
            let o = e.observation();
            let m = copilot_protocol::geometry::shortest_path_move(o.player, o.target).unwrap();
            let d = o.player.manhattan(o.target);
            let info = e.step(m);
            assert!(info.closer);
            if d == 1 {
                assert!(info.visible_hit);
                assert_eq!(info.reward, 1.0);
            } else {
                assert_eq!(info.reward, 0.5);
            }
        }
        // A move away costs -0.5.
        let o = e.observation();
        let away = Move::ALL
            .into_iter()
            .find(|m| {
                let n = o.player.step(*m);
                n.inside(16) && n.manhattan(o.target) > o.player.manhattan(o.target)
            })
            .unwrap();
        let info = e.step(away);
        assert!(info.away);
        assert_eq!(info.reward, -0.5);
    }

    #[test]
    fn invisible_targets_appear_at_the_configured_rate_and_only_one_at_a_time() {
        let mut e = env(EnvVariant::Invisible, 5);
        let mut spawned = 0;
        let steps = 200_000;
        let mut rng = copilot_protocol::seed::rng(9);
        for _ in 0..steps {
            let before = e.full_state().invisible;
            let m = Move::ALL[rng.random_range(0..4)];
            let info = e.step(m);
            if info.invisible_spawned {
                assert!(before.is_none() || info.invisible_hit);
                spawned += 1;
            }
            if let Some(p) = e.full_state().invisible {
                assert_ne!(p, e.observation().player);
                assert_ne!(p, e.observation().target);
            }
        }
        // A random walk rarely reaches the invisible target, so it exists most of the time and
        // spawns are far rarer than 1 per 100 steps; they must still happen.
        assert!(spawned > 10, "spawned {spawned}");
        let v = env(EnvVariant::Visible, 5);
        assert_eq!(v.full_state().invisible, None);
    }

    #[test]
    fn spawn_rate_when_always_collected() {
        // Reset right after each appearance, so an invisible target is absent at every step and
        // appearances are Bernoulli(p) per step.
        let mut e = GridEnv::new(EnvConfig::new(EnvVariant::Invisible), 11).unwrap();
        let mut appear = 0u32;
        let steps = 200_000u32;
        for i in 0..steps {
            let m = if i % 2 == 0 { Move::Left } else { Move::Right };
            if e.step(m).invisible_spawned {
                appear += 1;
                e.reset_episode();
            }
        }
        let expected = 0.01 * f64::from(steps);
        let sigma = (expected * 0.99).sqrt();
        assert!(
            (f64::from(appear) - expected).abs() < 5.0 * sigma,
            "{appear} vs {expected}"
        );
    }

    #[test]
    fn same_seed_same_world() {
        let mut a = env(EnvVariant::Invisible, 77);
        let mut b = env(EnvVariant::Invisible, 77);
        let mut r = copilot_protocol::seed::rng(1);
        for _ in 0..5000 {
            let m = Move::ALL[r.random_range(0..4)];
            assert_eq!(a.step(m), b.step(m));
            assert_eq!(a.full_state(), b.full_state());
        }
    }

    #[test]
    fn bad_config_is_rejected() {
        let mut c = EnvConfig {
            size: 1,
            ..EnvConfig::default()
        };
        assert!(GridEnv::new(c.clone(), 0).is_err());
        c.size = 16;
        c.spawn = Some((16, 0));
        assert!(GridEnv::new(c.clone(), 0).is_err());
        c.spawn = None;
        c.invisible_prob = 1.5;
        assert!(GridEnv::new(c, 0).is_err());
    }

    proptest! {
        #[test]
        fn player_always_inside_and_targets_distinct(seed in any::<u64>(), moves in proptest::collection::vec(0usize..4, 1..300)) {
            let mut e = env(EnvVariant::Invisible, seed);
            for m in moves {
                let info = e.step(Move::ALL[m]);
                let s = e.full_state();
                prop_assert!(s.obs.player.inside(16));
                prop_assert!(s.obs.target.inside(16));
                prop_assert_ne!(s.obs.player, s.obs.target);
                prop_assert!(!(info.closer && info.away));
                if info.fail { prop_assert_eq!(s.obs.player, Pos::new(8, 8)); }
            }
        }
    }
}
