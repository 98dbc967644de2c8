//! The pure model of `copilot top`: telemetry frames in, a [`Snapshot`] out. It keeps the last
//! `window` steps' per-stage latencies and publish times (the frames carry only this step's
//! latencies and the run's running totals) and computes p50/p99 per stage and the step rate over
//! that sliding window. No IPC, no terminal: unit-tested on made-up frames.

use copilot_core::scheme::Scheme;
use copilot_protocol::frames::{role_state, TelemetryFrame, TELEMETRY_STAGES};
use copilot_runfile::latency::STAGES;
use serde::Serialize;
use std::collections::VecDeque;

/// The default sliding window, in steps.
pub const DEFAULT_WINDOW: usize = 1000;

/// One step of the window.
#[derive(Debug, Clone, Copy)]
struct Sample {
    step: u64,
    sent_ns: u64,
    stage_ns: [u32; TELEMETRY_STAGES],
}

/// The frames seen so far: the last one (running totals, role states) and the window.
#[derive(Debug, Clone)]
pub struct Model {
    run: String,
    window: usize,
    samples: VecDeque<Sample>,
    last: Option<TelemetryFrame>,
    received: u64,
    /// Steps after the first seen whose frame never reached us (the subscriber's buffer
    /// overflowed): the window then samples the steps.
    unseen: u64,
    rejected: u64,
}

/// A role process as shown.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RoleView {
    pub role: String,
    /// `alive`, `down` (dead: restarting or given up) or `stopped`.
    pub state: String,
    pub alive: bool,
    pub restarts: u32,
    /// Deadline misses so far (agents only: the environment and the EEG source have none).
    pub misses: Option<u32>,
    /// Rejected frames so far.
    pub malformed: u32,
}

/// One latency stage over the window, microseconds.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StageView {
    pub stage: String,
    pub what: String,
    /// Steps of the window that measured it.
    pub n: usize,
    pub p50_us: f64,
    pub p99_us: f64,
    pub max_us: f64,
}

/// The run's running totals (the paper's counts), as of the last frame.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Totals {
    pub visible: u64,
    pub invisible: u64,
    pub fails: u64,
    pub blocks: u64,
    pub closer: u64,
    pub halts: u64,
    pub reward: f64,
}

/// What `copilot top` shows, and `--once --json` writes.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Snapshot {
    pub run: String,
    /// The scheme's name (`unknown:<code>` for a code this build does not know).
    pub scheme: String,
    /// The last completed step.
    pub step: u64,
    pub steps_requested: u64,
    /// The last step of the run has been seen.
    pub finished: bool,
    /// Steps per second over the window (0 with fewer than two steps in it).
    pub steps_per_s: f64,
    /// Steps decided with an agent's answer missing, so far.
    pub degraded_steps: u64,
    /// The window: its capacity and the steps it holds now.
    pub window: usize,
    pub window_steps: usize,
    /// Frames taken, steps whose frame never arrived, frames rejected (another run, bad codes).
    pub frames_received: u64,
    pub frames_unseen: u64,
    pub frames_rejected: u64,
    /// Since the last frame was published, ms (at the time of the snapshot).
    pub age_ms: f64,
    /// The run's role processes (those it has; the EEG source only in front of an online human).
    pub roles: Vec<RoleView>,
    /// The stages measured in the window, in the latency table's order.
    pub stages: Vec<StageView>,
    pub totals: Totals,
}

/// The `q`-quantile of sorted values, nearest rank.
fn quantile(sorted: &[u32], q: f64) -> u32 {
    if sorted.is_empty() {
        return 0;
    }
    let rank = (q * sorted.len() as f64).ceil() as usize;
    sorted[rank.clamp(1, sorted.len()) - 1]
}

fn state_name(code: u8) -> &'static str {
    match code {
        role_state::ALIVE => "alive",
        role_state::STOPPED => "stopped",
        _ => "down",
    }
}

impl Model {
    pub fn new(run: &str, window: usize) -> Model {
        let window = window.max(1);
        Model {
            run: run.to_string(),
            window,
            samples: VecDeque::with_capacity(window.min(1 << 16)),
            last: None,
            received: 0,
            unseen: 0,
            rejected: 0,
        }
    }

    /// Take a checked frame. A frame of a step not after the last one (the history a new
    /// subscriber is handed, twice) changes nothing; returns whether it was taken.
    pub fn push(&mut self, f: &TelemetryFrame) -> bool {
        let step = f.header.step;
        if let Some(last) = &self.last {
            if step <= last.header.step {
                return false;
            }
            self.unseen += step - last.header.step - 1;
        }
        self.received += 1;
        self.last = Some(*f);
        // Step 0 carries no latency (start-up), as in the latency table.
        if step > 0 {
            self.samples.push_back(Sample {
                step,
                sent_ns: f.header.sent_ns,
                stage_ns: f.stage_ns,
            });
            while self.samples.len() > self.window {
                self.samples.pop_front();
            }
        }
        true
    }

