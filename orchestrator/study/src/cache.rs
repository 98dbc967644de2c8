//! The artifact cache: trained weights and calibrations in files named by a key of everything
//! that determines them, loaded when present, else made and saved. A file that exists but does
//! not load is reported and replaced, never trusted.

use copilot_protocol::seed;
use std::fmt::Display;
use std::path::Path;

/// The file-name key of an artifact determined by `parts` (its kind, variant, seed, config and
/// the crate version, joined by `|`): 16 hex digits.
pub fn key(parts: &str) -> String {
    format!("{:016x}", seed::derive(0x5eed, parts))
}

/// Load `path`, or `make` the artifact (with what making it reported, `X`) and `save` it
/// there. Returns the artifact and, when it was made now, the report.
pub fn load_or_make<W, X, E, LE: Display>(
    path: &Path,
    load: impl FnOnce(&Path) -> Result<W, LE>,
    make: impl FnOnce() -> Result<(W, X), E>,
    save: impl FnOnce(&W, &Path) -> Result<(), E>,
) -> Result<(W, Option<X>), E> {
    match load(path) {
        Ok(w) => return Ok((w, None)),
        Err(e) if path.exists() => tracing::warn!("{}: {e}; making it again", path.display()),
        Err(_) => {}
    }
    let (w, x) = make()?;
    save(&w, path)?;
    Ok((w, Some(x)))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn load(p: &Path) -> Result<String, String> {
        let s = std::fs::read_to_string(p).map_err(|e| e.to_string())?;
        s.strip_prefix("ok:")
            .map(str::to_string)
            .ok_or_else(|| "not an artifact".to_string())
    }

    fn save(w: &String, p: &Path) -> Result<(), String> {
        std::fs::write(p, format!("ok:{w}")).map_err(|e| e.to_string())
    }

    #[test]
    fn made_once_then_loaded_and_a_bad_file_is_replaced() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join(format!("a-{}.bin", key("a|1")));
        let made = load_or_make(&p, load, || Ok(("w".to_string(), 7)), save).unwrap();
        assert_eq!(made, ("w".to_string(), Some(7)));
        let again: (String, Option<u32>) =
            load_or_make(&p, load, || Err("must not make".to_string()), save).unwrap();
        assert_eq!(again, ("w".to_string(), None));
        std::fs::write(&p, "garbage").unwrap();
        let fixed = load_or_make(&p, load, || Ok(("v".to_string(), 1)), save).unwrap();
        assert_eq!(fixed, ("v".to_string(), Some(1)));
        assert_eq!(load(&p).unwrap(), "v");
    }

    #[test]
    fn keys_differ_by_every_part() {
        assert_eq!(key("td3|visible|1"), key("td3|visible|1"));
        assert_ne!(key("td3|visible|1"), key("td3|visible|2"));
        assert_eq!(key("x").len(), 16);
    }
}
