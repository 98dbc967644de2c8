//! The run's counters ([`Ledger`]): one place, read by the report, the run file's summary and
//! telemetry. Every count of the run is changed here, by what happened, not by its reader.

use super::rejection::{sender_name, SenderPid};
use super::spec::{FaultRecord, Lateness, RunReport};
use copilot_core::decision_tree::Decision;
use copilot_protocol::frames::Role;
use copilot_protocol::validate::Reason;
use copilot_runfile::recorder::{EventKind, RunEvent, RunSummary};

/// The run's counters: one place, read by the report, the run file's summary and telemetry.
pub(super) struct Ledger {
    report: RunReport,
    /// Per agent, `Role::AGENTS` order.
    misses: [u64; 3],
    malformed: [u64; 3],
    late: [u64; 3],
    decided_twice: u64,
    /// What was missing at the previous step (`role:why,...`; empty: nothing).
    missing_desc: String,
    interrupted: bool,
}

impl Ledger {
    /// The counters of a run that starts with `report` (its names and bounds filled in).
    pub(super) fn new(report: RunReport) -> Ledger {
        Ledger {
            report,
            misses: [0; 3],
            malformed: [0; 3],
            late: [0; 3],
            decided_twice: 0,
            missing_desc: String::new(),
            interrupted: false,
        }
    }

    /// The report so far.
    pub(super) fn report(&self) -> &RunReport {
        &self.report
    }

    /// Deadline misses per agent (`Role::AGENTS` order).
    pub(super) fn misses(&self) -> [u64; 3] {
        self.misses
    }

    pub(super) fn interrupted(&self) -> bool {
        self.interrupted
    }

    /// SIGINT/SIGTERM stopped the run early: the steps not run are not lost.
    pub(super) fn interrupt(&mut self) {
        self.interrupted = true;
    }

    pub(super) fn event(&mut self, e: RunEvent) {
        self.report.events.push(e);
    }

    /// A frame of `role` rejected for `reason`, sent by `sender`.
    pub(super) fn rejected(&mut self, role: Role, reason: Reason, sender: SenderPid) {
        *self
            .report
            .inputs
            .rejected_by_sender
            .entry(role.name().into())
            .or_default()
            .entry(sender_name(sender))
            .or_default()
            .entry(reason.name().into())
            .or_insert(0) += 1;
        *self
            .report
            .inputs
            .malformed
            .entry(role.name().into())
            .or_default()
            .entry(reason.name().into())
            .or_insert(0) += 1;
        if let Some(i) = role.agent_index() {
            self.malformed[i] += 1;
        }
    }

    /// A frame of `role` answering an earlier step, `frame_step`, seen at `step`; `own`: sent
    /// by the role's process (a foreign process's old frame is no late answer of the agent).
    /// `true`: it answers the step just decided (an answer that came too late, not a history
    /// sample).
    pub(super) fn late(&mut self, role: Role, frame_step: u64, step: u64, own: bool) -> bool {
        self.report.inputs.late_frames += 1;
        if !own {
            return false;
        }
        // History after a (re)start repeats the last answer: only a frame of the step just
        // decided is an answer that came too late.
        if frame_step + 1 != step {
            return false;
        }
        if let Some(i) = role.agent_index() {
            self.late[i] += 1;
        }
        true
    }

    /// Agent `i` missed its deadline.
    pub(super) fn miss(&mut self, i: usize) {
        self.misses[i] += 1;
    }

    /// A second state of a decided step: the environment executed it twice.
    pub(super) fn decided_twice(&mut self) {
        self.decided_twice += 1;
    }

    pub(super) fn lost_steps(&mut self, n: u64) {
        self.report.recovery.lost_steps += n;
    }

    pub(super) fn env_forwarded(&mut self) {
        self.report.recovery.env_forwarded_steps += 1;
    }

    pub(super) fn env_resume_mismatch(&mut self) {
        self.report.recovery.env_resume_mismatches += 1;
    }

    pub(super) fn env_snapshot_resume(&mut self) {
        self.report.recovery.env_snapshot_resumes += 1;
    }

    pub(super) fn restart(&mut self, role: Role) {
        *self
            .report
            .recovery
            .restarts
            .entry(role.name().into())
            .or_insert(0) += 1;
    }

    pub(super) fn gave_up(&mut self, role: Role, reason: &str) {
        self.report
            .recovery
            .gave_up
            .push(format!("{role}: {reason}"));
    }

    pub(super) fn swap(&mut self) {
        self.report.recovery.swaps += 1;
    }

    /// A decided step with what was missing (`why`: `role:why` of each missing agent;
    /// `missing`: their bits): counted, and the fallback event when what is missing changed
    /// since the previous step (one event per change, not per degraded step: the run file
    /// shows when each fallback began and ended).
    pub(super) fn decided(
        &mut self,
        why: &[String],
        missing: u8,
        d: &Decision,
    ) -> Option<(EventKind, String)> {
        if missing != 0 {
            self.report.inputs.degraded_steps += 1;
            for w in why {
                *self.report.inputs.degraded_by.entry(w.clone()).or_insert(0) += 1;
            }
        }
        let desc = why.join(",");
        let change = fallback_change(&self.missing_desc, &desc, missing, d);
        if change.is_some() {
            self.missing_desc = desc;
        }
        if d.executed.is_none() {
            self.report.inputs.halted_steps += 1;
        }
        if d.unguarded {
            self.report.inputs.unguarded_steps += 1;
        }
        change
    }

