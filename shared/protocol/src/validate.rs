//! Validation of an agent's answer against the step it should answer: the frame's own checks
//! ([`crate::frames`]: magic, version, run, sender, ranges, NaN, posteriors) plus what only the
//! receiver knows: the step index, and whether the timestamps are plausible for this step.
//! A rejected frame is treated as missing and counted by [`Reason`]; it is never executed.
//!
//! The value rules ([`check_posterior`], [`check_geometry`], [`check_proto`], [`check_risk`])
//! are the one definition of a plausible value: the frames apply them to what arrives, the run
//! file reader to what it reads back, so a file holds nothing the loop would have refused.

use crate::agent::{BlockerOutput, HumanOutput, MachineOutput};
use crate::frames::{FrameError, FrameHeader};
use crate::geometry::{FullState, Pos};
use serde::{Deserialize, Serialize};

/// Why an answer was not used.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Reason {
    BadMagic,
    WrongVersion,
    WrongRun,
    WrongSender,
    /// A value outside its range: an action/move index outside 0..=3, a proto-action beyond
    /// [`PROTO_LIMIT`].
    OutOfRange,
    NotFinite,
    /// A posterior outside [0, 1] or not summing to 1.
    BadPosterior,
    BadRisk,
    BadGeometry,
    BadCode,
    /// A step index ahead of the current step (an old step is only late, not malformed).
    WrongStep,
    /// Timestamps that cannot belong to an answer of this step's input.
    StaleTimestamp,
}

impl Reason {
    pub const ALL: [Reason; 12] = [
        Reason::BadMagic,
        Reason::WrongVersion,
        Reason::WrongRun,
        Reason::WrongSender,
        Reason::OutOfRange,
        Reason::NotFinite,
        Reason::BadPosterior,
        Reason::BadRisk,
        Reason::BadGeometry,
        Reason::BadCode,
        Reason::WrongStep,
        Reason::StaleTimestamp,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Reason::BadMagic => "bad-magic",
            Reason::WrongVersion => "wrong-version",
            Reason::WrongRun => "wrong-run",
            Reason::WrongSender => "wrong-sender",
            Reason::OutOfRange => "out-of-range",
            Reason::NotFinite => "not-finite",
            Reason::BadPosterior => "bad-posterior",
            Reason::BadRisk => "bad-risk",
            Reason::BadGeometry => "bad-geometry",
            Reason::BadCode => "bad-code",
            Reason::WrongStep => "wrong-step",
            Reason::StaleTimestamp => "stale-timestamp",
        }
    }
}

impl From<FrameError> for Reason {
    fn from(e: FrameError) -> Reason {
        match e {
            FrameError::BadMagic => Reason::BadMagic,
            FrameError::WrongVersion => Reason::WrongVersion,
            FrameError::WrongRun => Reason::WrongRun,
            FrameError::WrongSender => Reason::WrongSender,
            FrameError::MoveOutOfRange | FrameError::ProtoOutOfRange => Reason::OutOfRange,
            FrameError::NotFinite => Reason::NotFinite,
            FrameError::BadPosterior => Reason::BadPosterior,
            FrameError::BadRisk => Reason::BadRisk,
            FrameError::BadGeometry => Reason::BadGeometry,
            FrameError::BadCode => Reason::BadCode,
            // Only the online human reads EEG blocks; its counts are out of range.
            FrameError::BadBlock => Reason::OutOfRange,
        }
    }
}

impl std::fmt::Display for Reason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// How far a posterior's sum may be from 1 (f32 rounding of a softmax or an LDA's posterior).
pub const POSTERIOR_TOLERANCE: f32 = 1e-3;

/// The largest magnitude of a proto-action component: a TD3 actor's tanh output is within
/// [-1, 1], a DQN's Q-values within max|reward| / (1 - gamma), orders of magnitude below this for
/// any reward the environment can be configured with. Beyond it a value is corruption.
pub const PROTO_LIMIT: f32 = 1e9;

/// The grid sizes a frame may carry (those `copilot_env::EnvConfig::validate` allows).
pub const GRID_SIZES: std::ops::RangeInclusive<i32> = 2..=1024;

