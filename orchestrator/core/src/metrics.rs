//! The paper's per-run metrics (Section 3.1), computed from decisions and environment events.
//! Definitions are in docs/DESIGN.md ("Metrics"). Human action and workload each have more than
//! one rule ([`HumanActionRule`], [`WorkloadRule`]); the plain `human_action_pct` and
//! `workload_pct` are the ones that reproduce the paper's reported values (docs/STUDY.md).

use crate::decision_tree::{Authority, Decision, Layer};
use copilot_env::StepInfo;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Metrics {
    pub steps: u64,
    /// Visible targets reached.
    pub visible: u64,
    /// Invisible targets reached.
    pub invisible: u64,
    /// Moves across the boundary.
    pub fails: u64,
    /// Blocker vetoes.
    pub blocks: u64,
    /// Moves that reduced the distance to the visible target (a hit counts).
    pub closer: u64,
    pub away: u64,
    /// Steps with nothing executed.
    pub halts: u64,
    /// Steps executed while the blocker was missing and the scheme ran unguarded.
    pub unguarded: u64,
    /// Steps whose executed action had the human alone as authority.
    pub human_only: u64,
    /// Steps with TD3 alone as authority.
    pub td3_only: u64,
    /// Steps where both agreed on the executed action.
    pub shared: u64,
    /// Steps per decision layer, indexed by `Layer as usize`.
    pub by_layer: [u64; Layer::COUNT],
    pub reward: f64,
}

/// How a step is counted for "percentage of human action" (Section 3.1,
/// `100 x N_ae / (N_ae + N_ar)`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum HumanActionRule {
    /// The rule the paper's numbers imply: every step the copilot tree (or the EEG decoder)
    /// decides is a human action, whatever its layer; only a veto's replacement and a step that
    /// the scheme gives to TD3 are TD3 actions. Co-FB then gives 100 - blocks / 10 per 1000
    /// steps, the paper's 99.56 for 4.42 blocks.
    Paper,
    /// By the executed move's authority: human-only steps count for the human, TD3-only steps for
    /// TD3, a shared step (both proposed the executed move) for both.
    Authority,
}

/// How "human workload" is counted (Section 3.1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum WorkloadRule {
    /// `100 x N_v / (N_v + N_iv)` as printed (N_v visible, N_iv invisible targets reached).
    Printed,
    /// The printed formula with the two counts swapped, `100 x N_iv / (N_v + N_iv)`: the share of
    /// reached targets that only the human could see. On the paper's own Co-FB means it gives
    /// 6.08 / (51.25 + 6.08) = 10.6 % against the reported 10.81 %.
    Swapped,
    /// Steps whose executed move had the human alone as authority, over all steps.
    Steps,
}

impl HumanActionRule {
    pub const ALL: [HumanActionRule; 2] = [HumanActionRule::Paper, HumanActionRule::Authority];
    /// The rule that reproduces the paper's values, used by the scores.
    pub const CHOSEN: HumanActionRule = HumanActionRule::Paper;

    pub fn name(self) -> &'static str {
        match self {
            HumanActionRule::Paper => "paper",
            HumanActionRule::Authority => "authority",
        }
    }
}

impl WorkloadRule {
    pub const ALL: [WorkloadRule; 3] = [
        WorkloadRule::Printed,
        WorkloadRule::Swapped,
        WorkloadRule::Steps,
    ];
    /// The rule that reproduces the paper's values, used by the scores.
    pub const CHOSEN: WorkloadRule = WorkloadRule::Swapped;

    pub fn name(self) -> &'static str {
        match self {
            WorkloadRule::Printed => "printed",
            WorkloadRule::Swapped => "swapped",
            WorkloadRule::Steps => "steps",
        }
    }
}

fn pct(part: u64, whole: u64) -> f64 {
    if whole == 0 {
        0.0
    } else {
        100.0 * part as f64 / whole as f64
    }
}

impl Metrics {
    pub fn add(&mut self, d: &Decision, info: &StepInfo) {
        self.steps += 1;
        self.visible += u64::from(info.visible_hit);
        self.invisible += u64::from(info.invisible_hit);
        self.fails += u64::from(info.fail);
        self.blocks += u64::from(d.vetoed);
        self.closer += u64::from(info.closer);
        self.away += u64::from(info.away);
        self.halts += u64::from(d.executed.is_none());
        self.unguarded += u64::from(d.unguarded);
        self.by_layer[d.layer as usize] += 1;
        match d.authority {
            Authority::Human => self.human_only += 1,
            Authority::Td3 => self.td3_only += 1,
            Authority::Shared => self.shared += 1,
            Authority::None => {}
        }
        self.reward += f64::from(info.reward);
    }

    /// The paper's target-approaching score: closer moves plus visible targets.
    pub fn approach_score(&self) -> u64 {
        self.closer + self.visible
    }

    fn layer(&self, l: Layer) -> u64 {
        self.by_layer[l as usize]
    }

    /// Percentage of human action under the chosen rule ([`HumanActionRule::CHOSEN`]).
    pub fn human_action_pct(&self) -> f64 {
        self.human_action_pct_by(HumanActionRule::CHOSEN)
    }

    /// `100 x N_ae / (N_ae + N_ar)` under `rule`. Steps decided by a fallback or halted count
    /// for neither agent.
    pub fn human_action_pct_by(&self, rule: HumanActionRule) -> f64 {
        let (h, t) = match rule {
            HumanActionRule::Paper => (
                self.layer(Layer::Agreement)
                    + self.layer(Layer::Arbitration)
                    + self.layer(Layer::Fused),
                self.layer(Layer::Td3) + self.layer(Layer::Veto),
            ),
            HumanActionRule::Authority => {
                (self.human_only + self.shared, self.td3_only + self.shared)
            }
        };
        pct(h, h + t)
    }

