//! Writing a run file: entries gathered into chunks of [`CHUNK_ENTRIES`], coded as columns
//! (chunk.rs) and appended to `<path>.partial` by a writer thread, the file renamed to `<path>`
//! when the run finishes.
//!
//! The step loop only hands a full chunk over (a channel send): coding 1024 steps takes a few
//! hundred microseconds, which must not land inside one step of a paced loop. The channel
//! holds [`QUEUED_CHUNKS`]; a writer that falls further behind makes the loop wait rather than
//! the queue grow without bound.

use super::*;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender};
use std::sync::Arc;
use std::thread::JoinHandle;

/// Chunks handed to the writer thread and not yet written.
const QUEUED_CHUNKS: usize = 4;

/// Streams entries to `<path>.partial`; [`Recorder::finish`] renames it to `<path>`.
pub struct Recorder {
    path: PathBuf,
    partial: PathBuf,
    pending: Vec<Entry>,
    tx: Option<SyncSender<Vec<Entry>>>,
    /// Emptied batches coming back from the writer thread: a chunk is ~1024 x 400 bytes, and
    /// a fresh allocation of that size is fresh pages (page faults) every chunk.
    spent: Receiver<Vec<Entry>>,
    worker: Option<JoinHandle<Result<File, RecorderError>>>,
    /// Set by the writer thread when it stopped on an error (joined to get it).
    failed: Arc<AtomicBool>,
}

/// What the writer keeps between chunks: the coding context and its buffers.
pub(super) struct Framer {
    cx: steps::Context,
    rows: Vec<StepRow>,
    payload: Vec<u8>,
}

impl Framer {
    pub(super) fn new() -> Framer {
        Framer {
            cx: steps::Context::new(),
            rows: Vec::new(),
            payload: Vec::new(),
        }
    }

    /// One chunk as it goes into the file: length, CRC-32, payload.
    pub(super) fn frame(
        &mut self,
        entries: &[Entry],
        out: &mut Vec<u8>,
    ) -> Result<(), RecorderError> {
        chunk::encode(entries, &mut self.cx, &mut self.rows, &mut self.payload)
            .map_err(RecorderError::Encode)?;
        let payload = &self.payload;
        let len = u32::try_from(payload.len())
            .ok()
            .filter(|n| *n <= MAX_CHUNK)
            .ok_or_else(|| RecorderError::Encode(format!("chunk of {} bytes", payload.len())))?;
        out.clear();
        out.extend_from_slice(&len.to_le_bytes());
        out.extend_from_slice(&crc32fast::hash(payload).to_le_bytes());
        out.extend_from_slice(payload);
        Ok(())
    }
}

