//! Rows <-> Arrow record batches: [`steps_batch`] and [`events_batch`] build the tables from the
//! run file's rows, [`step_rows`] and [`run_events`] rebuild the rows from a table (the round
//! trip every format is tested with).

use crate::schema::{arrow_schema, event_columns, step_columns, Column, Ty, AGENTS, V};
use crate::ExportError;
use arrow_array::builder::{
    BooleanBuilder, Float32Builder, Int32Builder, Int64Builder, StringBuilder, UInt64Builder,
    UInt8Builder,
};
use arrow_array::{
    Array, ArrayRef, BooleanArray, Float32Array, Int32Array, Int64Array, RecordBatch, StringArray,
    UInt64Array, UInt8Array,
};
use copilot_core::decision_tree::{Authority, Decision, Layer, StepInputs};
use copilot_core::evaluator::StepRecord;
use copilot_protocol::agent::{BlockerOutput, HumanOutput, MachineOutput};
use copilot_protocol::frames::Role;
use copilot_protocol::geometry::{FullState, Move, Observation, Pos};
use copilot_protocol::step::StepInfo;
use copilot_protocol::validate::Reason;
use copilot_runfile::recorder::{EventKind, RunEvent, StepRow, StepTimes};
use std::collections::HashMap;
use std::sync::Arc;

/// A typed column being filled.
pub(crate) enum Builder {
    U64(UInt64Builder),
    I64(Int64Builder),
    U8(UInt8Builder),
    I32(Int32Builder),
    F32(Float32Builder),
    Bool(BooleanBuilder),
    Str(StringBuilder),
}

impl Builder {
    pub(crate) fn new(ty: Ty, n: usize) -> Builder {
        match ty {
            Ty::U64 => Builder::U64(UInt64Builder::with_capacity(n)),
            Ty::I64 => Builder::I64(Int64Builder::with_capacity(n)),
            Ty::U8 => Builder::U8(UInt8Builder::with_capacity(n)),
            Ty::I32 => Builder::I32(Int32Builder::with_capacity(n)),
            Ty::F32 => Builder::F32(Float32Builder::with_capacity(n)),
            Ty::Bool => Builder::Bool(BooleanBuilder::with_capacity(n)),
            Ty::Str => Builder::Str(StringBuilder::with_capacity(n, n * 8)),
        }
    }

    /// Appends `v`; a value of another type than the column's is an internal error.
    pub(crate) fn append(&mut self, v: V<'_>, column: &str) -> Result<(), ExportError> {
        match (self, v) {
            (Builder::U64(b), V::U64(x)) => b.append_option(x),
            (Builder::I64(b), V::I64(x)) => b.append_option(x),
            (Builder::U8(b), V::U8(x)) => b.append_option(x),
            (Builder::I32(b), V::I32(x)) => b.append_option(x),
            (Builder::F32(b), V::F32(x)) => b.append_option(x),
            (Builder::Bool(b), V::Bool(x)) => b.append_option(x),
            (Builder::Str(b), V::Str(x)) => b.append_option(x),
            (_, v) => {
                return Err(ExportError::Internal(format!(
                    "column {column}: a {} value in a column of another type",
                    v.ty().name()
                )))
            }
        }
        Ok(())
    }

    pub(crate) fn finish(self) -> ArrayRef {
        match self {
            Builder::U64(mut b) => Arc::new(b.finish()),
            Builder::I64(mut b) => Arc::new(b.finish()),
            Builder::U8(mut b) => Arc::new(b.finish()),
            Builder::I32(mut b) => Arc::new(b.finish()),
            Builder::F32(mut b) => Arc::new(b.finish()),
            Builder::Bool(mut b) => Arc::new(b.finish()),
            Builder::Str(mut b) => Arc::new(b.finish()),
        }
    }
}

fn batch_of<T>(cols: &[Column<T>], rows: &[T]) -> Result<RecordBatch, ExportError> {
    let mut arrays = Vec::with_capacity(cols.len());
    for c in cols {
        let mut b = Builder::new(c.ty, rows.len());
        for r in rows {
            b.append(c.get(r), &c.name)?;
        }
        arrays.push(b.finish());
    }
    RecordBatch::try_new(arrow_schema(cols), arrays)
        .map_err(|e| ExportError::Internal(format!("building a table: {e}")))
}

/// The steps table of `rows`; relative times count from `origin` (the run's start anchor).
pub fn steps_batch(rows: &[StepRow], origin: u64) -> Result<RecordBatch, ExportError> {
    batch_of(&step_columns(origin), rows)
}

/// The events table of `events`; relative times count from `origin`.
pub fn events_batch(events: &[RunEvent], origin: u64) -> Result<RecordBatch, ExportError> {
    batch_of(&event_columns(origin), events)
}

