//! Where runs live: the cache directory every command shares, the runs folder inside it (where
//! `copilot run` records by default), and a run given as a path or as a recorded run's name.
//! One place, so `copilot`, `copilot-export` and `copilot-top` resolve a run the same way.

use std::path::{Path, PathBuf};
use thiserror::Error;

/// A run that is neither a file nor the name of a recorded run.
#[derive(Debug, Error)]
#[error("{}: no such run file, and no run named '{name}' in {} (`copilot runs` lists the recorded runs)", arg.display(), dir.display())]
pub struct RunNotFound {
    pub arg: PathBuf,
    pub name: String,
    pub dir: PathBuf,
}

/// The artifact and run cache: `$XDG_CACHE_HOME/copilot`, else `~/.cache/copilot`, else a
/// folder in the temporary directory (a process with no home still runs).
pub fn cache_dir() -> PathBuf {
    if let Some(x) = std::env::var_os("XDG_CACHE_HOME").filter(|v| !v.is_empty()) {
        return PathBuf::from(x).join("copilot");
    }
    match std::env::var_os("HOME") {
        Some(h) => PathBuf::from(h).join(".cache").join("copilot"),
        None => std::env::temp_dir().join("copilot-cache"),
    }
}

/// Where `copilot run` records by default.
pub fn runs_dir() -> PathBuf {
    cache_dir().join("runs")
}

/// A run file given as a path, or as a run name recorded in [`runs_dir`] (`NAME.run`, else the
/// unfinished `NAME.run.partial`).
pub fn resolve(arg: &Path) -> Result<PathBuf, RunNotFound> {
    resolve_in(arg, &runs_dir())
}

/// [`resolve`] against another runs folder.
pub fn resolve_in(arg: &Path, dir: &Path) -> Result<PathBuf, RunNotFound> {
    if arg.exists() {
        return Ok(arg.to_path_buf());
    }
    let name = arg.to_string_lossy().into_owned();
    for candidate in [format!("{name}.run"), format!("{name}.run.partial")] {
        let p = dir.join(&candidate);
        if p.is_file() {
            return Ok(p);
        }
    }
    Err(RunNotFound {
        arg: arg.to_path_buf(),
        name,
        dir: dir.to_path_buf(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_name_finds_the_finished_run_before_the_partial_one() {
        let d = tempfile::tempdir().unwrap();
        std::fs::write(d.path().join("a.run.partial"), b"x").unwrap();
        assert_eq!(
            resolve_in(Path::new("a"), d.path()).unwrap(),
            d.path().join("a.run.partial")
        );
        std::fs::write(d.path().join("a.run"), b"x").unwrap();
        assert_eq!(
            resolve_in(Path::new("a"), d.path()).unwrap(),
            d.path().join("a.run")
        );
    }

    #[test]
    fn an_unknown_run_says_where_it_looked_and_what_lists_runs() {
        let d = tempfile::tempdir().unwrap();
        let e = resolve_in(Path::new("nope"), d.path())
            .unwrap_err()
            .to_string();
        assert!(e.contains("nope") && e.contains("copilot runs"), "{e}");
        assert!(e.contains(&d.path().display().to_string()), "{e}");
    }
}
