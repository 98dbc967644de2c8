//! Format 7's step rows: every field of a chunk's rows as columns (bits.rs), each value stored as
//! its difference from a prediction the reader makes too, so what is left is mostly zeros and
//! jitter. The predictions (docs/PROTOCOL.md, "The run file", lists them exactly):
//!
//! - the state from the previous row (the player moved by the executed move), the decision from
//!   the last one taken on the same discrete inputs (the decoders' moves, TD3's, the blocker's
//!   flags: the tree is a function of little more; not `decide` itself, so that what a file
//!   means does not change with the tree's code), the human's intent from the state (the
//!   replayed human's rule, copied here for the same reason);
//! - values seen before: the human's answer (decoders and posteriors) from a dictionary of the
//!   answers seen with the same intent (the replayed human repeats calibration trials), TD3's
//!   and the blocker's answers from the last answer to the same observation (they are functions
//!   of it), the reward and step events from a dictionary;
//! - floats that are new: the XOR of their bits with the previous row's (TD3, blocker), or with
//!   `1 - (p0 + p1 + p2)` for a posterior's last entry;
//! - timestamps: each as its distance from an earlier stamp ([`REFS`]), less the chunk's median
//!   of that distance.
//!
//! The dictionaries and the previous row carry over from chunk to chunk ([`Context`]): a chunk
//! decodes after the ones before it, as the reader reads them (it stops at the first damaged
//! one anyway).

use super::bits::{unzigzag, zigzag, BitReader, BitWriter, Short};
use super::times::{fields, times, FIELDS};
use super::{StepRow, StepTimes};
use copilot_core::decision_tree::Authority;
use copilot_core::decision_tree::{Decision, Layer, StepInputs};
use copilot_core::evaluator::StepRecord;
use copilot_env::StepInfo;
use copilot_protocol::agent::{BlockerOutput, HumanOutput, MachineOutput};
use copilot_protocol::geometry::{FullState, Move, Observation, Pos};
use std::collections::HashMap as StdMap;
use std::hash::{BuildHasherDefault, Hash, Hasher};

/// A multiply-rotate hash (FxHash's): SipHash's resistance to chosen keys is not needed for
/// keys of at most 2^16 (decisions) or a bounded dictionary, and it cost a third of coding.
#[derive(Default, Clone, Copy)]
struct Fx(u64);

impl Fx {
    fn add(&mut self, v: u64) {
        self.0 = (self.0.rotate_left(5) ^ v).wrapping_mul(0x517c_c1b7_2722_0a95);
    }
}

impl Hasher for Fx {
    fn write(&mut self, bytes: &[u8]) {
        for c in bytes.chunks(8) {
            let mut b = [0u8; 8];
            b[..c.len()].copy_from_slice(c);
            self.add(u64::from_le_bytes(b));
        }
    }
    fn write_u8(&mut self, v: u8) {
        self.add(u64::from(v));
    }
    fn write_u32(&mut self, v: u32) {
        self.add(u64::from(v));
    }
    fn write_u64(&mut self, v: u64) {
        self.add(v);
    }
    fn write_i32(&mut self, v: i32) {
        self.add(u64::from(v as u32));
    }
    fn write_usize(&mut self, v: usize) {
        self.add(v as u64);
    }
    fn finish(&self) -> u64 {
        self.0
    }
}

type HashMap<K, V> = StdMap<K, V, BuildHasherDefault<Fx>>;

/// A dictionary that reaches this many entries starts again empty (both sides at the same
/// row): an online human's posteriors never repeat, and must not grow it without bound.
const DICT_CAP: usize = 1 << 14;
/// Likewise the observations whose TD3 and blocker answers are remembered.
const SEEN_CAP: usize = 1 << 16;

/// Values seen, by first sight: the writer finds a value's index, the reader the value.
struct Dict<K> {
    index: HashMap<K, u64>,
    values: Vec<K>,
}

impl<K: Copy + Eq + Hash> Dict<K> {
    fn new() -> Dict<K> {
        Dict {
            index: HashMap::with_capacity_and_hasher(1024, Default::default()),
            values: Vec::new(),
        }
    }

    fn make_room(&mut self) {
        if self.values.len() >= DICT_CAP {
            self.index.clear();
            self.values.clear();
        }
    }

    /// 1 + the value's index, or 0 when it is new (and then added).
    fn code(&mut self, k: K) -> u64 {
        if let Some(i) = self.index.get(&k) {
            return i + 1;
        }
        self.make_room();
        self.index.insert(k, self.values.len() as u64);
        self.values.push(k);
        0
    }

    /// The value with code `c` (not 0).
    fn get(&self, c: u64) -> Option<K> {
        let i = usize::try_from(c.checked_sub(1)?).ok()?;
        self.values.get(i).copied()
    }

    /// The reader's side of a new value.
    fn add(&mut self, k: K) {
        self.make_room();
        self.values.push(k);
    }
}

/// The human's answer but intent and gives_input (predicted / coded apart): floats as bits.
type HumanKey = (u8, u8, [u32; 4], [u32; 4]);
/// Reward bits and the six step-event flags.
type InfoKey = (u32, u8);
type ObsKey = [i32; 5];

