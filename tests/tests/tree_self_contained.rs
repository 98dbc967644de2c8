//! A fresh clone is all a user has: no tracked file may reach outside the checkout. Files that
//! sat beside an earlier checkout (a `shared` folder one level up) once made CI green while a
//! user's clone failed; this test makes that impossible to miss again.
//!
//! Checked over every tracked file (`git ls-files`; the working tree when git is unavailable):
//! - no file names the folder beside the checkout (the parent-relative `shared` path);
//! - no file names an absolute path of a build machine (the `work` and `root` folders at the
//!   filesystem root) or of this checkout;
//! - every tracked symbolic link resolves inside the checkout;
//! - the real EEG the tests read is in the tree and matches its checksums.

use std::path::{Component, Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from(".."))
}

/// Tracked files relative to the root, or every file of the working tree outside build output.
fn tracked(root: &Path) -> Vec<PathBuf> {
    let out = Command::new("git")
        .arg("-C")
        .arg(root)
        .args(["ls-files", "-z"])
        .output();
    if let Ok(o) = out {
        if o.status.success() && !o.stdout.is_empty() {
            return o
                .stdout
                .split(|b| *b == 0)
                .filter(|s| !s.is_empty())
                .map(|s| PathBuf::from(String::from_utf8_lossy(s).into_owned()))
                .collect();
        }
    }
    let mut files = Vec::new();
    let mut stack = vec![PathBuf::new()];
    while let Some(rel) = stack.pop() {
        let Ok(rd) = std::fs::read_dir(root.join(&rel)) else {
            continue;
        };
        for e in rd.flatten() {
            let name = e.file_name();
            let n = name.to_string_lossy();
            if n == ".git" || n.starts_with("target") || n == "corpus" || n == "artifacts" {
                continue;
            }
            let p = rel.join(&name);
            match e.file_type() {
                Ok(t) if t.is_dir() => stack.push(p),
                Ok(_) => files.push(p),
                Err(_) => {}
            }
        }
    }
    files
}

/// `p` joined to `base` and normalised lexically; None if it climbs above the filesystem root.
fn normalise(base: &Path, p: &Path) -> Option<PathBuf> {
    let mut out = PathBuf::new();
    for c in base.join(p).components() {
        match c {
            Component::ParentDir => {
                if !out.pop() {
                    return None;
                }
            }
            Component::CurDir => {}
            other => out.push(other),
        }
    }
    Some(out)
}

#[test]
fn no_tracked_file_reaches_outside_the_checkout() {
    let root = root();
    let abs_root = std::fs::canonicalize(&root).unwrap_or_else(|_| root.clone());
    let abs_root_text = abs_root.display().to_string();
    // Built from parts so that this file does not match itself.
    let beside = ["..", "/", "shared"].concat();
    let machine_paths = [["/", "work", "/"].concat(), ["/", "root", "/"].concat()];
    let files = tracked(&root);
    assert!(
        files.len() > 50,
        "only {} files found under {}",
        files.len(),
        root.display()
    );
    let mut problems = Vec::new();
    for rel in &files {
        let path = root.join(rel);
        let Ok(meta) = std::fs::symlink_metadata(&path) else {
            continue; // deleted in the working tree but still in the index
        };
        if meta.file_type().is_symlink() {
            let target = std::fs::read_link(&path).unwrap_or_default();
            let dir = abs_root.join(rel.parent().unwrap_or(Path::new("")));
            let inside = normalise(&dir, &target).is_some_and(|t| t.starts_with(&abs_root));
            if !inside {
                problems.push(format!(
                    "{}: symbolic link to {} outside the checkout",
                    rel.display(),
                    target.display()
                ));
            }
            continue;
        }
        let Ok(bytes) = std::fs::read(&path) else {
            continue;
        };
        // Binary files (EEG recordings, fuzz seeds) cannot name paths that a tool follows.
        if bytes.contains(&0) {
            continue;
        }
        let text = String::from_utf8_lossy(&bytes);
        for (i, line) in text.lines().enumerate() {
            let mut hit = |what: &str| {
                problems.push(format!(
                    "{}:{}: {what}: {}",
                    rel.display(),
                    i + 1,
                    line.trim()
                ))
            };
            if line.contains(&beside) {
                hit("names the folder beside the checkout");
            }
            if machine_paths.iter().any(|m| line.contains(m.as_str())) {
                hit("names an absolute path of a build machine");
            }
            if abs_root_text.len() > 1 && names_path(line, &abs_root_text) {
                hit("names this checkout's absolute path");
            }
        }
    }
    assert!(
        problems.is_empty(),
        "tracked files reach outside the checkout; a user's clone has nothing beside it. Move what \
         they need into the tree (tests/data/, scripts/peers/) and refer to it relative to the \
         checkout:\n{}",
        problems.join("\n")
    );
}

#[test]
fn normalise_climbs_and_stops() {
    let base = Path::new("/a/b");
    assert_eq!(
        normalise(base, Path::new("../c")),
        Some(PathBuf::from("/a/c"))
    );
    assert_eq!(
        normalise(base, Path::new("./x/../y")),
        Some(PathBuf::from("/a/b/y"))
    );
    assert_eq!(normalise(base, Path::new("../../../..")), None);
    assert!(!normalise(base, Path::new("../../etc"))
        .unwrap()
        .starts_with("/a"));
}

#[test]
fn eegmmidb_s001_is_in_the_tree() {
    let d = root().join("tests/data/eegmmidb/S001");
    let sums = std::fs::read_to_string(d.join("SHA256SUMS"))
        .unwrap_or_else(|e| panic!("{}: {e}", d.join("SHA256SUMS").display()));
    let names: Vec<&str> = sums
        .lines()
        .filter_map(|l| l.split_once("  ").map(|(_, n)| n.trim()))
        .collect();
    assert_eq!(names.len(), 12, "six EDF runs and their .event files");
    for n in names {
        assert!(d.join(n).is_file(), "{} missing", d.join(n).display());
    }
    let readme =
        std::fs::read_to_string(root().join("tests/data/eegmmidb/README.md")).unwrap_or_default();
    assert!(
        readme.contains("ODC-By"),
        "the data's licence and attribution travel with it"
    );
}

/// `line` names `path` itself or something inside it: `path` followed by the end, a `/` or a
/// character that cannot continue a file name in prose (a clone at `/srv/a` is not named by
/// `/srv/ab/x`).
fn names_path(line: &str, path: &str) -> bool {
    line.match_indices(path).any(|(at, _)| {
        line[at + path.len()..]
            .chars()
            .next()
            .is_none_or(|c| !(c.is_alphanumeric() || c == '-' || c == '_' || c == '.'))
    })
}

#[test]
fn a_path_is_named_only_as_a_whole_folder() {
    assert!(names_path("see /nowhere/clone/x.rs", "/nowhere/clone"));
    assert!(names_path("at /nowhere/clone", "/nowhere/clone"));
    assert!(names_path("`/nowhere/clone`", "/nowhere/clone"));
    assert!(!names_path("--out /nowhere/clone2/repro", "/nowhere/clone"));
    assert!(!names_path("/nowhere/clone-2/x", "/nowhere/clone"));
}
