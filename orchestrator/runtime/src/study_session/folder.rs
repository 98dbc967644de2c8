//! The session folder: `<runs folder>/<session>/`, one run file per block (`<block>.run`) and
//! the index `session.toml` (written atomically after every change). What is done is read from
//! the truth, the run files: a block whose file is complete with its steps is done; a block
//! with a `.partial` that no live process records is redone under the same name after the
//! stale file is removed; a finished file that is not complete (interrupted, damaged, short) is
//! set aside as `<block>.attempt-N.run` (kept, and listed in the index) and the block redone.

use super::protocol::{Block, Protocol};
use super::SessionFileError as E;
use crate::run_state::{self, RunState};
use copilot_runfile::recorder::{Entry, RunReader};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The index's name in the session folder.
pub const INDEX_FILE: &str = "session.toml";

/// The index of a session folder: the protocol, the order, and every block's state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SessionIndex {
    pub session: String,
    /// The protocol file (absolute).
    pub protocol: String,
    pub participant: u32,
    pub subject: Option<u32>,
    /// `latin-square` (row `participant - 1` of the balanced Latin square) or `as-listed`.
    pub order: String,
    pub created_unix_ms: u64,
    pub updated_unix_ms: u64,
    /// The blocks in the order they run.
    pub block: Vec<IndexBlock>,
}

/// One block of the index.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IndexBlock {
    /// Its place in the session's order (1-based).
    pub position: usize,
    pub name: String,
    /// Its place in the protocol file (1-based).
    pub listed: usize,
    pub scheme: String,
    pub env: String,
    pub steps: u64,
    pub seed: u64,
    /// The run's name.
    pub run: String,
    /// The run file, in the session folder.
    pub file: String,
    /// pending, running, complete, interrupted or failed.
    pub state: String,
    pub steps_run: u64,
    /// How many times the block was started.
    pub attempts: u32,
    /// Earlier, incomplete recordings of the block, kept beside it.
    pub set_aside: Vec<String>,
    pub finished_unix_ms: Option<u64>,
}

impl IndexBlock {
    fn of(p: &Protocol, position: usize, b: &Block) -> IndexBlock {
        IndexBlock {
            position,
            name: b.name.clone(),
            listed: b.listed,
            scheme: b.scheme.name().into(),
            env: b.env.name().into(),
            steps: b.steps,
            seed: b.seed,
            run: format!("{}-{}", p.name, b.name),
            file: format!("{}.run", b.name),
            state: "pending".into(),
            steps_run: 0,
            attempts: 0,
            set_aside: Vec::new(),
            finished_unix_ms: None,
        }
    }

    /// What the protocol asks of the block (not what happened to it).
    fn asked(&self) -> (usize, &str, usize, &str, &str, u64, u64) {
        (
            self.position,
            &self.name,
            self.listed,
            &self.scheme,
            &self.env,
            self.steps,
            self.seed,
        )
    }
}

/// What a block's files say.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum BlockFound {
    /// Its run file is complete with every step.
    Done { steps: u64 },
    /// Nothing left of it (any stale or incomplete file removed or set aside): run it.
    ToRun,
}

/// An open session folder and its index.
pub struct SessionFolder {
    pub dir: PathBuf,
    pub index: SessionIndex,
}

fn io(path: &Path, e: impl std::fmt::Display) -> E {
    E::Io {
        path: path.to_path_buf(),
        detail: e.to_string(),
    }
}

impl SessionIndex {
    /// The index a fresh session of `p` starts with.
    pub fn new(p: &Protocol) -> SessionIndex {
        let now = crate::session::unix_ms();
        SessionIndex {
            session: p.name.clone(),
            protocol: p.path.display().to_string(),
            participant: p.participant,
            subject: p.subject,
            order: p.order.name().into(),
            created_unix_ms: now,
            updated_unix_ms: now,
            block: p
                .ordered()
                .into_iter()
                .enumerate()
                .map(|(i, b)| IndexBlock::of(p, i + 1, b))
                .collect(),
        }
    }

    /// Read the index of a session folder.
    pub fn load(dir: &Path) -> Result<SessionIndex, E> {
        let path = dir.join(INDEX_FILE);
        let text = copilot_protocol::artifact::read_text_bounded(
            &path,
            copilot_protocol::artifact::MAX_TEXT_BYTES,
        )
        .map_err(|e| E::Index {
            path: path.clone(),
            detail: format!(
                "cannot read: {e} (a session folder is made by `copilot session PROTOCOL.toml`)"
            ),
        })?;
        toml::from_str(&text).map_err(|e| E::Index {
            path,
            detail: e.to_string(),
        })
    }

    /// The run file of each block, in the session's order.
    pub fn run_files(&self, dir: &Path) -> Vec<(&IndexBlock, PathBuf)> {
        self.block.iter().map(|b| (b, dir.join(&b.file))).collect()
    }
}

