//! The paper's per-run metrics (Section 3.1), computed from decisions and environment events.
//! Definitions are in docs/DESIGN.md ("Metrics").

use crate::decision_tree::{Authority, Decision};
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
    pub reward: f64,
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

    /// 100 * N_human / (N_human + N_td3), where a shared step counts for both agents.
    pub fn human_action_pct(&self) -> f64 {
        let h = self.human_only + self.shared;
        let t = self.td3_only + self.shared;
        if h + t == 0 {
            0.0
        } else {
            100.0 * h as f64 / (h + t) as f64
        }
    }

    /// Percentage of steps in which the human's decoded command alone decided the move: what the
    /// human had to deliver without the machine's support. TD3 gives 0 %, EEG-NB 100 %.
    pub fn workload_pct(&self) -> f64 {
        if self.steps == 0 {
            0.0
        } else {
            100.0 * self.human_only as f64 / self.steps as f64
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
            ("workload_pct", self.workload_pct()),
            ("closer", self.closer as f64),
            ("away", self.away as f64),
            ("reward", self.reward),
            ("aggregated", self.aggregated()),
            ("halts", self.halts as f64),
            ("unguarded", self.unguarded as f64),
        ]
    }
}
