//! Every number the paper reports for the metrics of Sections 3.1-3.4 and for the d-index
//! (Section 3.3), for the side-by-side tables of REPORT.md.
//!
//! Environments: where the paper gives a pair (A & B) for the environments with and without
//! invisible targets, A is read as the visible-only and
//! B as the invisible-target environment: only that reading pairs Co-FB's 51.25 with its
//! invisible score 6.08, and 6.08 / (51.25 + 6.08) = 10.6 % is the reported workload of
//! 10.81 % (docs/STUDY.md). A value given once without an environment is compared with both.

use copilot_core::scheme::Scheme;
use copilot_env::EnvVariant;

/// Which of the paper's two datasets a number comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PaperSet {
    /// Kaya et al. (2018), 12 subjects: our main set.
    Main,
    /// The BCI Competition set (Tangermann et al. 2012): our low-accuracy set.
    Low,
}

impl PaperSet {
    pub fn describe(self) -> &'static str {
        match self {
            PaperSet::Main => "Kaya et al. 2018, 12 subjects",
            PaperSet::Low => "BCI Competition (Tangermann et al. 2012)",
        }
    }

    /// Our dataset names that are the paper's dataset (anything else is another dataset).
    pub fn ours(self) -> &'static [&'static str] {
        match self {
            PaperSet::Main => &["kaya"],
            PaperSet::Low => &["bci2a"],
        }
    }
}

/// One reported value of a per-run metric.
pub struct PaperValue {
    pub set: PaperSet,
    pub section: &'static str,
    pub scheme: Scheme,
    /// Our metric key (analysis::METRICS) it is compared with.
    pub metric: &'static str,
    /// The environment it is reported for; `None`: not stated.
    pub env: Option<EnvVariant>,
    pub mean: f64,
    /// The reported SD; `None` for a value reported without one (e.g. "0", "100%").
    pub sd: Option<f64>,
    /// What the paper reports, in our words (the number exactly as printed).
    pub what: &'static str,
}

// One argument per column of the table below.
#[allow(clippy::too_many_arguments)]
const fn v(
    set: PaperSet,
    section: &'static str,
    scheme: Scheme,
    metric: &'static str,
    env: Option<EnvVariant>,
    mean: f64,
    sd: Option<f64>,
    what: &'static str,
) -> PaperValue {
    PaperValue {
        set,
        section,
        scheme,
        metric,
        env,
        mean,
        sd,
        what,
    }
}

use EnvVariant::{Invisible as INV, Visible as VIS};
use PaperSet::{Low, Main};
use Scheme::*;