/// The cell at `row` of `array` (one of the six types of [`Ty`]), or None for another type.
pub fn cell(array: &dyn Array, row: usize) -> Option<V<'_>> {
    let any = array.as_any();
    let null = array.is_null(row);
    macro_rules! get {
        ($t:ty, $v:ident) => {
            if let Some(a) = any.downcast_ref::<$t>() {
                return Some(V::$v((!null).then(|| a.value(row))));
            }
        };
    }
    get!(UInt64Array, U64);
    get!(Int64Array, I64);
    get!(UInt8Array, U8);
    get!(Int32Array, I32);
    get!(Float32Array, F32);
    get!(BooleanArray, Bool);
    get!(StringArray, Str);
    None
}

/// Reads the cells of one row by column name, with the errors a reader of a foreign table needs.
struct RowView<'a> {
    batch: &'a RecordBatch,
    index: &'a HashMap<String, usize>,
    row: usize,
    table: &'static str,
}

impl<'a> RowView<'a> {
    fn get(&self, name: &str) -> Result<V<'a>, ExportError> {
        let bad = |detail: String| ExportError::BadTable {
            table: self.table,
            detail,
        };
        let i = *self
            .index
            .get(name)
            .ok_or_else(|| bad(format!("no column {name}")))?;
        cell(self.batch.column(i).as_ref(), self.row)
            .ok_or_else(|| bad(format!("column {name} has an unexpected type")))
    }

    fn bad(&self, name: &str, what: &str) -> ExportError {
        ExportError::BadTable {
            table: self.table,
            detail: format!("row {}: column {name}: {what}", self.row),
        }
    }

    fn opt_u64(&self, n: &str) -> Result<Option<u64>, ExportError> {
        match self.get(n)? {
            V::U64(v) => Ok(v),
            _ => Err(self.bad(n, "not uint64")),
        }
    }
    fn u64(&self, n: &str) -> Result<u64, ExportError> {
        self.opt_u64(n)?.ok_or_else(|| self.bad(n, "null"))
    }
    fn opt_u8(&self, n: &str) -> Result<Option<u8>, ExportError> {
        match self.get(n)? {
            V::U8(v) => Ok(v),
            _ => Err(self.bad(n, "not uint8")),
        }
    }
    fn u8(&self, n: &str) -> Result<u8, ExportError> {
        self.opt_u8(n)?.ok_or_else(|| self.bad(n, "null"))
    }
    fn opt_i32(&self, n: &str) -> Result<Option<i32>, ExportError> {
        match self.get(n)? {
            V::I32(v) => Ok(v),
            _ => Err(self.bad(n, "not int32")),
        }
    }
    fn i32(&self, n: &str) -> Result<i32, ExportError> {
        self.opt_i32(n)?.ok_or_else(|| self.bad(n, "null"))
    }
    fn opt_f32(&self, n: &str) -> Result<Option<f32>, ExportError> {
        match self.get(n)? {
            V::F32(v) => Ok(v),
            _ => Err(self.bad(n, "not float32")),
        }
    }
    fn f32(&self, n: &str) -> Result<f32, ExportError> {
        self.opt_f32(n)?.ok_or_else(|| self.bad(n, "null"))
    }
    fn opt_bool(&self, n: &str) -> Result<Option<bool>, ExportError> {
        match self.get(n)? {
            V::Bool(v) => Ok(v),
            _ => Err(self.bad(n, "not bool")),
        }
    }
    fn bool(&self, n: &str) -> Result<bool, ExportError> {
        self.opt_bool(n)?.ok_or_else(|| self.bad(n, "null"))
    }
    fn opt_str(&self, n: &str) -> Result<Option<&'a str>, ExportError> {
        match self.get(n)? {
            V::Str(v) => Ok(v),
            _ => Err(self.bad(n, "not a string")),
        }
    }
    fn str(&self, n: &str) -> Result<&'a str, ExportError> {
        self.opt_str(n)?.ok_or_else(|| self.bad(n, "null"))
    }
    fn opt_move(&self, n: &str) -> Result<Option<Move>, ExportError> {
        match self.opt_str(n)? {
            None => Ok(None),
            Some(s) => Move::ALL
                .into_iter()
                .find(|m| m.name() == s)
                .map(Some)
                .ok_or_else(|| self.bad(n, &format!("{s:?} is not a move"))),
        }
    }
    fn a_move(&self, n: &str) -> Result<Move, ExportError> {
        self.opt_move(n)?.ok_or_else(|| self.bad(n, "null"))
    }
    fn moves_f32(&self, prefix: &str) -> Result<[f32; 4], ExportError> {
        let mut v = [0.0; 4];
        for (x, m) in v.iter_mut().zip(Move::ALL) {
            *x = self.f32(&format!("{prefix}_{}", m.name()))?;
        }
        Ok(v)
    }
    /// A timestamp column: null is the run file's 0 ("did not happen").
    fn stamp(&self, n: &str) -> Result<u64, ExportError> {
        Ok(self.opt_u64(n)?.unwrap_or(0))
    }

    fn agents_u64(&self, suffix: &str) -> Result<[u64; 3], ExportError> {
        let mut v = [0; 3];
        for (x, a) in v.iter_mut().zip(AGENTS) {
            *x = self.stamp(&format!("t_{a}_{suffix}"))?;
        }
        Ok(v)
    }

    fn step_row(&self) -> Result<StepRow, ExportError> {
        let invisible = match (self.opt_i32("invisible_x")?, self.opt_i32("invisible_y")?) {
            (Some(x), Some(y)) => Some(Pos::new(x, y)),
            (None, None) => None,
            _ => return Err(self.bad("invisible_x", "only one of x and y is null")),
        };
        let human = match self.opt_move("human_a_fc")? {
            None => None,
            Some(a_fc) => Some(HumanOutput {
                a_fc,
                a_bp: self.a_move("human_a_bp")?,
                p_fc: self.moves_f32("human_p_fc")?,
                p_bp: self.moves_f32("human_p_bp")?,
                gives_input: self.bool("human_gives_input")?,
                intent: self.a_move("human_intent")?,
            }),
        };
        let td3 = match self.opt_move("td3_action")? {
            None => None,
            Some(action) => Some(MachineOutput {
                action,
                proto: self.moves_f32("td3_proto")?,
            }),
        };
        let blocker = match self.opt_f32("blocker_risk_left")? {
            None => None,
            Some(_) => {
                let mut risky = [false; 4];
                for (x, m) in risky.iter_mut().zip(Move::ALL) {
                    *x = self.bool(&format!("blocker_risky_{}", m.name()))?;
                }
                Some(BlockerOutput {
                    risk: self.moves_f32("blocker_risk")?,
                    risky,
                })
            }
        };
        let layer_name = self.str("layer")?;
        let layer = (0..Layer::COUNT as u8)
            .filter_map(Layer::from_code)
            .find(|l| l.name() == layer_name)
            .ok_or_else(|| self.bad("layer", &format!("{layer_name:?} is not a layer")))?;
        let auth_name = self.str("authority")?;
        let authority = (0..4u8)
            .filter_map(Authority::from_code)
            .find(|a| a.name() == auth_name)
            .ok_or_else(|| self.bad("authority", &format!("{auth_name:?} is not an authority")))?;
        Ok(StepRow {
            record: StepRecord {
                step: self.u64("step")?,
                state: FullState {
                    obs: Observation {
                        player: Pos::new(self.i32("player_x")?, self.i32("player_y")?),
                        target: Pos::new(self.i32("target_x")?, self.i32("target_y")?),
                        size: self.i32("grid_size")?,
                    },
                    invisible,
                },
                inputs: StepInputs {
                    human,
                    td3,
                    blocker,
                },
                decision: Decision {
                    executed: self.opt_move("executed")?,
                    layer,
                    authority,
                    vetoed: self.bool("vetoed")?,
                    unguarded: self.bool("unguarded")?,
                },
                info: StepInfo {
                    reward: self.f32("reward")?,
                    closer: self.bool("closer")?,
                    away: self.bool("away")?,
                    visible_hit: self.bool("visible_hit")?,
                    invisible_hit: self.bool("invisible_hit")?,
                    fail: self.bool("fail")?,
                    invisible_spawned: self.bool("invisible_spawned")?,
                },
            },
            times: StepTimes {
                state_sent: self.stamp("t_state_sent")?,
                state_in: self.stamp("t_state_in")?,
                agent_recv: self.agents_u64("recv")?,
                agent_sent: self.agents_u64("sent")?,
                agent_input_sent: self.agents_u64("input_sent")?,
                agent_in: self.agents_u64("in")?,
                decide_ns: self.u64("decide_ns")?,
                action_sent: self.stamp("t_action_sent")?,
                env_recv: self.stamp("t_env_recv")?,
                next_state_sent: self.stamp("t_next_state_sent")?,
                scheduled: self.stamp("t_scheduled")?,
                human_source_ns: self.stamp("human_source_ns")?,
            },
            missed: self.u8("missed")?,
            malformed: self.u8("malformed")?,
        })
    }

    fn run_event(&self) -> Result<RunEvent, ExportError> {
        let role = match self.opt_str("role")? {
            None => None,
            Some(s) => Some(
                s.parse::<Role>()
                    .map_err(|e| self.bad("role", &e.to_string()))?,
            ),
        };
        let name = self.str("kind")?;
        let kind = KINDS
            .iter()
            .find(|k| k.name() == name)
            .copied()
            .ok_or_else(|| self.bad("kind", &format!("{name:?} is not an event kind")))?;
        let kind = match kind {
            EventKind::Malformed { .. } => {
                let r = self.str("reason")?;
                EventKind::Malformed {
                    reason: Reason::ALL
                        .into_iter()
                        .find(|x| x.name() == r)
                        .ok_or_else(|| self.bad("reason", &format!("{r:?} is not a reason")))?,
                }
            }
            EventKind::Rejected { .. } => {
                let r = self.str("reason")?;
                let narrow =
                    |n: &str| u32::try_from(self.u64(n)?).map_err(|_| self.bad(n, "beyond u32"));
                EventKind::Rejected {
                    reason: Reason::ALL
                        .into_iter()
                        .find(|x| x.name() == r)
                        .ok_or_else(|| self.bad("reason", &format!("{r:?} is not a reason")))?,
                    sender: narrow("rejected_sender")?,
                    frames: narrow("rejected_frames")?,
                }
            }
            EventKind::Fallback { .. } => EventKind::Fallback {
                missing: self.u8("fallback_missing")?,
                halted: self.bool("fallback_halted")?,
                unguarded: self.bool("fallback_unguarded")?,
            },
            EventKind::EnvResumed { .. } => EventKind::EnvResumed {
                same: self.bool("env_resumed_same")?,
            },
            EventKind::Reanchored { .. } => EventKind::Reanchored {
                late_ns: self.u64("late_ns")?,
            },
            EventKind::Skipped { .. } => EventKind::Skipped {
                late_ns: self.u64("late_ns")?,
                periods: self.u64("skipped_periods")?,
            },
            k => k,
        };
        Ok(RunEvent {
            t_ns: self.u64("t_ns")?,
            step: self.u64("step")?,
            role,
            kind,
            detail: self.str("detail")?.to_string(),
        })
    }
}

