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

/// The environment variable that names the cache for every command at once (what `--cache DIR`
/// names for one command).
pub const CACHE_ENV: &str = "COPILOT_CACHE";

/// The one cache rule of every command (trained weights, calibrations, recorded runs): the
/// command's `--cache DIR` when given, else `$COPILOT_CACHE`, else `$XDG_CACHE_HOME/copilot`,
/// else `~/.cache/copilot`, else a folder in the temporary directory (a process with no home
/// still runs). Empty variables count as unset.
pub fn cache_dir(flag: Option<&Path>) -> PathBuf {
    cache_dir_in(flag, &|name| std::env::var_os(name), &std::env::temp_dir())
}

/// [`cache_dir`] with the environment and the temporary directory given (the rule, testable
/// without touching the process's environment).
fn cache_dir_in(
    flag: Option<&Path>,
    env: &dyn Fn(&str) -> Option<std::ffi::OsString>,
    temp: &Path,
) -> PathBuf {
    if let Some(d) = flag {
        return d.to_path_buf();
    }
    let var = |name: &str| env(name).filter(|v| !v.is_empty());
    if let Some(c) = var(CACHE_ENV) {
        return PathBuf::from(c);
    }
    if let Some(x) = var("XDG_CACHE_HOME") {
        return PathBuf::from(x).join("copilot");
    }
    match var("HOME") {
        Some(h) => PathBuf::from(h).join(".cache").join("copilot"),
        None => temp.join("copilot-cache"),
    }
}

/// The runs folder of a cache (where `copilot run` and `copilot chaos` record by default):
/// `<cache>/runs`, the cache by [`cache_dir`].
pub fn runs_dir(flag: Option<&Path>) -> PathBuf {
    cache_dir(flag).join("runs")
}

/// A run file given as a path, or as a run name recorded in the default [`runs_dir`]
/// (`NAME.run`, else the unfinished `NAME.run.partial`).
pub fn resolve(arg: &Path) -> Result<PathBuf, RunNotFound> {
    resolve_in(arg, &runs_dir(None))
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
    fn the_cache_is_the_flag_else_copilot_cache_else_xdg_else_home() {
        let t = Path::new("/tmp");
        let env = |vars: &'static [(&'static str, &'static str)]| {
            move |k: &str| {
                vars.iter()
                    .find(|(n, _)| *n == k)
                    .map(|(_, v)| std::ffi::OsString::from(v))
            }
        };
        let all = env(&[
            (CACHE_ENV, "/env-cache"),
            ("XDG_CACHE_HOME", "/xdg"),
            ("HOME", "/home/u"),
        ]);
        let flag = Some(Path::new("/flag"));
        assert_eq!(cache_dir_in(flag, &all, t), PathBuf::from("/flag"));
        assert_eq!(cache_dir_in(None, &all, t), PathBuf::from("/env-cache"));
        let empty = env(&[
            (CACHE_ENV, ""),
            ("XDG_CACHE_HOME", "/xdg"),
            ("HOME", "/home/u"),
        ]);
        assert_eq!(cache_dir_in(None, &empty, t), PathBuf::from("/xdg/copilot"));
        let home = env(&[("HOME", "/home/u")]);
        assert_eq!(
            cache_dir_in(None, &home, t),
            PathBuf::from("/home/u/.cache/copilot")
        );
        let none = env(&[]);
        assert_eq!(
            cache_dir_in(None, &none, t),
            PathBuf::from("/tmp/copilot-cache")
        );
        assert_eq!(runs_dir(flag), PathBuf::from("/flag/runs"));
    }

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
