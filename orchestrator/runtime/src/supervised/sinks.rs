//! Where completed steps and events go ([`Sinks`]): the run file, the latency histograms and
//! the kept records. A recorder error does not stop the loop at once: the first is kept and
//! ends the run at the next decided step (or when it finishes).

use copilot_core::evaluator::StepRecord;
use copilot_runfile::latency::Latency;
use copilot_runfile::recorder::{Recorder, RecorderError, RunEvent, RunSummary, StepRow};
use std::path::PathBuf;

/// Where completed steps go: the run file, the latency histograms, the kept records.
pub(super) struct Sinks {
    /// The previous step, completed (reward, events, timestamps) by the next state.
    pending: Option<StepRow>,
    rec: Option<Recorder>,
    /// The first error of writing an event (steps fail the run at once).
    rec_err: Option<RecorderError>,
    latency: Latency,
    records: Option<Vec<StepRecord>>,
}

impl Sinks {
    /// Steps and events go to `rec` when recording; with `keep_records`, every completed
    /// step's record is kept too (room for `steps`).
    pub(super) fn new(rec: Option<Recorder>, keep_records: bool, steps: u64) -> Sinks {
        let records = keep_records
            .then(|| Vec::with_capacity(usize::try_from(steps).unwrap_or(0).min(1 << 24)));
        Sinks {
            pending: None,
            rec,
            rec_err: None,
            latency: Latency::new(),
            records,
        }
    }

    /// An event of the run, into the run file.
    pub(super) fn event(&mut self, e: &RunEvent) {
        if let Some(rec) = self.rec.as_mut() {
            if let Err(err) = rec.event(e.clone()) {
                self.rec_err.get_or_insert(err);
            }
        }
    }

    /// A decided step, completed by the next state.
    pub(super) fn hold(&mut self, row: StepRow) {
        self.pending = Some(row);
    }

    /// The decided step waiting for its next state.
    pub(super) fn take_pending(&mut self) -> Option<StepRow> {
        self.pending.take()
    }

    /// A completed step: into the latency histograms, the run file and the kept records.
    pub(super) fn complete(&mut self, row: &StepRow) -> Result<(), RecorderError> {
        self.latency.add(row);
        if let Some(rec) = self.rec.as_mut() {
            rec.step(*row)?;
        }
        if let Some(v) = self.records.as_mut() {
            v.push(row.record);
        }
        Ok(())
    }

    /// The first recorder error since the last call.
    pub(super) fn take_error(&mut self) -> Option<RecorderError> {
        self.rec_err.take()
    }

    /// The recorder, taken out: nothing more is written to the run file.
    pub(super) fn detach(&mut self) -> Option<Recorder> {
        self.rec.take()
    }

    /// The run ended: finish the run file with `summary`; the finished file, when recording.
    pub(super) fn finish(
        &mut self,
        mut summary: RunSummary,
    ) -> Result<Option<PathBuf>, RecorderError> {
        summary.clock_end = crate::provenance::clock_anchor();
        let file = match self.rec.take() {
            Some(rec) => Some(rec.finish(summary)?),
            None => None,
        };
        match self.rec_err.take() {
            Some(e) => Err(e),
            None => Ok(file),
        }
    }

    /// The latency histograms and the kept records.
    pub(super) fn into_parts(self) -> (Latency, Vec<StepRecord>) {
        (self.latency, self.records.unwrap_or_default())
    }
}

/// The run failed: keep its unfinished run file (`<path>.partial`).
pub(super) fn abandon(rec: Recorder) {
    match rec.abandon() {
        Ok(p) => tracing::warn!(file = %p.display(), "the unfinished run file is kept"),
        Err(w) => tracing::warn!(error = %w, "writing the unfinished run file"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use copilot_core::decision_tree::{decide, StepInputs, TreeConfig};
    use copilot_core::scheme::Scheme;
    use copilot_env::{EnvConfig, EnvVariant, GridEnv, StepInfo};
    use copilot_runfile::recorder::{EventKind, RunHeader, RunMode, StepTimes};

    fn row(step: u64) -> StepRow {
        let env = GridEnv::new(EnvConfig::new(EnvVariant::Visible), 3).unwrap();
        let inputs = StepInputs {
            human: None,
            td3: None,
            blocker: None,
        };
        let decision = decide(Scheme::CoFb, &TreeConfig::default(), &inputs);
        StepRow {
            record: StepRecord {
                step,
                state: env.full_state(),
                inputs,
                decision,
                info: StepInfo::from_events(0.0, 0),
            },
            times: StepTimes {
                state_sent: 10 + step,
                ..StepTimes::default()
            },
            missed: 0,
            malformed: 0,
        }
    }

    #[test]
    fn without_a_recorder_the_kept_records_are_the_completed_steps() {
        let mut s = Sinks::new(None, true, 2);
        s.hold(row(0));
        let r = s.take_pending().unwrap();
        assert!(s.take_pending().is_none());
        s.complete(&r).unwrap();
        s.complete(&row(1)).unwrap();
        s.event(&RunEvent {
            t_ns: 1,
            step: 0,
            role: None,
            kind: EventKind::Started,
            detail: String::new(),
        });
        assert_eq!(s.finish(RunSummary::default()).unwrap(), None);
        let (_, records) = s.into_parts();
        assert_eq!(records.iter().map(|r| r.step).collect::<Vec<_>>(), [0, 1]);
        let (_, none) = Sinks::new(None, false, 2).into_parts();
        assert!(none.is_empty());
    }

    #[test]
    fn steps_and_events_are_written_in_their_order() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.run");
        let header = RunHeader {
            run: "t".into(),
            scheme: Scheme::CoFb,
            env: EnvConfig::new(EnvVariant::Visible),
            steps: 1,
            seed: 1,
            subject: 1,
            tree: TreeConfig::default(),
            mode: RunMode::Lockstep,
            wait: "event".into(),
            commands: Vec::new(),
            started_unix_ms: 0,
            provenance: Default::default(),
            clock: Default::default(),
        };
        let mut s = Sinks::new(Some(Recorder::create(&path, header).unwrap()), false, 1);
        let e = RunEvent {
            t_ns: 5,
            step: 0,
            role: None,
            kind: EventKind::Started,
            detail: "scheme co-fb".into(),
        };
        s.event(&e);
        s.complete(&row(0)).unwrap();
        let file = s.finish(RunSummary::default()).unwrap().unwrap();
        let f = copilot_runfile::recorder::read_all(&file).unwrap();
        assert_eq!(f.events, [e]);
        assert_eq!(f.steps.len(), 1);
        // A detached recorder writes nothing more.
        let mut s = Sinks::new(None, false, 1);
        assert!(s.detach().is_none());
    }
}
