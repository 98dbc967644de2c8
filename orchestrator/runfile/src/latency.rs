//! Latency per stage of the step loop, from the timestamps every frame carries (all processes
//! share `CLOCK_MONOTONIC`). Built the same way live and from a run file, so `copilot report`
//! prints exactly what `copilot run` printed.
//!
//! Step 0 is left out: it includes process start-up.

use crate::recorder::StepRow;
use copilot_protocol::frames::Role;
use hdrhistogram::Histogram;
use serde::Serialize;
use serde_json::{json, Value};

/// The stages, in print order.
pub const STAGES: [(&str, &str); 15] = [
    (
        "state->human",
        "state published -> received by the human agent",
    ),
    ("state->td3", "state published -> received by the TD3 agent"),
    (
        "state->blocker",
        "state published -> received by the blocker",
    ),
    ("compute.human", "human agent: received -> answer published"),
    ("compute.td3", "TD3 agent: received -> answer published"),
    ("compute.blocker", "blocker: received -> answer published"),
    (
        "all-three-in",
        "state published -> last agent frame received",
    ),
    ("decision", "the decision tree"),
    (
        "action->env",
        "action published -> received by the environment",
    ),
    (
        "end-to-end",
        "state published -> its action received by the environment",
    ),
    (
        "step",
        "state published -> next state published (lockstep cycle)",
    ),
    ("jitter", "paced: next state published - its scheduled time"),
    // With an EEG source in front of the human (the online human), these replace
    // compute.human, and state->human covers state -> block -> human (taken, not decoded).
    (
        "state->eeg-block",
        "state published -> the EEG source's block published",
    ),
    (
        "eeg-block->human",
        "EEG block published -> received by the online human",
    ),
    (
        "decode.human",
        "online human: block received -> answer published (window, features, LDAs)",
    ),
];

pub struct Latency {
    hists: Vec<Histogram<u64>>,
    pub misses: [u64; 3],
    pub steps: u64,
}

impl Default for Latency {
    fn default() -> Self {
        Latency::new()
    }
}

fn hist() -> Histogram<u64> {
    // 1 ns .. 100 s at 3 significant digits: constant, valid bounds.
    Histogram::new_with_bounds(1, 100_000_000_000, 3).expect("constant histogram bounds are valid")
}

fn delta(later: u64, earlier: u64) -> Option<u64> {
    (later != 0 && earlier != 0 && later >= earlier).then(|| later - earlier)
}

impl Latency {
    pub fn new() -> Latency {
        Latency {
            hists: STAGES.iter().map(|_| hist()).collect(),
            misses: [0; 3],
            steps: 0,
        }
    }

    fn rec(&mut self, stage: usize, v: Option<u64>) {
        if let (Some(v), Some(h)) = (v, self.hists.get_mut(stage)) {
            h.saturating_record(v.max(1));
        }
    }

    pub fn add(&mut self, row: &StepRow) {
        for (i, _) in Role::AGENTS.iter().enumerate() {
            if row.missed & (1 << i) != 0 {
                self.misses[i] += 1;
            }
        }
        if row.record.step == 0 {
            return;
        }
        self.steps += 1;
        for (i, v) in stage_values(row).into_iter().enumerate() {
            self.rec(i, v);
        }
    }

    pub fn histogram(&self, stage: &str) -> Option<&Histogram<u64>> {
        STAGES
            .iter()
            .position(|(n, _)| *n == stage)
            .and_then(|i| self.hists.get(i))
    }

    fn quantiles(h: &Histogram<u64>) -> [f64; 6] {
        let us = |v: u64| v as f64 / 1000.0;
        [
            us(h.value_at_quantile(0.5)),
            us(h.value_at_quantile(0.9)),
            us(h.value_at_quantile(0.99)),
            us(h.value_at_quantile(0.999)),
            us(h.max()),
            h.mean() / 1000.0,
        ]
    }

    pub fn table(&self) -> String {
        let mut s = format!(
            "latency over {} steps (us; step 0 excluded)\n  {:<16} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9}\n",
            self.steps, "stage", "p50", "p90", "p99", "p99.9", "max", "n"
        );
        for (i, (name, _)) in STAGES.iter().enumerate() {
            let Some(h) = self.hists.get(i) else { continue };
            if h.is_empty() {
                continue;
            }
            let q = Latency::quantiles(h);
            s.push_str(&format!(
                "  {:<16} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9}\n",
                name,
                q[0],
                q[1],
                q[2],
                q[3],
                q[4],
                h.len()
            ));
        }
        s.push_str(&format!(
            "  deadline misses: human {}, td3 {}, blocker {}\n",
            self.misses[0], self.misses[1], self.misses[2]
        ));
        s
    }

    pub fn json(&self) -> Value {
        let mut stages = serde_json::Map::new();
        for (i, (name, what)) in STAGES.iter().enumerate() {
            let Some(h) = self.hists.get(i) else { continue };
            if h.is_empty() {
                continue;
            }
            let q = Latency::quantiles(h);
            stages.insert(
                name.to_string(),
                json!({"what": what, "n": h.len(), "p50_us": q[0], "p90_us": q[1], "p99_us": q[2],
                       "p999_us": q[3], "max_us": q[4], "mean_us": q[5]}),
            );
        }
        json!({
            "steps": self.steps,
            "stages": stages,
            "deadline_misses": {"human": self.misses[0], "td3": self.misses[1], "blocker": self.misses[2]},
        })
    }
}

