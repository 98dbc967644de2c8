//! Reading a run file back, also one cut short by a crash: chunk by chunk, stopping at the
//! first truncated or corrupt chunk, or the first entry holding values no run records
//! (validate.rs), and saying so.

use super::*;

/// Reads a run file chunk by chunk (from disk, [`RunReader::open`], or from memory,
/// [`RunReader::from_bytes`]).
pub struct RunReader {
    path: PathBuf,
    r: Box<dyn Read + Send>,
    version: u32,
    /// A format-5-layout chunk being read (formats 5 and 6).
    chunk5: Option<v5::Entries>,
    /// A columns chunk being read (format 7; its buffers reused chunk after chunk), and what the chunks
    /// before carried.
    chunk6: chunk::Decoded,
    cx: steps::Context,
    payload: Vec<u8>,
    /// Set when the file ends inside a chunk, a chunk fails its checksum or an entry its
    /// validation.
    pub damaged: Option<String>,
    /// The run header's grid size, once read: every step's state must be on that grid.
    grid_size: Option<i32>,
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
        if !(OLDEST_READ..=VERSION).contains(&version) {
            return Err(RecorderError::WrongVersion {
                path,
                found: version,
            });
        }
        let reserved = u32::from_le_bytes([head[12], head[13], head[14], head[15]]);
        if reserved != 0 {
            return Err(RecorderError::Reserved {
                path,
                found: reserved,
            });
        }
        let mut reader = RunReader {
            path: path.clone(),
            r,
            version,
            chunk5: None,
            chunk6: chunk::Decoded::default(),
            cx: steps::Context::new(),
            payload: Vec::new(),
            damaged: None,
            grid_size: None,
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

    /// Reads and decodes the next chunk; false at the end of the file or at damage.
    fn read_chunk(&mut self) -> bool {
        let mut lc = [0u8; 8];
        match self.r.read_exact(&mut lc[..1]) {
            Ok(()) => {}
            Err(_) => return false,
        }
        if let Err(e) = self.r.read_exact(&mut lc[1..]) {
            self.damaged = Some(format!("truncated chunk header: {e}"));
            return false;
        }
        let len = u32::from_le_bytes([lc[0], lc[1], lc[2], lc[3]]);
        let crc = u32::from_le_bytes([lc[4], lc[5], lc[6], lc[7]]);
        if len > MAX_CHUNK {
            self.damaged = Some(format!("chunk length {len} is implausible"));
            return false;
        }
        // Read what is there rather than allocate the claimed length up front: a corrupt
        // length in a short file then costs the file's size, not 256 MiB.
        let mut payload = std::mem::take(&mut self.payload);
        payload.clear();
        payload.reserve((len as usize).min(1 << 20));
        let read = (&mut self.r).take(len as u64).read_to_end(&mut payload);
        let ok = self.check(read, &payload, len, crc) && self.decode(&payload);
        self.payload = payload;
        ok
    }

    fn check(&mut self, read: std::io::Result<usize>, payload: &[u8], len: u32, crc: u32) -> bool {
        if let Err(e) = read {
            self.damaged = Some(format!("chunk ({len} bytes) cannot be read: {e}"));
            return false;
        }
        if payload.len() != len as usize {
            self.damaged = Some(format!(
                "truncated chunk: {len} bytes expected, the file ends after {}",
                payload.len()
            ));
            return false;
        }
        if crc32fast::hash(payload) != crc {
            self.damaged = Some("chunk checksum mismatch".into());
            return false;
        }
        true
    }

    fn decode(&mut self, payload: &[u8]) -> bool {
        let done = if self.version < COLUMNS_FROM {
            v5::decode(payload).map(|e| self.chunk5 = Some(e))
        } else {
            chunk::decode(payload, &mut self.cx, &mut self.chunk6)
        };
        match done {
            Ok(()) => true,
            Err(e) => {
                self.damaged = Some(format!("chunk {e}"));
                false
            }
        }
    }

    fn next_in_chunk(&mut self) -> Option<Entry> {
        match self.chunk5.as_mut() {
            Some(c) => c.next(),
            None => self.chunk6.next(),
        }
    }
}

impl Iterator for RunReader {
    type Item = Entry;
    fn next(&mut self) -> Option<Entry> {
        loop {
            if let Some(e) = self.next_in_chunk() {
                if let Err(why) = validate::entry(&e, self.grid_size) {
                    // Damage like a failed checksum: nothing after it is read.
                    self.damaged = Some(format!("invalid entry: {why}"));
                    self.chunk5 = None;
                    self.chunk6 = chunk::Decoded::default();
                    return None;
                }
                if let Entry::Header(h) = &e {
                    self.grid_size = Some(h.env.size);
                }
                return Some(e);
            }
            if self.damaged.is_some() {
                return None;
            }
            self.chunk5 = None;
            if !self.read_chunk() {
                return None;
            }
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
