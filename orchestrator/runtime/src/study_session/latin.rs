//! The counterbalanced order of a session's blocks: a balanced Latin square (Williams design).
//!
//! Row `r` of the square for `n` conditions starts from the sequence `0, 1, n-1, 2, n-2, 3, ...`
//! and adds `r` to every entry (mod n). For even `n` the `n` rows form a Latin square (every
//! condition once in every position) in which every condition is immediately followed by every
//! other exactly once. For odd `n` no `n`-row square can do that, so the rows of odd `r` are
//! reversed and the design repeats every `2n` participants: over those `2n` rows every
//! condition is in every position twice and followed by every other twice. Participant `p`
//! (1-based, as a protocol file numbers them) takes row `p - 1` (mod `n`, or `2n` for odd `n`).

/// The number of participants after which the orders repeat: `n` for even `n`, `2n` for odd.
pub fn period(n: usize) -> usize {
    if n & 1 == 0 {
        n
    } else {
        n.saturating_mul(2)
    }
}

/// Row `row` (0-based) of the balanced Latin square of `n` conditions: a permutation of
/// `0..n`, the order in which that participant meets the conditions.
pub fn balanced_row(n: usize, row: usize) -> Vec<usize> {
    if n == 0 {
        return Vec::new();
    }
    let shift = row % n;
    let (mut low, mut high) = (0usize, 0usize);
    let mut out: Vec<usize> = (0..n)
        .map(|i| {
            // 0, 1, n-1, 2, n-2, ...: the odd positions count up, the even ones (from 2) down.
            let v = if i < 2 || i % 2 == 1 {
                low += 1;
                low - 1
            } else {
                high += 1;
                n - high
            };
            (v + shift) % n
        })
        .collect();
    if n & 1 == 1 && row & 1 == 1 {
        out.reverse();
    }
    out
}

/// The order of participant `participant` (1-based).
pub fn order_of(n: usize, participant: u32) -> Vec<usize> {
    let p = usize::try_from(participant.saturating_sub(1)).unwrap_or(0);
    balanced_row(n, p % period(n).max(1))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;

    fn rows(n: usize) -> Vec<Vec<usize>> {
        (0..period(n)).map(|r| balanced_row(n, r)).collect()
    }

    #[test]
    fn every_row_is_a_permutation() {
        for n in 1..=9 {
            for r in rows(n) {
                let mut s = r.clone();
                s.sort();
                assert_eq!(s, (0..n).collect::<Vec<_>>(), "n={n}: {r:?}");
            }
        }
    }

    #[test]
    fn every_condition_is_in_every_position_equally_often() {
        for n in 1..=9 {
            let rows = rows(n);
            let times = rows.len() / n;
            for pos in 0..n {
                let mut count = BTreeMap::new();
                for r in &rows {
                    *count.entry(r[pos]).or_insert(0) += 1;
                }
                assert_eq!(count.len(), n, "n={n} position {pos}");
                assert!(count.values().all(|c| *c == times), "n={n}: {count:?}");
            }
        }
    }

    #[test]
    fn every_condition_follows_every_other_equally_often() {
        for n in 2..=9 {
            let rows = rows(n);
            let times = if n & 1 == 0 { 1 } else { 2 };
            let mut pairs = BTreeMap::new();
            for r in &rows {
                for w in r.windows(2) {
                    *pairs.entry((w[0], w[1])).or_insert(0) += 1;
                }
            }
            assert_eq!(pairs.len(), n * (n - 1), "n={n}: every ordered pair");
            assert!(pairs.values().all(|c| *c == times), "n={n}: {pairs:?}");
        }
    }

    #[test]
    fn the_known_square_of_four_and_the_participants_rows() {
        assert_eq!(
            rows(4),
            vec![
                vec![0, 1, 3, 2],
                vec![1, 2, 0, 3],
                vec![2, 3, 1, 0],
                vec![3, 0, 2, 1]
            ]
        );
        assert_eq!(order_of(4, 1), vec![0, 1, 3, 2]);
        assert_eq!(order_of(4, 5), order_of(4, 1));
        // Three conditions repeat after six participants; the second is the first reversed
        // and shifted.
        assert_eq!(order_of(3, 1), vec![0, 1, 2]);
        assert_eq!(order_of(3, 2), vec![0, 2, 1]);
        assert_eq!(order_of(3, 7), order_of(3, 1));
        assert_eq!(order_of(1, 9), vec![0]);
    }
}
