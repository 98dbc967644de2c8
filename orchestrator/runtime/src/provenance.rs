//! What the run file's header records about where a run came from and when: this build, this
//! machine, the orchestrator's command line, the artifacts the roles read, and the clock anchor.

use copilot_runfile::recorder::{ArtifactRef, ClockAnchor, Machine, Provenance};
use std::path::PathBuf;
use thiserror::Error;

/// An artifact named by the launch file cannot be read to hash it.
#[derive(Debug, Error)]
#[error("artifact {name} ({path}): cannot be read to record its SHA-256: {source} (train or calibrate it again, or point the option at a readable file)")]
pub struct ArtifactHashError {
    pub name: String,
    pub path: PathBuf,
    #[source]
    pub source: std::io::Error,
}

/// The provenance of a run of this process that reads `artifacts`.
pub fn provenance(artifacts: &[(&str, PathBuf)]) -> Result<Provenance, ArtifactHashError> {
    let artifacts = artifacts
        .iter()
        .map(|(name, path)| {
            ArtifactRef::of(name, path).map_err(|source| ArtifactHashError {
                name: name.to_string(),
                path: path.clone(),
                source,
            })
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok(Provenance {
        version: env!("CARGO_PKG_VERSION").to_string(),
        commit: env!("COPILOT_COMMIT").to_string(),
        argv: std::env::args_os()
            .map(|a| a.to_string_lossy().into_owned())
            .collect(),
        cwd: std::env::current_dir()
            .map(|d| d.display().to_string())
            .unwrap_or_default(),
        machine: Machine::this(),
        artifacts,
    })
}

/// The monotonic clock of every timestamp of the run against the wall clock, now.
pub fn clock_anchor() -> ClockAnchor {
    ClockAnchor::take(copilot_ipc::clock::now_ns)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_run_records_this_build_and_every_artifact_by_hash() {
        let dir = tempfile::tempdir().unwrap();
        let w = dir.path().join("w.bin");
        std::fs::write(&w, b"abc").unwrap();
        let p = provenance(&[("td3_weights", w.clone())]).unwrap();
        assert_eq!(p.version, env!("CARGO_PKG_VERSION"));
        assert!(!p.commit.is_empty());
        assert!(!p.argv.is_empty());
        assert_eq!(p.artifacts.len(), 1);
        assert_eq!(p.artifacts[0].name, "td3_weights");
        assert!(p.artifacts[0].sha256.starts_with("ba7816bf"));
        let e = provenance(&[("calibration", dir.path().join("none.calb"))]).unwrap_err();
        assert!(
            e.to_string().contains("calibration") && e.to_string().contains("none.calb"),
            "{e}"
        );
    }

    #[test]
    fn the_anchor_is_taken_on_the_runs_clock() {
        let before = copilot_ipc::clock::now_ns();
        let a = clock_anchor();
        let after = copilot_ipc::clock::now_ns();
        assert!(before <= a.monotonic_ns && a.monotonic_ns <= after, "{a:?}");
        assert!(a.uncertainty_ns < 1_000_000_000);
    }
}