/// What both sides remember between rows and chunks.
pub(super) struct Context {
    prev: Option<StepRow>,
    /// The last invisible target's cell.
    invisible: Pos,
    human: [Dict<HumanKey>; 4],
    info: Dict<InfoKey>,
    seen: Seen,
    /// The last decision taken on each [`decision_key`].
    decisions: HashMap<u32, Decision>,
    cols: Vec<Vec<u64>>,
    lens: Vec<u64>,
}

impl Context {
    pub(super) fn new() -> Context {
        Context {
            // Sized for a run's usual spread: no rehashing while the first chunks are read.
            decisions: HashMap::with_capacity_and_hasher(256, Default::default()),
            prev: None,
            invisible: Pos::new(0, 0),
            human: [Dict::new(), Dict::new(), Dict::new(), Dict::new()],
            info: Dict::new(),
            seen: HashMap::with_capacity_and_hasher(4096, Default::default()),
            cols: vec![Vec::new(); N_COLS],
            lens: Vec::new(),
        }
    }
}

/// What the tree decides on, but the floats: roles present, the decoders' moves, the fused
/// posterior's move, TD3's move, the blocker's flags, whether the human gives input.
fn decision_key(inp: &StepInputs) -> u32 {
    let mut k = u32::from(inp.human.is_some())
        | u32::from(inp.td3.is_some()) << 1
        | u32::from(inp.blocker.is_some()) << 2;
    if let Some(h) = &inp.human {
        let fused: [f32; 4] = std::array::from_fn(|i| 0.5 * (h.p_fc[i] + h.p_bp[i]));
        k |= (h.a_fc as u32) << 3
            | (h.a_bp as u32) << 5
            | argmax(&fused) << 7
            | u32::from(h.gives_input) << 9;
    }
    if let Some(t) = &inp.td3 {
        k |= (t.action as u32) << 10;
    }
    if let Some(b) = &inp.blocker {
        for (i, r) in b.risky.iter().enumerate() {
            k |= u32::from(*r) << (12 + i);
        }
    }
    k
}

fn remember_decision(m: &mut HashMap<u32, Decision>, k: u32, d: Decision) {
    // At most 2^16 keys: no cap needed.
    m.insert(k, d);
}

type Seen = HashMap<ObsKey, (Option<MachineOutput>, Option<BlockerOutput>)>;

/// The answers to remember for `obs` (a missing one keeps what was there).
fn remember(
    seen: &mut Seen,
    obs: &Observation,
    td3: Option<MachineOutput>,
    b: Option<BlockerOutput>,
) {
    let key = obs_key(obs);
    if !seen.contains_key(&key) && seen.len() >= SEEN_CAP {
        seen.clear();
    }
    let e = seen.entry(key).or_insert((None, None));
    if td3.is_some() {
        e.0 = td3;
    }
    if b.is_some() {
        e.1 = b;
    }
}

fn obs_key(o: &Observation) -> ObsKey {
    [o.player.x, o.player.y, o.target.x, o.target.y, o.size]
}

// The columns, in the order they are written (count: which rows have one).
const PRESENT: usize = 0; // all rows: 7 ^ (bit 0 human, 1 td3, 2 blocker present)
const STEP: usize = 1; // all: zigzag(step - (prev step + 1))
const SIZE: usize = 2; // all: zigzag(size - prev size)
const PX: usize = 3; // all: zigzag(player - predicted), x then y
const PY: usize = 4;
const TX: usize = 5; // all: zigzag(target - prev target)
const TY: usize = 6;
const INV: usize = 7; // all: invisible target present
const DEC: usize = 8; // all: 0 the decision remembered for the row's inputs, 1 it is coded
const INFO: usize = 9; // all: info dictionary code
const FLAGS: usize = 10; // all: missed | malformed << 8
const TMASK: usize = 11; // all: timestamp presence mask ^ previous row's
const INV_X: usize = 12; // invisible rows: zigzag(cell - last invisible cell)
const INV_Y: usize = 13;
const DEC_EXEC: usize = 14; // coded decisions: executed (0 none, 1 + move)
const DEC_LAYER: usize = 15;
const DEC_AUTH: usize = 16;
const DEC_BITS: usize = 17; // vetoed | unguarded << 1
const INFO_REWARD: usize = 18; // new info: reward bits
const INFO_BITS: usize = 19; // new info: the six flags
const H_INTENT: usize = 20; // human rows: (intent - predicted) mod 4
const H_GIVES: usize = 21; // human rows: gives_input
const H_CODE: usize = 22; // human rows: code in the intent's dictionary
const T_HIT: usize = 23; // td3 rows: 1 the observation's remembered answer
const B_HIT: usize = 24; // blocker rows: likewise
const TIME: usize = 25; // 20 columns: timestamps present in the row (below)
const H_AFC: usize = TIME + FIELDS; // new human answers: a_fc, a_bp
const H_ABP: usize = H_AFC + 1;
const H_P: usize = H_ABP + 1; // 8 xor columns: p_fc then p_bp (bits, the last ^ prediction)
const T_ACT: usize = H_P + 8; // new td3 answers: action
const T_P: usize = T_ACT + 1; // 4 xor columns: proto ^ previous row's
const B_R: usize = T_P + 4; // new blocker answers: 4 xor columns: risk ^ previous row's
const B_RISKY: usize = B_R + 4; // risky bits
const N_COLS: usize = B_RISKY + 1;

