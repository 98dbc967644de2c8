//! The fixed-size frames the processes exchange over shared memory (docs/PROTOCOL.md is the
//! normative byte layout; a test asserts it against `offset_of!`).
//!
//! Every frame is `#[repr(C)]`, has no pointers and no implicit padding (every gap is a named
//! `pad*` field that senders zero), starts with a [`FrameHeader`], and carries an explicit
//! versioned iceoryx2 type name so that a process written in another language can open the same
//! services. iceoryx2 checks the type name and size when a service is opened, but not field
//! offsets: the header's magic and protocol version are the layout fingerprint receivers verify.

use crate::agent::{BlockerOutput, HumanOutput, MachineOutput};
use crate::geometry::{FullState, Move, Observation, Pos};
use crate::validate::{check_geometry, check_posterior, check_proto, check_risk};
use iceoryx2::prelude::ZeroCopySend;
use thiserror::Error;

/// `b"CPLT"` read as a little-endian u32.
pub const MAGIC: u32 = u32::from_le_bytes(*b"CPLT");
/// Bumped whenever the header's layout or meaning changes (every frame's); one frame's new
/// layout gets a new type name version instead (`CopilotTelemetryFrameV2`), which iceoryx2
/// checks when a service is opened.
pub const PROTOCOL_VERSION: u16 = 1;
/// `executed` value of an [`ActionFrame`] that holds still.
pub const HOLD: u8 = 255;

/// The sender of a frame.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize,
)]
#[repr(u8)]
pub enum Role {
    Env = 1,
    Human = 2,
    Td3 = 3,
    Blocker = 4,
    Orchestrator = 5,
    /// The EEG source: the amplifier (a recording, the generator, a live stream) in front of the
    /// online human agent. Optional: only runs whose human decodes EEG in the loop start it.
    Eeg = 6,
}

impl Role {
    /// The three agents whose frames the orchestrator merges, in the order of every per-agent
    /// array (misses, telemetry).
    pub const AGENTS: [Role; 3] = [Role::Human, Role::Td3, Role::Blocker];
    /// The role processes an orchestrator may start, in start order (the EEG source before the
    /// human that reads it).
    pub const PROCESSES: [Role; 5] = [Role::Env, Role::Eeg, Role::Human, Role::Td3, Role::Blocker];
    pub const ALL: [Role; 6] = [
        Role::Env,
        Role::Human,
        Role::Td3,
        Role::Blocker,
        Role::Orchestrator,
        Role::Eeg,
    ];

    pub fn from_code(c: u8) -> Option<Role> {
        Role::ALL.into_iter().find(|r| *r as u8 == c)
    }

    pub fn name(self) -> &'static str {
        match self {
            Role::Env => "env",
            Role::Human => "human",
            Role::Td3 => "td3",
            Role::Blocker => "blocker",
            Role::Orchestrator => "orchestrator",
            Role::Eeg => "eeg",
        }
    }

    /// Index into per-agent arrays (`None` for env and orchestrator).
    pub fn agent_index(self) -> Option<usize> {
        Role::AGENTS.iter().position(|r| *r == self)
    }
}

impl std::fmt::Display for Role {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A role name that names no role.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("unknown role '{0}': expected env, human, td3, blocker, orchestrator or eeg")]
pub struct UnknownRole(pub String);

impl std::str::FromStr for Role {
    type Err = UnknownRole;
    fn from_str(s: &str) -> Result<Role, UnknownRole> {
        Role::ALL
            .into_iter()
            .find(|r| r.name() == s)
            .ok_or_else(|| UnknownRole(s.to_string()))
    }
}

/// What a frame is; the header's `kind` byte.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum FrameKind {
    State = 1,
    Observation = 2,
    Human = 3,
    Td3 = 4,
    Blocker = 5,
    Action = 6,
    Telemetry = 7,
    Snapshot = 8,
    EegBlock = 9,
}

/// The first 48 bytes of every frame. Timestamps are `CLOCK_MONOTONIC` nanoseconds, which all
/// processes on one machine share.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[type_name("CopilotFrameHeaderV1")]
#[repr(C)]
pub struct FrameHeader {
    pub magic: u32,
    pub version: u16,
    pub role: u8,
    pub kind: u8,
    /// FNV-1a 64 of the run name (see `services::run_id`).
    pub run_id: u64,
    /// The step this frame belongs to: a state frame's step, or the step an answer answers.
    pub step: u64,
    /// When the sender published this frame.
    pub sent_ns: u64,
    /// `sent_ns` of the input this frame answers (0 when it answers nothing).
    pub answers_ns: u64,
    /// When the sender received that input (0 when it answers nothing).
    pub received_ns: u64,
}

