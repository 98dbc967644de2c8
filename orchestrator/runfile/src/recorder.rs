//! The run file: every step's inputs, decision, timestamps and flags, and every event, streamed
//! to disk while the run goes on.
//!
//! ```text
//! offset size  field
//! 0      8     magic  b"CPLTRUN\0"
//! 8      4     format version (u32 LE), currently 2 (1: before the fault events; not read)
//! 12     4     reserved, zero
//! 16     ...   chunks, each: payload length n (u32 LE), CRC-32 of the payload (u32 LE),
//!              n bytes of bincode 2 (standard config, serde) encoding a Vec<Entry>
//! ```
//!
//! The first chunk holds the [`RunHeader`], the last the [`RunSummary`]. Chunks are flushed every
//! [`CHUNK_ENTRIES`] entries, so a crash loses at most the last chunk: the reader stops at a
//! truncated or corrupt chunk and reports it. The file is written as `<path>.partial` and renamed
//! to `<path>` when the run finishes, so a complete file never sits under the final name half
//! written.

use copilot_core::decision_tree::TreeConfig;
use copilot_core::evaluator::StepRecord;
use copilot_core::metrics::Metrics;
use copilot_core::scheme::Scheme;
use copilot_env::EnvConfig;
use copilot_shared::frames::Role;
use copilot_shared::validate::Reason;
use serde::{Deserialize, Serialize};
use std::fs::File;
use std::io::{BufReader, Read, Write};
use std::path::{Path, PathBuf};
use thiserror::Error;

pub const MAGIC: [u8; 8] = *b"CPLTRUN\0";
pub const VERSION: u32 = 2;
pub const CHUNK_ENTRIES: usize = 1024;
/// A chunk larger than this is corruption, not data.
const MAX_CHUNK: u32 = 256 << 20;

#[derive(Debug, Error)]
pub enum RecorderError {
    #[error("{path}: {detail}")]
    Io { path: PathBuf, detail: String },
    #[error("{path}: not a copilot run file (bad magic)")]
    BadMagic { path: PathBuf },
    #[error("{path}: run file format version {found}; this build reads version {VERSION} only (record the run again with this build, or read it with the build that wrote it)")]
    WrongVersion { path: PathBuf, found: u32 },
    #[error("{path}: the first chunk holds no run header: {detail}")]
    NoHeader { path: PathBuf, detail: String },
    #[error("cannot encode a run file entry: {0}")]
    Encode(String),
}

/// How the step loop was clocked.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum RunMode {
    /// As fast as the slowest participant allows.
    Lockstep,
    /// A fixed step rate; each agent's frame must arrive within its deadline after the state.
    Paced {
        rate_hz: f64,
        /// Per agent, in `Role::AGENTS` order.
        deadlines_ns: [u64; 3],
    },
}

/// Everything needed to interpret and re-decide the run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunHeader {
    pub run: String,
    pub scheme: Scheme,
    pub env: EnvConfig,
    pub steps: u64,
    pub seed: u64,
    pub subject: u32,
    pub tree: TreeConfig,
    pub mode: RunMode,
    pub wait: String,
    /// The command line of each role as launched.
    pub commands: Vec<(String, Vec<String>)>,
    pub started_unix_ms: u64,
}

/// Monotonic timestamps (ns) of one step; 0 where the event did not happen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct StepTimes {
    /// The environment published this step's state.
    pub state_sent: u64,
    /// The orchestrator saw the state.
    pub state_in: u64,
    /// Per agent (`Role::AGENTS` order): received the state / published its answer / the
    /// orchestrator received that answer.
    pub agent_recv: [u64; 3],
    pub agent_sent: [u64; 3],
    /// `sent_ns` of the input each agent answered (the observation frame for TD3 and the
    /// blocker, the state frame for the human).
    pub agent_input_sent: [u64; 3],
    pub agent_in: [u64; 3],
    /// Duration of `decide`.
    pub decide_ns: u64,
    pub action_sent: u64,
    /// The environment received the action.
    pub env_recv: u64,
    /// The environment published the next state.
    pub next_state_sent: u64,
    /// Paced mode: when this step's state was scheduled (0 in lockstep).
    pub scheduled: u64,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StepRow {
    pub record: StepRecord,
    pub times: StepTimes,
    /// Bit `i`: agent `Role::AGENTS[i]` missed its deadline this step.
    pub missed: u8,
    /// Bit `i`: agent `i`'s frame was malformed this step.
    pub malformed: u8,
}

