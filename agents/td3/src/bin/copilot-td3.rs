//! `copilot-td3`: the td3 process as its own binary (see `copilot_td3::process`).

fn main() -> anyhow::Result<()> {
    copilot_td3::process::main()
}