/// Why a frame was rejected; malformed frames are treated as missing and counted by reason.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Error, serde::Serialize, serde::Deserialize)]
pub enum FrameError {
    #[error("bad magic (not a copilot frame or a different layout)")]
    BadMagic,
    #[error("unknown protocol version")]
    WrongVersion,
    #[error("frame of another run")]
    WrongRun,
    #[error("frame from the wrong role or of the wrong kind")]
    WrongSender,
    #[error("move index out of range")]
    MoveOutOfRange,
    #[error("NaN or infinite value")]
    NotFinite,
    #[error("posterior outside [0, 1] or not summing to 1")]
    BadPosterior,
    #[error("risk outside [0, 1] or veto flag not 0/1")]
    BadRisk,
    #[error("proto-action beyond the plausible range (validate::PROTO_LIMIT)")]
    ProtoOutOfRange,
    #[error("grid coordinates out of range")]
    BadGeometry,
    #[error("unknown layer, authority or scheme code")]
    BadCode,
    #[error("EEG block: channel or sample count, sampling rate or length inconsistent")]
    BadBlock,
}

impl FrameHeader {
    pub fn new(role: Role, kind: FrameKind, run_id: u64, step: u64) -> FrameHeader {
        FrameHeader {
            magic: MAGIC,
            version: PROTOCOL_VERSION,
            role: role as u8,
            kind: kind as u8,
            run_id,
            step,
            sent_ns: 0,
            answers_ns: 0,
            received_ns: 0,
        }
    }

    /// Check the fingerprint, the run and the sender of a received frame.
    pub fn check(&self, run_id: u64, role: Role, kind: FrameKind) -> Result<(), FrameError> {
        if self.magic != MAGIC {
            return Err(FrameError::BadMagic);
        }
        if self.version != PROTOCOL_VERSION {
            return Err(FrameError::WrongVersion);
        }
        if self.run_id != run_id {
            return Err(FrameError::WrongRun);
        }
        if self.role != role as u8 || self.kind != kind as u8 {
            return Err(FrameError::WrongSender);
        }
        Ok(())
    }
}

/// Every frame type: gives generic code access to the header.
pub trait Frame: Copy + std::fmt::Debug + ZeroCopySend + 'static {
    const KIND: FrameKind;
    /// The role allowed to publish this frame.
    const SENDER: Role;
    fn header(&self) -> &FrameHeader;
    fn header_mut(&mut self) -> &mut FrameHeader;
}

macro_rules! impl_frame {
    ($t:ty, $kind:expr, $sender:expr) => {
        impl Frame for $t {
            const KIND: FrameKind = $kind;
            const SENDER: Role = $sender;
            fn header(&self) -> &FrameHeader {
                &self.header
            }
            fn header_mut(&mut self) -> &mut FrameHeader {
                &mut self.header
            }
        }
    };
}

/// A frame's bytes as they lie in memory: what the Unix-socket baseline and the Zenoh bridge
/// carry.
pub fn frame_bytes<F: Frame>(f: &F) -> &[u8] {
    // SAFETY: frames are #[repr(C)] plain old data without implicit padding (asserted against
    // docs/PROTOCOL.md by the layout tests), so viewing one as bytes reads only initialised
    // memory, for exactly its size.
    unsafe { std::slice::from_raw_parts((f as *const F).cast::<u8>(), std::mem::size_of::<F>()) }
}

/// The frame whose bytes are `b`, or `None` when `b` is not exactly a frame's size. No checks
/// beyond the size: the receiver checks the header and the fields.
pub fn frame_from_bytes<F: Frame>(b: &[u8]) -> Option<F> {
    if b.len() != std::mem::size_of::<F>() {
        return None;
    }
    // SAFETY: every bit pattern is a valid frame (integers, floats and byte arrays only; moves
    // are u8 codes checked by the receiver); the length is exactly the frame's size and
    // read_unaligned copes with any alignment of `b`.
    Some(unsafe { std::ptr::read_unaligned(b.as_ptr().cast::<F>()) })
}