/// What happened. Events concerning one role carry it in [`RunEvent::role`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum EventKind {
    /// The orchestrator started the run (before any role answered).
    Started,
    /// Every role answered step 0: the run proper starts.
    Ready,
    /// A role's process was started (first start, restart or swap).
    Spawned,
    /// A process nobody spawned joined the run (found in iceoryx2's node registry).
    Joined,
    /// Detection: the role's process died (pidfd), with its exit cause in the detail.
    Died,
    /// Detection: a live process missed its deadline and is stopped (SIGSTOP: a hang).
    Unresponsive,
    /// Detection: a live process's answer missed the step's deadline.
    DeadlineMiss,
    /// An answer to an earlier step arrived and was dropped.
    Late,
    /// Detection: a frame was rejected (treated as missing), by reason.
    Malformed {
        reason: Reason,
    },
    /// What is missing changed: the decision tree's fallback for it starts here.
    Fallback {
        /// Bit `i`: agent `Role::AGENTS[i]` is missing.
        missing: u8,
        halted: bool,
        unguarded: bool,
    },
    /// Every agent answers again: the fallback ends.
    Recovered,
    RestartScheduled,
    /// The restart policy gives up on the role: it stays down.
    GaveUp,
    /// A role that was not spawned by us died: waiting for a new process to join.
    AwaitingRejoin,
    /// A (re)started or continued role answered again.
    BackInLoop,
    /// The role's process was replaced by another command (`copilot swap`).
    Swap,
    /// A restarted environment is being fast-forwarded to the current step.
    EnvResume,
    /// The restarted environment reached the current step; `same`: its state equals the one
    /// the dead environment published last.
    EnvResumed {
        same: bool,
    },
    /// The environment published a state ahead of the current step.
    StepsLost,
    /// Stale iceoryx2 resources of dead nodes were removed.
    Cleanup,
    /// Chaos: a scheduled fault was injected / cleared (SIGCONT) / skipped (no process).
    FaultInjected,
    FaultCleared,
    FaultSkipped,
    /// A role did not exit on SIGTERM at shutdown and was killed.
    Killed,
    /// SIGINT/SIGTERM stopped the run early.
    Interrupted,
    Finished,
}

