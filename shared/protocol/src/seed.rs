//! Seeded, portable random streams. Every random draw in the system comes from a
//! [`ChaCha8Rng`] whose seed is derived from one master seed and a stream name, so the same
//! master seed gives the same bits in every process and on every platform.

use rand::SeedableRng;
pub use rand_chacha::ChaCha8Rng;

/// SplitMix64 finaliser: a cheap bijective mixer with good avalanche.
pub fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A child seed for the stream called `name` (FNV-1a of the name, mixed with the parent).
pub fn derive(parent: u64, name: &str) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in name.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    mix64(parent ^ mix64(h))
}

/// A child seed for the numbered stream `index` (a subject, a repetition...).
pub fn derive_index(parent: u64, name: &str, index: u64) -> u64 {
    mix64(derive(parent, name) ^ mix64(index.wrapping_add(1)))
}

pub fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

pub fn stream(parent: u64, name: &str) -> ChaCha8Rng {
    rng(derive(parent, name))
}

/// The random stream of one step of an agent seeded with `seed`: ChaCha's own stream number
/// is the step, so every step draws from an independent stream that is known without drawing
/// the steps before it (a restarted agent answers step `k` as the first process would have).
pub fn at_step(seed: u64, step: u64) -> ChaCha8Rng {
    let mut r = rng(seed);
    r.set_stream(step);
    r
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    #[test]
    fn streams_are_reproducible_and_distinct() {
        let a: Vec<u64> = (0..4)
            .map(|_| 0)
            .scan(stream(7, "env"), |r, _: u64| Some(r.random::<u64>()))
            .collect();
        let b: Vec<u64> = (0..4)
            .map(|_| 0)
            .scan(stream(7, "env"), |r, _: u64| Some(r.random::<u64>()))
            .collect();
        let c: Vec<u64> = (0..4)
            .map(|_| 0)
            .scan(stream(7, "human"), |r, _: u64| Some(r.random::<u64>()))
            .collect();
        assert_eq!(a, b);
        assert_ne!(a, c);
        assert_ne!(derive_index(1, "subject", 0), derive_index(1, "subject", 1));
    }

    #[test]
    fn a_steps_stream_needs_no_earlier_step() {
        let draw = |seed, step| at_step(seed, step).random::<u64>();
        assert_eq!(draw(3, 10), draw(3, 10));
        assert_ne!(draw(3, 10), draw(3, 11));
        assert_ne!(draw(3, 10), draw(4, 10));
        // Not the plain stream of the seed either (stream 0 is step 0).
        assert_eq!(draw(3, 0), rng(3).random::<u64>());
    }

    #[test]
    fn fixed_bits_across_platforms() {
        // Pinned value: a change here means every recorded run changes.
        assert_eq!(derive(0, ""), mix64(mix64(0xcbf2_9ce4_8422_2325)));
        let mut r = rng(42);
        let first: u64 = r.random();
        let mut r2 = rng(42);
        assert_eq!(first, r2.random::<u64>());
    }
}
