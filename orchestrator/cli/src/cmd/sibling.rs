//! The commands whose code lives in a binary of its own beside `copilot` (`copilot-bridge`
//! links Zenoh, `copilot-export` Arrow and Parquet, `copilot-top` the terminal UI): `copilot
//! NAME ARGS...` runs `copilot-NAME ARGS...` in its place, so the README's `copilot` build
//! compiles none of them and `cargo build --release` builds them all.

use anyhow::{bail, Result};
use clap::Args;
use copilot_runtime::launcher;
use std::os::unix::process::CommandExt;
use std::path::PathBuf;

/// The arguments of a command run by its own binary, passed on untouched.
#[derive(Debug, Args)]
pub struct SiblingArgs {
    /// Everything the binary takes (`copilot COMMAND --help` lists it).
    #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
    pub args: Vec<String>,
}

/// `copilot-NAME` beside this executable, or how to build it.
pub fn find(name: &str) -> Result<PathBuf> {
    let exe = launcher::bin_dir().join(format!("copilot-{name}"));
    if !exe.is_file() {
        bail!(
            "`copilot {name}` runs {}, which is not built: build it with `cargo build --release -p copilot-{name}` (or every binary with `cargo build --release`)",
            exe.display()
        );
    }
    Ok(exe)
}

/// Replaces this process by `copilot-NAME ARGS...`: signals, exit status and output are the
/// binary's own.
pub fn exec(name: &str, a: SiblingArgs) -> Result<()> {
    let exe = find(name)?;
    let e = std::process::Command::new(&exe).args(&a.args).exec();
    bail!("starting {}: {e}", exe.display())
}