/// A posterior: finite, each entry in [0, 1], summing to 1 within [`POSTERIOR_TOLERANCE`].
pub fn check_posterior(p: &[f32; 4]) -> Result<(), FrameError> {
    if p.iter().any(|v| !v.is_finite()) {
        return Err(FrameError::NotFinite);
    }
    let sum: f32 = p.iter().sum();
    if p.iter().any(|v| !(0.0..=1.0).contains(v)) || (sum - 1.0).abs() > POSTERIOR_TOLERANCE {
        return Err(FrameError::BadPosterior);
    }
    Ok(())
}

/// A grid size in [`GRID_SIZES`] and every cell inside that grid.
pub fn check_geometry(size: i32, cells: &[(i32, i32)]) -> Result<(), FrameError> {
    if !GRID_SIZES.contains(&size) {
        return Err(FrameError::BadGeometry);
    }
    if cells.iter().any(|(x, y)| !Pos::new(*x, *y).inside(size)) {
        return Err(FrameError::BadGeometry);
    }
    Ok(())
}

/// A proto-action: finite, each component within ±[`PROTO_LIMIT`].
pub fn check_proto(p: &[f32; 4]) -> Result<(), FrameError> {
    if p.iter().any(|v| !v.is_finite()) {
        return Err(FrameError::NotFinite);
    }
    if p.iter().any(|v| v.abs() > PROTO_LIMIT) {
        return Err(FrameError::ProtoOutOfRange);
    }
    Ok(())
}

/// A blocker's risks: finite, each in [0, 1].
pub fn check_risk(r: &[f32; 4]) -> Result<(), FrameError> {
    if r.iter().any(|v| !v.is_finite()) {
        return Err(FrameError::NotFinite);
    }
    if r.iter().any(|v| !(0.0..=1.0).contains(v)) {
        return Err(FrameError::BadRisk);
    }
    Ok(())
}

/// A full state: its grid size and its cells (player, target, invisible target).
pub fn check_state(s: &FullState) -> Result<(), FrameError> {
    let o = &s.obs;
    let mut cells = vec![(o.player.x, o.player.y), (o.target.x, o.target.y)];
    if let Some(i) = s.invisible {
        cells.push((i.x, i.y));
    }
    check_geometry(o.size, &cells)
}

/// The human's answer as its frame is checked: both posteriors.
pub fn check_human(h: &HumanOutput) -> Result<(), FrameError> {
    check_posterior(&h.p_fc)?;
    check_posterior(&h.p_bp)
}

/// TD3's answer as its frame is checked: the proto-action.
pub fn check_machine(m: &MachineOutput) -> Result<(), FrameError> {
    check_proto(&m.proto)
}

/// The blocker's answer as its frame is checked: the risks.
pub fn check_blocker(b: &BlockerOutput) -> Result<(), FrameError> {
    check_risk(&b.risk)
}

/// What the receiver knows about the step being collected.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Expect {
    pub step: u64,
    /// `prev`: when the previous step ended, so that nothing answering this step can be older
    /// (the orchestrator: the first send of the previous step's action, the run's start at step
    /// 0; the conformance suite: when it took the previous step's answer, its start at the
    /// first step).
    pub not_before_ns: u64,
    /// Now: nothing can have been sent later.
    pub now_ns: u64,
}

/// How an answer relates to the step being collected.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Timing {
    /// Answers this step.
    Current,
    /// Answers an earlier step (late, e.g. after SIGCONT): ignored, not malformed.
    Late,
}