impl EventKind {
    /// The kebab-case name used in logs, reports and JSON.
    pub fn name(&self) -> &'static str {
        match self {
            EventKind::Started => "started",
            EventKind::Ready => "ready",
            EventKind::Spawned => "spawned",
            EventKind::Joined => "joined",
            EventKind::Died => "died",
            EventKind::Unresponsive => "unresponsive",
            EventKind::DeadlineMiss => "deadline-miss",
            EventKind::Late => "late",
            EventKind::Malformed { .. } => "malformed",
            EventKind::Fallback { .. } => "fallback",
            EventKind::Recovered => "recovered",
            EventKind::RestartScheduled => "restart-scheduled",
            EventKind::GaveUp => "gave-up",
            EventKind::AwaitingRejoin => "awaiting-rejoin",
            EventKind::BackInLoop => "back-in-loop",
            EventKind::Swap => "swap",
            EventKind::EnvResume => "env-resume",
            EventKind::EnvResumed { .. } => "env-resumed",
            EventKind::StepsLost => "steps-lost",
            EventKind::Cleanup => "cleanup",
            EventKind::FaultInjected => "fault-injected",
            EventKind::FaultCleared => "fault-cleared",
            EventKind::FaultSkipped => "fault-skipped",
            EventKind::Killed => "killed",
            EventKind::Interrupted => "interrupted",
            EventKind::Finished => "finished",
        }
    }

    /// Detections of a fault (death, hang, missed deadline, malformed frame).
    pub fn is_detection(&self) -> bool {
        matches!(
            self,
            EventKind::Died
                | EventKind::Unresponsive
                | EventKind::DeadlineMiss
                | EventKind::Malformed { .. }
        )
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunEvent {
    /// Monotonic nanoseconds (the clock of every timestamp in the file).
    pub t_ns: u64,
    /// The step the loop was at.
    pub step: u64,
    pub role: Option<Role>,
    pub kind: EventKind,
    /// Human-readable particulars (pid, exit cause, restart attempt, ...).
    pub detail: String,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RunSummary {
    pub steps_run: u64,
    pub metrics: Metrics,
    /// Per agent, `Role::AGENTS` order.
    pub misses: [u64; 3],
    pub malformed: [u64; 3],
    pub late: [u64; 3],
    pub interrupted: bool,
    /// Steps with at least one agent missing.
    pub degraded_steps: u64,
    /// Steps never executed / executed twice by the environment (both must be 0).
    pub lost_steps: u64,
    pub duplicated_steps: u64,
    /// Restarts per role, in `[env, human, td3, blocker]` order.
    pub restarts: [u32; 4],
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Entry {
    Header(RunHeader),
    Step(StepRow),
    Event(RunEvent),
    Summary(RunSummary),
}

fn cfg() -> bincode::config::Configuration {
    bincode::config::standard()
}

fn io_err(path: &Path, what: &str, e: std::io::Error) -> RecorderError {
    RecorderError::Io {
        path: path.to_path_buf(),
        detail: format!("{what}: {e}"),
    }
}

/// Streams entries to `<path>.partial`; [`Recorder::finish`] renames it to `<path>`.
pub struct Recorder {
    path: PathBuf,
    partial: PathBuf,
    file: File,
    pending: Vec<Entry>,
    buf: Vec<u8>,
}

impl Recorder {
    pub fn create(path: &Path, header: RunHeader) -> Result<Recorder, RecorderError> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| io_err(dir, "creating the directory", e))?;
        }
        let mut partial = path.as_os_str().to_owned();
        partial.push(".partial");
        let partial = PathBuf::from(partial);
        let mut file = File::create(&partial).map_err(|e| io_err(&partial, "creating", e))?;
        let mut head = Vec::with_capacity(16);
        head.extend_from_slice(&MAGIC);
        head.extend_from_slice(&VERSION.to_le_bytes());
        head.extend_from_slice(&0u32.to_le_bytes());
        file.write_all(&head)
            .map_err(|e| io_err(&partial, "writing", e))?;
        let mut r = Recorder {
            path: path.to_path_buf(),
            partial,
            file,
            pending: Vec::with_capacity(CHUNK_ENTRIES),
            buf: Vec::new(),
        };
        r.pending.push(Entry::Header(header));
        r.flush()?;
        Ok(r)
    }

    pub fn push(&mut self, e: Entry) -> Result<(), RecorderError> {
        self.pending.push(e);
        if self.pending.len() >= CHUNK_ENTRIES {
            self.flush()?;
        }
        Ok(())
    }

    pub fn step(&mut self, row: StepRow) -> Result<(), RecorderError> {
        self.push(Entry::Step(row))
    }

    pub fn event(&mut self, e: RunEvent) -> Result<(), RecorderError> {
        self.push(Entry::Event(e))
    }

    /// Write the pending entries as one chunk.
    pub fn flush(&mut self) -> Result<(), RecorderError> {
        if self.pending.is_empty() {
            return Ok(());
        }
        let payload = bincode::serde::encode_to_vec(&self.pending, cfg())
            .map_err(|e| RecorderError::Encode(e.to_string()))?;
        let len = u32::try_from(payload.len())
            .ok()
            .filter(|n| *n <= MAX_CHUNK)
            .ok_or_else(|| RecorderError::Encode(format!("chunk of {} bytes", payload.len())))?;
        self.buf.clear();
        self.buf.extend_from_slice(&len.to_le_bytes());
        self.buf
            .extend_from_slice(&crc32fast::hash(&payload).to_le_bytes());
        self.buf.extend_from_slice(&payload);
        self.file
            .write_all(&self.buf)
            .map_err(|e| io_err(&self.partial, "writing", e))?;
        self.pending.clear();
        Ok(())
    }

    /// A run that failed: write what is pending and leave the file as `<path>.partial` (readers
    /// open it, and report that it has no summary). Returns that name.
    pub fn abandon(mut self) -> Result<PathBuf, RecorderError> {
        self.flush()?;
        self.file
            .sync_all()
            .map_err(|e| io_err(&self.partial, "syncing", e))?;
        Ok(self.partial)
    }

    /// Write the summary, sync, and move the file to its final name. Returns that name.
    pub fn finish(mut self, summary: RunSummary) -> Result<PathBuf, RecorderError> {
        self.pending.push(Entry::Summary(summary));
        self.flush()?;
        self.file
            .sync_all()
            .map_err(|e| io_err(&self.partial, "syncing", e))?;
        std::fs::rename(&self.partial, &self.path)
            .map_err(|e| io_err(&self.path, "renaming the finished run file into place", e))?;
        Ok(self.path)
    }
}