pub const PAPER: [PaperValue; 36] = [
    v(
        Main,
        "3.1",
        Td3,
        "approach_score",
        Some(VIS),
        1068.0,
        Some(2.52),
        "TD3 visible score 1068 +- 2.52 (a target-approaching score)",
    ),
    v(
        Main,
        "3.1",
        Td3,
        "approach_score",
        Some(INV),
        1002.0,
        Some(1.93),
        "TD3 visible score 1002 +- 1.93 (a target-approaching score)",
    ),
    v(
        Main,
        "3.1",
        Td3,
        "fails",
        None,
        0.0,
        None,
        "TD3 total fail 0",
    ),
    v(
        Main,
        "3.1",
        Td3,
        "blocks",
        None,
        0.0,
        None,
        "TD3 total block 0",
    ),
    v(
        Main,
        "3.1",
        Td3,
        "workload_pct",
        None,
        0.0,
        None,
        "TD3 human workload 0%",
    ),
    v(
        Main,
        "3.1",
        Td3,
        "human_action_pct",
        None,
        0.0,
        None,
        "TD3 human action 0%",
    ),
    v(
        Main,
        "3.1",
        Td3,
        "invisible_targets",
        Some(INV),
        11.0,
        Some(0.52),
        "TD3 invisible score 11 +- 0.52",
    ),
    v(
        Main,
        "3.1",
        EegNb,
        "invisible_targets",
        Some(INV),
        7.25,
        Some(2.01),
        "EEG-NB invisible score 7.25 +- 2.01",
    ),
    v(
        Main,
        "3.1",
        EegNb,
        "fails",
        None,
        4.92,
        Some(3.80),
        "EEG-NB total fail 4.92 +- 3.80",
    ),
    v(
        Main,
        "3.1",
        EegNb,
        "workload_pct",
        None,
        100.0,
        None,
        "EEG-NB human workload 100%",
    ),
    v(
        Main,
        "3.1",
        EegFb,
        "visible_targets",
        Some(VIS),
        52.5,
        Some(22.97),
        "EEG-FB visible score 52.5 +- 22.97",
    ),
    v(
        Main,
        "3.1",
        EegFb,
        "visible_targets",
        Some(INV),
        44.42,
        Some(22.51),
        "EEG-FB visible score 44.42 +- 22.51",
    ),
    v(
        Main,
        "3.1",
        EegFb,
        "fails",
        None,
        0.0,
        None,
        "EEG-FB total fail 0",
    ),
    v(
        Main,
        "3.1",
        CoNb,
        "workload_pct",
        None,
        47.71,
        Some(34.41),
        "Co-NB human workload 47.71% +- 34.41%",
    ),
    v(
        Main,
        "3.1",
        CoPpb,
        "fails",
        None,
        0.0,
        None,
        "Co-PPB total fail 0",
    ),
    v(
        Main,
        "3.1",
        CoFb,
        "visible_targets",
        Some(VIS),
        61.75,
        Some(18.66),
        "Co-FB visible score 61.75 +- 18.66",
    ),
    v(
        Main,
        "3.1",
        CoFb,
        "visible_targets",
        Some(INV),
        51.25,
        Some(17.75),
        "Co-FB visible score 51.25 +- 17.75",
    ),
    v(
        Main,
        "3.1",
        CoFb,
        "invisible_targets",
        Some(INV),
        6.08,
        Some(2.11),
        "Co-FB invisible score 6.08% +- 2.11% (printed with %)",
    ),
    v(
        Main,
        "3.1",
        CoFb,
        "fails",
        None,
        0.0,
        None,
        "Co-FB total fail 0",
    ),
    v(
        Main,
        "3.1",
        CoFb,
        "workload_pct",
        None,
        10.81,
        Some(2.69),
        "Co-FB human workload 10.81% +- 2.69%",
    ),
    v(
        Main,
        "3.1",
        CoFb,
        "human_action_pct",
        None,
        99.56,
        Some(0.34),
        "Co-FB human action 99.56% +- 0.34%",
    ),
    v(
        Main,
        "3.1",
        CoFb,
        "blocks",
        None,
        4.42,
        Some(3.40),
        "Co-FB total block 4.42% +- 3.40% (printed with %)",
    ),
    v(
        Main,
        "3.2",
        CoFb,
        "adjusted",
        None,
        406.66,
        Some(147.28),
        "Co-FB adjusted score 406.66 +- 147.28",
    ),
    v(
        Main,
        "3.2",
        EegNb,
        "adjusted",
        None,
        148.33,
        Some(279.19),
        "EEG-NB adjusted score 148.33 +- 279.19",
    ),
    v(
        Main,
        "3.2",
        Td3,
        "adjusted",
        None,
        92.67,
        Some(5.42),
        "TD3 adjusted score 92.67 +- 5.42",
    ),
    v(
        Low,
        "3.4",
        CoFb,
        "visible_targets",
        None,
        20.44,
        Some(4.22),
        "Co-FB visible score 20.44 +- 4.22",
    ),
    v(
        Low,
        "3.4",
        CoFb,
        "fails",
        None,
        0.0,
        None,
        "Co-FB total fail 0",
    ),
    v(
        Low,
        "3.4",
        CoFb,
        "workload_pct",
        None,
        2.73,
        Some(1.13),
        "Co-FB human workload 2.73% +- 1.13%",
    ),
    v(
        Low,
        "3.4",
        CoFb,
        "adjusted",
        None,
        71.18,
        Some(37.76),
        "Co-FB adjusted score 71.18 +- 37.76",
    ),
    v(
        Low,
        "3.4",
        EegNb,
        "adjusted",
        None,
        -176.77,
        Some(69.02),
        "EEG-NB adjusted score -176.77 +- 69.02",
    ),
    v(
        Low,
        "3.4",
        CoFbSp,
        "visible_targets",
        None,
        43.11,
        Some(7.74),
        "Co-FB-SP visible score 43.11 +- 7.74",
    ),
    v(
        Low,
        "3.4",
        CoFbSp,
        "invisible_targets",
        Some(INV),
        1.22,
        Some(0.67),
        "Co-FB-SP invisible score 1.22 +- 0.67",
    ),
    v(
        Low,
        "3.4",
        CoFbSp,
        "fails",
        None,
        0.0,
        None,
        "Co-FB-SP total fail 0",
    ),
    v(
        Low,
        "3.4",
        CoFbSp,
        "blocks",
        None,
        11.33,
        Some(4.24),
        "Co-FB-SP total block 11.33 +- 4.24",
    ),
    v(
        Low,
        "3.4",
        CoFbSp,
        "human_action_pct",
        None,
        63.43,
        Some(9.46),
        "Co-FB-SP human action 63.43% +- 9.46%",
    ),
    v(
        Low,
        "3.4",
        CoFbSp,
        "adjusted",
        None,
        139.53,
        Some(39.71),
        "Co-FB-SP adjusted score 139.53 +- 39.71",
    ),
];