/// One step's value of every stage in [`STAGES`] order, ns (`None`: not measured this step).
/// What [`Latency::add`] records, and what the live telemetry carries per step.
pub fn stage_values(row: &StepRow) -> [Option<u64>; STAGES.len()] {
    let mut v = [None; STAGES.len()];
    let t = &row.times;
    for i in 0..3 {
        if i == 0 && t.human_source_ns > 0 {
            // The human answered an EEG block that answered the state.
            v[0] = delta(t.agent_recv[0], t.state_sent);
            v[12] = Some(t.human_source_ns);
            v[13] = delta(t.agent_recv[0], t.agent_input_sent[0]);
            v[14] = delta(t.agent_sent[0], t.agent_recv[0]);
            continue;
        }
        v[i] = delta(t.agent_recv[i], t.agent_input_sent[i]);
        v[3 + i] = delta(t.agent_sent[i], t.agent_recv[i]);
    }
    if row.missed == 0 && row.malformed == 0 {
        let last = t.agent_in.iter().copied().max().unwrap_or(0);
        v[6] = delta(last, t.state_sent);
    }
    v[7] = Some(t.decide_ns);
    v[8] = delta(t.env_recv, t.action_sent);
    v[9] = delta(t.env_recv, t.state_sent);
    if t.scheduled == 0 {
        v[10] = delta(t.next_state_sent, t.state_sent);
    } else {
        // Early and late both count: the magnitude of the deviation.
        v[11] = Some(t.state_sent.abs_diff(t.scheduled));
    }
    v
}

/// Percentiles of a sample of times (linear interpolation): fault detection and recovery times,
/// conformance round trips.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct Percentiles {
    pub n: usize,
    pub p50: f64,
    pub p90: f64,
    pub max: f64,
}

pub fn percentiles(v: &[f64]) -> Percentiles {
    if v.is_empty() {
        return Percentiles::default();
    }
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    let q = |p: f64| {
        let x = p * (s.len() - 1) as f64;
        let (i, f) = (x.floor() as usize, x.fract());
        let j = (i + 1).min(s.len() - 1);
        s[i] + (s[j] - s[i]) * f
    };
    Percentiles {
        n: s.len(),
        p50: q(0.5),
        p90: q(0.9),
        max: s[s.len() - 1],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn summary_percentiles() {
        let s = percentiles(&[4.0, 1.0, 3.0, 2.0, 5.0]);
        assert_eq!((s.n, s.p50, s.max), (5, 3.0, 5.0));
        assert_eq!(percentiles(&[]).n, 0);
    }

    use crate::recorder::StepTimes;

    #[test]
    fn stages_from_timestamps() {
        let mut l = Latency::new();
        let rows = crate::recorder::tests_support::rows(3);
        for (k, mut r) in rows.into_iter().enumerate() {
            let b = 1_000_000 * (k as u64 + 1);
            r.times = StepTimes {
                state_sent: b,
                state_in: b + 1_000,
                agent_recv: [b + 10_000, b + 20_000, b + 30_000],
                agent_sent: [b + 15_000, b + 22_000, b + 31_000],
                agent_input_sent: [b; 3],
                agent_in: [b + 16_000, b + 25_000, b + 40_000],
                decide_ns: 500,
                action_sent: b + 41_000,
                env_recv: b + 50_000,
                next_state_sent: b + 60_000,
                scheduled: 0,
                human_source_ns: 0,
            };
            r.missed = if k == 2 { 0b010 } else { 0 };
            l.add(&r);
        }
        assert_eq!(l.steps, 2);
        assert_eq!(l.misses, [0, 1, 0]);
        let e2e = l.histogram("end-to-end").unwrap();
        assert_eq!(e2e.len(), 2);
        assert!(e2e.equivalent(e2e.value_at_quantile(0.5), 50_000));
        // The step with a miss has no all-three-in sample.
        assert_eq!(l.histogram("all-three-in").unwrap().len(), 1);
        assert!(l.table().contains("end-to-end"));
        assert_eq!(l.json()["stages"]["action->env"]["n"], 2);
    }

    #[test]
    fn an_eeg_source_splits_the_human_s_latency() {
        let mut l = Latency::new();
        for (k, mut r) in crate::recorder::tests_support::rows(3)
            .into_iter()
            .enumerate()
        {
            let b = 1_000_000 * (k as u64 + 1);
            // State at b, block published at b + 4 us, received at b + 10 us, answer at b + 30 us.
            r.times = StepTimes {
                state_sent: b,
                agent_recv: [b + 10_000, b + 20_000, b + 20_000],
                agent_sent: [b + 30_000, b + 21_000, b + 21_000],
                agent_input_sent: [b + 4_000, b, b],
                human_source_ns: 4_000,
                ..StepTimes::default()
            };
            l.add(&r);
        }
        let p50 = |stage: &str| {
            let h = l.histogram(stage).unwrap();
            (h.len(), h.value_at_quantile(0.5))
        };
        let near = |(n, v): (u64, u64), want: u64| n == 2 && (v as f64 - want as f64).abs() < 20.0;
        assert!(near(p50("state->eeg-block"), 4_000));
        assert!(near(p50("eeg-block->human"), 6_000));
        assert!(near(p50("decode.human"), 20_000));
        assert!(near(p50("state->human"), 10_000));
        assert_eq!(l.histogram("compute.human").unwrap().len(), 0);
        assert!(near(p50("compute.td3"), 1_000));
        assert!(l.table().contains("decode.human"));
    }
}
