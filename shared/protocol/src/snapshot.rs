//! The environment's whole state between two steps ([`EnvSnapshot`]): what a restarted
//! environment needs to resume at the run's current step without replaying the run. The
//! environment publishes it after every state ([`crate::frames::SnapshotFrame`]); when the
//! orchestrator restarts the environment it writes the last one to a file ([`ResumeFile`], an
//! artifact) and names it in the new process's `COPILOT_ENV_RESUME`.

use crate::artifact::{self, ArtifactError};
use crate::geometry::Pos;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The environment variable that names a restarted environment's resume file.
pub const RESUME_VAR: &str = "COPILOT_ENV_RESUME";
/// Artifact kind and version of a resume file.
pub const RESUME_KIND: [u8; 4] = *b"ENVS";
pub const RESUME_VERSION: u32 = 1;

/// The grid between steps: after `step` executed steps, before the state of `step` is
/// published.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EnvSnapshot {
    /// Steps executed so far: the step of the state this snapshot goes with.
    pub step: u64,
    /// The grid's random stream position, in 32-bit words (ChaCha8, seeded from the run's seed).
    pub rng_word_pos: u128,
    pub player: Pos,
    pub target: Pos,
    pub invisible: Option<Pos>,
    /// Episode counter (1-based).
    pub episode: u64,
    /// The reward and event bits of the move that led to `step` (the state frame of `step`
    /// carries them).
    pub reward: f32,
    pub events: u32,
}

/// A resume file: the snapshot, and the run and seed it belongs to (a snapshot of another run
/// or seed is not used).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ResumeFile {
    pub run_id: u64,
    pub seed: u64,
    pub snapshot: EnvSnapshot,
}

impl ResumeFile {
    /// Write atomically (a reader sees the whole file or none).
    pub fn save(&self, path: &Path) -> Result<(), ArtifactError> {
        artifact::save(path, RESUME_KIND, RESUME_VERSION, self)
    }

    /// Read and verify (magic, kind, version, checksum, payload).
    pub fn load(path: &Path) -> Result<ResumeFile, ArtifactError> {
        artifact::load(path, RESUME_KIND, RESUME_VERSION)
    }

    /// Decode from bytes already read (`path` names them in errors).
    pub fn decode(path: &Path, bytes: &[u8]) -> Result<ResumeFile, ArtifactError> {
        artifact::decode(path, RESUME_KIND, RESUME_VERSION, bytes)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn file() -> ResumeFile {
        ResumeFile {
            run_id: 7,
            seed: 3,
            snapshot: EnvSnapshot {
                step: 1234,
                rng_word_pos: (1u128 << 70) + 5,
                player: Pos::new(3, 4),
                target: Pos::new(9, 1),
                invisible: Some(Pos::new(0, 15)),
                episode: 17,
                reward: -0.25,
                events: 0b10_0001,
            },
        }
    }

    #[test]
    fn a_resume_file_round_trips_and_a_damaged_one_is_refused() {
        let dir = std::env::temp_dir().join(format!("envs-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("r.envs");
        file().save(&p).unwrap();
        assert_eq!(ResumeFile::load(&p).unwrap(), file());
        let mut bytes = std::fs::read(&p).unwrap();
        let last = bytes.len() - 1;
        bytes[last] ^= 0xff;
        assert!(matches!(
            ResumeFile::decode(&p, &bytes),
            Err(ArtifactError::Checksum { .. })
        ));
        assert!(ResumeFile::decode(&p, &bytes[..10]).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
