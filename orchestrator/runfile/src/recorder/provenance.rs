//! Where a run came from and when it happened in wall-clock time: the software and the machine
//! that recorded it, the artifacts it read (by content hash), and the monotonic <-> wall-clock
//! anchors that let any other recording (EEG amplifier, LSL, video) be aligned with its steps.

use serde::{Deserialize, Serialize};
use std::io::Read;
use std::path::Path;

/// The software, machine, command line and artifacts of a run.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Provenance {
    /// The package version of the recording build (`copilot --version`).
    pub version: String,
    /// The git commit the recording build was compiled from ("unknown" when it was built outside
    /// a git checkout). It names HEAD at build time, not whether the tree had edits.
    pub commit: String,
    /// The orchestrator's own command line, as given (the roles' are in `RunHeader::commands`).
    pub argv: Vec<String>,
    /// The orchestrator's working directory (relative paths of `argv` resolve against it).
    pub cwd: String,
    pub machine: Machine,
    /// Every artifact file the roles read, by the launch file's placeholder name.
    pub artifacts: Vec<ArtifactRef>,
}

/// The machine that recorded the run.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Machine {
    pub host: String,
    /// `model name` of /proc/cpuinfo.
    pub cpu: String,
    /// Cores available to the orchestrator (`std::thread::available_parallelism`).
    pub cores: u32,
    /// The kernel release (/proc/sys/kernel/osrelease).
    pub kernel: String,
}

/// One artifact a run read: where and what (its SHA-256), so a result can be traced to the exact
/// weights or calibration even after the cache is rebuilt.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ArtifactRef {
    /// The launch file's placeholder (`calibration`, `td3_weights`, `blocker_weights`).
    pub name: String,
    /// Absolute path.
    pub path: String,
    pub bytes: u64,
    /// SHA-256 of the content, lowercase hex.
    pub sha256: String,
}

impl ArtifactRef {
    /// Hashes the file at `path` (streamed: an artifact may be large).
    pub fn of(name: &str, path: &Path) -> std::io::Result<ArtifactRef> {
        use sha2::{Digest, Sha256};
        let abs = std::path::absolute(path)?;
        let mut f = std::fs::File::open(&abs)?;
        let mut h = Sha256::new();
        let mut buf = vec![0u8; 1 << 16];
        let mut bytes = 0u64;
        loop {
            let n = f.read(&mut buf)?;
            if n == 0 {
                break;
            }
            h.update(&buf[..n]);
            bytes = bytes.saturating_add(n as u64);
        }
        let sha256 = h.finalize().iter().map(|b| format!("{b:02x}")).collect();
        Ok(ArtifactRef {
            name: name.to_string(),
            path: abs.display().to_string(),
            bytes,
            sha256,
        })
    }
}

impl Machine {
    /// This machine, from /proc (fields that cannot be read are empty, never an error: the
    /// description must not stop a run).
    pub fn this() -> Machine {
        let text = |p: &str| {
            copilot_protocol::artifact::read_text_bounded(Path::new(p), 1 << 20)
                .map(|s| s.trim().to_string())
                .unwrap_or_default()
        };
        let cpu = text("/proc/cpuinfo")
            .lines()
            .find_map(|l| {
                let (k, v) = l.split_once(':')?;
                (k.trim() == "model name").then(|| v.trim().to_string())
            })
            .unwrap_or_default();
        Machine {
            host: text("/proc/sys/kernel/hostname"),
            cpu,
            cores: std::thread::available_parallelism()
                .map(|n| u32::try_from(n.get()).unwrap_or(u32::MAX))
                .unwrap_or(0),
            kernel: text("/proc/sys/kernel/osrelease"),
        }
    }
}

/// One reading of the monotonic clock (the clock of every timestamp in the run file) against
/// the wall clock: `unix_ns` was the wall-clock time at `monotonic_ns`, within
/// `± uncertainty_ns`. Two anchors (start and end) also give the drift between the clocks over
/// the run (NTP slews the wall clock; CLOCK_MONOTONIC follows the slew, so it is small).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct ClockAnchor {
    pub monotonic_ns: u64,
    /// Nanoseconds since the Unix epoch (UTC).
    pub unix_ns: u64,
    /// Half the monotonic interval the wall-clock read took: the anchor's error bound.
    pub uncertainty_ns: u64,
}

impl ClockAnchor {
    /// Reads the wall clock between two readings of `monotonic` (ns), keeping the tightest of a
    /// few tries (a preemption between the reads only widens one of them).
    pub fn take(monotonic: impl Fn() -> u64) -> ClockAnchor {
        let mut best: Option<ClockAnchor> = None;
        for _ in 0..5 {
            let m0 = monotonic();
            let wall = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map(|d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
                .unwrap_or(0);
            let m1 = monotonic();
            let half = m1.saturating_sub(m0) / 2;
            let a = ClockAnchor {
                monotonic_ns: m0.saturating_add(half),
                unix_ns: wall,
                uncertainty_ns: half,
            };
            if best.is_none_or(|b| a.uncertainty_ns < b.uncertainty_ns) {
                best = Some(a);
            }
        }
        best.unwrap_or_default()
    }

    /// The wall-clock time (ns since the epoch) of the monotonic time `t_ns`; None for 0 (an
    /// absent timestamp) or out of range.
    pub fn unix_of(&self, t_ns: u64) -> Option<i128> {
        (t_ns != 0)
            .then(|| i128::from(self.unix_ns) + (i128::from(t_ns) - i128::from(self.monotonic_ns)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_anchor_pairs_the_clocks_within_its_uncertainty() {
        let t = std::cell::Cell::new(1_000u64);
        // A fake monotonic clock that advances 10 ns per read.
        let a = ClockAnchor::take(|| {
            t.set(t.get() + 10);
            t.get()
        });
        assert_eq!(a.uncertainty_ns, 5);
        assert!(a.unix_ns > 1_600_000_000_000_000_000, "{a:?}");
        assert_eq!(a.unix_of(a.monotonic_ns), Some(i128::from(a.unix_ns)));
        assert_eq!(
            a.unix_of(a.monotonic_ns + 7),
            Some(i128::from(a.unix_ns) + 7)
        );
        assert_eq!(a.unix_of(0), None);
    }

    #[test]
    fn an_artifact_is_named_by_its_absolute_path_and_content_hash() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("w.bin");
        std::fs::write(&p, b"abc").unwrap();
        let a = ArtifactRef::of("td3_weights", &p).unwrap();
        // FIPS 180-2's test vector for "abc".
        assert_eq!(
            a.sha256,
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
        assert_eq!(a.bytes, 3);
        assert!(Path::new(&a.path).is_absolute());
        assert!(ArtifactRef::of("x", &dir.path().join("missing")).is_err());
    }

    #[test]
    fn this_machine_has_cores_and_a_kernel() {
        let m = Machine::this();
        assert!(m.cores >= 1);
        assert!(!m.kernel.is_empty());
    }
}
