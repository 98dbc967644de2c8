//! The artifact envelope: every file the system writes for another process to load
//! (calibration, weights, run files' headers) is one serde value wrapped as
//!
//! ```text
//! offset size  field
//! 0      8     magic  b"COPILOT\0"
//! 8      4     kind   four ASCII bytes naming the payload type, e.g. b"CALB", b"TD3W"
//! 12     4     format version of that payload type (u32 little endian)
//! 16     8     payload length in bytes (u64 LE)
//! 24     4     CRC-32 (IEEE) of the payload (u32 LE)
//! 28     4     reserved, zero
//! 32     n     payload: bincode 2 (standard config) encoding of the serde value
//! ```
//!
//! Files are written to a temporary sibling and renamed into place, so a crash never leaves a
//! half-written artifact under the final name.

use serde::{de::DeserializeOwned, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};
use thiserror::Error;

pub const MAGIC: [u8; 8] = *b"COPILOT\0";
pub const HEADER_LEN: usize = 32;
/// Refuse payloads above this size before allocating (a corrupt length field must not OOM us).
pub const MAX_PAYLOAD: u64 = 4 << 30;

#[derive(Debug, Error)]
pub enum ArtifactError {
    #[error("{path}: cannot read: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: cannot write: {source}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error(
        "{path}: larger than {max} bytes, more than any artifact holds: is it the right file?"
    )]
    TooLarge { path: PathBuf, max: u64 },
    #[error("{path}: not a copilot artifact (bad magic); was it written by `copilot`?")]
    BadMagic { path: PathBuf },
    #[error("{path}: truncated: {detail}")]
    Truncated { path: PathBuf, detail: String },
    #[error("{path}: holds a '{found}' artifact, expected '{expected}'")]
    WrongKind {
        path: PathBuf,
        expected: String,
        found: String,
    },
    #[error("{path}: format version {found}, this build reads version {expected}; regenerate the artifact with this version of copilot")]
    WrongVersion {
        path: PathBuf,
        expected: u32,
        found: u32,
    },
    #[error("{path}: checksum mismatch (stored {stored:08x}, computed {computed:08x}): the file is corrupt; regenerate it")]
    Checksum {
        path: PathBuf,
        stored: u32,
        computed: u32,
    },
    #[error("{path}: payload does not decode: {detail}")]
    Decode { path: PathBuf, detail: String },
    #[error("cannot encode artifact: {0}")]
    Encode(String),
}

fn bincode_cfg() -> bincode::config::Configuration {
    bincode::config::standard()
}

/// Encode `value` as a complete artifact (header + payload) in memory.
pub fn encode<T: Serialize>(
    kind: [u8; 4],
    version: u32,
    value: &T,
) -> Result<Vec<u8>, ArtifactError> {
    let payload = bincode::serde::encode_to_vec(value, bincode_cfg())
        .map_err(|e| ArtifactError::Encode(e.to_string()))?;
    let mut out = Vec::with_capacity(HEADER_LEN + payload.len());
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&kind);
    out.extend_from_slice(&version.to_le_bytes());
    out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    out.extend_from_slice(&crc32fast::hash(&payload).to_le_bytes());
    out.extend_from_slice(&[0u8; 4]);
    out.extend_from_slice(&payload);
    Ok(out)
}

fn kind_str(k: &[u8]) -> String {
    String::from_utf8_lossy(k).into_owned()
}

/// bincode allocates a string's claimed length before reading it, so a corrupt payload whose
/// checksum still matches could demand gigabytes (found by cargo-fuzz, target `artifact`). A
/// limit on what one decode may claim, 16x the payload (in-memory sizes exceed the varint
/// encoding by at most 8x), refuses such claims before allocating.
///
/// Every reader of bincode 2 (standard config) data from a file goes through this: the
/// artifact envelope here and the run file's chunks (`copilot_runfile::recorder`).
/// Returns the value and the number of payload bytes it used.
pub fn decode_payload<T: DeserializeOwned>(
    payload: &[u8],
) -> Result<(T, usize), bincode::error::DecodeError> {
    use bincode::serde::decode_from_slice;
    let cfg = bincode_cfg();
    match payload.len() {
        n if n <= 1 << 16 => decode_from_slice(payload, cfg.with_limit::<{ 1 << 20 }>()),
        n if n <= 1 << 22 => decode_from_slice(payload, cfg.with_limit::<{ 1 << 26 }>()),
        n if n <= 1 << 26 => decode_from_slice(payload, cfg.with_limit::<{ 1 << 30 }>()),
        n if n <= 1 << 28 => decode_from_slice(payload, cfg.with_limit::<{ 1 << 32 }>()),
        _ => decode_from_slice(payload, cfg),
    }
}

