//! `--cache DIR` of every command that reads or writes the artifact and run cache (`run`,
//! `chaos`, `reproduce`, `train`, `runs`, `report`, `replay`): one flag, one help text, one rule
//! ([`copilot_runfile::folder::cache_dir`]), so the same TD3 is trained once whichever command
//! asks first.

use clap::Args;
use copilot_runfile::folder;
use std::path::PathBuf;

#[derive(Debug, Clone, Default, Args)]
pub struct CacheArg {
    /// The artifact and run cache, shared by every command: trained weights and calibrations
    /// (made on first use, then loaded) and the recorded runs (<cache>/runs). Default:
    /// $COPILOT_CACHE, else $XDG_CACHE_HOME/copilot, else ~/.cache/copilot.
    #[arg(id = "cache", long = "cache", value_name = "DIR")]
    pub dir: Option<PathBuf>,
}

impl CacheArg {
    /// The cache by the one rule.
    pub fn path(&self) -> PathBuf {
        folder::cache_dir(self.dir.as_deref())
    }

    /// Its runs folder.
    pub fn runs_dir(&self) -> PathBuf {
        folder::runs_dir(self.dir.as_deref())
    }
}