/// Step events, as bits of the state/observation `events` field.
pub mod events {
    pub const CLOSER: u32 = 1 << 0;
    pub const AWAY: u32 = 1 << 1;
    pub const VISIBLE_HIT: u32 = 1 << 2;
    pub const INVISIBLE_HIT: u32 = 1 << 3;
    pub const FAIL: u32 = 1 << 4;
    pub const INVISIBLE_SPAWNED: u32 = 1 << 5;
    /// The bits an observation may carry: nothing about the invisible target.
    pub const OBSERVATION_MASK: u32 = CLOSER | AWAY | VISIBLE_HIT | FAIL;
    pub const ALL: u32 = OBSERVATION_MASK | INVISIBLE_HIT | INVISIBLE_SPAWNED;
}

/// The full state of step `header.step` (env -> human, orchestrator), with the reward and
/// events of the move that led to it (zero at step 0).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("CopilotStateFrameV1")]
#[repr(C)]
pub struct StateFrame {
    pub header: FrameHeader,
    pub player_x: i32,
    pub player_y: i32,
    pub target_x: i32,
    pub target_y: i32,
    pub size: i32,
    /// 1 when an invisible target exists (then `invisible_*` hold its cell), else 0.
    pub has_invisible: u8,
    pub pad0: [u8; 3],
    pub invisible_x: i32,
    pub invisible_y: i32,
    pub reward: f32,
    pub events: u32,
    /// Episode counter of the environment (1-based).
    pub episode: u64,
}
impl_frame!(StateFrame, FrameKind::State, Role::Env);

/// The environment's whole state with the state of `header.step` (env -> orchestrator), published
/// after every state: what a restarted environment needs to resume at that step without
/// replaying the run ([`crate::snapshot`]).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("CopilotEnvSnapshotFrameV1")]
#[repr(C)]
pub struct SnapshotFrame {
    pub header: FrameHeader,
    /// The grid's random stream position in 32-bit words: low and high 64 bits.
    pub rng_word_pos_lo: u64,
    pub rng_word_pos_hi: u64,
    pub episode: u64,
    pub player_x: i32,
    pub player_y: i32,
    pub target_x: i32,
    pub target_y: i32,
    pub size: i32,
    pub has_invisible: u8,
    pub pad0: [u8; 3],
    pub invisible_x: i32,
    pub invisible_y: i32,
    /// The reward and events of the move that led to this step (as in its state frame).
    pub reward: f32,
    pub events: u32,
}
impl_frame!(SnapshotFrame, FrameKind::Snapshot, Role::Env);

/// The observation of step `header.step` (env -> TD3, blocker): no field for the invisible
/// target, the reward without the invisible-target bonus, and only [`events::OBSERVATION_MASK`].
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("CopilotObservationFrameV1")]
#[repr(C)]
pub struct ObservationFrame {
    pub header: FrameHeader,
    pub player_x: i32,
    pub player_y: i32,
    pub target_x: i32,
    pub target_y: i32,
    pub size: i32,
    pub pad0: u32,
    pub reward: f32,
    pub events: u32,
    pub episode: u64,
}
impl_frame!(ObservationFrame, FrameKind::Observation, Role::Env);

/// The human agent's answer (human -> orchestrator).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("CopilotHumanFrameV1")]
#[repr(C)]
pub struct HumanFrame {
    pub header: FrameHeader,
    pub a_fc: u8,
    pub a_bp: u8,
    pub gives_input: u8,
    /// For metrics only: no scheme reads it.
    pub intent: u8,
    pub p_fc: [f32; 4],
    pub p_bp: [f32; 4],
    /// With an EEG source in front of the human (the online human): the source's time from
    /// the state published to its EEG block published, in ns (saturating). 0: the human
    /// answered the state itself.
    pub source_ns: u32,
}
impl_frame!(HumanFrame, FrameKind::Human, Role::Human);

/// The TD3 role's answer (td3 -> orchestrator).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("CopilotTd3FrameV1")]
#[repr(C)]
pub struct Td3Frame {
    pub header: FrameHeader,
    pub action: u8,
    pub pad0: [u8; 3],
    pub proto: [f32; 4],
    pub pad1: u32,
}
impl_frame!(Td3Frame, FrameKind::Td3, Role::Td3);