    /// `steps` steps are done.
    pub(super) fn steps_done(&mut self, steps: u64) {
        self.report.steps_done = steps;
    }

    pub(super) fn metrics(&mut self) -> &mut copilot_core::metrics::Metrics {
        &mut self.report.metrics
    }

    /// A fault injected (`injected`: its signal was sent); its index in the report.
    pub(super) fn fault(&mut self, f: FaultRecord) -> usize {
        self.report.faults.push(f);
        self.report.faults.len() - 1
    }

    /// Whether fault `i` is a signal that ends the process (kill, term), sent, and its exit
    /// not seen yet.
    pub(super) fn exit_unseen(&self, i: usize) -> bool {
        self.report.faults.get(i).is_some_and(|f| {
            f.injected
                && f.detection_us.is_none()
                && matches!(
                    f.fault.kind,
                    super::FaultKind::Kill | super::FaultKind::Term
                )
        })
    }

    /// The loop noticed fault `i` at `now`, by `how` (only the first notice counts).
    pub(super) fn detected(&mut self, i: usize, now: u64, how: &str) {
        let f = &mut self.report.faults[i];
        if f.detection_us.is_none() {
            f.detection_us = Some(now.saturating_sub(f.injected_ns) as f64 / 1_000.0);
            f.how_detected = how.into();
        }
    }

    /// The role that fault `i` took down answered again, `back_ns` after going down.
    pub(super) fn back_in_loop(&mut self, i: usize, back_ns: u64) {
        self.report.faults[i].back_in_loop_us = Some(back_ns as f64 / 1_000.0);
    }

    /// The run ended after `elapsed_ns` of `steps_requested`, with `resends` action resends.
    pub(super) fn close(&mut self, steps_requested: u64, resends: u64, elapsed_ns: u64) {
        self.report.recovery.duplicated_steps = self.decided_twice;
        self.report.recovery.action_resends = resends;
        let done = self.report.steps_done;
        if done < steps_requested && !self.interrupted {
            self.report.recovery.lost_steps += steps_requested - done;
        }
        self.report.elapsed_s = elapsed_ns as f64 / 1e9;
    }

    /// A paced run's late releases and the late policy's corrections.
    pub(super) fn lateness(&mut self, l: Lateness) {
        self.report.lateness = Some(l);
    }

    /// The run file's summary entry.
    pub(super) fn summary(&self) -> RunSummary {
        let r = &self.report;
        let restarts = [Role::Env, Role::Human, Role::Td3, Role::Blocker]
            .map(|role| r.recovery.restarts.get(role.name()).copied().unwrap_or(0));
        RunSummary {
            steps_run: r.metrics.steps,
            metrics: r.metrics,
            misses: self.misses,
            malformed: self.malformed,
            late: self.late,
            interrupted: self.interrupted,
            degraded_steps: r.inputs.degraded_steps,
            lost_steps: r.recovery.lost_steps,
            duplicated_steps: r.recovery.duplicated_steps,
            restarts,
            // Taken when the file is finished (Sinks::finish).
            clock_end: Default::default(),
        }
    }

    /// The finished report (the orchestrator survived the run).
    pub(super) fn into_report(mut self) -> RunReport {
        self.report.orchestrator_survived = true;
        self.report
    }
}