/// Reads a run file chunk by chunk (from disk, [`RunReader::open`], or from memory,
/// [`RunReader::from_bytes`]).
pub struct RunReader {
    path: PathBuf,
    r: Box<dyn Read + Send>,
    chunk: std::vec::IntoIter<Entry>,
    /// Set when the file ends inside a chunk or a chunk fails its checksum.
    pub damaged: Option<String>,
}

impl RunReader {
    /// Open a run file (or, when `path` does not exist, the `.partial` of an unfinished run) and
    /// read its header.
    pub fn open(path: &Path) -> Result<(RunHeader, RunReader), RecorderError> {
        let path = if path.exists() {
            path.to_path_buf()
        } else {
            let mut p = path.as_os_str().to_owned();
            p.push(".partial");
            let p = PathBuf::from(p);
            if p.exists() {
                p
            } else {
                path.to_path_buf()
            }
        };
        let f = File::open(&path).map_err(|e| io_err(&path, "opening the run file", e))?;
        RunReader::start(Box::new(BufReader::new(f)), path)
    }

    /// Reads a run file held in memory (the fuzz target `runfile`, tests); `src` names it in
    /// errors. Same checks as [`RunReader::open`].
    pub fn from_bytes(bytes: Vec<u8>, src: &Path) -> Result<(RunHeader, RunReader), RecorderError> {
        RunReader::start(Box::new(std::io::Cursor::new(bytes)), src.to_path_buf())
    }

