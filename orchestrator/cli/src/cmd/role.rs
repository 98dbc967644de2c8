//! `copilot role <env|human|td3|blocker|eeg> [ARGS]`: one role process, the same code as the role's
//! own binary (`copilot-env`, ...). The default launch files start the roles this way so that
//! the one build of `copilot` that `cargo run --bin copilot` makes runs every process; they are
//! still separate processes, and a launch file can name any other program instead.

use anyhow::Result;
use clap::{Args, ValueEnum};

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum RoleName {
    Env,
    Human,
    Td3,
    Blocker,
    /// The EEG source in front of the online human.
    Eeg,
}

impl RoleName {
    /// The name of the role's own binary, shown in its usage and errors.
    fn program(self) -> &'static str {
        match self {
            RoleName::Env => "copilot-env",
            RoleName::Human => "copilot-human",
            RoleName::Td3 => "copilot-td3",
            RoleName::Blocker => "copilot-blocker",
            RoleName::Eeg => "copilot-eeg",
        }
    }
}

#[derive(Args)]
#[command(disable_help_flag = true)]
pub struct RoleArgs {
    /// Which role to run.
    #[arg(value_enum)]
    pub role: RoleName,
    /// The role's own arguments (`copilot role env --help` lists them).
    #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
    pub args: Vec<String>,
}

pub fn run(a: RoleArgs) -> Result<()> {
    use clap::Parser;
    let argv = std::iter::once(a.role.program().to_string()).chain(a.args);
    match a.role {
        RoleName::Env => copilot_env::process::run(copilot_env::process::Args::parse_from(argv)),
        RoleName::Human => {
            copilot_human::process::run(copilot_human::process::Args::parse_from(argv))
        }
        RoleName::Td3 => copilot_td3::process::run(copilot_td3::process::Args::parse_from(argv)),
        RoleName::Blocker => {
            copilot_blocker::process::run(copilot_blocker::process::Args::parse_from(argv))
        }
        RoleName::Eeg => {
            copilot_human::eeg_process::run(copilot_human::eeg_process::Args::parse_from(argv))
        }
    }
}
