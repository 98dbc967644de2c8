//! Test support, never shipped (a dev-dependency of the crates whose tests use it, `publish =
//! false`): the pinned Python environment of the cross-checks (scikit-learn, SciPy, MNE),
//! `$COPILOT_VENV`, else `~/.cache/copilot/venv` (scripts/setup_venv.sh makes it).

use std::path::PathBuf;

/// The venv's python, or None when the Python checks are explicitly skipped
/// (`COPILOT_SKIP_PY=1`; `what` names the check in the message). A missing venv fails the
/// calling test with what to do: a cross-check that silently skipped would prove nothing.
pub fn cross_check_python(what: &str) -> Option<PathBuf> {
    if skipped(what) {
        return None;
    }
    let py = python_path();
    assert!(
        py.exists(),
        "{} missing: run scripts/test.sh (or scripts/setup_venv.sh) to create the pinned venv, \
         or set COPILOT_SKIP_PY=1 to skip the Python cross-checks",
        py.display()
    );
    Some(py)
}

/// Whether the Python cross-checks are switched off (`COPILOT_SKIP_PY=1`); says so for `what`.
pub fn skipped(what: &str) -> bool {
    let skip = std::env::var("COPILOT_SKIP_PY").as_deref() == Ok("1");
    if skip {
        eprintln!("COPILOT_SKIP_PY=1: {what} skipped");
    }
    skip
}

/// The venv's python: `$COPILOT_VENV/bin/python`, else `~/.cache/copilot/venv/bin/python`.
pub fn python_path() -> PathBuf {
    std::env::var("COPILOT_VENV")
        .map(PathBuf::from)
        .unwrap_or_else(|_| {
            PathBuf::from(std::env::var("HOME").unwrap_or_default()).join(".cache/copilot/venv")
        })
        .join("bin/python")
}

/// Runs `script` with `py`, `input` on its stdin; its stdout. A failing script fails the calling
/// test with its stderr.
pub fn run_script(py: &std::path::Path, script: &str, input: &str) -> Vec<u8> {
    use std::io::Write as _;
    use std::process::{Command, Stdio};
    let mut child = Command::new(py)
        .args(["-c", script])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("starting {}: {e}", py.display()));
    if let Some(mut stdin) = child.stdin.take() {
        stdin
            .write_all(input.as_bytes())
            .unwrap_or_else(|e| panic!("writing to {}: {e}", py.display()));
    }
    let out = child
        .wait_with_output()
        .unwrap_or_else(|e| panic!("waiting for {}: {e}", py.display()));
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out.stdout
}
