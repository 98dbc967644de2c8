//! The executed move of every step of a run, kept so that a restarted environment can be
//! fast-forwarded to the current step (see [`crate::supervised`]).
//!
//! One byte per step held in memory made the orchestrator grow with the run (1 MB per million
//! steps, the only slope in its memory). Here only the newest chunk of moves stays in memory;
//! full chunks go to an anonymous temporary file (unlinked at creation, so not even a SIGKILL
//! leaves it behind), which is read back only when an environment restarts. If no temporary
//! file can be made or written, the moves stay in memory (logged once): a restart must never
//! find a gap.

use std::fs::File;
use std::io::Write;
use std::os::unix::fs::FileExt;

/// Moves per chunk: one page-cache-friendly write per 64 Ki steps (65 s at 1 kHz).
const CHUNK: usize = 64 * 1024;

#[derive(Debug, thiserror::Error)]
pub enum MoveLogError {
    #[error("reading the move of step {step} back from the temporary move log: {source}")]
    Read {
        step: u64,
        #[source]
        source: std::io::Error,
    },
}

#[derive(Debug, Default)]
pub struct MoveLog {
    /// Moves `spilled..spilled + tail.len()`.
    tail: Vec<u8>,
    /// Moves `0..spilled` are in `file`.
    spilled: u64,
    file: Option<File>,
    /// Set once the file failed: everything from then on stays in `tail`.
    in_memory: bool,
    /// The last chunk read back: `(first step, moves)`.
    cache: Option<(u64, Vec<u8>)>,
}

impl MoveLog {
    pub fn new() -> MoveLog {
        MoveLog {
            tail: Vec::with_capacity(CHUNK),
            ..MoveLog::default()
        }
    }

    /// Steps recorded so far.
    pub fn len(&self) -> u64 {
        self.spilled + self.tail.len() as u64
    }

    pub fn push(&mut self, code: u8) {
        self.tail.push(code);
        if self.tail.len() >= CHUNK && !self.in_memory {
            self.spill();
        }
    }

    fn spill(&mut self) {
        if self.file.is_none() {
            match tempfile::tempfile() {
                Ok(f) => self.file = Some(f),
                Err(e) => return self.stay_in_memory(&e),
            }
        }
        let Some(f) = self.file.as_mut() else {
            return;
        };
        // The file is only ever appended to, in whole chunks: a failed write leaves nothing
        // half-counted, because `spilled` moves only after the write succeeded.
        match f.write_all(&self.tail) {
            Ok(()) => {
                self.spilled += self.tail.len() as u64;
                self.tail.clear();
            }
            Err(e) => self.stay_in_memory(&e),
        }
    }

    fn stay_in_memory(&mut self, e: &std::io::Error) {
        tracing::warn!(error = %e, "no temporary file for the move log: keeping it in memory");
        self.in_memory = true;
    }

    /// The move of step `k`, `None` past the end.
    pub fn get(&mut self, k: u64) -> Result<Option<u8>, MoveLogError> {
        if k >= self.len() {
            return Ok(None);
        }
        if k >= self.spilled {
            return Ok(self.tail.get((k - self.spilled) as usize).copied());
        }
        let start = k - k % CHUNK as u64;
        if self.cache.as_ref().is_none_or(|(s, _)| *s != start) {
            let n = (self.spilled - start).min(CHUNK as u64) as usize;
            let mut buf = vec![0u8; n];
            let read = match self.file.as_ref() {
                Some(f) => f.read_exact_at(&mut buf, start),
                None => Err(std::io::Error::other("the move log file is gone")),
            };
            read.map_err(|source| MoveLogError::Read { step: k, source })?;
            self.cache = Some((start, buf));
        }
        Ok(self
            .cache
            .as_ref()
            .and_then(|(s, buf)| buf.get((k - s) as usize).copied()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn code(k: u64) -> u8 {
        (k.wrapping_mul(2_654_435_761) >> 7) as u8 % 5
    }

    #[test]
    fn every_move_reads_back_across_chunks_in_any_order() {
        let mut log = MoveLog::new();
        let n = 2 * CHUNK as u64 + 123;
        for k in 0..n {
            log.push(code(k));
        }
        assert_eq!(log.len(), n);
        assert_eq!(log.spilled, 2 * CHUNK as u64, "full chunks left memory");
        assert!(log.tail.len() < CHUNK);
        for k in (0..n)
            .step_by(7)
            .chain([0, CHUNK as u64 - 1, CHUNK as u64, n - 1])
        {
            assert_eq!(log.get(k).unwrap(), Some(code(k)), "step {k}");
        }
        // Backwards, forcing a re-read of every chunk.
        for k in (0..n).rev().step_by(1001) {
            assert_eq!(log.get(k).unwrap(), Some(code(k)));
        }
        assert_eq!(log.get(n).unwrap(), None);
    }

    #[test]
    fn without_a_file_everything_stays_in_memory() {
        let mut log = MoveLog::new();
        log.in_memory = true;
        for k in 0..CHUNK as u64 + 10 {
            log.push(code(k));
        }
        assert_eq!(log.spilled, 0);
        assert_eq!(
            log.get(CHUNK as u64 + 9).unwrap(),
            Some(code(CHUNK as u64 + 9))
        );
        assert_eq!(log.get(3).unwrap(), Some(code(3)));
    }
}
