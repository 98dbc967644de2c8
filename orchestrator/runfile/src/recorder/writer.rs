//! Writing a run file: entries buffered into CRC-framed chunks of `<path>.partial`, renamed to
//! `<path>` when the run finishes.

use super::*;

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
            copilot_protocol::artifact::create_private_dir_all(dir)
                .map_err(|e| io_err(dir, "creating the directory", e))?;
        }
        let mut partial = path.as_os_str().to_owned();
        partial.push(".partial");
        let partial = PathBuf::from(partial);
        // 0600: a run holds a participant's decoded EEG and actions.
        let mut file = copilot_protocol::artifact::create_private_file(&partial)
            .map_err(|e| io_err(&partial, "creating", e))?;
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
