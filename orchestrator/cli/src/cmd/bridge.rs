//! `copilot bridge ARGS...`: runs the `copilot-bridge` binary beside this one with the same
//! arguments. The bridge links Zenoh, which the `copilot` binary does not: its build stays
//! lean, and a host that only bridges needs only `copilot-bridge`.

use anyhow::{bail, Result};
use clap::Args;
use copilot_runtime::launcher;
use std::os::unix::process::CommandExt;

#[derive(Debug, Args)]
pub struct BridgeArgs {
    /// Everything `copilot-bridge` takes (`copilot bridge --help` lists it).
    #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
    pub args: Vec<String>,
}

pub fn run(a: BridgeArgs) -> Result<()> {
    let exe = launcher::bin_dir().join("copilot-bridge");
    if !exe.is_file() {
        bail!(
            "{} is not built: build it with `cargo build --release -p copilot-bridge` (it links Zenoh, so the copilot binary does not include it)",
            exe.display()
        );
    }
    // Replaces this process: signals, exit status and output are the bridge's own.
    let e = std::process::Command::new(&exe).args(&a.args).exec();
    bail!("starting {}: {e}", exe.display())
}