    /// Human workload under the chosen rule ([`WorkloadRule::CHOSEN`]).
    pub fn workload_pct(&self) -> f64 {
        self.workload_pct_by(WorkloadRule::CHOSEN)
    }

    /// Human workload under `rule`; 0 when the rule's denominator is 0.
    pub fn workload_pct_by(&self, rule: WorkloadRule) -> f64 {
        let targets = self.visible + self.invisible;
        match rule {
            WorkloadRule::Printed => pct(self.visible, targets),
            WorkloadRule::Swapped => pct(self.invisible, targets),
            WorkloadRule::Steps => pct(self.human_only, self.steps),
        }
    }

    /// 1*visible + 10*invisible - 10*fail - 5*block (visible = targets reached).
    pub fn aggregated(&self) -> f64 {
        self.visible as f64 + 10.0 * self.invisible as f64
            - 10.0 * self.fails as f64
            - 5.0 * self.blocks as f64
    }

    /// Named figures in a stable order, for tables and JSON.
    pub fn figures(&self) -> Vec<(&'static str, f64)> {
        vec![
            ("steps", self.steps as f64),
            ("visible_targets", self.visible as f64),
            ("approach_score", self.approach_score() as f64),
            ("invisible_targets", self.invisible as f64),
            ("fails", self.fails as f64),
            ("blocks", self.blocks as f64),
            ("human_action_pct", self.human_action_pct()),
            (
                "human_action_authority_pct",
                self.human_action_pct_by(HumanActionRule::Authority),
            ),
            ("workload_pct", self.workload_pct()),
            (
                "workload_printed_pct",
                self.workload_pct_by(WorkloadRule::Printed),
            ),
            (
                "workload_steps_pct",
                self.workload_pct_by(WorkloadRule::Steps),
            ),
            ("closer", self.closer as f64),
            ("away", self.away as f64),
            ("reward", self.reward),
            ("aggregated", self.aggregated()),
            ("halts", self.halts as f64),
            ("unguarded", self.unguarded as f64),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn step(layer: Layer, authority: Authority, vetoed: bool) -> Decision {
        Decision {
            executed: Some(copilot_protocol::geometry::Move::Up),
            layer,
            authority,
            vetoed,
            unguarded: false,
        }
    }

    /// A hand-made Co-FB-like run of 10 steps: 4 agreements (1 shared), 2 arbitrations, 2 fused
    /// (1 shared), 1 veto replaced by TD3, 1 fallback; 3 visible and 1 invisible target.
    fn hand_made() -> Metrics {
        let mut m = Metrics::default();
        let mut info = StepInfo::default();
        let steps = [
            step(Layer::Agreement, Authority::Human, false),
            step(Layer::Agreement, Authority::Human, false),
            step(Layer::Agreement, Authority::Human, false),
            step(Layer::Agreement, Authority::Shared, false),
            step(Layer::Arbitration, Authority::Shared, false),
            step(Layer::Arbitration, Authority::Shared, false),
            step(Layer::Fused, Authority::Human, false),
            step(Layer::Fused, Authority::Shared, false),
            step(Layer::Veto, Authority::Td3, true),
            step(Layer::Fallback, Authority::None, true),
        ];
        for (i, d) in steps.iter().enumerate() {
            info.visible_hit = i < 3;
            info.invisible_hit = i == 3;
            m.add(d, &info);
        }
        m
    }

    #[test]
    fn human_action_rules_by_hand() {
        let m = hand_made();
        assert_eq!(m.by_layer, [0, 4, 2, 2, 1, 1, 0]);
        // Paper: 8 tree steps for the human, 1 veto replacement for TD3; the fallback for nobody.
        assert!((m.human_action_pct_by(HumanActionRule::Paper) - 800.0 / 9.0).abs() < 1e-12);
        assert_eq!(
            m.human_action_pct(),
            m.human_action_pct_by(HumanActionRule::Paper)
        );
        // Authority: human 4 + shared 4 = 8, TD3 1 + shared 4 = 5.
        assert!((m.human_action_pct_by(HumanActionRule::Authority) - 800.0 / 13.0).abs() < 1e-12);
    }

    #[test]
    fn workload_rules_by_hand() {
        let m = hand_made();
        assert_eq!((m.visible, m.invisible), (3, 1));
        assert_eq!(m.workload_pct_by(WorkloadRule::Printed), 75.0);
        assert_eq!(m.workload_pct_by(WorkloadRule::Swapped), 25.0);
        assert_eq!(m.workload_pct(), 25.0);
        // Human-only authority: 3 agreements and 1 fused step of 10.
        assert_eq!(m.workload_pct_by(WorkloadRule::Steps), 40.0);
        // No targets: 0, not NaN.
        assert_eq!(
            Metrics::default().workload_pct_by(WorkloadRule::Printed),
            0.0
        );
    }

    #[test]
    fn paper_human_action_of_co_fb_is_one_minus_the_block_rate() {
        // 1000 tree steps of which 5 vetoed (replaced by TD3): 99.5 %, the paper's arithmetic
        // for 4.42 blocks -> 99.56 %.
        let mut m = Metrics::default();
        let info = StepInfo::default();
        for i in 0..1000 {
            let d = if i < 5 {
                step(Layer::Veto, Authority::Td3, true)
            } else {
                step(Layer::Arbitration, Authority::Shared, false)
            };
            m.add(&d, &info);
        }
        assert!((m.human_action_pct() - 99.5).abs() < 1e-12);
    }
}
