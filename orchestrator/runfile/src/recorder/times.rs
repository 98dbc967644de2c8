//! The steps' timestamps of one chunk, packed. Most of a step's bytes were its twenty
//! nanosecond stamps (9 bytes each as varints); what carries information is how long each stage
//! took, so each stamp is stored as its distance from the stamp it follows (the agent's answer
//! from its receipt, the receipt from the input's send, ...), and that distance as its change from
//! the same distance one step earlier: a few bytes of jitter instead of nine.
//!
//! ```text
//! for each row:               varint  presence mask (bit f: field f is not 0)
//! for each field f in FIELDS: for each row whose bit f is set:
//!                             varint  zigzag(d - d_prev), d = value - reference (wrapping u64)
//! ```
//! `d_prev` is the field's previous `d` in the chunk (0 at its start), so every chunk decodes on
//! its own. A field's reference is an earlier field of the same row (see [`REFS`]); one that is 0
//! falls back to the row's `state_sent`. The transform is exact for every u64 value.

use super::StepTimes;

/// Fields in decoding order; `REFS[f]` names what field `f` is stored relative to.
pub(super) const FIELDS: usize = 20;

#[derive(Clone, Copy)]
enum Ref {
    /// Stored as is (the first stamp, and durations).
    Zero,
    /// An earlier field of the row.
    Field(usize),
    /// The latest of earlier fields of the row (the action follows every answer).
    Latest([usize; 3]),
    /// The next row's `state_sent` (the next state is the next step's state), else a field.
    NextState(usize),
}

const REFS: [Ref; FIELDS] = [
    Ref::Zero,                 // 0 state_sent
    Ref::Field(0),             // 1 scheduled
    Ref::Field(0),             // 2 state_in
    Ref::Field(0),             // 3 agent_input_sent[human] (the state)
    Ref::Field(0),             // 4 agent_input_sent[td3] (the observation)
    Ref::Field(4),             // 5 agent_input_sent[blocker] (the same observation)
    Ref::Field(3),             // 6 agent_recv[human]
    Ref::Field(4),             // 7 agent_recv[td3]
    Ref::Field(5),             // 8 agent_recv[blocker]
    Ref::Field(6),             // 9 agent_sent[human]
    Ref::Field(7),             // 10 agent_sent[td3]
    Ref::Field(8),             // 11 agent_sent[blocker]
    Ref::Field(9),             // 12 agent_in[human]
    Ref::Field(10),            // 13 agent_in[td3]
    Ref::Field(11),            // 14 agent_in[blocker]
    Ref::Latest([12, 13, 14]), // 15 action_sent
    Ref::Field(15),            // 16 env_recv
    Ref::NextState(16),        // 17 next_state_sent
    Ref::Zero,                 // 18 decide_ns (a duration)
    Ref::Zero,                 // 19 human_source_ns (a duration)
];

/// A row's timestamps as one array, in the order of the formats' columns (5 and 7 alike).
pub(super) fn fields(t: &StepTimes) -> [u64; FIELDS] {
    [
        t.state_sent,
        t.scheduled,
        t.state_in,
        t.agent_input_sent[0],
        t.agent_input_sent[1],
        t.agent_input_sent[2],
        t.agent_recv[0],
        t.agent_recv[1],
        t.agent_recv[2],
        t.agent_sent[0],
        t.agent_sent[1],
        t.agent_sent[2],
        t.agent_in[0],
        t.agent_in[1],
        t.agent_in[2],
        t.action_sent,
        t.env_recv,
        t.next_state_sent,
        t.decide_ns,
        t.human_source_ns,
    ]
}

/// The inverse of [`fields`].
pub(super) fn times(v: &[u64; FIELDS]) -> StepTimes {
    StepTimes {
        state_sent: v[0],
        scheduled: v[1],
        state_in: v[2],
        agent_input_sent: [v[3], v[4], v[5]],
        agent_recv: [v[6], v[7], v[8]],
        agent_sent: [v[9], v[10], v[11]],
        agent_in: [v[12], v[13], v[14]],
        action_sent: v[15],
        env_recv: v[16],
        next_state_sent: v[17],
        decide_ns: v[18],
        human_source_ns: v[19],
    }
}

/// The reference of field `f` of row `i`: every field it names is decoded by then (earlier
/// fields of the row, and field 0 of every row).
fn reference(rows: &[[u64; FIELDS]], i: usize, f: usize) -> u64 {
    let row = &rows[i];
    let or_anchor = |v: u64| if v != 0 { v } else { row[0] };
    match REFS[f] {
        Ref::Zero => 0,
        Ref::Field(j) => or_anchor(row[j]),
        Ref::Latest(js) => or_anchor(js.iter().map(|&j| row[j]).max().unwrap_or(0)),
        Ref::NextState(j) => match rows.get(i + 1).map(|r| r[0]) {
            Some(next) if next != 0 => next,
            _ => or_anchor(row[j]),
        },
    }
}

#[cfg(test)]
fn zigzag(v: i64) -> u64 {
    ((v << 1) ^ (v >> 63)) as u64
}

fn unzigzag(v: u64) -> i64 {
    ((v >> 1) as i64) ^ -((v & 1) as i64)
}

#[cfg(test)]
pub(super) fn put_varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

/// Reads a LEB128 varint at `*pos`; None at the end of `b` or for more than 64 bits.
pub(super) fn get_varint(b: &[u8], pos: &mut usize) -> Option<u64> {
    let mut v = 0u64;
    for shift in (0..64).step_by(7) {
        let byte = *b.get(*pos)?;
        *pos += 1;
        let bits = u64::from(byte & 0x7f);
        if shift == 63 && bits > 1 {
            return None;
        }
        v |= bits << shift;
        if byte & 0x80 == 0 {
            return Some(v);
        }
    }
    None
}