/// Columns whose values are xor-coded.
fn is_xor(c: usize) -> bool {
    (H_P..H_P + 8).contains(&c) || (T_P..T_P + 4).contains(&c) || (B_R..B_R + 4).contains(&c)
}

#[derive(Clone, Copy)]
enum Ref {
    /// Stored as is (durations).
    Zero,
    /// The previous row's `next_state_sent` (this row's state), else its `state_sent`.
    Prev,
    /// An earlier field of the row.
    Field(usize),
    /// The latest of earlier fields of the row (the action follows every answer).
    Latest([usize; 3]),
}

/// Fields in coding order and what each is stored relative to; a reference that is 0 falls
/// back to the row's `state_sent`.
const REFS: [Ref; FIELDS] = [
    Ref::Prev,                 // 0 state_sent
    Ref::Field(0),             // 1 scheduled
    Ref::Field(0),             // 2 state_in
    Ref::Field(0),             // 3 agent_input_sent[human] (the state)
    Ref::Field(3),             // 4 agent_input_sent[td3] (the observation)
    Ref::Field(4),             // 5 agent_input_sent[blocker] (the same observation)
    Ref::Field(3),             // 6 agent_recv[human]
    Ref::Field(2),             // 7 agent_recv[td3]
    Ref::Field(3),             // 8 agent_recv[blocker]
    Ref::Field(6),             // 9 agent_sent[human]
    Ref::Field(7),             // 10 agent_sent[td3]
    Ref::Field(8),             // 11 agent_sent[blocker]
    Ref::Field(2),             // 12 agent_in[human]
    Ref::Field(2),             // 13 agent_in[td3]
    Ref::Field(13),            // 14 agent_in[blocker]
    Ref::Latest([12, 13, 14]), // 15 action_sent
    Ref::Field(15),            // 16 env_recv
    Ref::Field(16),            // 17 next_state_sent
    Ref::Zero,                 // 18 decide_ns
    Ref::Zero,                 // 19 human_source_ns
];

fn mask(v: &[u64; FIELDS]) -> u64 {
    v.iter()
        .enumerate()
        .fold(0, |m, (f, x)| if *x != 0 { m | 1 << f } else { m })
}

/// Field `f`'s reference in a row whose earlier fields are `row`.
fn reference(row: &[u64; FIELDS], prev: Option<&StepTimes>, f: usize) -> u64 {
    let or_anchor = |v: u64| if v != 0 { v } else { row[0] };
    match REFS[f] {
        Ref::Zero => 0,
        Ref::Prev => match prev {
            Some(p) if p.next_state_sent != 0 => p.next_state_sent,
            Some(p) => p.state_sent,
            None => 0,
        },
        Ref::Field(j) => or_anchor(row[j]),
        Ref::Latest(js) => or_anchor(js.iter().map(|&j| row[j]).max().unwrap_or(0)),
    }
}

/// Where the player is expected: the previous row's player moved by its executed move.
fn predicted_player(prev: Option<&StepRecord>) -> Pos {
    match prev {
        Some(p) => {
            let at = p.state.obs.player;
            match p.decision.executed {
                // Checked: the codec runs before the reader's validation, on any values.
                Some(m) if !p.info.fail => {
                    let (dx, dy) = delta(m);
                    match (at.x.checked_add(dx), at.y.checked_add(dy)) {
                        (Some(x), Some(y)) => Pos::new(x, y),
                        _ => at,
                    }
                }
                _ => at,
            }
        }
        None => Pos::new(0, 0),
    }
}

// The predictions are the format's own code, not the crates' functions they mirror: what a
// file decodes to must not change when those change.

/// A move's cell offset (x right, y down).
fn delta(m: Move) -> (i32, i32) {
    match m {
        Move::Left => (-1, 0),
        Move::Right => (1, 0),
        Move::Up => (0, -1),
        Move::Down => (0, 1),
    }
}

/// The replayed human's intent in `state` (`copilot_human::replay::intent`: the shortest-path
/// move to the invisible target if present, else the visible one, the larger axis first, x on
/// ties, Left when there), for cells a grid can hold (any other: Left).
fn intent_of(state: &FullState) -> u8 {
    let a = state.obs.player;
    let b = state.invisible.unwrap_or(state.obs.target);
    let small = |p: Pos| p.x.unsigned_abs() < 1 << 30 && p.y.unsigned_abs() < 1 << 30;
    if !(small(a) && small(b)) {
        return Move::Left as u8;
    }
    let (dx, dy) = (b.x - a.x, b.y - a.y);
    let m = if dx == 0 && dy == 0 {
        Move::Left
    } else if dx.abs() >= dy.abs() {
        if dx > 0 {
            Move::Right
        } else {
            Move::Left
        }
    } else if dy > 0 {
        Move::Down
    } else {
        Move::Up
    };
    m as u8
}

/// The index of the largest of `v`, the first on ties; NaN never wins.
fn argmax(v: &[f32; 4]) -> u32 {
    let mut best = 0;
    for i in 1..4 {
        if v[i] > v[best] || v[best].is_nan() {
            best = i;
        }
    }
    best as u32
}

fn sub32(a: i32, b: i32) -> u64 {
    zigzag(i64::from(a) - i64::from(b))
}

fn add32(b: i32, z: u64) -> Result<i32, Short> {
    i32::try_from(i64::from(b).checked_add(unzigzag(z)).ok_or(BAD)?).map_err(|_| BAD)
}

