//! The two tables of an exported run, column by column: name, type, whether it can be null,
//! what it means, and how it is read from a [`StepRow`] or a [`RunEvent`]. One list drives the
//! Arrow schema, the three writers and the readers, so Parquet, CSV and JSON Lines carry the same
//! columns with the same values (docs/DESIGN.md, "Exported runs").

use copilot_protocol::frames::Role;
use copilot_protocol::geometry::Move;
use copilot_runfile::recorder::{EventKind, RunEvent, StepRow, StepTimes};
use std::sync::Arc;

use arrow_schema::{DataType, Field, Schema, SchemaRef};

/// Bumped when a column is renamed, retyped or removed (adding one is not a new version).
/// 2: absent timestamps are null (were 0); `*_rel_ns` columns relative to the run's start.
pub const SCHEMA_VERSION: u32 = 2;

/// The type of a column, the same in every format.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ty {
    U64,
    I64,
    U8,
    I32,
    F32,
    Bool,
    Str,
}

impl Ty {
    pub fn data_type(self) -> DataType {
        match self {
            Ty::U64 => DataType::UInt64,
            Ty::I64 => DataType::Int64,
            Ty::U8 => DataType::UInt8,
            Ty::I32 => DataType::Int32,
            Ty::F32 => DataType::Float32,
            Ty::Bool => DataType::Boolean,
            Ty::Str => DataType::Utf8,
        }
    }

    /// The name in docs/DESIGN.md's schema table.
    pub fn name(self) -> &'static str {
        match self {
            Ty::U64 => "uint64",
            Ty::I64 => "int64",
            Ty::U8 => "uint8",
            Ty::I32 => "int32",
            Ty::F32 => "float32",
            Ty::Bool => "bool",
            Ty::Str => "string",
        }
    }
}

/// One cell: `None` is null.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum V<'a> {
    U64(Option<u64>),
    I64(Option<i64>),
    U8(Option<u8>),
    I32(Option<i32>),
    F32(Option<f32>),
    Bool(Option<bool>),
    Str(Option<&'a str>),
}

impl V<'_> {
    pub fn ty(&self) -> Ty {
        match self {
            V::U64(_) => Ty::U64,
            V::I64(_) => Ty::I64,
            V::U8(_) => Ty::U8,
            V::I32(_) => Ty::I32,
            V::F32(_) => Ty::F32,
            V::Bool(_) => Ty::Bool,
            V::Str(_) => Ty::Str,
        }
    }

    pub fn is_null(&self) -> bool {
        match self {
            V::U64(v) => v.is_none(),
            V::I64(v) => v.is_none(),
            V::U8(v) => v.is_none(),
            V::I32(v) => v.is_none(),
            V::F32(v) => v.is_none(),
            V::Bool(v) => v.is_none(),
            V::Str(v) => v.is_none(),
        }
    }
}

type Getter<T> = Box<dyn for<'a> Fn(&'a T) -> V<'a> + Send + Sync>;

/// A column of the table of `T` rows.
pub struct Column<T> {
    pub name: String,
    pub ty: Ty,
    pub nullable: bool,
    /// Meaning and unit, as in docs/DESIGN.md.
    pub doc: String,
    get: Getter<T>,
}

impl<T> Column<T> {
    pub fn get<'a>(&self, row: &'a T) -> V<'a> {
        (self.get)(row)
    }
}

fn col<T, F>(
    name: impl Into<String>,
    ty: Ty,
    nullable: bool,
    doc: impl Into<String>,
    get: F,
) -> Column<T>
where
    F: for<'a> Fn(&'a T) -> V<'a> + Send + Sync + 'static,
{
    Column {
        name: name.into(),
        ty,
        nullable,
        doc: doc.into(),
        get: Box::new(get),
    }
}

/// The Arrow schema of a column list.
pub fn arrow_schema<T>(cols: &[Column<T>]) -> SchemaRef {
    Arc::new(Schema::new(
        cols.iter()
            .map(|c| Field::new(&c.name, c.ty.data_type(), c.nullable))
            .collect::<Vec<_>>(),
    ))
}

