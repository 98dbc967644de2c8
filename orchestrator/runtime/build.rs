//! The git commit this build is compiled from, for the run file's provenance
//! (`COPILOT_COMMIT`): read from `.git` directly (no `git` process), "unknown" outside a
//! checkout. Reruns when HEAD or the branch it names moves.

use std::path::{Path, PathBuf};

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let commit = git_dir(&root)
        .and_then(|g| head_commit(&g))
        .unwrap_or_else(|| "unknown".to_string());
    println!("cargo:rustc-env=COPILOT_COMMIT={commit}");
}

/// `.git`, or the folder a worktree's `.git` file points to.
fn git_dir(root: &Path) -> Option<PathBuf> {
    let dot = root.join(".git");
    if dot.is_dir() {
        return Some(dot);
    }
    let text = std::fs::read_to_string(&dot).ok()?;
    let dir = text.strip_prefix("gitdir:")?.trim();
    Some(root.join(dir))
}

fn head_commit(git: &Path) -> Option<String> {
    let head_file = git.join("HEAD");
    println!("cargo:rerun-if-changed={}", head_file.display());
    let head = std::fs::read_to_string(&head_file).ok()?;
    let head = head.trim();
    let Some(name) = head.strip_prefix("ref:").map(str::trim) else {
        return Some(head.to_string());
    };
    // A worktree keeps its HEAD apart but shares refs with the main repository.
    let common = std::fs::read_to_string(git.join("commondir"))
        .ok()
        .map(|c| git.join(c.trim()))
        .unwrap_or_else(|| git.to_path_buf());
    let loose = common.join(name);
    println!("cargo:rerun-if-changed={}", loose.display());
    println!(
        "cargo:rerun-if-changed={}",
        common.join("packed-refs").display()
    );
    if let Ok(id) = std::fs::read_to_string(&loose) {
        return Some(id.trim().to_string());
    }
    let packed = std::fs::read_to_string(common.join("packed-refs")).ok()?;
    packed.lines().find_map(|l| {
        let (id, r) = l.split_once(' ')?;
        (r.trim() == name).then(|| id.to_string())
    })
}