/// The blocker's answer (blocker -> orchestrator).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("CopilotBlockerFrameV1")]
#[repr(C)]
pub struct BlockerFrame {
    pub header: FrameHeader,
    pub risk: [f32; 4],
    /// 1 where the blocker vetoes the move (risk at or above its threshold), else 0.
    pub risky: [u8; 4],
    pub pad0: u32,
}
impl_frame!(BlockerFrame, FrameKind::Blocker, Role::Blocker);

/// The decision of step `header.step` (orchestrator -> env).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("CopilotActionFrameV1")]
#[repr(C)]
pub struct ActionFrame {
    pub header: FrameHeader,
    /// Move index 0..=3, or [`HOLD`].
    pub executed: u8,
    pub layer: u8,
    pub authority: u8,
    pub vetoed: u8,
    pub unguarded: u8,
    pub scheme: u8,
    /// Bit `i` set: agent `Role::AGENTS[i]` was missing this step.
    pub missing: u8,
    pub pad0: u8,
    /// Monotonic time at which the environment publishes the next state (0: at once). This is
    /// how the paced mode keeps its schedule.
    pub release_at_ns: u64,
}
impl_frame!(ActionFrame, FrameKind::Action, Role::Orchestrator);

/// Per-step live telemetry (orchestrator -> any monitor, e.g. `copilot top`): running totals,
/// the state of every role process and this step's latency per stage.
///
/// Version 2: the first 128 bytes are version 1's fields at the same offsets; the rest is new.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("CopilotTelemetryFrameV2")]
#[repr(C)]
pub struct TelemetryFrame {
    pub header: FrameHeader,
    pub visible: u64,
    pub invisible: u64,
    pub fails: u64,
    pub blocks: u64,
    pub closer: u64,
    pub halts: u64,
    pub reward: f64,
    /// This step's state-published -> action-received-by-env latency (ns).
    pub e2e_ns: u64,
    /// Deadline misses so far, per agent in `Role::AGENTS` order.
    pub misses: [u32; 3],
    pub pad0: u32,
    /// The steps the run was asked for (the run ends after step `steps_requested - 1`).
    pub steps_requested: u64,
    /// Steps decided with at least one agent's answer missing, so far.
    pub degraded: u64,
    /// The scheme's code (as in [`ActionFrame::scheme`]).
    pub scheme: u8,
    /// Per role process in [`TelemetryFrame::ROLES`] order: a [`role_state`] code.
    pub role_state: [u8; 5],
    pub pad1: [u8; 2],
    /// Restarts so far, per role process in [`TelemetryFrame::ROLES`] order.
    pub restarts: [u32; 5],
    /// Rejected (malformed) frames so far, per role process in [`TelemetryFrame::ROLES`] order.
    pub malformed: [u32; 5],
    /// This step's latency per stage in ns (saturating at `u32::MAX`), in the order of the run
    /// file's latency table (`copilot_runfile::latency::STAGES`); 0: not measured this step
    /// (a measured 0 is sent as 1). All 0 at step 0, which the latency table leaves out too.
    pub stage_ns: [u32; TELEMETRY_STAGES],
    pub pad2: u32,
}

/// The latency stages a [`TelemetryFrame`] carries (`copilot_runfile::latency::STAGES`).
pub const TELEMETRY_STAGES: usize = 15;

/// [`TelemetryFrame::role_state`] codes.
pub mod role_state {
    /// The run has no such process (e.g. no EEG source in front of a replayed human).
    pub const ABSENT: u8 = 0;
    /// Its process is running.
    pub const ALIVE: u8 = 1;
    /// Its process is dead: being restarted, or given up on.
    pub const DOWN: u8 = 2;
    /// Its process is stopped (SIGSTOP) and missed its deadline.
    pub const STOPPED: u8 = 3;
}

impl TelemetryFrame {
    /// The order of the per-role arrays.
    pub const ROLES: [Role; 5] = Role::PROCESSES;