const BAD: Short = "a step column holds a value no row has";

fn info_bits(i: &StepInfo) -> u8 {
    [
        i.closer,
        i.away,
        i.visible_hit,
        i.invisible_hit,
        i.fail,
        i.invisible_spawned,
    ]
    .iter()
    .enumerate()
    .fold(0, |m, (k, b)| m | (u8::from(*b) << k))
}

fn info_of(reward: u32, b: u8) -> StepInfo {
    let bit = |k: u32| b & (1 << k) != 0;
    StepInfo {
        reward: f32::from_bits(reward),
        closer: bit(0),
        away: bit(1),
        visible_hit: bit(2),
        invisible_hit: bit(3),
        fail: bit(4),
        invisible_spawned: bit(5),
    }
}

fn exec_code(e: Option<Move>) -> u64 {
    e.map_or(0, |m| m as u64 + 1)
}

fn move_of(v: u64) -> Result<Move, Short> {
    usize::try_from(v)
        .ok()
        .and_then(Move::from_index)
        .ok_or(BAD)
}

/// The bits of a posterior's last entry predicted from the other three.
fn last_posterior(p: &[u32; 4]) -> u32 {
    let s = f32::from_bits(p[0]) + f32::from_bits(p[1]) + f32::from_bits(p[2]);
    (1.0f32 - s).to_bits()
}

/// Equal to the bit (not float comparison: -0.0 is not 0.0 here, NaN is NaN).
fn same_machine(a: &MachineOutput, b: &MachineOutput) -> bool {
    a.action == b.action && bits4(&a.proto) == bits4(&b.proto)
}

fn same_blocker(a: &BlockerOutput, b: &BlockerOutput) -> bool {
    a.risky == b.risky && bits4(&a.risk) == bits4(&b.risk)
}

fn bits4(v: &[f32; 4]) -> [u32; 4] {
    v.map(f32::to_bits)
}

fn floats4(v: &[u32; 4]) -> [f32; 4] {
    v.map(f32::from_bits)
}