    /// Count a frame that failed its check.
    pub fn reject(&mut self) {
        self.rejected += 1;
    }

    /// The last frame taken.
    pub fn last(&self) -> Option<&TelemetryFrame> {
        self.last.as_ref()
    }

    /// The run's last step has been seen.
    pub fn finished(&self) -> bool {
        self.last
            .as_ref()
            .is_some_and(|f| f.steps_requested > 0 && f.header.step + 1 >= f.steps_requested)
    }

    /// Steps per second over the window, from the frames' publish times.
    pub fn steps_per_s(&self) -> f64 {
        let (Some(a), Some(b)) = (self.samples.front(), self.samples.back()) else {
            return 0.0;
        };
        let dt = b.sent_ns.saturating_sub(a.sent_ns);
        if b.step <= a.step || dt == 0 {
            return 0.0;
        }
        (b.step - a.step) as f64 * 1e9 / dt as f64
    }

    fn stages(&self) -> Vec<StageView> {
        let us = |v: u32| f64::from(v) / 1000.0;
        let mut out = Vec::new();
        let mut values: Vec<u32> = Vec::with_capacity(self.samples.len());
        for (i, (name, what)) in STAGES.iter().enumerate() {
            values.clear();
            values.extend(
                self.samples
                    .iter()
                    .filter_map(|s| s.stage_ns.get(i).copied())
                    .filter(|v| *v > 0),
            );
            if values.is_empty() {
                continue;
            }
            values.sort_unstable();
            out.push(StageView {
                stage: name.to_string(),
                what: what.to_string(),
                n: values.len(),
                p50_us: us(quantile(&values, 0.5)),
                p99_us: us(quantile(&values, 0.99)),
                max_us: us(values[values.len() - 1]),
            });
        }
        out
    }

    /// What the frames say, at monotonic time `now_ns`; `None` before the first frame.
    pub fn snapshot(&self, now_ns: u64) -> Option<Snapshot> {
        let f = self.last.as_ref()?;
        let roles = TelemetryFrame::ROLES
            .iter()
            .enumerate()
            .filter(|(i, _)| f.role_state.get(*i).copied() != Some(role_state::ABSENT))
            .map(|(i, role)| {
                let code = f.role_state.get(i).copied().unwrap_or(role_state::ABSENT);
                RoleView {
                    role: role.name().to_string(),
                    state: state_name(code).to_string(),
                    alive: code == role_state::ALIVE,
                    restarts: f.restarts.get(i).copied().unwrap_or(0),
                    misses: role.agent_index().and_then(|a| f.misses.get(a).copied()),
                    malformed: f.malformed.get(i).copied().unwrap_or(0),
                }
            })
            .collect();
        let scheme = Scheme::from_code(f.scheme)
            .map_or_else(|| format!("unknown:{}", f.scheme), |s| s.name().to_string());
        Some(Snapshot {
            run: self.run.clone(),
            scheme,
            step: f.header.step,
            steps_requested: f.steps_requested,
            finished: self.finished(),
            steps_per_s: self.steps_per_s(),
            degraded_steps: f.degraded,
            window: self.window,
            window_steps: self.samples.len(),
            frames_received: self.received,
            frames_unseen: self.unseen,
            frames_rejected: self.rejected,
            age_ms: now_ns.saturating_sub(f.header.sent_ns) as f64 / 1e6,
            roles,
            stages: self.stages(),
            totals: Totals {
                visible: f.visible,
                invisible: f.invisible,
                fails: f.fails,
                blocks: f.blocks,
                closer: f.closer,
                halts: f.halts,
                reward: f.reward,
            },
        })
    }
}