    /// A frame of step `step` with every count, code and latency zero.
    pub fn new(run_id: u64, step: u64) -> TelemetryFrame {
        TelemetryFrame {
            header: FrameHeader::new(Role::Orchestrator, FrameKind::Telemetry, run_id, step),
            visible: 0,
            invisible: 0,
            fails: 0,
            blocks: 0,
            closer: 0,
            halts: 0,
            reward: 0.0,
            e2e_ns: 0,
            misses: [0; 3],
            pad0: 0,
            steps_requested: 0,
            degraded: 0,
            scheme: 0,
            role_state: [role_state::ABSENT; 5],
            pad1: [0; 2],
            restarts: [0; 5],
            malformed: [0; 5],
            stage_ns: [0; TELEMETRY_STAGES],
            pad2: 0,
        }
    }

    /// Check a received frame: header (run, sender), a finite reward, known role states.
    pub fn check(&self, run_id: u64) -> Result<(), FrameError> {
        self.header
            .check(run_id, Role::Orchestrator, FrameKind::Telemetry)?;
        if !self.reward.is_finite() {
            return Err(FrameError::NotFinite);
        }
        if self.role_state.iter().any(|s| *s > role_state::STOPPED) {
            return Err(FrameError::BadCode);
        }
        Ok(())
    }
}
impl_frame!(TelemetryFrame, FrameKind::Telemetry, Role::Orchestrator);

fn move_code(m: Move) -> u8 {
    m as u8
}

fn to_move(c: u8) -> Result<Move, FrameError> {
    Move::from_index(usize::from(c)).ok_or(FrameError::MoveOutOfRange)
}

impl StateFrame {
    pub fn new(
        run_id: u64,
        step: u64,
        s: &FullState,
        reward: f32,
        events: u32,
        episode: u64,
    ) -> StateFrame {
        let inv = s.invisible.unwrap_or(Pos::new(0, 0));
        StateFrame {
            header: FrameHeader::new(Role::Env, FrameKind::State, run_id, step),
            player_x: s.obs.player.x,
            player_y: s.obs.player.y,
            target_x: s.obs.target.x,
            target_y: s.obs.target.y,
            size: s.obs.size,
            has_invisible: u8::from(s.invisible.is_some()),
            pad0: [0; 3],
            invisible_x: inv.x,
            invisible_y: inv.y,
            reward,
            events,
            episode,
        }
    }

    pub fn full_state(&self, run_id: u64) -> Result<FullState, FrameError> {
        self.header.check(run_id, Role::Env, FrameKind::State)?;
        let invisible = check_world(&World {
            size: self.size,
            player: (self.player_x, self.player_y),
            target: (self.target_x, self.target_y),
            has_invisible: self.has_invisible,
            invisible: (self.invisible_x, self.invisible_y),
            reward: self.reward,
            events: self.events,
        })?;
        Ok(FullState {
            obs: Observation {
                player: Pos::new(self.player_x, self.player_y),
                target: Pos::new(self.target_x, self.target_y),
                size: self.size,
            },
            invisible,
        })
    }
}

/// The world fields a state and a snapshot frame share, as received.
struct World {
    size: i32,
    player: (i32, i32),
    target: (i32, i32),
    has_invisible: u8,
    invisible: (i32, i32),
    reward: f32,
    events: u32,
}

/// Check a received world (cells inside the grid, a 0/1 flag, a finite reward, known event
/// bits); returns the invisible target.
fn check_world(w: &World) -> Result<Option<Pos>, FrameError> {
    let mut cells = vec![w.player, w.target];
    let invisible = match w.has_invisible {
        0 => None,
        1 => {
            cells.push(w.invisible);
            Some(Pos::new(w.invisible.0, w.invisible.1))
        }
        _ => return Err(FrameError::BadCode),
    };
    check_geometry(w.size, &cells)?;
    if !w.reward.is_finite() {
        return Err(FrameError::NotFinite);
    }
    if w.events & !events::ALL != 0 {
        return Err(FrameError::BadCode);
    }
    Ok(invisible)
}

impl SnapshotFrame {
    pub fn new(run_id: u64, s: &crate::snapshot::EnvSnapshot, size: i32) -> SnapshotFrame {
        let inv = s.invisible.unwrap_or(Pos::new(0, 0));
        SnapshotFrame {
            header: FrameHeader::new(Role::Env, FrameKind::Snapshot, run_id, s.step),
            rng_word_pos_lo: s.rng_word_pos as u64,
            rng_word_pos_hi: (s.rng_word_pos >> 64) as u64,
            episode: s.episode,
            player_x: s.player.x,
            player_y: s.player.y,
            target_x: s.target.x,
            target_y: s.target.y,
            size,
            has_invisible: u8::from(s.invisible.is_some()),
            pad0: [0; 3],
            invisible_x: inv.x,
            invisible_y: inv.y,
            reward: s.reward,
            events: s.events,
        }
    }