/// The agents in the order of every per-agent array of the run file.
pub const AGENTS: [&str; 3] = ["human", "td3", "blocker"];

fn mv(m: Option<Move>) -> V<'static> {
    V::Str(m.map(Move::name))
}

/// A timestamp of the run file: 0 is "did not happen".
fn stamp(t: u64) -> Option<u64> {
    (t != 0).then_some(t)
}

/// `t` relative to `origin` (both monotonic ns), signed: an agent may answer an input sent
/// before the run's start anchor was taken.
pub fn relative(t: u64, origin: u64) -> Option<i64> {
    stamp(t).map(|t| {
        let d = i128::from(t) - i128::from(origin);
        i64::try_from(d).unwrap_or(if d < 0 { i64::MIN } else { i64::MAX })
    })
}

/// The columns of the steps table, one row per recorded step; the `*_rel_ns` columns count from
/// `origin`, the monotonic time of the run's start anchor (header `clock.monotonic_ns`).
pub fn step_columns(origin: u64) -> Vec<Column<StepRow>> {
    let mut c: Vec<Column<StepRow>> = vec![
        col("step", Ty::U64, false, "step index, from 0", |r: &StepRow| {
            V::U64(Some(r.record.step))
        }),
        col("player_x", Ty::I32, false, "player cell x (grows rightwards) of the state the agents answered", |r: &StepRow| {
            V::I32(Some(r.record.state.obs.player.x))
        }),
        col("player_y", Ty::I32, false, "player cell y (grows downwards, row 0 at the top)", |r: &StepRow| {
            V::I32(Some(r.record.state.obs.player.y))
        }),
        col("target_x", Ty::I32, false, "visible target cell x", |r: &StepRow| {
            V::I32(Some(r.record.state.obs.target.x))
        }),
        col("target_y", Ty::I32, false, "visible target cell y", |r: &StepRow| {
            V::I32(Some(r.record.state.obs.target.y))
        }),
        col("grid_size", Ty::I32, false, "side length of the grid (cells)", |r: &StepRow| {
            V::I32(Some(r.record.state.obs.size))
        }),
        col("invisible_x", Ty::I32, true, "invisible target cell x; null: none this step", |r: &StepRow| {
            V::I32(r.record.state.invisible.map(|p| p.x))
        }),
        col("invisible_y", Ty::I32, true, "invisible target cell y; null: none this step", |r: &StepRow| {
            V::I32(r.record.state.invisible.map(|p| p.y))
        }),
        col("human_a_fc", Ty::Str, true, "human: FC decoder's move (left/right/up/down); null on every human_ column: the human's answer was missing", |r: &StepRow| {
            mv(r.record.inputs.human.map(|h| h.a_fc))
        }),
        col("human_a_bp", Ty::Str, true, "human: band-power decoder's move", |r: &StepRow| {
            mv(r.record.inputs.human.map(|h| h.a_bp))
        }),
    ];
    for (i, m) in Move::ALL.into_iter().enumerate() {
        c.push(col(
            format!("human_p_fc_{}", m.name()),
            Ty::F32,
            true,
            format!("human: FC posterior of {}", m.name()),
            move |r: &StepRow| V::F32(r.record.inputs.human.map(|h| h.p_fc[i])),
        ));
    }
    for (i, m) in Move::ALL.into_iter().enumerate() {
        c.push(col(
            format!("human_p_bp_{}", m.name()),
            Ty::F32,
            true,
            format!("human: band-power posterior of {}", m.name()),
            move |r: &StepRow| V::F32(r.record.inputs.human.map(|h| h.p_bp[i])),
        ));
    }
    c.push(col(
        "human_gives_input",
        Ty::Bool,
        true,
        "human: actively giving input (an invisible target is present)",
        |r: &StepRow| V::Bool(r.record.inputs.human.map(|h| h.gives_input)),
    ));
    c.push(col(
        "human_intent",
        Ty::Str,
        true,
        "human: the intended move (metrics only; no scheme reads it)",
        |r: &StepRow| mv(r.record.inputs.human.map(|h| h.intent)),
    ));
    c.push(col(
        "td3_action",
        Ty::Str,
        true,
        "TD3: its move; null on every td3_ column: TD3's answer was missing",
        |r: &StepRow| mv(r.record.inputs.td3.map(|t| t.action)),
    ));
    for (i, m) in Move::ALL.into_iter().enumerate() {
        c.push(col(
            format!("td3_proto_{}", m.name()),
            Ty::F32,
            true,
            format!("TD3: proto-action component of {}", m.name()),
            move |r: &StepRow| V::F32(r.record.inputs.td3.map(|t| t.proto[i])),
        ));
    }
    for (i, m) in Move::ALL.into_iter().enumerate() {
        c.push(col(format!("blocker_risk_{}", m.name()), Ty::F32, true, format!("blocker: failure risk of {}; null on every blocker_ column: the blocker's answer was missing", m.name()), move |r: &StepRow| {
            V::F32(r.record.inputs.blocker.map(|b| b.risk[i]))
        }));
    }
    for (i, m) in Move::ALL.into_iter().enumerate() {
        c.push(col(
            format!("blocker_risky_{}", m.name()),
            Ty::Bool,
            true,
            format!("blocker: vetoes {}", m.name()),
            move |r: &StepRow| V::Bool(r.record.inputs.blocker.map(|b| b.risky[i])),
        ));
    }
    c.push(col(
        "executed",
        Ty::Str,
        true,
        "the executed move; null: held still",
        |r: &StepRow| mv(r.record.decision.executed),
    ));
    c.push(col(
        "layer",
        Ty::Str,
        false,
        "the tree layer that decided: td3, agreement, arbitration, fused, veto, fallback, halt",
        |r: &StepRow| V::Str(Some(r.record.decision.layer.name())),
    ));
    c.push(col(
        "authority",
        Ty::Str,
        false,
        "whose command executed: none, human, td3, shared",
        |r: &StepRow| V::Str(Some(r.record.decision.authority.name())),
    ));
    c.push(col(
        "vetoed",
        Ty::Bool,
        false,
        "the blocker vetoed the temporary action",
        |r: &StepRow| V::Bool(Some(r.record.decision.vetoed)),
    ));
    c.push(col(
        "unguarded",
        Ty::Bool,
        false,
        "a move executed while the blocker was missing",
        |r: &StepRow| V::Bool(Some(r.record.decision.unguarded)),
    ));
    c.push(col(
        "reward",
        Ty::F32,
        false,
        "the environment's reward for the executed move",
        |r: &StepRow| V::F32(Some(r.record.info.reward)),
    ));
    type InfoFlag = (&'static str, &'static str, fn(&StepRow) -> bool);
    let flags: [InfoFlag; 6] = [
        ("closer", "the move got closer to the visible target", |r| {
            r.record.info.closer
        }),
        ("away", "the move got farther from it", |r| {
            r.record.info.away
        }),
        ("visible_hit", "the visible target was reached", |r| {
            r.record.info.visible_hit
        }),
        ("invisible_hit", "the invisible target was reached", |r| {
            r.record.info.invisible_hit
        }),
        (
            "fail",
            "the move crossed the boundary (episode over, player back at spawn)",
            |r| r.record.info.fail,
        ),
        (
            "invisible_spawned",
            "an invisible target appeared at the end of the step",
            |r| r.record.info.invisible_spawned,
        ),
    ];
    for (name, doc, f) in flags {
        c.push(col(name, Ty::Bool, false, doc, move |r: &StepRow| {
            V::Bool(Some(f(r)))
        }));
    }
    c.push(col(
        "missed",
        Ty::U8,
        false,
        "bit i: agent i (0 human, 1 td3, 2 blocker) missed its deadline",
        |r: &StepRow| V::U8(Some(r.missed)),
    ));
    c.push(col(
        "malformed",
        Ty::U8,
        false,
        "bit i: agent i's frame was malformed",
        |r: &StepRow| V::U8(Some(r.malformed)),
    ));
    let times = time_columns();
    for (name, doc, f) in &times {
        let f = f.clone();
        let stamp_col = name.starts_with("t_");
        let doc = if stamp_col {
            format!("{doc}; null: it did not happen")
        } else {
            doc.clone()
        };
        c.push(if name == "decide_ns" {
            col(name.as_str(), Ty::U64, false, doc, move |r: &StepRow| {
                V::U64(Some(f(&r.times)))
            })
        } else {
            col(name.as_str(), Ty::U64, true, doc, move |r: &StepRow| {
                V::U64(stamp(f(&r.times)))
            })
        });
    }
    for (name, doc, f) in times.into_iter().filter(|(n, _, _)| n.starts_with("t_")) {
        c.push(col(
            format!("{name}_rel_ns"),
            Ty::I64,
            true,
            format!("{} (ns since the run's start anchor, header clock.monotonic_ns; null: it did not happen)", doc.trim_start_matches("ns: ")),
            move |r: &StepRow| V::I64(relative(f(&r.times), origin)),
        ));
    }
    c
}