/// Check the header fields that depend on the step (the frame's own checks come from the
/// frame type's `output`). A header failing the layout fingerprint is reported first.
///
/// The one timestamp rule of docs/PROTOCOL.md ("What the orchestrator rejects"), used by the
/// orchestrator's intake and by the conformance suite alike: an answer of the current step is
/// accepted when `prev <= answers_ns <= received_ns <= sent_ns <= now` (all edges inclusive).
/// It does not require `answers_ns` to equal one input's `sent_ns`: a restarted agent may
/// answer the same state from the history or a refresh, the online human answers its EEG
/// block; only an order the clocks cannot produce is refused.
pub fn check_timing(h: &FrameHeader, e: &Expect) -> Result<Timing, Reason> {
    if h.magic != crate::frames::MAGIC {
        return Err(Reason::BadMagic);
    }
    if h.version != crate::frames::PROTOCOL_VERSION {
        return Err(Reason::WrongVersion);
    }
    if h.step < e.step {
        return Ok(Timing::Late);
    }
    if h.step > e.step {
        return Err(Reason::WrongStep);
    }
    // The answered input was published after the previous step ended, taken by the agent
    // after that, and answered after it was taken; the answer is no newer than now.
    let plausible = e.not_before_ns <= h.answers_ns
        && h.answers_ns <= h.received_ns
        && h.received_ns <= h.sent_ns
        && h.sent_ns <= e.now_ns;
    if plausible {
        Ok(Timing::Current)
    } else {
        Err(Reason::StaleTimestamp)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frames::{FrameKind, Role};

    fn header(step: u64, sent: u64) -> FrameHeader {
        let mut h = FrameHeader::new(Role::Td3, FrameKind::Td3, 1, step);
        h.sent_ns = sent;
        h.answers_ns = sent - 5;
        h.received_ns = sent - 3;
        h
    }

    #[test]
    fn timing_cases() {
        let e = Expect {
            step: 10,
            not_before_ns: 100,
            now_ns: 1_000,
        };
        assert_eq!(check_timing(&header(10, 500), &e), Ok(Timing::Current));
        let mut h = header(10, 500);
        h.answers_ns = 0;
        assert_eq!(check_timing(&h, &e), Err(Reason::StaleTimestamp));
        assert_eq!(check_timing(&header(9, 500), &e), Ok(Timing::Late));
        assert_eq!(check_timing(&header(11, 500), &e), Err(Reason::WrongStep));
        assert_eq!(
            check_timing(&header(10, 50), &e),
            Err(Reason::StaleTimestamp)
        );
        assert_eq!(
            check_timing(&header(10, 5_000), &e),
            Err(Reason::StaleTimestamp)
        );
        let mut h = header(10, 500);
        h.version = 9;
        assert_eq!(check_timing(&h, &e), Err(Reason::WrongVersion));
        for r in Reason::ALL {
            assert!(!r.name().is_empty());
        }
    }

    /// A header of step 10 with the four stamps of the chain.
    fn chain(answers: u64, received: u64, sent: u64) -> FrameHeader {
        let mut h = FrameHeader::new(Role::Td3, FrameKind::Td3, 1, 10);
        h.answers_ns = answers;
        h.received_ns = received;
        h.sent_ns = sent;
        h
    }

    #[test]
    fn timing_edges_are_inclusive() {
        let e = Expect {
            step: 10,
            not_before_ns: 100,
            now_ns: 1_000,
        };
        // Every stamp equal to its neighbour: the tightest chain the clocks can produce.
        assert_eq!(check_timing(&chain(100, 100, 100), &e), Ok(Timing::Current));
        assert_eq!(
            check_timing(&chain(1_000, 1_000, 1_000), &e),
            Ok(Timing::Current)
        );
        assert_eq!(
            check_timing(&chain(100, 500, 1_000), &e),
            Ok(Timing::Current)
        );
    }

    #[test]
    fn timing_one_ns_past_each_edge_is_stale() {
        let e = Expect {
            step: 10,
            not_before_ns: 100,
            now_ns: 1_000,
        };
        let stale = Err(Reason::StaleTimestamp);
        // answers_ns before prev.
        assert_eq!(check_timing(&chain(99, 500, 600), &e), stale);
        // received before the input was sent.
        assert_eq!(check_timing(&chain(400, 399, 600), &e), stale);
        // answered before it was received.
        assert_eq!(check_timing(&chain(400, 601, 600), &e), stale);
        // sent after now.
        assert_eq!(check_timing(&chain(400, 500, 1_001), &e), stale);
        // 1 us before the input's send but after prev: plausible (not required to be equal).
        assert_eq!(
            check_timing(&chain(500 - 1, 500, 600), &e),
            Ok(Timing::Current)
        );
    }
}