    /// The snapshot, checked like a state frame (cells inside the grid, finite reward, known
    /// event bits).
    pub fn snapshot(&self, run_id: u64) -> Result<crate::snapshot::EnvSnapshot, FrameError> {
        self.header.check(run_id, Role::Env, FrameKind::Snapshot)?;
        let invisible = check_world(&World {
            size: self.size,
            player: (self.player_x, self.player_y),
            target: (self.target_x, self.target_y),
            has_invisible: self.has_invisible,
            invisible: (self.invisible_x, self.invisible_y),
            reward: self.reward,
            events: self.events,
        })?;
        Ok(crate::snapshot::EnvSnapshot {
            step: self.header.step,
            rng_word_pos: u128::from(self.rng_word_pos_lo)
                | (u128::from(self.rng_word_pos_hi) << 64),
            player: Pos::new(self.player_x, self.player_y),
            target: Pos::new(self.target_x, self.target_y),
            invisible,
            episode: self.episode,
            reward: self.reward,
            events: self.events,
        })
    }
}

impl ObservationFrame {
    pub fn new(
        run_id: u64,
        step: u64,
        o: &Observation,
        reward: f32,
        events: u32,
        episode: u64,
    ) -> Self {
        ObservationFrame {
            header: FrameHeader::new(Role::Env, FrameKind::Observation, run_id, step),
            player_x: o.player.x,
            player_y: o.player.y,
            target_x: o.target.x,
            target_y: o.target.y,
            size: o.size,
            pad0: 0,
            reward,
            events: events & events::OBSERVATION_MASK,
            episode,
        }
    }

    pub fn observation(&self, run_id: u64) -> Result<Observation, FrameError> {
        self.header
            .check(run_id, Role::Env, FrameKind::Observation)?;
        check_geometry(
            self.size,
            &[
                (self.player_x, self.player_y),
                (self.target_x, self.target_y),
            ],
        )?;
        if !self.reward.is_finite() {
            return Err(FrameError::NotFinite);
        }
        Ok(Observation {
            player: Pos::new(self.player_x, self.player_y),
            target: Pos::new(self.target_x, self.target_y),
            size: self.size,
        })
    }
}

impl HumanFrame {
    pub fn new(run_id: u64, step: u64, h: &HumanOutput) -> HumanFrame {
        HumanFrame {
            header: FrameHeader::new(Role::Human, FrameKind::Human, run_id, step),
            a_fc: move_code(h.a_fc),
            a_bp: move_code(h.a_bp),
            gives_input: u8::from(h.gives_input),
            intent: move_code(h.intent),
            p_fc: h.p_fc,
            p_bp: h.p_bp,
            source_ns: 0,
        }
    }

    pub fn output(&self, run_id: u64) -> Result<HumanOutput, FrameError> {
        self.header.check(run_id, Role::Human, FrameKind::Human)?;
        check_posterior(&self.p_fc)?;
        check_posterior(&self.p_bp)?;
        let gives_input = match self.gives_input {
            0 => false,
            1 => true,
            _ => return Err(FrameError::BadCode),
        };
        Ok(HumanOutput {
            a_fc: to_move(self.a_fc)?,
            a_bp: to_move(self.a_bp)?,
            p_fc: self.p_fc,
            p_bp: self.p_bp,
            gives_input,
            intent: to_move(self.intent)?,
        })
    }
}

impl Td3Frame {
    pub fn new(run_id: u64, step: u64, m: &MachineOutput) -> Td3Frame {
        Td3Frame {
            header: FrameHeader::new(Role::Td3, FrameKind::Td3, run_id, step),
            action: move_code(m.action),
            pad0: [0; 3],
            proto: m.proto,
            pad1: 0,
        }
    }

    pub fn output(&self, run_id: u64) -> Result<MachineOutput, FrameError> {
        self.header.check(run_id, Role::Td3, FrameKind::Td3)?;
        check_proto(&self.proto)?;
        Ok(MachineOutput {
            action: to_move(self.action)?,
            proto: self.proto,
        })
    }
}