/// Decode an artifact from bytes; `path` is only used in error messages.
pub fn decode<T: DeserializeOwned>(
    path: &Path,
    kind: [u8; 4],
    version: u32,
    bytes: &[u8],
) -> Result<T, ArtifactError> {
    let p = || path.to_path_buf();
    if bytes.len() < HEADER_LEN {
        if bytes.len() >= 8 && bytes[..8] != MAGIC {
            return Err(ArtifactError::BadMagic { path: p() });
        }
        return Err(ArtifactError::Truncated {
            path: p(),
            detail: format!("{} bytes, the header alone is {HEADER_LEN}", bytes.len()),
        });
    }
    if bytes[..8] != MAGIC {
        return Err(ArtifactError::BadMagic { path: p() });
    }
    if bytes[8..12] != kind {
        return Err(ArtifactError::WrongKind {
            path: p(),
            expected: kind_str(&kind),
            found: kind_str(&bytes[8..12]),
        });
    }
    let found = u32::from_le_bytes([bytes[12], bytes[13], bytes[14], bytes[15]]);
    if found != version {
        return Err(ArtifactError::WrongVersion {
            path: p(),
            expected: version,
            found,
        });
    }
    let mut len8 = [0u8; 8];
    len8.copy_from_slice(&bytes[16..24]);
    let len = u64::from_le_bytes(len8);
    let avail = (bytes.len() - HEADER_LEN) as u64;
    if len > MAX_PAYLOAD || len != avail {
        return Err(ArtifactError::Truncated {
            path: p(),
            detail: format!("header announces {len} payload bytes, file holds {avail}"),
        });
    }
    let payload = &bytes[HEADER_LEN..];
    let stored = u32::from_le_bytes([bytes[24], bytes[25], bytes[26], bytes[27]]);
    let computed = crc32fast::hash(payload);
    if stored != computed {
        return Err(ArtifactError::Checksum {
            path: p(),
            stored,
            computed,
        });
    }
    let (value, used) = decode_payload(payload).map_err(|e| ArtifactError::Decode {
        path: p(),
        detail: e.to_string(),
    })?;
    if used != payload.len() {
        return Err(ArtifactError::Decode {
            path: p(),
            detail: format!("{} trailing bytes after the value", payload.len() - used),
        });
    }
    Ok(value)
}

/// Write `value` to `path` atomically (temporary sibling, fsync, rename).
pub fn save<T: Serialize>(
    path: &Path,
    kind: [u8; 4],
    version: u32,
    value: &T,
) -> Result<(), ArtifactError> {
    let bytes = encode(kind, version, value)?;
    write_atomic(path, &bytes)
}

/// Read and verify an artifact.
pub fn load<T: DeserializeOwned>(
    path: &Path,
    kind: [u8; 4],
    version: u32,
) -> Result<T, ArtifactError> {
    let bytes = read_bounded(path, MAX_ARTIFACT_BYTES)?;
    decode(path, kind, version, &bytes)
}

/// The largest artifact a reader accepts: TD3 and blocker weights are a few MB, a calibration
/// a few tens; a bound keeps `--td3-weights /dev/zero` from reading until memory runs out.
pub const MAX_ARTIFACT_BYTES: u64 = 1 << 30;

/// The whole of `path`, or [`ArtifactError::TooLarge`] once it holds more than `max` bytes
/// (read through a bound, so a device or a growing file cannot exhaust memory).
pub fn read_bounded(path: &Path, max: u64) -> Result<Vec<u8>, ArtifactError> {
    use std::io::Read as _;
    let read_err = |source| ArtifactError::Read {
        path: path.to_path_buf(),
        source,
    };
    let file = std::fs::File::open(path).map_err(read_err)?;
    let mut bytes = Vec::new();
    file.take(max.saturating_add(1))
        .read_to_end(&mut bytes)
        .map_err(read_err)?;
    if bytes.len() as u64 > max {
        return Err(ArtifactError::TooLarge {
            path: path.to_path_buf(),
            max,
        });
    }
    Ok(bytes)
}

/// The largest text file (launch file, fault schedule) a reader accepts.
pub const MAX_TEXT_BYTES: u64 = 1 << 20;

/// The whole of the UTF-8 text file `path`, at most `max` bytes ([`read_bounded`]).
pub fn read_text_bounded(path: &Path, max: u64) -> Result<String, ArtifactError> {
    String::from_utf8(read_bounded(path, max)?).map_err(|_| ArtifactError::Read {
        path: path.to_path_buf(),
        source: std::io::Error::new(std::io::ErrorKind::InvalidData, "not UTF-8 text"),
    })
}

/// Create `dir` and its missing parents readable by this user only (0700): runs, artifacts and
/// decoder outputs are a participant's data, wherever the cache is shared. Folders that exist
/// keep their mode.
pub fn create_private_dir_all(dir: &Path) -> std::io::Result<()> {
    use std::os::unix::fs::DirBuilderExt as _;
    std::fs::DirBuilder::new()
        .recursive(true)
        .mode(0o700)
        .create(dir)
}

