//! `--dataset` of `copilot calibrate` and `copilot reproduce`: the synthetic generator or one of
//! the real datasets the readers know ([`Dataset`]).

use clap::ValueEnum;
use copilot_eeg_files::discover::Dataset;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum DatasetArg {
    /// The embedded synthetic motor-imagery generator (no files needed; `calibrate --preset`
    /// picks one preset, `reproduce` runs both: Kaya-like, 12 subjects, and BCI-IV-2a-like, 9).
    Synthetic,
    /// Kaya et al. 2018 HaLT `.mat` files (needs --path).
    Kaya,
    /// BCI Competition IV 2a `.gdf` files (needs --path).
    Bci2a,
    /// PhysioNet EEGMMIDB EDF+ runs (needs --path).
    Eegmmidb,
}

impl DatasetArg {
    /// The real dataset, or `None` for the synthetic generator.
    pub fn real(self) -> Option<Dataset> {
        match self {
            DatasetArg::Synthetic => None,
            DatasetArg::Kaya => Some(Dataset::Kaya),
            DatasetArg::Bci2a => Some(Dataset::Bci2a),
            DatasetArg::Eegmmidb => Some(Dataset::Eegmmidb),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_real_dataset_has_its_argument_named_alike() {
        for d in Dataset::ALL {
            let arg = DatasetArg::from_str(d.name(), false).unwrap();
            assert_eq!(arg.real(), Some(d));
        }
        assert_eq!(DatasetArg::Synthetic.real(), None);
    }
}