impl BlockerFrame {
    pub fn new(run_id: u64, step: u64, b: &BlockerOutput) -> BlockerFrame {
        BlockerFrame {
            header: FrameHeader::new(Role::Blocker, FrameKind::Blocker, run_id, step),
            risk: b.risk,
            risky: b.risky.map(u8::from),
            pad0: 0,
        }
    }

    pub fn output(&self, run_id: u64) -> Result<BlockerOutput, FrameError> {
        self.header
            .check(run_id, Role::Blocker, FrameKind::Blocker)?;
        check_risk(&self.risk)?;
        if self.risky.iter().any(|v| *v > 1) {
            return Err(FrameError::BadRisk);
        }
        Ok(BlockerOutput {
            risk: self.risk,
            risky: self.risky.map(|v| v == 1),
        })
    }
}

impl ActionFrame {
    /// The executed move (`None`: hold still).
    pub fn executed(&self, run_id: u64) -> Result<Option<Move>, FrameError> {
        self.header
            .check(run_id, Role::Orchestrator, FrameKind::Action)?;
        if self.executed == HOLD {
            Ok(None)
        } else {
            to_move(self.executed).map(Some)
        }
    }

    pub fn encode_move(m: Option<Move>) -> u8 {
        m.map_or(HOLD, move_code)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use iceoryx2::prelude::ZeroCopySend;
    use std::mem::size_of;

    #[test]
    fn roles_parse_by_name_and_an_unknown_one_is_said() {
        for r in Role::ALL {
            assert_eq!(r.name().parse::<Role>(), Ok(r));
        }
        let e = "pilot".parse::<Role>().unwrap_err();
        assert_eq!(e, UnknownRole("pilot".into()));
        assert_eq!(
            e.to_string(),
            "unknown role 'pilot': expected env, human, td3, blocker, orchestrator or eeg"
        );
    }

    #[test]
    fn sizes_are_fixed_and_multiple_of_eight() {
        assert_eq!(size_of::<FrameHeader>(), 48);
        assert_eq!(size_of::<StateFrame>(), 96);
        assert_eq!(size_of::<ObservationFrame>(), 88);
        assert_eq!(size_of::<HumanFrame>(), 88);
        assert_eq!(size_of::<Td3Frame>(), 72);
        assert_eq!(size_of::<BlockerFrame>(), 72);
        assert_eq!(size_of::<ActionFrame>(), 64);
        assert_eq!(size_of::<TelemetryFrame>(), 256);
        assert_eq!(size_of::<SnapshotFrame>(), 112);
    }

    #[test]
    fn a_snapshot_round_trips_and_a_bad_one_is_rejected() {
        let snap = crate::snapshot::EnvSnapshot {
            step: 77,
            rng_word_pos: (3u128 << 64) | 9,
            player: Pos::new(1, 2),
            target: Pos::new(15, 0),
            invisible: Some(Pos::new(4, 4)),
            episode: 5,
            reward: -0.5,
            events: events::CLOSER | events::INVISIBLE_SPAWNED,
        };
        let f = SnapshotFrame::new(42, &snap, 16);
        assert_eq!(f.header.step, 77);
        assert_eq!(f.snapshot(42), Ok(snap));
        assert_eq!(f.snapshot(43), Err(FrameError::WrongRun));
        let mut bad = f;
        bad.has_invisible = 2;
        assert_eq!(bad.snapshot(42), Err(FrameError::BadCode));
        let mut out = f;
        out.player_x = 16;
        assert_eq!(out.snapshot(42), Err(FrameError::BadGeometry));
        let mut nan = f;
        nan.reward = f32::NAN;
        assert_eq!(nan.snapshot(42), Err(FrameError::NotFinite));
    }

    #[test]
    fn type_names_are_versioned() {
        // SAFETY: type_name is a plain accessor generated by the derive.
        let names = unsafe {
            [
                StateFrame::type_name(),
                ObservationFrame::type_name(),
                HumanFrame::type_name(),
                Td3Frame::type_name(),
                BlockerFrame::type_name(),
                ActionFrame::type_name(),
            ]
        };
        for n in names {
            assert!(n.starts_with("Copilot") && n.ends_with("FrameV1"), "{n}");
        }
        // SAFETY: as above.
        let telemetry = unsafe { TelemetryFrame::type_name() };
        assert_eq!(telemetry, "CopilotTelemetryFrameV2");
    }

    #[test]
    fn a_telemetry_frame_is_checked() {
        let f = TelemetryFrame::new(9, 4);
        assert_eq!(f.check(9), Ok(()));
        assert_eq!(f.check(10), Err(FrameError::WrongRun));
        let mut bad = f;
        bad.role_state[1] = 4;
        assert_eq!(bad.check(9), Err(FrameError::BadCode));
        let mut bad = f;
        bad.reward = f64::INFINITY;
        assert_eq!(bad.check(9), Err(FrameError::NotFinite));
        let mut bad = f;
        bad.header.role = Role::Env as u8;
        assert_eq!(bad.check(9), Err(FrameError::WrongSender));
        assert_eq!(TelemetryFrame::ROLES[0], Role::Env);
    }

    fn human() -> HumanOutput {
        HumanOutput {
            a_fc: Move::Up,
            a_bp: Move::Down,
            p_fc: [0.1, 0.1, 0.7, 0.1],
            p_bp: [0.1, 0.1, 0.2, 0.6],
            gives_input: true,
            intent: Move::Up,
        }
    }

    #[test]
    fn round_trips_and_rejections() {
        let h = human();
        let f = HumanFrame::new(7, 3, &h);
        assert_eq!(f.output(7), Ok(h));
        assert_eq!(f.output(8), Err(FrameError::WrongRun));
        let mut bad = f;
        bad.p_fc[0] = f32::NAN;
        assert_eq!(bad.output(7), Err(FrameError::NotFinite));
        let mut bad = f;
        bad.p_bp = [0.5, 0.5, 0.5, 0.0];
        assert_eq!(bad.output(7), Err(FrameError::BadPosterior));
        let mut bad = f;
        bad.a_fc = 4;
        assert_eq!(bad.output(7), Err(FrameError::MoveOutOfRange));
        let mut bad = f;
        bad.header.version = 2;
        assert_eq!(bad.output(7), Err(FrameError::WrongVersion));
        let mut bad = f;
        bad.header.magic = 0;
        assert_eq!(bad.output(7), Err(FrameError::BadMagic));

        let m = MachineOutput {
            action: Move::Left,
            proto: [0.3, -0.2, 0.0, 0.1],
        };
        assert_eq!(Td3Frame::new(1, 0, &m).output(1), Ok(m));
        // A proto-action beyond any policy's range is corruption (the run file reader applies
        // the same rule); the limit itself still passes.
        let mut huge = Td3Frame::new(1, 0, &m);
        huge.proto[2] = 1.2e24;
        assert_eq!(huge.output(1), Err(FrameError::ProtoOutOfRange));
        assert_eq!(
            crate::validate::Reason::from(FrameError::ProtoOutOfRange),
            crate::validate::Reason::OutOfRange
        );
        huge.proto[2] = -crate::validate::PROTO_LIMIT;
        assert!(huge.output(1).is_ok());
        huge.proto[2] = f32::NAN;
        assert_eq!(huge.output(1), Err(FrameError::NotFinite));
        let b = BlockerOutput::from_risk([0.9, 0.0, 0.2, 0.5], 0.5);
        assert_eq!(BlockerFrame::new(1, 0, &b).output(1), Ok(b));
        let mut wrong = BlockerFrame::new(1, 0, &b);
        wrong.header.role = Role::Td3 as u8;
        assert_eq!(wrong.output(1), Err(FrameError::WrongSender));

        let s = FullState {
            obs: Observation {
                player: Pos::new(1, 2),
                target: Pos::new(3, 4),
                size: 16,
            },
            invisible: Some(Pos::new(5, 6)),
        };
        let all = events::CLOSER | events::INVISIBLE_HIT | events::INVISIBLE_SPAWNED;
        let sf = StateFrame::new(1, 9, &s, 10.5, all, 2);
        assert_eq!(sf.full_state(1), Ok(s));
        let of = ObservationFrame::new(1, 9, &s.obs, 0.5, all, 2);
        assert_eq!(of.observation(1), Ok(s.obs));
        assert_eq!(of.events, events::CLOSER);
        let mut off = sf;
        off.player_x = 16;
        assert_eq!(off.full_state(1), Err(FrameError::BadGeometry));
    }
}