impl SessionFolder {
    /// The folder of `p` under `runs_dir`: made (0700) with a fresh index, or opened and checked
    /// against `p` (same participant, blocks and order), so that a resumed session is the
    /// session that was started. `runs_dir` is made too when `make_runs_dir` (the default runs
    /// folder, as `copilot run` makes it); a folder given must exist.
    pub fn open(p: &Protocol, runs_dir: &Path, make_runs_dir: bool) -> Result<SessionFolder, E> {
        let dir = runs_dir.join(&p.name);
        let fresh = SessionIndex::new(p);
        if dir.join(INDEX_FILE).exists() {
            let index = SessionIndex::load(&dir)?;
            check_same(&index, &fresh).map_err(|detail| E::Changed {
                dir: dir.clone(),
                detail,
            })?;
            return Ok(SessionFolder { dir, index });
        }
        if !make_runs_dir && !runs_dir.is_dir() {
            return Err(io(
                runs_dir,
                "no such folder: make it, or leave --dir out for the runs folder",
            ));
        }
        copilot_protocol::artifact::create_private_dir_all(&dir).map_err(|e| io(&dir, e))?;
        let mut f = SessionFolder { dir, index: fresh };
        f.write()?;
        Ok(f)
    }

    /// Write the index atomically.
    pub fn write(&mut self) -> Result<(), E> {
        self.index.updated_unix_ms = crate::session::unix_ms();
        let path = self.dir.join(INDEX_FILE);
        let text = toml::to_string(&self.index).map_err(|e| io(&path, e))?;
        let head = "# The index of a study session (`copilot session`): the protocol, the order of its\n# blocks and each block's state. Rewritten after every block; the run files are the truth.\n";
        copilot_protocol::artifact::write_atomic(&path, format!("{head}{text}").as_bytes())
            .map_err(|e| io(&path, e))
    }

    /// The run file of block `i` (in the session's order).
    pub fn run_file(&self, i: usize) -> PathBuf {
        self.dir
            .join(self.index.block.get(i).map_or("", |b| b.file.as_str()))
    }

    /// What block `i`'s files say, after clearing what must not stay: a stale `.partial` is
    /// removed (never one a live process records: that is an error with its pid), an
    /// incomplete finished file set aside.
    pub fn settle(&mut self, i: usize) -> Result<BlockFound, E> {
        let Some(b) = self.index.block.get(i).cloned() else {
            return Ok(BlockFound::ToRun);
        };
        let file = self.run_file(i);
        let mut partial = file.clone().into_os_string();
        partial.push(".partial");
        let partial = PathBuf::from(partial);
        if partial.exists() {
            if let Some(pid) = run_state::live_pid(&b.run) {
                return Err(E::Live {
                    block: b.name,
                    run: b.run,
                    pid,
                });
            }
            std::fs::remove_file(&partial).map_err(|e| io(&partial, e))?;
            tracing::info!(block = %b.name, "removed the stale .partial of an unfinished run");
            // The killed run's roles may still be exiting: its name is free only once they are.
            run_state::wait_until_gone(&b.run, std::time::Duration::from_secs(10)).map_err(
                |pids| E::Leftover {
                    block: b.name.clone(),
                    run: b.run.clone(),
                    pids,
                },
            )?;
        }
        if !file.exists() {
            return Ok(BlockFound::ToRun);
        }
        let (state, steps) = read_state(&file);
        if state == Some(RunState::Complete) && steps == b.steps {
            return Ok(BlockFound::Done { steps });
        }
        let n = b.set_aside.len() + 1;
        let aside = format!("{}.attempt-{n}.run", b.name);
        std::fs::rename(&file, self.dir.join(&aside)).map_err(|e| io(&file, e))?;
        if let Some(ib) = self.index.block.get_mut(i) {
            ib.set_aside.push(aside);
        }
        Ok(BlockFound::ToRun)
    }

    /// Set block `i`'s state (and the steps it ran), and write the index.
    pub fn record(&mut self, i: usize, state: &str, steps_run: u64) -> Result<(), E> {
        let now = crate::session::unix_ms();
        if let Some(b) = self.index.block.get_mut(i) {
            if state == "running" {
                b.attempts = b.attempts.saturating_add(1);
                b.run = attempt_run_name(&b.run, b.attempts);
                b.finished_unix_ms = None;
            } else {
                b.finished_unix_ms = Some(now);
            }
            b.state = state.into();
            b.steps_run = steps_run;
        }
        self.write()
    }
}

/// The run name of a block's attempt `n`: the block's name for the first, `-a<n>` after it for
/// the others. A SIGKILLed attempt can leave iceoryx2 services half made (a creator killed while
/// creating them), which its name would meet again; a new attempt starts under a new name.
pub fn attempt_run_name(run: &str, n: u32) -> String {
    let base = match run.rsplit_once("-a") {
        Some((b, k)) if !k.is_empty() && k.bytes().all(|c| c.is_ascii_digit()) => b,
        _ => run,
    };
    if n <= 1 {
        base.to_string()
    } else {
        format!("{base}-a{n}")
    }
}

impl SessionFolder {
    /// The run name block `i`'s next attempt will have.
    pub fn next_run_name(&self, i: usize) -> Option<String> {
        let b = self.index.block.get(i)?;
        Some(attempt_run_name(&b.run, b.attempts.saturating_add(1)))
    }
}