    /// Checks the file header and reads the run header from the first chunk.
    fn start(
        mut r: Box<dyn Read + Send>,
        path: PathBuf,
    ) -> Result<(RunHeader, RunReader), RecorderError> {
        let mut head = [0u8; 16];
        r.read_exact(&mut head)
            .map_err(|e| io_err(&path, "reading the file header", e))?;
        if head[..8] != MAGIC {
            return Err(RecorderError::BadMagic { path });
        }
        let version = u32::from_le_bytes([head[8], head[9], head[10], head[11]]);
        if version != VERSION {
            return Err(RecorderError::WrongVersion {
                path,
                found: version,
            });
        }
        let mut reader = RunReader {
            path: path.clone(),
            r,
            chunk: Vec::new().into_iter(),
            damaged: None,
        };
        match reader.next() {
            Some(Entry::Header(h)) => Ok((h, reader)),
            other => Err(RecorderError::NoHeader {
                path,
                detail: match (other, &reader.damaged) {
                    (_, Some(d)) => d.clone(),
                    (Some(_), None) => "it starts with another entry".into(),
                    (None, None) => "the file is empty".into(),
                },
            }),
        }
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    fn read_chunk(&mut self) -> Option<Vec<Entry>> {
        let mut lc = [0u8; 8];
        match self.r.read_exact(&mut lc[..1]) {
            Ok(()) => {}
            Err(_) => return None,
        }
        if let Err(e) = self.r.read_exact(&mut lc[1..]) {
            self.damaged = Some(format!("truncated chunk header: {e}"));
            return None;
        }
        let len = u32::from_le_bytes([lc[0], lc[1], lc[2], lc[3]]);
        let crc = u32::from_le_bytes([lc[4], lc[5], lc[6], lc[7]]);
        if len > MAX_CHUNK {
            self.damaged = Some(format!("chunk length {len} is implausible"));
            return None;
        }
        // Read what is there rather than allocate the claimed length up front: a corrupt
        // length in a short file then costs the file's size, not 256 MiB.
        let mut payload = Vec::with_capacity((len as usize).min(1 << 20));
        if let Err(e) = (&mut self.r).take(len as u64).read_to_end(&mut payload) {
            self.damaged = Some(format!("chunk ({len} bytes) cannot be read: {e}"));
            return None;
        }
        if payload.len() != len as usize {
            self.damaged = Some(format!(
                "truncated chunk: {len} bytes expected, the file ends after {}",
                payload.len()
            ));
            return None;
        }
        if crc32fast::hash(&payload) != crc {
            self.damaged = Some("chunk checksum mismatch".into());
            return None;
        }
        // A chunk whose checksum matches can still claim a string of 2^60 bytes: decode with
        // the artifact reader's allocation limit (16x the payload).
        match copilot_shared::artifact::decode_payload::<Vec<Entry>>(&payload) {
            Ok((v, _)) => Some(v),
            Err(e) => {
                self.damaged = Some(format!("chunk does not decode: {e}"));
                None
            }
        }
    }
}

impl Iterator for RunReader {
    type Item = Entry;
    fn next(&mut self) -> Option<Entry> {
        loop {
            if let Some(e) = self.chunk.next() {
                return Some(e);
            }
            if self.damaged.is_some() {
                return None;
            }
            self.chunk = self.read_chunk()?.into_iter();
        }
    }
}

/// A whole run file in memory (tests and small runs; `report` and `replay` stream instead).
#[derive(Debug, Clone, PartialEq)]
pub struct RunFile {
    pub header: RunHeader,
    pub steps: Vec<StepRow>,
    pub events: Vec<RunEvent>,
    pub summary: Option<RunSummary>,
    pub damaged: Option<String>,
}

pub fn read_all(path: &Path) -> Result<RunFile, RecorderError> {
    collect(RunReader::open(path)?)
}

/// [`read_all`] of a run file held in memory; `src` names it in errors.
pub fn read_all_from_bytes(bytes: Vec<u8>, src: &Path) -> Result<RunFile, RecorderError> {
    collect(RunReader::from_bytes(bytes, src)?)
}

fn collect((header, mut reader): (RunHeader, RunReader)) -> Result<RunFile, RecorderError> {
    let mut f = RunFile {
        header,
        steps: Vec::new(),
        events: Vec::new(),
        summary: None,
        damaged: None,
    };
    for e in reader.by_ref() {
        match e {
            Entry::Step(s) => f.steps.push(s),
            Entry::Event(e) => f.events.push(e),
            Entry::Summary(s) => f.summary = Some(s),
            Entry::Header(_) => {}
        }
    }
    f.damaged = reader.damaged.take();
    Ok(f)
}

#[cfg(test)]
pub(crate) mod tests_support {
    use super::*;
    use copilot_core::decision_tree::{decide, StepInputs};
    use copilot_env::{EnvVariant, GridEnv};
    use copilot_shared::agent::{BlockerOutput, MachineOutput};