/// The d-index values of Section 3.3 (main set), and the mean four-class accuracy of 3.4.
pub struct PaperDValue {
    pub key: &'static str,
    pub what: &'static str,
    pub mean: f64,
    pub sd: Option<f64>,
}

pub const PAPER_D: [PaperDValue; 9] = [
    PaperDValue {
        key: "delta_acc_d0",
        what: "mean improvement dAcc at d = 0 (%)",
        mean: 11.37,
        sd: Some(5.61),
    },
    PaperDValue {
        key: "delta_acc_d1",
        what: "mean improvement dAcc at d = 1 (%)",
        mean: 5.16,
        sd: Some(1.67),
    },
    PaperDValue {
        key: "ath_diff_d0",
        what: "mean difference of the human's and TD3's authority at d = 0 (%)",
        mean: 0.93,
        sd: None,
    },
    PaperDValue {
        key: "ath_diff_d1",
        what: "mean difference of the human's and TD3's authority at d = 1 (%)",
        mean: 49.33,
        sd: None,
    },
    PaperDValue {
        key: "r_acc_pp_delta_acc",
        what: "median over d of r(Acc_pp, dAcc), p < 0.05 over d = [0, 1]",
        mean: -0.94,
        sd: None,
    },
    PaperDValue {
        key: "r_acc_pp_ath_r",
        what: "r(Acc_pp, Ath_r), p < 0.001 (d not stated; ours at d = 0.5)",
        mean: -0.93,
        sd: None,
    },
    PaperDValue {
        key: "low_acc_pp_subject",
        what: "lowest-accuracy subject (subject 7): Acc_pp (%) and its dAcc at d = 0.5 (14.54%)",
        mean: 29.14,
        sd: None,
    },
    PaperDValue {
        key: "high_acc_pp_subject",
        what: "highest-accuracy subject (subject 9): Acc_pp (%) and its dAcc at d = 0.5 (3.33%)",
        mean: 93.82,
        sd: None,
    },
    PaperDValue {
        key: "low_set_acc_pp",
        what: "BCI Competition set: mean four-class accuracy without the copilot (%)",
        mean: 31.55,
        sd: None,
    },
];
