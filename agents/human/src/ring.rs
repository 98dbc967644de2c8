//! The online human's ring buffer of the EEG stream: the newest `capacity` samples of every
//! channel, from which each step's window is read.

/// The newest samples of a multichannel stream.
#[derive(Debug, Clone)]
pub struct SampleRing {
    channels: usize,
    capacity: usize,
    /// Channel-major: channel `c` occupies `data[c * capacity..(c + 1) * capacity]`.
    data: Vec<f32>,
    /// Samples pushed so far; the next sample goes to column `written % capacity`.
    written: u64,
}

impl SampleRing {
    pub fn new(channels: usize, capacity: usize) -> SampleRing {
        SampleRing {
            channels,
            capacity: capacity.max(1),
            data: vec![0.0; channels.saturating_mul(capacity.max(1))],
            written: 0,
        }
    }

    pub fn channels(&self) -> usize {
        self.channels
    }

    /// Samples pushed since the ring was made.
    pub fn written(&self) -> u64 {
        self.written
    }

    /// Forget everything (the stream restarted).
    pub fn clear(&mut self) {
        self.written = 0;
    }

    /// Append a sample-major block (`block.len() / channels` samples of every channel).
    /// Returns `false`, changing nothing, when the block is not a whole number of samples.
    pub fn push_interleaved(&mut self, block: &[f32]) -> bool {
        if self.channels == 0 || !block.len().is_multiple_of(self.channels) {
            return false;
        }
        for frame in block.chunks_exact(self.channels) {
            let col = (self.written % self.capacity as u64) as usize;
            for (c, &v) in frame.iter().enumerate() {
                self.data[c * self.capacity + col] = v;
            }
            self.written += 1;
        }
        true
    }

    /// The newest `n` samples of every channel, channel-major, into `out`; `false` when fewer
    /// than `n` have been pushed or `n` exceeds the capacity.
    pub fn window_into(&self, n: usize, out: &mut Vec<f32>) -> bool {
        if n == 0 || n > self.capacity || self.written < n as u64 {
            return false;
        }
        out.clear();
        let start = ((self.written - n as u64) % self.capacity as u64) as usize;
        for c in 0..self.channels {
            let ch = &self.data[c * self.capacity..(c + 1) * self.capacity];
            let first = (self.capacity - start).min(n);
            out.extend_from_slice(&ch[start..start + first]);
            out.extend_from_slice(&ch[..n - first]);
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// Whatever the block sizes, the window is the newest samples of each channel.
        #[test]
        fn the_window_is_the_newest_samples(
            sizes in proptest::collection::vec(1usize..40, 1..30),
            cap in 1usize..64,
            n in 1usize..64,
        ) {
            let ch = 3;
            let mut ring = SampleRing::new(ch, cap);
            let mut all: Vec<Vec<f32>> = vec![Vec::new(); ch];
            let mut k = 0f32;
            for s in sizes {
                let mut block = Vec::new();
                for _ in 0..s {
                    for (c, col) in all.iter_mut().enumerate() {
                        let v = k * 10.0 + c as f32;
                        col.push(v);
                        block.push(v);
                    }
                    k += 1.0;
                }
                prop_assert!(ring.push_interleaved(&block));
            }
            let mut out = Vec::new();
            let ok = ring.window_into(n, &mut out);
            let total = all[0].len();
            prop_assert_eq!(ok, n <= cap && n <= total);
            if ok {
                let want: Vec<f32> = all.iter().flat_map(|col| col[total - n..].to_vec()).collect();
                prop_assert_eq!(out, want);
            }
        }
    }

    #[test]
    fn a_ragged_block_is_refused() {
        let mut r = SampleRing::new(2, 4);
        assert!(!r.push_interleaved(&[1.0, 2.0, 3.0]));
        assert_eq!(r.written(), 0);
    }
}