/// Appends the columns of `rows` to `w`, advancing `cx` past them.
pub(super) fn encode(rows: &[StepRow], cx: &mut Context, w: &mut BitWriter) {
    if rows.is_empty() {
        return;
    }
    for c in &mut cx.cols {
        c.clear();
    }
    let mut prev_mask = cx.prev.as_ref().map_or(0, |p| mask(&fields(&p.times)));
    for (i, row) in rows.iter().enumerate() {
        let r = &row.record;
        // The row before: the chunk's, or the last of the chunks before.
        let prev = if i == 0 {
            cx.prev.as_ref()
        } else {
            rows.get(i - 1)
        };
        let prev_rec = prev.map(|p| &p.record);
        let cols = &mut cx.cols;
        let inp = &r.inputs;
        let present = u64::from(inp.human.is_some())
            | u64::from(inp.td3.is_some()) << 1
            | u64::from(inp.blocker.is_some()) << 2;
        cols[PRESENT].push(present ^ 7);
        let prev_step = prev_rec.map_or(0, |p| p.step.wrapping_add(1));
        cols[STEP].push(zigzag(r.step.wrapping_sub(prev_step) as i64));
        let o = &r.state.obs;
        cols[SIZE].push(sub32(o.size, prev_rec.map_or(0, |p| p.state.obs.size)));
        let pp = predicted_player(prev_rec);
        cols[PX].push(sub32(o.player.x, pp.x));
        cols[PY].push(sub32(o.player.y, pp.y));
        let pt = prev_rec.map_or(Pos::new(0, 0), |p| p.state.obs.target);
        cols[TX].push(sub32(o.target.x, pt.x));
        cols[TY].push(sub32(o.target.y, pt.y));
        cols[INV].push(u64::from(r.state.invisible.is_some()));
        if let Some(v) = r.state.invisible {
            cols[INV_X].push(sub32(v.x, cx.invisible.x));
            cols[INV_Y].push(sub32(v.y, cx.invisible.y));
            cx.invisible = v;
        }
        let d = &r.decision;
        let dkey = decision_key(inp);
        if cx.decisions.get(&dkey) == Some(d) {
            cols[DEC].push(0);
        } else {
            remember_decision(&mut cx.decisions, dkey, *d);
            cols[DEC].push(1);
            cols[DEC_EXEC].push(exec_code(d.executed));
            cols[DEC_LAYER].push(d.layer as u64);
            cols[DEC_AUTH].push(d.authority as u64);
            cols[DEC_BITS].push(u64::from(d.vetoed) | u64::from(d.unguarded) << 1);
        }
        let key = (r.info.reward.to_bits(), info_bits(&r.info));
        let c = cx.info.code(key);
        cols[INFO].push(c);
        if c == 0 {
            cols[INFO_REWARD].push(u64::from(key.0));
            cols[INFO_BITS].push(u64::from(key.1));
        }
        cols[FLAGS].push(u64::from(row.missed) | u64::from(row.malformed) << 8);
        if let Some(h) = &inp.human {
            let intent = h.intent as u8;
            cols[H_INTENT].push(u64::from(intent.wrapping_sub(intent_of(&r.state)) & 3));
            cols[H_GIVES].push(u64::from(h.gives_input));
            let key: HumanKey = (h.a_fc as u8, h.a_bp as u8, bits4(&h.p_fc), bits4(&h.p_bp));
            let c = cx.human[usize::from(intent)].code(key);
            cols[H_CODE].push(c);
            if c == 0 {
                cols[H_AFC].push(u64::from(key.0));
                cols[H_ABP].push(u64::from(key.1));
                for (k, p) in [key.2, key.3].iter().enumerate() {
                    for j in 0..3 {
                        cols[H_P + 4 * k + j].push(u64::from(p[j]));
                    }
                    cols[H_P + 4 * k + 3].push(u64::from(p[3] ^ last_posterior(p)));
                }
            }
        }
        let seen = match (inp.td3, inp.blocker) {
            (None, None) => (None, None),
            _ => cx.seen.get(&obs_key(o)).copied().unwrap_or((None, None)),
        };
        let (mut coded_t, mut coded_b) = (false, false);
        if let Some(t) = &inp.td3 {
            if seen.0.is_some_and(|s| same_machine(&s, t)) {
                cols[T_HIT].push(1);
            } else {
                coded_t = true;
                cols[T_HIT].push(0);
                cols[T_ACT].push(t.action as u64);
                let before = prev_rec
                    .and_then(|p| p.inputs.td3)
                    .map_or([0; 4], |p| bits4(&p.proto));
                for (j, (v, b)) in bits4(&t.proto).iter().zip(before).enumerate() {
                    cols[T_P + j].push(u64::from(v ^ b));
                }
            }
        }
        if let Some(b) = &inp.blocker {
            if seen.1.is_some_and(|s| same_blocker(&s, b)) {
                cols[B_HIT].push(1);
            } else {
                coded_b = true;
                cols[B_HIT].push(0);
                let before = prev_rec
                    .and_then(|p| p.inputs.blocker)
                    .map_or([0; 4], |p| bits4(&p.risk));
                for (j, (v, r)) in bits4(&b.risk).iter().zip(before).enumerate() {
                    cols[B_R + j].push(u64::from(v ^ r));
                }
                let risky = b
                    .risky
                    .iter()
                    .enumerate()
                    .fold(0u64, |m, (k, x)| m | u64::from(*x) << k);
                cols[B_RISKY].push(risky);
            }
        }
        // A hit changes nothing remembered: only a coded answer is remembered.
        if coded_t || coded_b {
            remember(&mut cx.seen, o, inp.td3, inp.blocker);
        }
        let v = fields(&row.times);
        let m = mask(&v);
        cx.cols[TMASK].push(m ^ prev_mask);
        prev_mask = m;
        let pt = prev.map(|p| &p.times);
        for f in 0..FIELDS {
            if v[f] != 0 {
                let d = v[f].wrapping_sub(reference(&v, pt, f));
                cx.cols[TIME + f].push(d);
            }
        }
    }
    cx.prev = rows.last().copied();
    let Context { cols, lens, .. } = cx;
    for (c, vals) in cols.iter_mut().enumerate() {
        if (TIME..TIME + FIELDS).contains(&c) {
            // Distances less their median: jitter around the typical duration.
            let base = median(vals);
            w.wide(zigzag(base as i64));
            for v in vals.iter_mut() {
                *v = zigzag(v.wrapping_sub(base) as i64);
            }
            w.column(vals);
        } else if is_xor(c) {
            w.xor_column(vals, lens);
        } else {
            w.column(vals);
        }
    }
}

/// The median of `v` as a signed distance (0 for none); `v` is left reordered.
fn median(v: &mut [u64]) -> u64 {
    if v.is_empty() {
        return 0;
    }
    let mid = v.len() / 2;
    let mut s: Vec<i64> = v.iter().map(|&x| x as i64).collect();
    let (_, m, _) = s.select_nth_unstable(mid);
    *m as u64
}

/// Cursors over the decoded columns.
struct Take<'a> {
    cols: &'a [Vec<u64>],
    pos: [usize; N_COLS],
}

impl Take<'_> {
    fn next(&mut self, c: usize) -> Result<u64, Short> {
        let v = *self.cols[c].get(self.pos[c]).ok_or(BAD)?;
        self.pos[c] += 1;
        Ok(v)
    }

    /// A value of at most `max`.
    fn upto(&mut self, c: usize, max: u64) -> Result<u64, Short> {
        Some(self.next(c)?).filter(|v| *v <= max).ok_or(BAD)
    }

    fn u32(&mut self, c: usize) -> Result<u32, Short> {
        u32::try_from(self.next(c)?).map_err(|_| BAD)
    }

    fn bits4(&mut self, c: usize, xor: [u32; 4]) -> Result<[u32; 4], Short> {
        let mut v = [0u32; 4];
        for (j, x) in v.iter_mut().enumerate() {
            *x = self.u32(c + j)? ^ xor[j];
        }
        Ok(v)
    }
}

fn count(v: &[u64], f: impl Fn(u64) -> bool) -> usize {
    v.iter().filter(|x| f(**x)).count()
}

