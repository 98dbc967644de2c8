//! `copilot-blocker`: the blocker process as its own binary (see `copilot_blocker::process`).

fn main() -> anyhow::Result<()> {
    copilot_blocker::process::main()
}
