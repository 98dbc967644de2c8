//! Validation of an agent's answer against the step it should answer: the frame's own checks
//! ([`crate::frames`]: magic, version, run, sender, ranges, NaN, posteriors) plus what only the
//! receiver knows: the step index, and whether the timestamps are plausible for this step.
//! A rejected frame is treated as missing and counted by [`Reason`]; it is never executed.

use crate::frames::{FrameError, FrameHeader};
use serde::{Deserialize, Serialize};

/// Why an answer was not used.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Reason {
    BadMagic,
    WrongVersion,
    WrongRun,
    WrongSender,
    /// An action/move index outside 0..=3.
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
            FrameError::MoveOutOfRange => Reason::OutOfRange,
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