/// Reads `n` rows' columns from `r` into `out` (appended), advancing `cx` past them.
pub(super) fn decode(
    r: &mut BitReader,
    n: usize,
    cx: &mut Context,
    out: &mut Vec<StepRow>,
) -> Result<(), Short> {
    // No rows, no columns (encode writes none).
    if n == 0 {
        return Ok(());
    }
    let cols = &mut cx.cols;
    for col in &mut cols[..=TMASK] {
        r.column(n, col)?;
    }
    let present: Vec<u64> = cols[PRESENT].iter().map(|p| p ^ 7).collect();
    if present.iter().any(|p| *p > 7) {
        return Err(BAD);
    }
    let mut masks = Vec::with_capacity(n);
    let mut m = cx.prev.as_ref().map_or(0, |p| mask(&fields(&p.times)));
    for x in &cols[TMASK] {
        m ^= x;
        if m >> FIELDS != 0 {
            return Err(BAD);
        }
        masks.push(m);
    }
    let n_inv = count(&cols[INV], |v| v != 0);
    let n_dec = count(&cols[DEC], |v| v != 0);
    let n_info = count(&cols[INFO], |v| v == 0);
    let n_role = |bit: u64| count(&present, |p| p & bit != 0);
    let (n_h, n_t, n_b) = (n_role(1), n_role(2), n_role(4));
    for (c, k) in [
        (INV_X, n_inv),
        (INV_Y, n_inv),
        (DEC_EXEC, n_dec),
        (DEC_LAYER, n_dec),
        (DEC_AUTH, n_dec),
        (DEC_BITS, n_dec),
        (INFO_REWARD, n_info),
        (INFO_BITS, n_info),
        (H_INTENT, n_h),
        (H_GIVES, n_h),
        (H_CODE, n_h),
        (T_HIT, n_t),
        (B_HIT, n_b),
    ] {
        r.column(k, &mut cols[c])?;
    }
    for f in 0..FIELDS {
        let base = unzigzag(r.wide()?) as u64;
        let col = &mut cols[TIME + f];
        r.column(count(&masks, |m| m & (1 << f) != 0), col)?;
        for v in col.iter_mut() {
            *v = (unzigzag(*v) as u64).wrapping_add(base);
        }
    }
    let new_h = count(&cols[H_CODE], |v| v == 0);
    let new_t = count(&cols[T_HIT], |v| v == 0);
    let new_b = count(&cols[B_HIT], |v| v == 0);
    for (c, col) in cols.iter_mut().enumerate().skip(H_AFC) {
        let k = match c {
            _ if c < T_ACT => new_h,
            _ if c < B_R => new_t,
            _ => new_b,
        };
        if is_xor(c) {
            r.xor_column(k, col)?;
        } else {
            r.column(k, col)?;
        }
    }
    let mut t = Take {
        cols: &cx.cols,
        pos: [0; N_COLS],
    };
    out.reserve(n);
    let first = out.len();
    for i in 0..n {
        let prev = if i == 0 { cx.prev.as_ref() } else { out.last() };
        let prev_rec = prev.map(|p| &p.record);
        let step = prev_rec
            .map_or(0, |p| p.step.wrapping_add(1))
            .wrapping_add(unzigzag(t.next(STEP)?) as u64);
        let size = add32(prev_rec.map_or(0, |p| p.state.obs.size), t.next(SIZE)?)?;
        let pp = predicted_player(prev_rec);
        let player = Pos::new(add32(pp.x, t.next(PX)?)?, add32(pp.y, t.next(PY)?)?);
        let pt = prev_rec.map_or(Pos::new(0, 0), |p| p.state.obs.target);
        let target = Pos::new(add32(pt.x, t.next(TX)?)?, add32(pt.y, t.next(TY)?)?);
        let invisible = match t.upto(INV, 1)? {
            0 => None,
            _ => {
                let v = Pos::new(
                    add32(cx.invisible.x, t.next(INV_X)?)?,
                    add32(cx.invisible.y, t.next(INV_Y)?)?,
                );
                cx.invisible = v;
                Some(v)
            }
        };
        let obs = Observation {
            player,
            target,
            size,
        };
        let state = FullState { obs, invisible };
        let human = if present[i] & 1 != 0 {
            let intent = (t.upto(H_INTENT, 3)? as u8 + intent_of(&state)) & 3;
            let gives_input = t.upto(H_GIVES, 1)? != 0;
            let dict = &mut cx.human[usize::from(intent)];
            let key = match t.next(H_CODE)? {
                0 => {
                    let a = t.upto(H_AFC, 3)? as u8;
                    let b = t.upto(H_ABP, 3)? as u8;
                    let mut fc = t.bits4(H_P, [0; 4])?;
                    fc[3] ^= last_posterior(&fc);
                    let mut bp = t.bits4(H_P + 4, [0; 4])?;
                    bp[3] ^= last_posterior(&bp);
                    let key = (a, b, fc, bp);
                    dict.add(key);
                    key
                }
                c => dict.get(c).ok_or(BAD)?,
            };
            Some(HumanOutput {
                a_fc: move_of(u64::from(key.0))?,
                a_bp: move_of(u64::from(key.1))?,
                p_fc: floats4(&key.2),
                p_bp: floats4(&key.3),
                gives_input,
                intent: move_of(u64::from(intent))?,
            })
        } else {
            None
        };
        let mut coded = false;
        let td3 = if present[i] & 2 != 0 {
            Some(match t.upto(T_HIT, 1)? {
                1 => cx.seen.get(&obs_key(&obs)).and_then(|s| s.0).ok_or(BAD)?,
                _ => {
                    coded = true;
                    let action = move_of(t.next(T_ACT)?)?;
                    let before = prev_rec
                        .and_then(|p| p.inputs.td3)
                        .map_or([0; 4], |p| bits4(&p.proto));
                    MachineOutput {
                        action,
                        proto: floats4(&t.bits4(T_P, before)?),
                    }
                }
            })
        } else {
            None
        };
        let blocker = if present[i] & 4 != 0 {
            Some(match t.upto(B_HIT, 1)? {
                1 => cx.seen.get(&obs_key(&obs)).and_then(|s| s.1).ok_or(BAD)?,
                _ => {
                    coded = true;
                    let before = prev_rec
                        .and_then(|p| p.inputs.blocker)
                        .map_or([0; 4], |p| bits4(&p.risk));
                    let risk = floats4(&t.bits4(B_R, before)?);
                    let m = t.upto(B_RISKY, 15)?;
                    BlockerOutput {
                        risk,
                        risky: [0, 1, 2, 3].map(|k| m & (1 << k) != 0),
                    }
                }
            })
        } else {
            None
        };
        let inputs = StepInputs {
            human,
            td3,
            blocker,
        };
        let dkey = decision_key(&inputs);
        let decision = match t.upto(DEC, 1)? {
            0 => *cx.decisions.get(&dkey).ok_or(BAD)?,
            _ => {
                let executed = match t.upto(DEC_EXEC, 4)? {
                    0 => None,
                    e => Some(move_of(e - 1)?),
                };
                let layer = Layer::from_code(t.upto(DEC_LAYER, 255)? as u8).ok_or(BAD)?;
                let authority = Authority::from_code(t.upto(DEC_AUTH, 255)? as u8).ok_or(BAD)?;
                let b = t.upto(DEC_BITS, 3)?;
                let d = Decision {
                    executed,
                    layer,
                    authority,
                    vetoed: b & 1 != 0,
                    unguarded: b & 2 != 0,
                };
                remember_decision(&mut cx.decisions, dkey, d);
                d
            }
        };
        let (reward, ib) = match t.next(INFO)? {
            0 => {
                let key = (t.u32(INFO_REWARD)?, t.upto(INFO_BITS, 63)? as u8);
                cx.info.add(key);
                key
            }
            c => cx.info.get(c).ok_or(BAD)?,
        };
        let flags = t.upto(FLAGS, 0xffff)?;
        let pt = prev.map(|p| &p.times);
        let mut v = [0u64; FIELDS];
        for f in 0..FIELDS {
            if masks[i] & (1 << f) != 0 {
                let d = t.next(TIME + f)?;
                v[f] = reference(&v, pt, f).wrapping_add(d);
                if v[f] == 0 {
                    return Err("a present timestamp decodes to 0");
                }
            }
        }
        let row = StepRow {
            record: StepRecord {
                step,
                state,
                inputs,
                decision,
                info: info_of(reward, ib),
            },
            times: times(&v),
            missed: (flags & 0xff) as u8,
            malformed: (flags >> 8) as u8,
        };
        if coded {
            remember(&mut cx.seen, &obs, td3, blocker);
        }
        out.push(row);
    }
    if out.len() > first {
        cx.prev = out.last().copied();
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use copilot_core::decision_tree::{decide, TreeConfig};
    use copilot_core::scheme::Scheme;
    use proptest::prelude::*;

    /// Bit-exact comparison (f32's `==` would call NaN unequal and -0.0 equal to 0.0).
    fn bytes(rows: &[StepRow]) -> Vec<u8> {
        bincode::serde::encode_to_vec(rows, bincode::config::standard()).unwrap()
    }

    /// Float bits: any (NaN, -0.0, subnormal) or a few repeated values.
    fn float() -> impl Strategy<Value = f32> {
        prop_oneof![
            any::<u32>().prop_map(f32::from_bits),
            Just(0.0f32),
            Just(-0.0f32),
            Just(0.25f32),
            (0.0f32..1.0)
        ]
    }

    fn floats() -> impl Strategy<Value = [f32; 4]> {
        prop_oneof![
            3 => [float(), float(), float(), float()],
            1 => Just([0.1f32, 0.2, 0.3, 0.4]),
            1 => Just([0.7f32, 0.1, 0.1, 0.1]),
        ]
    }

    fn mv() -> impl Strategy<Value = Move> {
        (0usize..4).prop_map(|i| Move::ALL[i])
    }

    fn coord() -> impl Strategy<Value = i32> {
        prop_oneof![3 => 0i32..4, 1 => any::<i32>()]
    }

    fn pos() -> impl Strategy<Value = Pos> {
        (coord(), coord()).prop_map(|(x, y)| Pos::new(x, y))
    }

    fn stamp() -> impl Strategy<Value = u64> {
        prop_oneof![Just(0u64), any::<u64>(), 1_000u64..1_100, Just(u64::MAX)]
    }

    fn row() -> impl Strategy<Value = StepRow> {
        let human = proptest::option::weighted(
            0.8,
            (mv(), mv(), floats(), floats(), any::<bool>(), mv()).prop_map(
                |(a_fc, a_bp, p_fc, p_bp, gives_input, intent)| HumanOutput {
                    a_fc,
                    a_bp,
                    p_fc,
                    p_bp,
                    gives_input,
                    intent,
                },
            ),
        );
        let td3 = proptest::option::weighted(
            0.8,
            (mv(), floats()).prop_map(|(action, proto)| MachineOutput { action, proto }),
        );
        let blocker = proptest::option::weighted(
            0.8,
            (floats(), any::<[bool; 4]>()).prop_map(|(risk, risky)| BlockerOutput { risk, risky }),
        );
        let decision = (
            proptest::option::of(mv()),
            0u8..7,
            0u8..4,
            any::<bool>(),
            any::<bool>(),
        )
            .prop_map(|(executed, l, a, vetoed, unguarded)| Decision {
                executed,
                layer: Layer::from_code(l).unwrap_or(Layer::Td3),
                authority: Authority::from_code(a).unwrap_or(Authority::None),
                vetoed,
                unguarded,
            });
        let info = (prop_oneof![float(), Just(1.0f32), Just(-0.1f32)], 0u8..64)
            .prop_map(|(r, b)| info_of(r.to_bits(), b));
        let times = proptest::collection::vec(stamp(), FIELDS)
            .prop_map(|v| times(&v.try_into().unwrap_or([0; FIELDS])));
        (
            (
                prop_oneof![3 => 0u64..3, 1 => any::<u64>()],
                pos(),
                pos(),
                coord(),
                proptest::option::of(pos()),
            ),
            (human, td3, blocker),
            proptest::option::weighted(0.2, decision),
            info,
            times,
            any::<u8>(),
            any::<u8>(),
        )
            .prop_map(
                |(
                    (step, player, target, size, invisible),
                    (human, td3, blocker),
                    dec,
                    info,
                    times,
                    missed,
                    malformed,
                )| {
                    let inputs = StepInputs {
                        human,
                        td3,
                        blocker,
                    };
                    StepRow {
                        record: StepRecord {
                            step,
                            state: FullState {
                                obs: Observation {
                                    player,
                                    target,
                                    size,
                                },
                                invisible,
                            },
                            inputs,
                            // Mostly the tree's own decision (predicted), else any.
                            decision: dec.unwrap_or_else(|| {
                                decide(Scheme::CoFb, &TreeConfig::default(), &inputs)
                            }),
                            info,
                        },
                        times,
                        missed,
                        malformed,
                    }
                },
            )
    }

    proptest! {
        #![proptest_config(ProptestConfig {
            cases: std::env::var("PROPTEST_CASES").ok().and_then(|c| c.parse().ok()).unwrap_or(128),
            ..ProptestConfig::default()
        })]

        /// Every field of every row comes back bit for bit, chunk after chunk (the context
        /// carried over), whatever the values.
        #[test]
        fn every_field_of_every_row_round_trips_exactly(
            chunks in proptest::collection::vec(proptest::collection::vec(row(), 0..24), 1..4),
        ) {
            let mut wcx = Context::new();
            let mut rcx = Context::new();
            for rows in &chunks {
                let mut w = BitWriter::default();
                encode(rows, &mut wcx, &mut w);
                w.finish();
                let mut r = BitReader::new(&w.out);
                let mut back = Vec::new();
                decode(&mut r, rows.len(), &mut rcx, &mut back).unwrap();
                prop_assert_eq!(bytes(&back), bytes(rows));
                prop_assert_eq!(r.used_bytes(), w.out.len());
            }
        }

        #[test]
        fn garbled_columns_are_an_error_not_a_panic(
            b in proptest::collection::vec(any::<u8>(), 0..300),
            n in 0usize..40,
        ) {
            let mut cx = Context::new();
            let mut out = Vec::new();
            let _ = decode(&mut BitReader::new(&b), n, &mut cx, &mut out);
        }
    }

    #[test]
    fn the_predictions_are_the_functions_they_mirror() {
        use copilot_protocol::geometry::shortest_path_move;
        for (px, py, tx, ty) in
            (0..25).flat_map(|a| (0..25).map(move |b| (a % 5, a / 5, b % 5, b / 5)))
        {
            let state = FullState {
                obs: Observation {
                    player: Pos::new(px, py),
                    target: Pos::new(tx, ty),
                    size: 5,
                },
                invisible: (px == 2).then(|| Pos::new(ty, tx)),
            };
            let goal = state.human_goal();
            let m = shortest_path_move(state.obs.player, goal).unwrap_or(Move::Left);
            assert_eq!(intent_of(&state), m as u8);
            for m in Move::ALL {
                assert_eq!(delta(m), m.delta());
            }
        }
        for v in [
            [0.1f32, 0.5, 0.5, 0.2],
            [f32::NAN, 0.1, 0.2, 0.2],
            [0.0; 4],
            [0.1, 0.2, f32::NAN, 0.3],
        ] {
            assert_eq!(argmax(&v), Move::argmax(&v) as u32);
        }
    }

    #[test]
    fn a_full_dictionary_starts_again_on_both_sides() {
        let mut w = Dict::new();
        let mut r = Dict::new();
        for k in 0..(DICT_CAP as u64 * 2 + 5) {
            let key = k % (DICT_CAP as u64 + 3);
            match w.code(key) {
                0 => r.add(key),
                c => assert_eq!(r.get(c), Some(key)),
            }
        }
        assert!(w.values.len() <= DICT_CAP && r.values.len() == w.values.len());
    }
}
