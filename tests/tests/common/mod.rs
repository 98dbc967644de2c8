//! Helpers for the cross-process tests: build the role binaries once, unique run names.

#![allow(dead_code)]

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

/// The directory holding the `copilot` and role binaries of this build profile, built on first
/// use with the same cargo, target directory and profile as the test itself.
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
        cmd.args([
            "build",
            "-p",
            "copilot-env",
            "-p",
            "copilot-human",
            "-p",
            "copilot-td3",
            "-p",
            "copilot-blocker",
            "-p",
            "copilot-cli",
            "-p",
            "copilot-bridge",
            "--bins",
            // The test crate has the live LSL source (tests/Cargo.toml), so its binaries do too.
            "--features",
            "copilot-cli/lsl",
        ]);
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

pub fn copilot() -> Command {
    Command::new(bin_dir().join("copilot"))
}

/// The Zenoh bridge (`copilot bridge` runs this binary).
pub fn bridge() -> Command {
    Command::new(bin_dir().join("copilot-bridge"))
}
