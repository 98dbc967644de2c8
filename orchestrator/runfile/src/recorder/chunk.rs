//! Format 7's chunk payload: the step rows as columns (steps.rs over bits.rs), the other entries
//! (header, events, summary: rare) as bincode with their place among the rows.
//!
//! ```text
//! payload = varint n                     the chunk's step rows
//!           bincode 2 (standard config, serde) of Vec<(u64, WireEntry)>: each entry that is not
//!           a step row, after how many of the chunk's step rows it comes (non-decreasing, <= n)
//!           the step columns of the n rows (steps.rs), to the payload's end, the last byte
//!           padded with zero bits
//! ```
//! The step columns are coded against what the chunks before carried ([`Context`]): a chunk is
//! read after the ones before it.

use super::bits::{BitReader, BitWriter};
use super::steps::{self, Context};
use super::{Entry, RunEvent, RunHeader, RunSummary, StepRow};
use serde::{Deserialize, Serialize};

#[derive(Serialize)]
enum Borrowed<'a> {
    Header(&'a RunHeader),
    Event(&'a RunEvent),
    Summary(&'a RunSummary),
}

#[derive(Deserialize)]
enum Owned {
    Header(RunHeader),
    Event(RunEvent),
    Summary(RunSummary),
}

/// The payload of `entries`, coded on from `cx` (which then holds what they carried).
pub(super) fn encode(
    entries: &[Entry],
    cx: &mut Context,
    rows: &mut Vec<StepRow>,
    out: &mut Vec<u8>,
) -> Result<(), String> {
    rows.clear();
    let mut others = Vec::new();
    for e in entries {
        let at = rows.len() as u64;
        match e {
            Entry::Step(s) => rows.push(*s),
            Entry::Header(h) => others.push((at, Borrowed::Header(h))),
            Entry::Event(e) => others.push((at, Borrowed::Event(e))),
            Entry::Summary(s) => others.push((at, Borrowed::Summary(s))),
        }
    }
    out.clear();
    put_varint(out, rows.len() as u64);
    bincode::serde::encode_into_std_write(&others, out, bincode::config::standard())
        .map_err(|e| e.to_string())?;
    let mut w = BitWriter::after(std::mem::take(out));
    steps::encode(rows, cx, &mut w);
    w.finish();
    *out = w.out;
    Ok(())
}

/// A decoded chunk's entries in their order; the buffers are kept for the next chunk.
#[derive(Default)]
pub(super) struct Decoded {
    steps: Vec<StepRow>,
    /// The other entries, last first, each with the step rows before it.
    others: Vec<(u64, Entry)>,
    next_step: usize,
}

impl Iterator for Decoded {
    type Item = Entry;
    fn next(&mut self) -> Option<Entry> {
        match self.others.last() {
            Some((at, _)) if *at == self.next_step as u64 => self.others.pop().map(|(_, e)| e),
            _ => match self.steps.get(self.next_step) {
                Some(s) => {
                    self.next_step += 1;
                    Some(Entry::Step(*s))
                }
                None => self.others.pop().map(|(_, e)| e),
            },
        }
    }
}

/// Decodes `payload` into `d` (its buffers reused), on from `cx`.
pub(super) fn decode(payload: &[u8], cx: &mut Context, d: &mut Decoded) -> Result<(), String> {
    d.steps.clear();
    d.others.clear();
    d.next_step = 0;
    let mut pos = 0;
    let n = super::times::get_varint(payload, &mut pos).ok_or("no step count")?;
    // Every step row takes at least one bit of the columns: a larger count is corruption.
    let n = usize::try_from(n)
        .ok()
        .filter(|n| *n <= payload.len().saturating_mul(8))
        .ok_or_else(|| format!("claims {n} step rows in {} bytes", payload.len()))?;
    // A chunk whose checksum matches can still claim a string of 2^60 bytes: decode with the
    // artifact reader's allocation limit (16x the payload).
    let (others, used) =
        copilot_protocol::artifact::decode_payload::<Vec<(u64, Owned)>>(&payload[pos..])
            .map_err(|e| format!("does not decode: {e}"))?;
    pos += used;
    let mut last = 0;
    for (at, _) in &others {
        if *at < last || *at > n as u64 {
            return Err(format!(
                "places an entry after step row {at} of {n} (out of order)"
            ));
        }
        last = *at;
    }
    d.others.extend(others.into_iter().rev().map(|(at, o)| {
        (
            at,
            match o {
                Owned::Header(h) => Entry::Header(h),
                Owned::Event(e) => Entry::Event(e),
                Owned::Summary(s) => Entry::Summary(s),
            },
        )
    }));
    let cols = &payload[pos..];
    let mut r = BitReader::new(cols);
    steps::decode(&mut r, n, cx, &mut d.steps).map_err(|e| e.to_string())?;
    let used = r.used_bytes();
    if used != cols.len() || !r.padding_is_zero() {
        return Err(format!(
            "holds {} bytes after its entries",
            cols.len().saturating_sub(used)
        ));
    }
    Ok(())
}

fn put_varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}
