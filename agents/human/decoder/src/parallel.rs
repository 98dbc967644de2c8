//! Data parallelism of the decoder: trials for the features, folds for the cross-validation.
//!
//! Every split hands out independent pieces of work whose results land in fixed places (a
//! trial's feature row, a fold's held-out rows), and no reduction crosses a split, so the output
//! is bit-identical for every thread count, 1 included. Threads are scoped and live for one call:
//! a calibration is seconds of work done a few times per session, not a hot loop worth a pool.

use std::num::NonZeroUsize;
use std::sync::atomic::{AtomicUsize, Ordering};

/// How many threads a decoding call may use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Threads(NonZeroUsize);

impl Threads {
    /// One thread: everything runs on the caller's thread, nothing is spawned.
    pub const ONE: Threads = Threads(NonZeroUsize::MIN);

    /// The cores this process may run on (1 when the OS does not say).
    pub fn available() -> Threads {
        Threads(std::thread::available_parallelism().unwrap_or(NonZeroUsize::MIN))
    }

    /// `n` threads; `None` for 0.
    pub fn new(n: usize) -> Option<Threads> {
        NonZeroUsize::new(n).map(Threads)
    }

    pub fn get(self) -> usize {
        self.0.get()
    }
}

impl Default for Threads {
    fn default() -> Self {
        Threads::available()
    }
}

/// Calls `f(first_row, block)` on contiguous blocks of the rows of `out` (`n_cols` values per
/// row), one block per thread; the calling thread takes the first block.
pub fn for_row_blocks<F>(out: &mut [f64], n_cols: usize, threads: Threads, f: F)
where
    F: Fn(usize, &mut [f64]) + Sync,
{
    let n_rows = out.len().checked_div(n_cols).unwrap_or(0);
    let t = threads.get().min(n_rows);
    if t <= 1 {
        f(0, out);
        return;
    }
    let per = n_rows.div_ceil(t);
    std::thread::scope(|s| {
        let mut blocks = out.chunks_mut(per * n_cols).enumerate();
        let first = blocks.next();
        for (i, block) in blocks {
            let f = &f;
            s.spawn(move || f(i * per, block));
        }
        if let Some((_, block)) = first {
            f(0, block);
        }
    });
}

/// `[f(0), f(1), ..., f(n-1)]`, computed on up to `threads` threads. Items are handed out one
/// at a time (folds differ in cost), and the calling thread works too.
pub fn map_indexed<T, F>(n: usize, threads: Threads, f: F) -> Vec<T>
where
    T: Send,
    F: Fn(usize) -> T + Sync,
{
    let t = threads.get().min(n);
    if t <= 1 {
        return (0..n).map(f).collect();
    }
    let next = AtomicUsize::new(0);
    let work = || {
        let mut done = Vec::new();
        loop {
            let i = next.fetch_add(1, Ordering::Relaxed);
            if i >= n {
                return done;
            }
            done.push((i, f(i)));
        }
    };
    let mut all: Vec<(usize, T)> = std::thread::scope(|s| {
        let helpers: Vec<_> = (1..t).map(|_| s.spawn(work)).collect();
        let mut all = work();
        for h in helpers {
            match h.join() {
                Ok(part) => all.extend(part),
                // A panic in a worker is a bug in `f`: re-raise it on the caller's thread.
                Err(payload) => std::panic::resume_unwind(payload),
            }
        }
        all
    });
    all.sort_unstable_by_key(|&(i, _)| i);
    all.into_iter().map(|(_, v)| v).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn row_blocks_cover_every_row_once_for_any_thread_count() {
        for n_rows in [0usize, 1, 2, 7, 64] {
            for t in [1usize, 2, 3, 8, 100] {
                let mut out = vec![0.0; n_rows * 3];
                for_row_blocks(&mut out, 3, Threads::new(t).unwrap(), |first, block| {
                    for (r, row) in block.chunks_exact_mut(3).enumerate() {
                        for v in row {
                            *v += (first + r) as f64 + 1.0;
                        }
                    }
                });
                let want: Vec<f64> = (0..n_rows).flat_map(|r| [r as f64 + 1.0; 3]).collect();
                assert_eq!(out, want, "{n_rows} rows, {t} threads");
            }
        }
    }

    #[test]
    fn map_indexed_keeps_index_order() {
        for t in [1usize, 2, 5] {
            let v = map_indexed(23, Threads::new(t).unwrap(), |i| i * i);
            assert_eq!(v, (0..23).map(|i| i * i).collect::<Vec<_>>());
        }
        assert!(map_indexed(0, Threads::new(4).unwrap(), |i| i).is_empty());
    }

    #[test]
    fn zero_threads_is_refused() {
        assert_eq!(Threads::new(0), None);
        assert_eq!(Threads::ONE.get(), 1);
        assert!(Threads::available().get() >= 1);
    }
}