type TimeCol = (
    String,
    String,
    std::sync::Arc<dyn Fn(&StepTimes) -> u64 + Send + Sync>,
);

/// The timestamp columns: CLOCK_MONOTONIC nanoseconds (every process of a run shares the
/// clock), null where the event did not happen; `decide_ns` and `human_source_ns` are
/// durations.
fn time_columns() -> Vec<TimeCol> {
    let mut v: Vec<TimeCol> = vec![
        (
            "t_state_sent".into(),
            "ns: the environment published the state".into(),
            std::sync::Arc::new(|t: &StepTimes| t.state_sent),
        ),
        (
            "t_state_in".into(),
            "ns: the orchestrator saw the state".into(),
            std::sync::Arc::new(|t: &StepTimes| t.state_in),
        ),
    ];
    type PerAgent = (&'static str, &'static str, fn(&StepTimes) -> [u64; 3]);
    let per: [PerAgent; 4] = [
        ("recv", "received its input", |t| t.agent_recv),
        ("sent", "published its answer", |t| t.agent_sent),
        ("input_sent", "send time of the input it answered (observation, state, or the EEG block for the online human)", |t| t.agent_input_sent),
        ("in", "the orchestrator received its answer", |t| t.agent_in),
    ];
    for (suffix, what, f) in per {
        for (i, a) in AGENTS.into_iter().enumerate() {
            v.push((
                format!("t_{a}_{suffix}"),
                format!("ns: {a} {what}"),
                std::sync::Arc::new(move |t: &StepTimes| f(t)[i]),
            ));
        }
    }
    v.extend::<[TimeCol; 6]>([
        ("decide_ns".into(), "duration ns of the decision tree".into(), std::sync::Arc::new(|t: &StepTimes| t.decide_ns)),
        ("t_action_sent".into(), "ns: the orchestrator published the action".into(), std::sync::Arc::new(|t: &StepTimes| t.action_sent)),
        ("t_env_recv".into(), "ns: the environment received the action".into(), std::sync::Arc::new(|t: &StepTimes| t.env_recv)),
        ("t_next_state_sent".into(), "ns: the environment published the next state".into(), std::sync::Arc::new(|t: &StepTimes| t.next_state_sent)),
        ("t_scheduled".into(), "ns: paced runs: when the state was scheduled (lockstep: null)".into(), std::sync::Arc::new(|t: &StepTimes| t.scheduled)),
        ("human_source_ns".into(), "duration ns: online human: state published -> EEG block published (null: the human answered the state)".into(), std::sync::Arc::new(|t: &StepTimes| t.human_source_ns)),
    ]);
    v
}