/// Appends the packed timestamps of `rows` (in row order) to `out`.
#[cfg(test)]
pub(super) fn encode(rows: &[StepTimes], out: &mut Vec<u8>) {
    let vals: Vec<[u64; FIELDS]> = rows.iter().map(fields).collect();
    for v in &vals {
        let mask = v
            .iter()
            .enumerate()
            .fold(0u64, |m, (f, x)| if *x != 0 { m | 1 << f } else { m });
        put_varint(out, mask);
    }
    for f in 0..FIELDS {
        let mut prev = 0u64;
        for i in 0..vals.len() {
            if vals[i][f] != 0 {
                let d = vals[i][f].wrapping_sub(reference(&vals, i, f));
                put_varint(out, zigzag(d.wrapping_sub(prev) as i64));
                prev = d;
            }
        }
    }
}

/// The `n` rows' timestamps packed at `b[*pos..]`, advancing `*pos` past them.
pub(super) fn decode(b: &[u8], pos: &mut usize, n: usize) -> Result<Vec<StepTimes>, String> {
    let short = || "the packed timestamps end early or hold a bad varint".to_string();
    let mut masks = Vec::with_capacity(n.min(1 << 20));
    for _ in 0..n {
        let m = get_varint(b, pos).ok_or_else(short)?;
        if m >> FIELDS != 0 {
            return Err(format!(
                "timestamp presence mask {m:#x} names unknown fields"
            ));
        }
        masks.push(m);
    }
    let mut vals = vec![[0u64; FIELDS]; n];
    for f in 0..FIELDS {
        let mut prev = 0u64;
        for i in 0..n {
            if masks[i] & (1 << f) != 0 {
                let y = get_varint(b, pos).ok_or_else(short)?;
                let d = prev.wrapping_add(unzigzag(y) as u64);
                prev = d;
                vals[i][f] = reference(&vals, i, f).wrapping_add(d);
                if vals[i][f] == 0 {
                    return Err(format!("step row {i}: a present timestamp decodes to 0"));
                }
            }
        }
    }
    Ok(vals.iter().map(times).collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn any_times() -> impl Strategy<Value = StepTimes> {
        // Zeros (absent stamps) often, big and small values otherwise.
        let stamp = prop_oneof![Just(0u64), any::<u64>(), 1u64..1_000_000, Just(u64::MAX)];
        proptest::collection::vec(stamp, FIELDS).prop_map(|v| {
            let a: [u64; FIELDS] = v.try_into().unwrap_or([0; FIELDS]);
            times(&a)
        })
    }

    proptest! {
        #[test]
        fn every_chunk_of_timestamps_round_trips_exactly(rows in proptest::collection::vec(any_times(), 0..40)) {
            let mut b = vec![7u8];
            encode(&rows, &mut b);
            let mut pos = 1;
            let back = decode(&b, &mut pos, rows.len()).unwrap();
            prop_assert_eq!(back, rows);
            prop_assert_eq!(pos, b.len());
        }

        #[test]
        fn cut_or_garbled_bytes_are_an_error_not_a_panic(bytes in proptest::collection::vec(any::<u8>(), 0..200), n in 0usize..50) {
            let mut pos = 0;
            let _ = decode(&bytes, &mut pos, n);
        }
    }

    #[test]
    fn a_steady_loop_costs_a_few_bytes_per_stamp() {
        // 1000 steps of a 200 us loop whose stages take 5-40 us with a little jitter.
        let rows: Vec<StepTimes> = (0..1000u64)
            .map(|k| {
                let t0 = 1_000_000_000_000 + k * 200_000 + (k * 7919) % 900;
                let j = (k * 104_729) % 700;
                StepTimes {
                    state_sent: t0,
                    state_in: t0 + 15_000 + j,
                    agent_input_sent: [t0, t0 - 60_000, t0 - 60_000],
                    agent_recv: [t0 + 20_000 + j, t0 - 50_000 + j, t0 - 51_000],
                    agent_sent: [t0 + 28_000 + j, t0 - 42_000, t0 - 41_000 + j],
                    agent_in: [t0 + 80_000, t0 + 50_000 + j, t0 + 60_000],
                    decide_ns: 1_800 + j % 100,
                    action_sent: t0 + 90_000 + j,
                    env_recv: t0 + 120_000,
                    next_state_sent: t0 + 200_000 + ((k + 1) * 7919) % 900,
                    scheduled: 0,
                    human_source_ns: 0,
                }
            })
            .collect();
        let mut b = Vec::new();
        encode(&rows, &mut b);
        // At most 2 bytes per stamp (9 as plain varints); the next state is the next step's
        // state, a distance of 0.
        assert!(
            b.len() < rows.len() * 2 * FIELDS,
            "{} bytes for {} rows",
            b.len(),
            rows.len()
        );
        let mut pos = 0;
        assert_eq!(decode(&b, &mut pos, rows.len()).unwrap(), rows);
    }

    #[test]
    fn varints_refuse_more_than_64_bits() {
        let mut b = Vec::new();
        put_varint(&mut b, u64::MAX);
        let mut pos = 0;
        assert_eq!(get_varint(&b, &mut pos), Some(u64::MAX));
        let mut pos = 0;
        assert_eq!(get_varint(&[0xff; 10], &mut pos), None);
        let mut pos = 0;
        assert_eq!(get_varint(&[0x80], &mut pos), None);
    }
}