/// Every event kind (payloads are placeholders, filled from their columns).
const KINDS: [EventKind; 29] = [
    EventKind::Started,
    EventKind::Ready,
    EventKind::Spawned,
    EventKind::Joined,
    EventKind::Died,
    EventKind::Unresponsive,
    EventKind::DeadlineMiss,
    EventKind::Late,
    EventKind::Malformed {
        reason: Reason::BadMagic,
    },
    EventKind::Fallback {
        missing: 0,
        halted: false,
        unguarded: false,
    },
    EventKind::Recovered,
    EventKind::RestartScheduled,
    EventKind::GaveUp,
    EventKind::AwaitingRejoin,
    EventKind::BackInLoop,
    EventKind::Swap,
    EventKind::EnvResume,
    EventKind::EnvResumed { same: false },
    EventKind::StepsLost,
    EventKind::Cleanup,
    EventKind::FaultInjected,
    EventKind::FaultCleared,
    EventKind::FaultSkipped,
    EventKind::Killed,
    EventKind::Interrupted,
    EventKind::Finished,
    EventKind::Rejected {
        reason: Reason::BadMagic,
        sender: 0,
        frames: 0,
    },
    EventKind::Reanchored { late_ns: 0 },
    EventKind::Skipped {
        late_ns: 0,
        periods: 0,
    },
];

fn rows_of<T>(
    batch: &RecordBatch,
    table: &'static str,
    f: impl Fn(&RowView<'_>) -> Result<T, ExportError>,
) -> Result<Vec<T>, ExportError> {
    let index: HashMap<String, usize> = batch
        .schema()
        .fields()
        .iter()
        .enumerate()
        .map(|(i, fld)| (fld.name().clone(), i))
        .collect();
    (0..batch.num_rows())
        .map(|row| {
            f(&RowView {
                batch,
                index: &index,
                row,
                table,
            })
        })
        .collect()
}

/// The step rows a steps table holds (any column order; extra columns are ignored).
pub fn step_rows(batch: &RecordBatch) -> Result<Vec<StepRow>, ExportError> {
    rows_of(batch, "steps", |v| v.step_row())
}

/// The events an events table holds.
pub fn run_events(batch: &RecordBatch) -> Result<Vec<RunEvent>, ExportError> {
    rows_of(batch, "events", |v| v.run_event())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_event_kind_is_listed_once() {
        let names: std::collections::BTreeSet<_> = KINDS.iter().map(|k| k.name()).collect();
        assert_eq!(names.len(), KINDS.len());
    }
}