/// The state of a finished run file and its step count (`None`: unreadable).
pub fn read_state(file: &Path) -> (Option<RunState>, u64) {
    let Ok((h, mut reader)) = RunReader::open(file) else {
        return (None, 0);
    };
    let (mut steps, mut summary) = (0u64, None);
    for e in reader.by_ref() {
        match e {
            Entry::Step(_) => steps += 1,
            Entry::Summary(s) => summary = Some(s),
            _ => {}
        }
    }
    let state = RunState::of(&h, reader.damaged.as_deref(), summary.as_ref());
    (Some(state), steps)
}

/// Whether the index on disk is of the same session as the protocol now: participant, order
/// rule and every block as asked.
fn check_same(on_disk: &SessionIndex, now: &SessionIndex) -> Result<(), String> {
    if on_disk.session != now.session
        || on_disk.participant != now.participant
        || on_disk.order != now.order
    {
        return Err(format!(
            "it holds session {} of participant {} ({}), the protocol now says session {} of participant {} ({})",
            on_disk.session, on_disk.participant, on_disk.order, now.session, now.participant, now.order
        ));
    }
    if on_disk.block.len() != now.block.len() {
        return Err(format!(
            "it has {} blocks, the protocol now {}",
            on_disk.block.len(),
            now.block.len()
        ));
    }
    for (a, b) in on_disk.block.iter().zip(&now.block) {
        if a.asked() != b.asked() {
            return Err(format!(
                "its block {} ({} {} {} steps seed {}) is {} ({} {} {} steps seed {}) in the protocol now",
                a.position, a.name, a.scheme, a.steps, a.seed, b.name, b.scheme, b.env, b.steps, b.seed
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    #[test]
    fn every_attempt_after_the_first_has_its_own_run_name() {
        assert_eq!(attempt_run_name("s-b1", 1), "s-b1");
        assert_eq!(attempt_run_name("s-b1", 2), "s-b1-a2");
        assert_eq!(attempt_run_name("s-b1-a2", 3), "s-b1-a3");
        // A block whose own name ends like an attempt keeps it on the first.
        assert_eq!(attempt_run_name("s-x-ab", 2), "s-x-ab-a2");
    }

    use super::*;

    const FILE: &str = r#"
[session]
name = "s1"
participant = 2
[[block]]
scheme = "co-fb"
env = "invisible"
steps = 10
seed = 1
[[block]]
scheme = "td3"
env = "visible"
steps = 10
seed = 2
"#;

    #[test]
    fn the_index_round_trips_and_a_changed_protocol_is_refused() {
        let d = tempfile::tempdir().unwrap();
        let p = Protocol::parse(FILE, Path::new("/x/s1.toml")).unwrap();
        let mut f = SessionFolder::open(&p, d.path(), false).unwrap();
        assert_eq!(f.index.block.len(), 2);
        // Participant 2 of two conditions: row 1 of the square, the second block first.
        assert_eq!(f.index.block[0].name, "b2");
        f.record(0, "running", 0).unwrap();
        let again = SessionFolder::open(&p, d.path(), false).unwrap();
        assert_eq!(again.index, f.index);
        assert_eq!(again.index.block[0].attempts, 1);
        let changed = Protocol::parse(
            &FILE.replace("seed = 2", "seed = 3"),
            Path::new("/x/s1.toml"),
        )
        .unwrap();
        let e = SessionFolder::open(&changed, d.path(), false)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(e.contains("seed 2") && e.contains("another name"), "{e}");
    }

    #[test]
    fn a_runs_folder_given_must_exist_the_default_one_is_made() {
        let d = tempfile::tempdir().unwrap();
        let p = Protocol::parse(FILE, Path::new("/x/s1.toml")).unwrap();
        let missing = d.path().join("nope");
        let e = SessionFolder::open(&p, &missing, false)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(e.contains("no such folder"), "{e}");
        assert!(!missing.exists());
        let f = SessionFolder::open(&p, &missing.join("runs"), true).unwrap();
        assert!(f.dir.join(INDEX_FILE).is_file());
    }

    #[test]
    fn a_stale_partial_is_removed_and_an_incomplete_file_set_aside() {
        let d = tempfile::tempdir().unwrap();
        let p = Protocol::parse(FILE, Path::new("/x/s1.toml")).unwrap();
        let mut f = SessionFolder::open(&p, d.path(), false).unwrap();
        assert_eq!(f.settle(0).unwrap(), BlockFound::ToRun);
        let file = f.run_file(0);
        let partial = PathBuf::from(format!("{}.partial", file.display()));
        std::fs::write(&partial, b"torn").unwrap();
        assert_eq!(f.settle(0).unwrap(), BlockFound::ToRun);
        assert!(!partial.exists());
        std::fs::write(&file, b"not a run file").unwrap();
        assert_eq!(f.settle(0).unwrap(), BlockFound::ToRun);
        assert!(!file.exists());
        assert!(f.dir.join("b2.attempt-1.run").exists());
        assert_eq!(f.index.block[0].set_aside, ["b2.attempt-1.run"]);
    }
}