    pub(crate) fn rows(n: u64) -> Vec<StepRow> {
        let mut env = GridEnv::new(EnvConfig::new(EnvVariant::Visible), 3).unwrap();
        (0..n)
            .map(|step| {
                let state = env.full_state();
                let inputs = StepInputs {
                    human: None,
                    td3: Some(MachineOutput {
                        action: copilot_env::OraclePolicy::decide(&state.obs),
                        proto: [0.0; 4],
                    }),
                    blocker: Some(BlockerOutput::none()),
                };
                let decision = decide(Scheme::Td3, &TreeConfig::default(), &inputs);
                let info = env.step_action(decision.executed);
                StepRow {
                    record: StepRecord {
                        step,
                        state,
                        inputs,
                        decision,
                        info,
                    },
                    times: StepTimes {
                        state_sent: step,
                        ..StepTimes::default()
                    },
                    missed: 0,
                    malformed: 0,
                }
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::tests_support::rows;
    use super::*;
    use copilot_env::EnvVariant;

    fn header() -> RunHeader {
        RunHeader {
            run: "t".into(),
            scheme: Scheme::Td3,
            env: EnvConfig::new(EnvVariant::Visible),
            steps: 3000,
            seed: 1,
            subject: 1,
            tree: TreeConfig::default(),
            mode: RunMode::Lockstep,
            wait: "event".into(),
            commands: vec![("env".into(), vec!["copilot-env".into()])],
            started_unix_ms: 0,
        }
    }

    #[test]
    fn round_trip_and_truncation_loses_at_most_the_last_chunk() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("r.run");
        let rs = rows(3000);
        let mut rec = Recorder::create(&path, header()).unwrap();
        for r in &rs {
            rec.step(*r).unwrap();
        }
        let ev = RunEvent {
            t_ns: 5,
            step: 7,
            role: Some(Role::Td3),
            kind: EventKind::Malformed {
                reason: Reason::BadPosterior,
            },
            detail: "sum 1.2".into(),
        };
        rec.event(ev.clone()).unwrap();
        let summary = RunSummary {
            steps_run: 3000,
            metrics: Metrics::default(),
            misses: [0, 1, 0],
            malformed: [0; 3],
            late: [0; 3],
            interrupted: false,
            degraded_steps: 1,
            lost_steps: 0,
            duplicated_steps: 0,
            restarts: [0, 0, 1, 0],
        };
        let out = rec.finish(summary).unwrap();
        let f = read_all(&out).unwrap();
        assert_eq!(f.header, header());
        assert_eq!(f.steps, rs);
        assert_eq!(f.events, vec![ev]);
        assert_eq!(f.summary, Some(summary));
        assert_eq!(f.damaged, None);

        // Cut the file in the middle of the last chunk: everything before it survives.
        let bytes = std::fs::read(&out).unwrap();
        let cut = dir.path().join("cut.run");
        std::fs::write(&cut, &bytes[..bytes.len() - 10]).unwrap();
        let g = read_all(&cut).unwrap();
        assert!(g.damaged.is_some());
        assert_eq!(g.steps.len(), 2048);
        assert_eq!(g.steps[..], rs[..2048]);

        let mut bad = bytes.clone();
        bad[0] = b'X';
        std::fs::write(&cut, &bad).unwrap();
        assert!(matches!(
            RunReader::open(&cut),
            Err(RecorderError::BadMagic { .. })
        ));
        let mut bad = bytes;
        bad[8] = 9;
        std::fs::write(&cut, &bad).unwrap();
        assert!(matches!(
            RunReader::open(&cut),
            Err(RecorderError::WrongVersion { found: 9, .. })
        ));
        // A file of the format before the fault events.
        bad[8] = 1;
        std::fs::write(&cut, &bad).unwrap();
        let e = RunReader::open(&cut).err().unwrap().to_string();
        assert!(
            e.contains("version 1") && e.contains("record the run again"),
            "{e}"
        );
    }

    /// A small finished run file (3 chunks: header, 1024 + 1 steps and an event, summary).
    fn small_run(dir: &Path) -> Vec<u8> {
        let path = dir.join("s.run");
        let mut rec = Recorder::create(&path, header()).unwrap();
        for r in rows(CHUNK_ENTRIES as u64 + 1) {
            rec.step(r).unwrap();
        }
        rec.event(RunEvent {
            t_ns: 1,
            step: 2,
            role: Some(Role::Human),
            kind: EventKind::Died,
            detail: "signal 9".into(),
        })
        .unwrap();
        let summary = RunSummary {
            steps_run: CHUNK_ENTRIES as u64 + 1,
            metrics: Metrics::default(),
            misses: [0; 3],
            malformed: [0; 3],
            late: [0; 3],
            interrupted: false,
            degraded_steps: 0,
            lost_steps: 0,
            duplicated_steps: 0,
            restarts: [0; 4],
        };
        std::fs::read(rec.finish(summary).unwrap()).unwrap()
    }

    /// The file header and one chunk framing `payload` with a correct checksum.
    fn framed(payload: &[u8]) -> Vec<u8> {
        let mut b = Vec::new();
        b.extend_from_slice(&MAGIC);
        b.extend_from_slice(&VERSION.to_le_bytes());
        b.extend_from_slice(&0u32.to_le_bytes());
        b.extend_from_slice(&(payload.len() as u32).to_le_bytes());
        b.extend_from_slice(&crc32fast::hash(payload).to_le_bytes());
        b.extend_from_slice(payload);
        b
    }

    #[test]
    fn from_bytes_reads_what_the_file_reader_reads() {
        let dir = tempfile::tempdir().unwrap();
        let bytes = small_run(dir.path());
        let on_disk = read_all(&dir.path().join("s.run")).unwrap();
        let in_memory = read_all_from_bytes(bytes.clone(), Path::new("mem.run")).unwrap();
        assert_eq!(in_memory, on_disk);
        assert_eq!(in_memory.steps.len(), CHUNK_ENTRIES + 1);
        let e = RunReader::from_bytes(bytes[..10].to_vec(), Path::new("mem.run"))
            .err()
            .unwrap();
        assert!(e.to_string().contains("mem.run"), "{e}");
    }

    #[test]
    fn runfile_huge_string_claim_in_a_valid_chunk_is_refused() {
        // Regression: a chunk whose CRC matches but whose payload claims a string of 2^40
        // bytes made bincode (no limit) try to allocate it: an abort, not an error.
        // Vec<Entry> of length 1, variant 0 (Header), `run` of length 2^40 (varint 0xfd + u64).
        let mut payload = vec![1u8, 0u8, 0xfd];
        payload.extend_from_slice(&(1u64 << 40).to_le_bytes());
        payload.extend_from_slice(b"abc");
        let e = RunReader::from_bytes(framed(&payload), Path::new("x.run"))
            .err()
            .unwrap();
        assert!(
            matches!(&e, RecorderError::NoHeader { detail, .. } if detail.contains("does not decode")),
            "{e}"
        );
    }

    #[test]
    fn runfile_chunk_length_beyond_the_file_is_not_allocated() {
        // A 24-byte file whose chunk claims 256 MiB: reported as truncated (the reader used to
        // allocate the claimed length before reading).
        let mut b = framed(&[]);
        b[16..20].copy_from_slice(&MAX_CHUNK.to_le_bytes());
        let e = RunReader::from_bytes(b, Path::new("x.run")).err().unwrap();
        assert!(
            e.to_string()
                .contains("truncated chunk: 268435456 bytes expected, the file ends after 0"),
            "{e}"
        );
    }

    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig {
            cases: std::env::var("PROPTEST_CASES").ok().and_then(|c| c.parse().ok()).unwrap_or(64),
            ..ProptestConfig::default()
        })]

        #[test]
        fn runfile_mutations_never_panic(
            flips in proptest::collection::vec((any::<usize>(), any::<u8>()), 0..8),
            cut in any::<usize>(),
            payload in proptest::collection::vec(any::<u8>(), 0..256),
        ) {
            // Whole files (checksums then mostly fail) and arbitrary payloads in valid chunks
            // (the bincode decoder itself sees the bytes).
            static RUN: std::sync::OnceLock<Vec<u8>> = std::sync::OnceLock::new();
            let mut bytes = RUN
                .get_or_init(|| small_run(tempfile::tempdir().unwrap().path()))
                .clone();
            for &(i, b) in &flips {
                let n = bytes.len();
                bytes[i % n] = b;
            }
            bytes.truncate(cut % (bytes.len() + 1));
            let _ = read_all_from_bytes(bytes, Path::new("p.run"));
            let _ = read_all_from_bytes(framed(&payload), Path::new("p.run"));
        }
    }
}
