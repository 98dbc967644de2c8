//! `copilot-env`: the env process as its own binary (see `copilot_env::process`).

fn main() -> anyhow::Result<()> {
    copilot_env::process::main()
}