impl Recorder {
    /// Creates `<path>.partial` (0600, in a folder made 0700) and writes the file header and
    /// the run header before returning, so a path that cannot be written fails here.
    pub fn create(path: &Path, header: RunHeader) -> Result<Recorder, RecorderError> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            copilot_protocol::artifact::create_private_dir_all(dir)
                .map_err(|e| io_err(dir, "creating the directory", e))?;
        }
        let mut partial = path.as_os_str().to_owned();
        partial.push(".partial");
        let partial = PathBuf::from(partial);
        // 0600: a run holds a participant's decoded EEG and actions.
        let mut file = copilot_protocol::artifact::create_private_file(&partial)
            .map_err(|e| io_err(&partial, "creating", e))?;
        let mut buf = Vec::with_capacity(1024);
        buf.extend_from_slice(&MAGIC);
        buf.extend_from_slice(&VERSION.to_le_bytes());
        buf.extend_from_slice(&0u32.to_le_bytes());
        let mut framer = Framer::new();
        let mut chunk = Vec::new();
        framer.frame(&[Entry::Header(header)], &mut chunk)?;
        buf.extend_from_slice(&chunk);
        file.write_all(&buf)
            .map_err(|e| io_err(&partial, "writing", e))?;
        let (tx, rx) = sync_channel::<Vec<Entry>>(QUEUED_CHUNKS);
        let (give_back, spent) = sync_channel::<Vec<Entry>>(QUEUED_CHUNKS + 1);
        let failed = Arc::new(AtomicBool::new(false));
        let flag = failed.clone();
        let name = partial.clone();
        let worker = std::thread::Builder::new()
            .name("run-file".into())
            .spawn(move || {
                let mut buf = Vec::new();
                for mut entries in rx {
                    let written = framer.frame(&entries, &mut buf).and_then(|()| {
                        file.write_all(&buf)
                            .map_err(|e| io_err(&name, "writing", e))
                    });
                    if let Err(e) = written {
                        flag.store(true, Ordering::Release);
                        return Err(e);
                    }
                    entries.clear();
                    // The recorder may be gone (finishing) or have enough spare: drop it then.
                    let _ = give_back.try_send(entries);
                }
                Ok(file)
            })
            .map_err(|e| io_err(&partial, "starting the writer thread", e))?;
        Ok(Recorder {
            path: path.to_path_buf(),
            partial,
            pending: Vec::with_capacity(CHUNK_ENTRIES),
            tx: Some(tx),
            spent,
            worker: Some(worker),
            failed,
        })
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

    /// Hands the pending entries to the writer thread as one chunk; the writer's error, if it
    /// stopped on one.
    pub fn flush(&mut self) -> Result<(), RecorderError> {
        if self.failed.load(Ordering::Acquire) {
            return Err(self.stop().err().unwrap_or_else(|| self.gone()));
        }
        if self.pending.is_empty() {
            return Ok(());
        }
        let next = self
            .spent
            .try_recv()
            .unwrap_or_else(|_| Vec::with_capacity(CHUNK_ENTRIES));
        let batch = std::mem::replace(&mut self.pending, next);
        match self.tx.as_ref().map(|tx| tx.send(batch)) {
            Some(Ok(())) => Ok(()),
            _ => Err(self.stop().err().unwrap_or_else(|| self.gone())),
        }
    }

    /// The error of a writer that is gone without saying why.
    fn gone(&self) -> RecorderError {
        io_err(
            &self.partial,
            "writing",
            std::io::Error::other("the run file's writer thread stopped"),
        )
    }

    /// Closes the queue and waits for the writer: the file, with every chunk handed over
    /// written, or the writer's error.
    fn stop(&mut self) -> Result<File, RecorderError> {
        self.tx = None;
        match self.worker.take().map(JoinHandle::join) {
            Some(Ok(r)) => r,
            Some(Err(_)) => Err(io_err(
                &self.partial,
                "writing",
                std::io::Error::other("the run file's writer thread panicked"),
            )),
            None => Err(self.gone()),
        }
    }

    /// Writes everything pending and syncs the file.
    fn drain(&mut self) -> Result<(), RecorderError> {
        self.flush()?;
        let file = self.stop()?;
        file.sync_all()
            .map_err(|e| io_err(&self.partial, "syncing", e))
    }

    /// A run that failed: write what is pending and leave the file as `<path>.partial` (readers
    /// open it, and report that it has no summary). Returns that name.
    pub fn abandon(mut self) -> Result<PathBuf, RecorderError> {
        self.drain()?;
        Ok(self.partial.clone())
    }

    /// Write the summary, sync, and move the file to its final name. Returns that name.
    pub fn finish(mut self, summary: RunSummary) -> Result<PathBuf, RecorderError> {
        self.pending.push(Entry::Summary(summary));
        self.drain()?;
        std::fs::rename(&self.partial, &self.path)
            .map_err(|e| io_err(&self.path, "renaming the finished run file into place", e))?;
        Ok(self.path.clone())
    }
}

impl Drop for Recorder {
    /// A recorder dropped without [`Recorder::finish`] or [`Recorder::abandon`] (an error path
    /// of its owner) still writes what it was given: the `.partial` file keeps every step.
    fn drop(&mut self) {
        if self.worker.is_some() {
            if let Err(e) = self.drain() {
                tracing::warn!(error = %e, "finishing the unfinished run file");
            }
        }
    }
}
