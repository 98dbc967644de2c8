//! The exchange format of the reference decoder `scripts/peers/eeg_decoder.py --input DIR`, so
//! the peer sees exactly our trials and folds (cross-check tests and `scripts/bench_eeg.sh`):
//!
//! ```text
//! meta.json  {"fs": 200.0, "n_trials": T, "n_channels": C, "n_times": S}
//! X.f32      float32 little-endian, (T, C, S) C order (= Trials::data)
//! y.i32      int32 labels, (T,)
//! fold.i32   int32 fold per trial, (T,) (optional)
//! ```
//!
//! The peer writes `Pfc.f64`, `Pbp.f64`, `Pfused.f64` (T x K, float64 LE) into `--out DIR`.

use crate::Trials;
use std::io;
use std::path::Path;

fn le_bytes<T: Copy, const N: usize>(v: &[T], f: impl Fn(T) -> [u8; N]) -> Vec<u8> {
    v.iter().flat_map(|&x| f(x)).collect()
}

fn invalid(path: &Path, detail: String) -> io::Error {
    io::Error::new(
        io::ErrorKind::InvalidData,
        format!("{}: {detail}", path.display()),
    )
}

/// Write `trials` (and `fold`, when given) into `dir` in the peer's input format.
pub fn export(trials: &Trials, fold: Option<&[usize]>, dir: &Path) -> io::Result<()> {
    std::fs::create_dir_all(dir)?;
    let meta = format!(
        "{{\"fs\": {:?}, \"n_trials\": {}, \"n_channels\": {}, \"n_times\": {}}}\n",
        trials.fs,
        trials.n_trials(),
        trials.n_channels(),
        trials.n_samples
    );
    std::fs::write(dir.join("meta.json"), meta)?;
    std::fs::write(dir.join("X.f32"), le_bytes(&trials.data, f32::to_le_bytes))?;
    let y: Vec<i32> = trials.labels.iter().map(|&l| i32::from(l)).collect();
    std::fs::write(dir.join("y.i32"), le_bytes(&y, i32::to_le_bytes))?;
    if let Some(f) = fold {
        let f: Vec<i32> = f.iter().map(|&k| k as i32).collect();
        std::fs::write(dir.join("fold.i32"), le_bytes(&f, i32::to_le_bytes))?;
    }
    Ok(())
}

fn meta_field(meta: &str, key: &str, path: &Path) -> io::Result<f64> {
    let pat = format!("\"{key}\"");
    let at = meta
        .find(&pat)
        .ok_or_else(|| invalid(path, format!("no \"{key}\" field")))?;
    let rest = meta[at + pat.len()..].trim_start();
    let rest = rest
        .strip_prefix(':')
        .ok_or_else(|| invalid(path, format!("\"{key}\" has no value")))?
        .trim_start();
    let end = rest
        .find(|c: char| !(c.is_ascii_digit() || "+-.eE".contains(c)))
        .unwrap_or(rest.len());
    rest[..end]
        .parse()
        .map_err(|_| invalid(path, format!("\"{key}\" is not a number")))
}

fn read_i32(path: &Path, n: usize) -> io::Result<Vec<i32>> {
    let b = std::fs::read(path)?;
    if b.len() != 4 * n {
        return Err(invalid(
            path,
            format!("{} bytes, expected {}", b.len(), 4 * n),
        ));
    }
    Ok(b.chunks_exact(4)
        .map(|c| i32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect())
}

/// Read a peer input folder back (channels are named `E0..`); the folds when present.
pub fn import(dir: &Path) -> io::Result<(Trials, Option<Vec<usize>>)> {
    let mp = dir.join("meta.json");
    let meta = std::fs::read_to_string(&mp)?;
    let fs = meta_field(&meta, "fs", &mp)?;
    let dims: Vec<usize> = ["n_trials", "n_channels", "n_times"]
        .iter()
        .map(|k| meta_field(&meta, k, &mp).map(|v| v as usize))
        .collect::<io::Result<_>>()?;
    let (t, c, s) = (dims[0], dims[1], dims[2]);
    let xp = dir.join("X.f32");
    let xb = std::fs::read(&xp)?;
    if xb.len() != 4 * t * c * s {
        return Err(invalid(
            &xp,
            format!("{} bytes, meta.json implies {}", xb.len(), 4 * t * c * s),
        ));
    }
    let data = xb
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    let yp = dir.join("y.i32");
    let labels = read_i32(&yp, t)?
        .into_iter()
        .map(|v| u8::try_from(v).map_err(|_| invalid(&yp, format!("label {v}"))))
        .collect::<io::Result<_>>()?;
    let fp = dir.join("fold.i32");
    let fold = if fp.exists() {
        Some(
            read_i32(&fp, t)?
                .into_iter()
                .map(|v| usize::try_from(v).map_err(|_| invalid(&fp, format!("fold {v}"))))
                .collect::<io::Result<_>>()?,
        )
    } else {
        None
    };
    let trials = Trials {
        fs,
        channels: (0..c).map(|i| format!("E{i}")).collect(),
        n_samples: s,
        data,
        labels,
    };
    Ok((trials, fold))
}

/// Read a `T x k` float64 matrix written by the peer.
pub fn read_f64_matrix(path: &Path, cols: usize) -> io::Result<Vec<Vec<f64>>> {
    let b = std::fs::read(path)?;
    if cols == 0 || b.len() % (8 * cols) != 0 {
        return Err(invalid(
            path,
            format!(
                "{} bytes is not a whole number of {cols}-column rows",
                b.len()
            ),
        ));
    }
    let v: Vec<f64> = b
        .chunks_exact(8)
        .map(|c| f64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]))
        .collect();
    Ok(v.chunks_exact(cols).map(|r| r.to_vec()).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn export_import_round_trip() {
        let t = Trials {
            fs: 160.0,
            channels: vec!["E0".into(), "E1".into()],
            n_samples: 3,
            data: (0..12).map(|v| v as f32 * 0.5).collect(),
            labels: vec![3, 1],
        };
        let dir = tempfile::tempdir().unwrap();
        export(&t, Some(&[1, 0]), dir.path()).unwrap();
        let (back, fold) = import(dir.path()).unwrap();
        assert_eq!(back, t);
        assert_eq!(fold, Some(vec![1, 0]));
        std::fs::write(dir.path().join("y.i32"), [0u8; 3]).unwrap();
        let e = import(dir.path()).unwrap_err().to_string();
        assert!(e.contains("y.i32") && e.contains("3 bytes"), "{e}");
    }
}
