//! The weighted scores of Section 3.3.
//!
//! - aggregated = 1 * visible targets + 10 * invisible targets - 10 * fails - 5 * blocks
//!   ([`Metrics::aggregated`]; "visible" counts targets reached, not the approach score);
//! - score_human_action = aggregated * (1 + human action fraction);
//! - score_workload = aggregated * (2 - workload fraction);
//!   (human action and workload under the rules that reproduce the paper's values,
//!   [`HumanActionRule::CHOSEN`] and [`WorkloadRule::CHOSEN`]; [`Scores::with_rules`] gives the
//!   scores under any other pair, for the rankings in REPORT.md);
//! - adjusted = the mean of the two. Both weightings reward the same aggregate; averaging them
//!   gives each the same weight and keeps the adjusted score on the aggregate's scale (a scheme
//!   with no human action and no workload scores 1.5 x its aggregate).

use copilot_core::metrics::{HumanActionRule, Metrics, WorkloadRule};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Scores {
    pub aggregated: f64,
    pub score_human_action: f64,
    pub score_workload: f64,
    pub adjusted: f64,
}

impl Scores {
    pub fn of(m: &Metrics) -> Scores {
        Scores::with_rules(m, HumanActionRule::CHOSEN, WorkloadRule::CHOSEN)
    }

    /// The scores when human action and workload are counted by `ha` and `wl`.
    pub fn with_rules(m: &Metrics, ha: HumanActionRule, wl: WorkloadRule) -> Scores {
        Scores::from_parts(
            m.aggregated(),
            m.human_action_pct_by(ha),
            m.workload_pct_by(wl),
        )
    }

    /// From the aggregate and the two percentages (0-100).
    pub fn from_parts(aggregated: f64, human_action_pct: f64, workload_pct: f64) -> Scores {
        let score_human_action = aggregated * (1.0 + human_action_pct / 100.0);
        let score_workload = aggregated * (2.0 - workload_pct / 100.0);
        Scores {
            aggregated,
            score_human_action,
            score_workload,
            adjusted: 0.5 * (score_human_action + score_workload),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weightings_by_hand() {
        let s = Scores::from_parts(100.0, 25.0, 10.0);
        assert_eq!(s.score_human_action, 125.0);
        assert_eq!(s.score_workload, 190.0);
        assert_eq!(s.adjusted, 157.5);
        // TD3 alone: no human action, no workload.
        let t = Scores::from_parts(60.0, 0.0, 0.0);
        assert_eq!(
            (t.score_human_action, t.score_workload, t.adjusted),
            (60.0, 120.0, 90.0)
        );
        let m = Metrics {
            visible: 50,
            invisible: 3,
            fails: 2,
            blocks: 4,
            ..Metrics::default()
        };
        assert_eq!(Scores::of(&m).aggregated, 50.0 + 30.0 - 20.0 - 20.0);
    }
}