/// The event of a change in what is missing (`prev` -> `now`, each `role:why,...`, empty:
/// nothing): a fallback that begins or changes, or the recovery; `None` when nothing changed.
pub(super) fn fallback_change(
    prev: &str,
    now: &str,
    missing: u8,
    d: &Decision,
) -> Option<(EventKind, String)> {
    if prev == now {
        return None;
    }
    if missing == 0 {
        return Some((EventKind::Recovered, "every agent answered again".into()));
    }
    let detail = format!(
        "missing {now}: layer {}, authority {}{}",
        d.layer.name(),
        d.authority.name(),
        if d.unguarded { ", unguarded" } else { "" }
    );
    let kind = EventKind::Fallback {
        missing,
        halted: d.executed.is_none(),
        unguarded: d.unguarded,
    };
    Some((kind, detail))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::supervised::spec::{Fault, FaultKind};
    use copilot_core::decision_tree::{StepInputs, TreeConfig};
    use copilot_core::scheme::Scheme;

    fn decision() -> Decision {
        let inputs = StepInputs {
            human: None,
            td3: None,
            blocker: None,
        };
        copilot_core::decide(Scheme::ALL[0], &TreeConfig::default(), &inputs)
    }

    #[test]
    fn one_event_per_change_of_what_is_missing() {
        let d = decision();
        assert_eq!(fallback_change("", "", 0, &d), None);
        assert_eq!(fallback_change("td3:dead", "td3:dead", 0b010, &d), None);
        let (kind, detail) = fallback_change("", "td3:dead", 0b010, &d).unwrap();
        assert_eq!(
            kind,
            EventKind::Fallback {
                missing: 0b010,
                halted: d.executed.is_none(),
                unguarded: d.unguarded,
            }
        );
        assert!(detail.starts_with("missing td3:dead: layer "), "{detail}");
        let (kind, _) = fallback_change("td3:dead", "td3:dead,blocker:stopped", 0b110, &d).unwrap();
        assert!(matches!(kind, EventKind::Fallback { missing: 0b110, .. }));
        let (kind, detail) = fallback_change("td3:dead", "", 0, &d).unwrap();
        assert_eq!(kind, EventKind::Recovered);
        assert_eq!(detail, "every agent answered again");
    }

    #[test]
    fn degraded_steps_are_counted_and_their_fallback_said_once() {
        let d = decision();
        let mut l = Ledger::new(RunReport::default());
        let why = ["td3:dead".to_string()];
        assert!(matches!(
            l.decided(&why, 0b010, &d),
            Some((EventKind::Fallback { .. }, _))
        ));
        assert_eq!(l.decided(&why, 0b010, &d), None);
        assert!(matches!(
            l.decided(&[], 0, &d),
            Some((EventKind::Recovered, _))
        ));
        assert_eq!(l.decided(&[], 0, &d), None);
        let r = l.report();
        assert_eq!(r.inputs.degraded_steps, 2);
        assert_eq!(r.inputs.degraded_by["td3:dead"], 2);
        let halted = u64::from(d.executed.is_none()) * 4;
        assert_eq!(r.inputs.halted_steps, halted);
    }

    #[test]
    fn only_a_late_answer_to_the_step_just_decided_counts_as_late() {
        let mut l = Ledger::new(RunReport::default());
        assert!(l.late(Role::Td3, 4, 5, true));
        assert!(!l.late(Role::Td3, 2, 5, true));
        assert!(l.late(Role::Env, 4, 5, true));
        // Another process's frame of the step just decided: not the agent's late answer.
        assert!(!l.late(Role::Td3, 4, 5, false));
        assert_eq!(l.report().inputs.late_frames, 4);
        assert_eq!(l.summary().late, [0, 1, 0]);
        l.rejected(Role::Blocker, Reason::WrongStep, Some(77));
        l.rejected(Role::Blocker, Reason::WrongStep, None);
        l.rejected(Role::Env, Reason::WrongStep, Some(77));
        assert_eq!(l.summary().malformed, [0, 0, 2]);
        let inputs = &l.report().inputs;
        assert_eq!(inputs.malformed["env"][Reason::WrongStep.name()], 1);
        assert_eq!(inputs.malformed["blocker"][Reason::WrongStep.name()], 2);
        let by = &inputs.rejected_by_sender["blocker"];
        assert_eq!(by["77"]["wrong-step"], 1);
        assert_eq!(by["unknown"]["wrong-step"], 1);
        assert_eq!(inputs.rejected_by_sender["env"]["77"]["wrong-step"], 1);
    }

    #[test]
    fn a_fault_is_detected_once_and_the_summary_orders_the_restarts() {
        let mut l = Ledger::new(RunReport::default());
        let i = l.fault(FaultRecord {
            fault: Fault {
                role: Role::Td3,
                step: 3,
                kind: FaultKind::Kill,
            },
            injected: true,
            injected_ns: 1_000,
            detection_us: None,
            back_in_loop_us: None,
            how_detected: String::new(),
        });
        l.detected(i, 3_000, "pidfd");
        l.detected(i, 9_000, "deadline");
        l.back_in_loop(i, 5_000);
        let f = &l.report().faults[i];
        assert_eq!(
            (f.detection_us, f.how_detected.as_str()),
            (Some(2.0), "pidfd")
        );
        assert_eq!(f.back_in_loop_us, Some(5.0));
        l.restart(Role::Td3);
        l.restart(Role::Env);
        l.restart(Role::Td3);
        assert_eq!(l.summary().restarts, [1, 0, 2, 0]);
    }

    #[test]
    fn steps_not_run_are_lost_unless_the_run_was_interrupted() {
        let mut l = Ledger::new(RunReport::default());
        l.steps_done(7);
        l.decided_twice();
        l.close(10, 4, 2_000_000_000);
        let r = l.report();
        assert_eq!(r.recovery.lost_steps, 3);
        assert_eq!(r.recovery.duplicated_steps, 1);
        assert_eq!(r.recovery.action_resends, 4);
        assert_eq!(r.elapsed_s, 2.0);
        let mut l = Ledger::new(RunReport::default());
        l.interrupt();
        l.close(10, 0, 0);
        assert_eq!(l.report().recovery.lost_steps, 0);
        assert!(l.summary().interrupted);
        assert!(l.into_report().orchestrator_survived);
    }
}
