//! Clock domains. Frame timestamps are `CLOCK_MONOTONIC` nanoseconds of the host that stamped
//! them. Two processes under one kernel (the same host, or network namespaces of it) share that
//! clock, and a bridge then passes frames on byte for byte. Across hosts the clocks differ by an
//! unknown offset: the importing bridge asks its peer for its clock a few times, keeps the
//! answer with the shortest round trip (the offset is then known to within half of it), and
//! moves the header's timestamps of every imported frame into its own clock, so the receiver's
//! timing checks (`copilot_protocol::validate::check_timing`) hold as for a local frame.

use copilot_protocol::frames::FrameHeader;

/// This kernel's boot id (`/proc/sys/kernel/random/boot_id`): equal ids share the monotonic
/// clock. Empty when unreadable, which never equals a peer's id, so the clocks are then
/// compared rather than assumed equal.
pub fn boot_id() -> String {
    std::fs::read_to_string("/proc/sys/kernel/random/boot_id")
        .map(|s| s.trim().to_string())
        .unwrap_or_default()
}

/// What a bridge's clock query answers: `<boot id> <monotonic ns>`.
pub fn encode_reply(boot_id: &str, now_ns: u64) -> String {
    format!("{boot_id} {now_ns}")
}

/// The reply's boot id and time, or `None` when it is not one.
pub fn decode_reply(s: &str) -> Option<(String, u64)> {
    let (id, t) = s.trim().rsplit_once(' ')?;
    Some((id.to_string(), t.parse().ok()?))
}

/// One clock query: sent at `t0`, answered with the peer's `remote`, back at `t1` (ours).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Probe {
    pub t0: u64,
    pub remote: u64,
    pub t1: u64,
}

/// The peer's clock minus ours, from the probe with the shortest round trip (assuming the
/// query and the reply took equal time); `None` without a usable probe (t1 before t0).
pub fn offset_ns(probes: &[Probe]) -> Option<i64> {
    let best = probes
        .iter()
        .filter(|p| p.t1 >= p.t0)
        .min_by_key(|p| p.t1 - p.t0)?;
    let mid = i128::from(best.t0) + i128::from(best.t1 - best.t0) / 2;
    i64::try_from(i128::from(best.remote) - mid).ok()
}

/// Move the header's timestamps from the peer's clock into ours (`offset`: theirs minus ours).
/// Zero stays zero (it means "did not happen"); the result is clamped to the clock's range.
pub fn translate(h: &mut FrameHeader, offset: i64) {
    let shift = |t: &mut u64| {
        if *t != 0 {
            let v = i128::from(*t) - i128::from(offset);
            *t = u64::try_from(v.clamp(1, i128::from(u64::MAX))).unwrap_or(u64::MAX);
        }
    };
    shift(&mut h.sent_ns);
    shift(&mut h.received_ns);
    shift(&mut h.answers_ns);
}

#[cfg(test)]
mod tests {
    use super::*;
    use copilot_protocol::frames::{FrameKind, Role};
    use proptest::prelude::*;

    #[test]
    fn the_shortest_round_trip_sets_the_offset() {
        let probes = [
            Probe {
                t0: 1_000,
                remote: 50_900,
                t1: 3_000,
            },
            // 200 ns round trip: the remote clock read 50_100 at our 1_100.
            Probe {
                t0: 1_000,
                remote: 50_100,
                t1: 1_200,
            },
            Probe {
                t0: 5,
                remote: 0,
                t1: 4,
            },
        ];
        assert_eq!(offset_ns(&probes), Some(49_000));
        assert_eq!(offset_ns(&[]), None);
    }

    #[test]
    fn replies_round_trip_and_bad_ones_are_refused() {
        let r = encode_reply("0f1e-77", 123);
        assert_eq!(decode_reply(&r), Some(("0f1e-77".into(), 123)));
        for bad in ["", "x", "id notanumber", "id -5"] {
            assert_eq!(decode_reply(bad), None, "{bad}");
        }
    }

    #[test]
    fn this_host_has_a_boot_id() {
        assert_eq!(boot_id().len(), 36, "{}", boot_id());
    }

    proptest! {
        /// Translating by an offset and back restores every timestamp, and "did not happen"
        /// (0) is never shifted; nothing else in the header changes.
        #[test]
        fn translation_shifts_only_real_times(
            sent in 2_000_000_000u64..u64::MAX / 2,
            answers in 2_000_000_000u64..u64::MAX / 2,
            off in -1_000_000_000i64..1_000_000_000,
        ) {
            let mut h = FrameHeader::new(Role::Td3, FrameKind::Td3, 1, 2);
            h.sent_ns = sent;
            h.answers_ns = answers;
            h.received_ns = 0;
            let before = h;
            translate(&mut h, off);
            prop_assert_eq!(h.received_ns, 0);
            prop_assert_eq!(i128::from(h.sent_ns), i128::from(sent) - i128::from(off));
            prop_assert_eq!(i128::from(h.answers_ns), i128::from(answers) - i128::from(off));
            translate(&mut h, -off);
            prop_assert_eq!(h, before);
        }
    }
}