impl Snapshot {
    /// The snapshot as plain text (what `--once` prints).
    pub fn text(&self) -> String {
        let mut s = format!(
            "run {}  scheme {}  step {}/{}{}  {:.1} steps/s  degraded {}\n",
            self.run,
            self.scheme,
            self.step,
            self.steps_requested,
            if self.finished { " (finished)" } else { "" },
            self.steps_per_s,
            self.degraded_steps
        );
        s.push_str(&format!(
            "  {:<8} {:<8} {:>8} {:>8} {:>9}\n",
            "role", "state", "restarts", "misses", "malformed"
        ));
        for r in &self.roles {
            let misses = r.misses.map_or_else(|| "-".to_string(), |m| m.to_string());
            s.push_str(&format!(
                "  {:<8} {:<8} {:>8} {:>8} {:>9}\n",
                r.role, r.state, r.restarts, misses, r.malformed
            ));
        }
        s.push_str(&format!(
            "latency over the last {} steps (us)\n  {:<16} {:>9} {:>9} {:>9} {:>6}\n",
            self.window_steps, "stage", "p50", "p99", "max", "n"
        ));
        for st in &self.stages {
            s.push_str(&format!(
                "  {:<16} {:>9.1} {:>9.1} {:>9.1} {:>6}\n",
                st.stage, st.p50_us, st.p99_us, st.max_us, st.n
            ));
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(step: u64, sent_ns: u64, e2e: u32) -> TelemetryFrame {
        let mut f = TelemetryFrame::new(1, step);
        f.header.sent_ns = sent_ns;
        f.steps_requested = 100;
        f.scheme = Scheme::CoFb.code();
        f.role_state = [
            role_state::ALIVE,
            role_state::ABSENT,
            role_state::ALIVE,
            role_state::DOWN,
            role_state::STOPPED,
        ];
        f.restarts = [0, 0, 1, 2, 0];
        f.misses = [3, 4, 5];
        f.malformed = [0, 0, 7, 0, 0];
        f.degraded = step / 2;
        if step > 0 {
            f.stage_ns[9] = e2e;
        }
        f
    }

    #[test]
    fn the_window_keeps_the_last_steps_and_their_percentiles() {
        let mut m = Model::new("r", 10);
        // Steps 1..=20, 1 ms apart, end-to-end 1..=20 us: the window holds steps 11..=20.
        for s in 0..=20u64 {
            assert!(m.push(&frame(s, 1_000_000 * s, 1000 * s as u32)));
        }
        let snap = m.snapshot(20_000_000).unwrap();
        assert_eq!(snap.window_steps, 10);
        let e2e = snap
            .stages
            .iter()
            .find(|s| s.stage == "end-to-end")
            .unwrap();
        assert_eq!(e2e.n, 10);
        assert_eq!(e2e.p50_us, 15.0);
        assert_eq!(e2e.p99_us, 20.0);
        assert_eq!(e2e.max_us, 20.0);
        // Only measured stages are shown.
        assert_eq!(snap.stages.len(), 1);
        assert!(
            (snap.steps_per_s - 1000.0).abs() < 1e-9,
            "{}",
            snap.steps_per_s
        );
    }

    #[test]
    fn quantiles_are_nearest_rank() {
        let v: Vec<u32> = (1..=100).collect();
        assert_eq!(quantile(&v, 0.5), 50);
        assert_eq!(quantile(&v, 0.99), 99);
        assert_eq!(quantile(&[7], 0.99), 7);
        assert_eq!(quantile(&[], 0.5), 0);
    }

    #[test]
    fn roles_scheme_and_totals_come_from_the_last_frame() {
        let mut m = Model::new("r", 100);
        m.push(&frame(4, 10, 5));
        let s = m.snapshot(2_000_010).unwrap();
        assert_eq!(s.scheme, "co-fb");
        assert_eq!(s.step, 4);
        assert_eq!(s.degraded_steps, 2);
        assert_eq!(s.age_ms, 2.0);
        let names: Vec<&str> = s.roles.iter().map(|r| r.role.as_str()).collect();
        // The EEG source is absent from this run.
        assert_eq!(names, ["env", "human", "td3", "blocker"]);
        let td3 = &s.roles[2];
        assert_eq!(
            (td3.state.as_str(), td3.alive, td3.restarts, td3.misses),
            ("down", false, 2, Some(4))
        );
        assert_eq!(s.roles[0].misses, None);
        assert_eq!(s.roles[1].malformed, 7);
        assert_eq!(s.roles[3].state, "stopped");
        assert!(!s.finished);
        m.push(&frame(99, 20, 5));
        assert!(m.snapshot(30).unwrap().finished);
    }

    #[test]
    fn old_or_repeated_frames_are_ignored_and_gaps_counted() {
        let mut m = Model::new("r", 100);
        assert!(m.snapshot(0).is_none());
        assert!(m.push(&frame(5, 50, 1)));
        assert!(!m.push(&frame(5, 50, 1)));
        assert!(!m.push(&frame(3, 30, 1)));
        assert!(m.push(&frame(9, 90, 1)));
        m.reject();
        let s = m.snapshot(100).unwrap();
        assert_eq!(
            (s.frames_received, s.frames_unseen, s.frames_rejected),
            (2, 3, 1)
        );
        assert_eq!(s.step, 9);
    }

    #[test]
    fn an_unknown_scheme_code_is_named_as_such() {
        let mut m = Model::new("r", 10);
        let mut f = frame(1, 1, 1);
        f.scheme = 200;
        m.push(&f);
        assert_eq!(m.snapshot(1).unwrap().scheme, "unknown:200");
    }

    #[test]
    fn the_text_has_every_role_and_stage() {
        let mut m = Model::new("r", 10);
        m.push(&frame(1, 1, 1500));
        let t = m.snapshot(1).unwrap().text();
        for w in [
            "co-fb",
            "env",
            "human",
            "td3",
            "blocker",
            "end-to-end",
            "p99",
        ] {
            assert!(t.contains(w), "{w} missing in\n{t}");
        }
    }
}
