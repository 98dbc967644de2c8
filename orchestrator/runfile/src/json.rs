//! Figures as JSON (`--json PATH` of every command that prints figures), written atomically and
//! without f32 widening noise, the same way by every binary.

use serde::Serialize;
use std::path::{Path, PathBuf};
use thiserror::Error;

#[derive(Debug, Error)]
pub enum JsonError {
    #[error("encoding JSON for {path}: {source}")]
    Encode {
        path: PathBuf,
        #[source]
        source: serde_json::Error,
    },
    #[error("the folder {dir} of {path} does not exist: create it first or give another path (a JSON file never makes folders)")]
    NoFolder { path: PathBuf, dir: PathBuf },
    #[error("writing JSON to {path}: {source}")]
    Write {
        path: PathBuf,
        #[source]
        source: copilot_protocol::artifact::ArtifactError,
    },
}

/// `value` as pretty JSON into `path` (atomically: a reader sees the old file or the new one),
/// in a folder that exists: a mistyped `--json /nonexist/x.json` is an error, not a new folder.
pub fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), JsonError> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        if !dir.is_dir() {
            return Err(JsonError::NoFolder {
                path: path.to_path_buf(),
                dir: dir.to_path_buf(),
            });
        }
    }
    let encode = |source| JsonError::Encode {
        path: path.to_path_buf(),
        source,
    };
    let mut doc = serde_json::to_value(value).map_err(encode)?;
    without_f32_noise(&mut doc);
    let text = serde_json::to_string_pretty(&doc).map_err(encode)?;
    copilot_protocol::artifact::write_atomic(path, text.as_bytes()).map_err(|source| {
        JsonError::Write {
            path: path.to_path_buf(),
            source,
        }
    })
}

/// Rewrites every number of `v` that is an f32 widened to f64 (0.30000001192092896) as the
/// f32's own shortest decimal (0.3): configurations hold f32s, and JSON should show what was
/// configured, not the widening. A value computed in f64 is left alone unless it is exactly an
/// f32, in which case the two decimals denote the same f32.
pub fn without_f32_noise(v: &mut serde_json::Value) {
    match v {
        serde_json::Value::Number(n) => {
            if let Some(x) = n.as_f64().filter(|x| x.is_finite() && x.fract() != 0.0) {
                let f = x as f32;
                if f64::from(f) == x {
                    if let Some(short) = format!("{f}")
                        .parse::<f64>()
                        .ok()
                        .and_then(serde_json::Number::from_f64)
                    {
                        *n = short;
                    }
                }
            }
        }
        serde_json::Value::Array(a) => a.iter_mut().for_each(without_f32_noise),
        serde_json::Value::Object(o) => o.values_mut().for_each(without_f32_noise),
        _ => {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_folder_is_an_error_and_is_not_made() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("missing").join("x.json");
        let e = write_json(&p, &serde_json::json!({"a": 1})).unwrap_err();
        assert!(matches!(e, JsonError::NoFolder { .. }), "{e}");
        assert!(e.to_string().contains("does not exist"), "{e}");
        assert!(!d.path().join("missing").exists());
    }

    #[test]
    fn a_configured_f32_reads_back_as_configured() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("x.json");
        write_json(
            &p,
            &serde_json::json!({"a": f64::from(0.3f32), "b": 0.1 + 0.2}),
        )
        .unwrap();
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
        assert_eq!(v["a"].as_f64(), Some(0.3));
        assert_eq!(v["b"].as_f64(), Some(0.1 + 0.2));
    }

    #[test]
    fn f32_widening_noise_is_removed_and_f64_values_are_kept() {
        let mut v = serde_json::json!({
            "lr": 0.001f32, "threshold": [0.3f32], "mean": 0.32521500000000003, "n": 12, "half": 0.5
        });
        without_f32_noise(&mut v);
        assert_eq!(
            v.to_string(),
            r#"{"half":0.5,"lr":0.001,"mean":0.32521500000000003,"n":12,"threshold":[0.3]}"#
        );
    }

    #[test]
    fn an_unwritable_path_is_named() {
        // Below a plain file: no folder can be made there, not even by root.
        let d = tempfile::tempdir().unwrap();
        let file = d.path().join("f");
        std::fs::write(&file, b"x").unwrap();
        let p = file.join("x.json");
        let e = write_json(&p, &1).unwrap_err();
        assert!(e.to_string().contains(&p.display().to_string()), "{e}");
    }
}
