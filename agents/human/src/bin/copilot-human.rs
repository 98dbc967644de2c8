//! `copilot-human`: the human process as its own binary (see `copilot_human::process`).

fn main() -> anyhow::Result<()> {
    copilot_human::process::main()
}
