//! Helpers for the cross-process tests: build the role binaries once, unique run names.

pub mod faults;

use std::path::PathBuf;
use std::process::Command;
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::OnceLock;

static COUNTER: AtomicU32 = AtomicU32::new(0);

/// A run name no other test (or test process) uses: pid + test name + counter.
pub fn run_name(test: &str) -> String {
    format!(
        "t{}-{}-{}",
        std::process::id(),
        test,
        COUNTER.fetch_add(1, Ordering::SeqCst)
    )
}

/// What `scripts/test.sh` builds before `cargo test`, with the same flags: the default members'
/// binaries, tests and examples with the live LSL source. One feature resolution (dev-dependencies
/// on, as in `cargo test`) so that the binaries and the tests share every compiled dependency:
/// `cargo build --bins` alone resolves without dev-dependencies and compiles much of the tree a
/// second time.
pub const BUILD_ARGS: [&str; 6] = [
    "build",
    "--bins",
    "--tests",
    "--examples",
    "--features",
    "copilot-cli/lsl",
];

/// The directory holding the `copilot` and role binaries of this build profile, built on first
/// use with the same cargo, target directory, profile and flags as `scripts/test.sh` (a no-op
/// after it).
pub fn bin_dir() -> PathBuf {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        // target/<profile>/deps/<test exe>
        let exe = std::env::current_exe().expect("test executable path");
        let dir = exe
            .parent()
            .and_then(|d| d.parent())
            .expect("target/<profile> directory")
            .to_path_buf();
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let mut cmd = Command::new(cargo);
        // From the workspace root, so that the default members are built.
        cmd.args(BUILD_ARGS).current_dir(repo());
        if dir.file_name().is_some_and(|n| n == "release") {
            cmd.arg("--release");
        }
        if let Some(target) = dir.parent() {
            cmd.env("CARGO_TARGET_DIR", target);
        }
        let st = cmd
            .status()
            .expect("running cargo build for the role binaries");
        assert!(st.success(), "building the role binaries failed");
        dir
    })
    .clone()
}

/// The checkout's root.
pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("the tests crate sits in the checkout")
        .to_path_buf()
}

pub fn copilot() -> Command {
    Command::new(bin_dir().join("copilot"))
}

/// Record a lockstep Co-FB run of `steps` steps with the stand-in agents into `dir/whole.run`
/// (`test` names the run), and return the file.
pub fn record_stand_in_run(dir: &std::path::Path, steps: u64, test: &str) -> PathBuf {
    let path = dir.join("whole.run");
    let out = copilot()
        .args(["run", "--agents", "stand-in", "--scheme", "co-fb"])
        .args(["--steps", &steps.to_string(), "--run", &run_name(test)])
        .arg("--record")
        .arg(&path)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    path
}

/// The Zenoh bridge (`copilot bridge` runs this binary).
pub fn bridge() -> Command {
    Command::new(bin_dir().join("copilot-bridge"))
}

/// The pinned venv's python when `probe` (Python source that imports and checks what the tests
/// need) succeeds; `None` when the Python tests are skipped (COPILOT_SKIP_PY=1, said once as
/// `what`). A venv that fails the probe fails the test with how to fix it (`lacks`: what is
/// missing).
pub fn python_with(what: &str, probe: &str, lacks: &str) -> Option<String> {
    if copilot_testkit::skipped(what) {
        return None;
    }
    let py = copilot_testkit::python_path();
    let ok = std::process::Command::new(&py)
        .args(["-c", probe])
        .status()
        .is_ok_and(|s| s.success());
    assert!(
        ok,
        "{} {lacks}: run scripts/setup_venv.sh (scripts/test.sh runs it), set COPILOT_VENV, or COPILOT_SKIP_PY=1 to skip",
        py.display()
    );
    Some(py.display().to_string())
}
