//! The eight control schemes of the paper (Sections 2.4, 3 and 3.4).

use serde::{Deserialize, Serialize};

/// Serialised (JSON, TOML, the export's header) by its CLI name, `co-fb`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, PartialOrd, Ord)]
#[serde(rename_all = "kebab-case")]
pub enum Scheme {
    /// The TD3 action only.
    Td3,
    /// The fused EEG decision `a_pp`, no blocker.
    EegNb,
    /// `a_pp`, a risky one replaced by the TD3 action.
    EegFb,
    /// The copilot tree without blocker.
    CoNb,
    /// The copilot tree; only an action taken from the fused posterior is checked.
    CoPpb,
    /// The copilot tree; every temporary final action is checked.
    CoFb,
    /// TD3 while the human gives no input, Co-FB while it does.
    CoFbSp,
    /// TD3 while the human gives no input, EEG-NB while it does.
    EegNbSc,
}

impl Scheme {
    pub const ALL: [Scheme; 8] = [
        Scheme::Td3,
        Scheme::EegNb,
        Scheme::EegFb,
        Scheme::CoNb,
        Scheme::CoPpb,
        Scheme::CoFb,
        Scheme::CoFbSp,
        Scheme::EegNbSc,
    ];

    /// The six schemes of the main comparison (Section 3).
    pub const MAIN: [Scheme; 6] = [
        Scheme::Td3,
        Scheme::EegNb,
        Scheme::EegFb,
        Scheme::CoNb,
        Scheme::CoPpb,
        Scheme::CoFb,
    ];

    /// The CLI / file name.
    pub fn name(self) -> &'static str {
        match self {
            Scheme::Td3 => "td3",
            Scheme::EegNb => "eeg-nb",
            Scheme::EegFb => "eeg-fb",
            Scheme::CoNb => "co-nb",
            Scheme::CoPpb => "co-ppb",
            Scheme::CoFb => "co-fb",
            Scheme::CoFbSp => "co-fb-sp",
            Scheme::EegNbSc => "eeg-nb-sc",
        }
    }

    /// The paper's label.
    pub fn label(self) -> &'static str {
        match self {
            Scheme::Td3 => "TD3",
            Scheme::EegNb => "EEG-NB",
            Scheme::EegFb => "EEG-FB",
            Scheme::CoNb => "Co-NB",
            Scheme::CoPpb => "Co-PPB",
            Scheme::CoFb => "Co-FB",
            Scheme::CoFbSp => "Co-FB-SP",
            Scheme::EegNbSc => "EEG-NB-SC",
        }
    }

    /// Wire code (action frame, run files).
    pub fn code(self) -> u8 {
        self as u8
    }

    pub fn from_code(c: u8) -> Option<Scheme> {
        Scheme::ALL.get(usize::from(c)).copied()
    }
}

impl std::fmt::Display for Scheme {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A scheme name that names no scheme.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown scheme '{0}': expected one of {names}", names = scheme_names())]
pub struct UnknownScheme(pub String);

fn scheme_names() -> String {
    let names: Vec<&str> = Scheme::ALL.iter().map(|x| x.name()).collect();
    names.join(", ")
}

impl std::str::FromStr for Scheme {
    type Err = UnknownScheme;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let l = s.to_ascii_lowercase();
        Scheme::ALL
            .into_iter()
            .find(|x| x.name() == l)
            .ok_or_else(|| UnknownScheme(s.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_and_codes_round_trip() {
        for s in Scheme::ALL {
            assert_eq!(s.name().parse::<Scheme>(), Ok(s));
            assert_eq!(s.label().parse::<Scheme>(), Ok(s));
            assert_eq!(Scheme::from_code(s.code()), Some(s));
        }
        let e = "co-xx".parse::<Scheme>().unwrap_err();
        assert_eq!(e, UnknownScheme("co-xx".into()));
        assert!(e
            .to_string()
            .starts_with("unknown scheme 'co-xx': expected one of "));
        assert!(e.to_string().contains("co-fb"), "{e}");
        assert_eq!(Scheme::from_code(8), None);
    }
}
