//! Output into a pipe whose reader has gone (`copilot report RUN | head -1`): the command ends
//! normally, exit 0, without a panic or a backtrace (issue 28).

use crate::common;

use std::os::fd::{FromRawFd as _, OwnedFd};
use std::path::Path;
use std::process::Stdio;

/// The write end of a pipe whose read end is already closed: every write to it fails with
/// EPIPE, whatever the timing.
fn closed_pipe() -> OwnedFd {
    let mut fds = [0i32; 2];
    // SAFETY: `fds` is a valid array of two descriptors for pipe(2) to fill.
    assert_eq!(unsafe { libc::pipe(fds.as_mut_ptr()) }, 0, "pipe(2) failed");
    // SAFETY: both descriptors were just returned by pipe(2) and are owned by nobody else.
    let (read, write) = unsafe { (OwnedFd::from_raw_fd(fds[0]), OwnedFd::from_raw_fd(fds[1])) };
    drop(read);
    write
}

fn into_closed_pipe(args: &[&str], file: &Path) -> (bool, String) {
    let out = common::copilot()
        .args(args)
        .arg(file)
        .env("RUST_BACKTRACE", "1")
        .stdout(Stdio::from(closed_pipe()))
        .stderr(Stdio::piped())
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn report_and_replay_into_a_closed_pipe_exit_zero_without_a_panic() {
    let dir = tempfile::tempdir().unwrap();
    let run = common::record_stand_in_run(dir.path(), 200, "closedpipe");
    for cmd in ["report", "replay"] {
        let (ok, err) = into_closed_pipe(&[cmd], &run);
        assert!(ok, "{cmd} into a closed pipe failed: {err}");
        assert!(
            !err.contains("panicked") && !err.contains("Broken pipe"),
            "{cmd}: {err}"
        );
    }
}