fn role_name(r: Option<Role>) -> V<'static> {
    V::Str(r.map(Role::name))
}

/// The columns of the events table, one row per recorded event (`t_rel_ns` from `origin`, as
/// the steps' `*_rel_ns`).
pub fn event_columns(origin: u64) -> Vec<Column<RunEvent>> {
    vec![
        col("t_ns", Ty::U64, false, "ns (CLOCK_MONOTONIC, the steps' clock): when it happened", |e: &RunEvent| V::U64(Some(e.t_ns))),
        col("t_rel_ns", Ty::I64, true, "ns since the run's start anchor (header clock.monotonic_ns)", move |e: &RunEvent| V::I64(relative(e.t_ns, origin))),
        col("step", Ty::U64, false, "the step the loop was at", |e: &RunEvent| V::U64(Some(e.step))),
        col("role", Ty::Str, true, "the role concerned (env, human, td3, blocker, orchestrator, eeg); null: the run as a whole", |e: &RunEvent| role_name(e.role)),
        col("kind", Ty::Str, false, "what happened (started, ready, spawned, died, deadline-miss, malformed, fallback, ...; `copilot report --events`)", |e: &RunEvent| V::Str(Some(e.kind.name()))),
        col("reason", Ty::Str, true, "malformed, rejected: why the frame was rejected (bad-magic, not-finite, ...)", |e: &RunEvent| match e.kind {
            EventKind::Malformed { reason } | EventKind::Rejected { reason, .. } => V::Str(Some(reason.name())),
            _ => V::Str(None),
        }),
        col("rejected_sender", Ty::U64, true, "rejected: the pid of the process that sent the frames (0: unknown)", |e: &RunEvent| match e.kind {
            EventKind::Rejected { sender, .. } => V::U64(Some(u64::from(sender))),
            _ => V::U64(None),
        }),
        col("rejected_frames", Ty::U64, true, "rejected: how many frames the event stands for", |e: &RunEvent| match e.kind {
            EventKind::Rejected { frames, .. } => V::U64(Some(u64::from(frames))),
            _ => V::U64(None),
        }),
        col("fallback_missing", Ty::U8, true, "fallback: bit i set while agent i is missing", |e: &RunEvent| match e.kind {
            EventKind::Fallback { missing, .. } => V::U8(Some(missing)),
            _ => V::U8(None),
        }),
        col("fallback_halted", Ty::Bool, true, "fallback: the tree holds still", |e: &RunEvent| match e.kind {
            EventKind::Fallback { halted, .. } => V::Bool(Some(halted)),
            _ => V::Bool(None),
        }),
        col("fallback_unguarded", Ty::Bool, true, "fallback: moves execute without the blocker", |e: &RunEvent| match e.kind {
            EventKind::Fallback { unguarded, .. } => V::Bool(Some(unguarded)),
            _ => V::Bool(None),
        }),
        col("env_resumed_same", Ty::Bool, true, "env-resumed: the restarted environment's state equals the last one published", |e: &RunEvent| match e.kind {
            EventKind::EnvResumed { same } => V::Bool(Some(same)),
            _ => V::Bool(None),
        }),
        col("late_ns", Ty::U64, true, "re-anchored, skipped-periods: how late the release that set it off was (ns after its time)", |e: &RunEvent| match e.kind {
            EventKind::Reanchored { late_ns } | EventKind::Skipped { late_ns, .. } => V::U64(Some(late_ns)),
            _ => V::U64(None),
        }),
        col("skipped_periods", Ty::U64, true, "skipped-periods: slots of the paced grid dropped", |e: &RunEvent| match e.kind {
            EventKind::Skipped { periods, .. } => V::U64(Some(periods)),
            _ => V::U64(None),
        }),
        col("detail", Ty::Str, false, "human-readable particulars (pid, exit cause, attempt, ...)", |e: &RunEvent| V::Str(Some(e.detail.as_str()))),
    ]
}