/// Create (or truncate) `path` for writing, readable by this user only (0600).
pub fn create_private_file(path: &Path) -> std::io::Result<std::fs::File> {
    use std::os::unix::fs::OpenOptionsExt as _;
    std::fs::OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(true)
        .mode(0o600)
        .open(path)
}

/// Write bytes to `path` through a temporary file in the same directory and a rename, so
/// readers see either the old file or the complete new one. The file is 0600 and the folders
/// made for it 0700 ([`create_private_dir_all`]).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), ArtifactError> {
    let err = |source| ArtifactError::Write {
        path: path.to_path_buf(),
        source,
    };
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    create_private_dir_all(&dir).map_err(err)?;
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
    let result = (|| {
        let mut f = create_private_file(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(err(e));
    }
    Ok(())
}

#[cfg(test)]
mod bounded_and_private_tests {
    use super::*;
    use std::os::unix::fs::PermissionsExt as _;

    #[test]
    fn an_endless_file_is_refused_at_the_bound() {
        let e = read_bounded(Path::new("/dev/zero"), 4096).unwrap_err();
        assert!(
            matches!(e, ArtifactError::TooLarge { max: 4096, .. }),
            "{e}"
        );
        assert!(e.to_string().contains("larger than 4096 bytes"), "{e}");
        let e = read_text_bounded(Path::new("/dev/zero"), MAX_TEXT_BYTES).unwrap_err();
        assert!(matches!(e, ArtifactError::TooLarge { .. }), "{e}");
    }

    #[test]
    fn a_file_at_the_bound_is_read_whole_and_text_must_be_utf8() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("x");
        std::fs::write(&p, [0xffu8; 16]).unwrap();
        assert_eq!(read_bounded(&p, 16).unwrap(), vec![0xff; 16]);
        assert!(read_bounded(&p, 15).is_err());
        assert!(read_text_bounded(&p, 16)
            .unwrap_err()
            .to_string()
            .contains("not UTF-8"));
    }

    #[test]
    fn written_files_are_the_users_only_in_folders_of_the_users_only() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("made").join("deeper").join("a.bin");
        write_atomic(&p, b"abc").unwrap();
        let mode = |q: &Path| std::fs::metadata(q).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode(&p), 0o600);
        assert_eq!(mode(&d.path().join("made")), 0o700);
        assert_eq!(mode(&d.path().join("made").join("deeper")), 0o700);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use serde::Deserialize;

    #[derive(Debug, PartialEq, Serialize, Deserialize)]
    struct Demo {
        name: String,
        w: Vec<f32>,
    }

    fn demo() -> Demo {
        Demo {
            name: "x".into(),
            w: vec![1.0, -2.5, 3.25],
        }
    }

    #[test]
    fn round_trip_through_a_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("sub/demo.bin");
        save(&p, *b"DEMO", 3, &demo()).unwrap();
        let back: Demo = load(&p, *b"DEMO", 3).unwrap();
        assert_eq!(back, demo());
        // No temporary file left behind.
        let names: Vec<_> = std::fs::read_dir(p.parent().unwrap())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names.len(), 1);
    }

    #[test]
    fn every_corruption_is_a_named_error() {
        let p = Path::new("demo.bin");
        let good = encode(*b"DEMO", 1, &demo()).unwrap();
        let r = |b: &[u8]| decode::<Demo>(p, *b"DEMO", 1, b).unwrap_err();
        assert!(matches!(r(&good[..10]), ArtifactError::Truncated { .. }));
        assert!(matches!(
            r(&good[..good.len() - 1]),
            ArtifactError::Truncated { .. }
        ));
        let mut bad = good.clone();
        bad[0] = b'X';
        assert!(matches!(r(&bad), ArtifactError::BadMagic { .. }));
        let mut bad = good.clone();
        bad[8] = b'Z';
        assert!(matches!(r(&bad), ArtifactError::WrongKind { .. }));
        let mut bad = good.clone();
        bad[12] = 2;
        assert!(matches!(
            r(&bad),
            ArtifactError::WrongVersion { found: 2, .. }
        ));
        let mut bad = good.clone();
        let last = bad.len() - 1;
        bad[last] ^= 0x40;
        let e = r(&bad);
        assert!(matches!(e, ArtifactError::Checksum { .. }));
        assert!(e.to_string().contains("demo.bin"));
    }

    proptest! {
        #[test]
        fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..200)) {
            let _ = decode::<Demo>(Path::new("f"), *b"DEMO", 1, &bytes);
            let mut framed = encode(*b"DEMO", 1, &demo()).unwrap();
            framed.truncate(HEADER_LEN);
            framed.extend_from_slice(&bytes);
            let _ = decode::<Demo>(Path::new("f"), *b"DEMO", 1, &framed);
        }
    }
}
