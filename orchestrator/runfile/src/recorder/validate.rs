//! What a decoded entry may hold: a chunk whose checksum matches can still carry values no run
//! produces (edited and re-checksummed, or written by a broken build). The rules are the ones
//! the loop applies to frames (`copilot_protocol::validate`) and the environment to its
//! configuration (`EnvConfig::validate`), so a file holds nothing the loop would have refused.
//! An entry failing them is damage: the reader stops there.

use super::{Entry, EventKind, RunEvent, RunHeader, RunSummary, StepRow};
use copilot_protocol::frames::FrameError;
use copilot_protocol::validate::{check_blocker, check_human, check_machine, check_state};

/// Every agent mask has one bit per agent (`Role::AGENTS`: bits 0-2).
const AGENT_MASK: u8 = 0b111;

/// Checks `e`; `grid_size` is the run header's grid size once it has been read. The error names
/// the entry (the step), the field and its value.
pub(super) fn entry(e: &Entry, grid_size: Option<i32>) -> Result<(), String> {
    match e {
        Entry::Header(h) => header(h),
        Entry::Step(s) => step(s, grid_size),
        Entry::Event(ev) => event(ev),
        Entry::Summary(s) => summary(s),
    }
}

fn header(h: &RunHeader) -> Result<(), String> {
    h.env
        .validate()
        .map_err(|e| format!("run header: env: {e}"))?;
    if let super::RunMode::Paced { rate_hz, .. } = h.mode {
        if !(rate_hz.is_finite() && rate_hz > 0.0) {
            return Err(format!(
                "run header: mode.rate_hz = {rate_hz}: not a positive finite rate"
            ));
        }
    }
    Ok(())
}

fn step(s: &StepRow, grid_size: Option<i32>) -> Result<(), String> {
    let r = &s.record;
    let at = |field: &str, value: String, why: &dyn std::fmt::Display| {
        format!("step {}: {field} = {value}: {why}", r.step)
    };
    let frame = |e: FrameError| format!("{e} (the rule the loop applies to frames)");
    check_state(&r.state).map_err(|e| {
        at(
            "state",
            format!(
                "size {}, player {:?}, target {:?}, invisible {:?}",
                r.state.obs.size, r.state.obs.player, r.state.obs.target, r.state.invisible
            ),
            &frame(e),
        )
    })?;
    if let Some(size) = grid_size.filter(|g| *g != r.state.obs.size) {
        return Err(at(
            "state.obs.size",
            r.state.obs.size.to_string(),
            &format!("the run header's grid is {size}"),
        ));
    }
    if let Some(h) = &r.inputs.human {
        check_human(h).map_err(|e| {
            at(
                "inputs.human",
                format!("p_fc {:?}, p_bp {:?}", h.p_fc, h.p_bp),
                &frame(e),
            )
        })?;
    }
    if let Some(m) = &r.inputs.td3 {
        check_machine(m)
            .map_err(|e| at("inputs.td3.proto", format!("{:?}", m.proto), &frame(e)))?;
    }
    if let Some(b) = &r.inputs.blocker {
        check_blocker(b)
            .map_err(|e| at("inputs.blocker.risk", format!("{:?}", b.risk), &frame(e)))?;
    }
    if !r.info.reward.is_finite() {
        return Err(at("info.reward", r.info.reward.to_string(), &"not finite"));
    }
    for (field, mask) in [("missed", s.missed), ("malformed", s.malformed)] {
        if mask & !AGENT_MASK != 0 {
            return Err(at(
                field,
                mask.to_string(),
                &"more than the 3 agents' bits (0-7)",
            ));
        }
    }
    Ok(())
}

fn event(e: &RunEvent) -> Result<(), String> {
    match e.kind {
        EventKind::Fallback { missing, .. } if missing & !AGENT_MASK != 0 => Err(format!(
            "event at step {}: fallback.missing = {missing}: more than the 3 agents' bits (0-7)",
            e.step
        )),
        // A skip drops at least the slot after the late release's own.
        EventKind::Skipped { periods: 0, .. } => Err(format!(
            "event at step {}: skipped-periods.periods = 0: a skip drops at least one period",
            e.step
        )),
        _ => Ok(()),
    }
}

fn summary(s: &RunSummary) -> Result<(), String> {
    if !s.metrics.reward.is_finite() {
        return Err(format!(
            "summary: metrics.reward = {}: not finite",
            s.metrics.reward
        ));
    }
    Ok(())
}
