//! `copilot-eeg`: the EEG source process as its own binary (see `copilot_human::eeg_process`).

fn main() -> anyhow::Result<()> {
    copilot_human::eeg_process::main()
}
