//! Format 5's chunk payload (formats 5 and 6, still read; format 7 writes [`super::chunk`]): its entries, the
//! steps' timestamps packed apart ([`super::times`]), the whole deflated.
//!
//! ```text
//! payload  = deflate(raw)                       (RFC 1951, no zlib or gzip wrapper)
//! raw      = varint n_steps, packed timestamps of the n_steps step rows (times.rs),
//!            bincode 2 (standard config, serde) of Vec<WireEntry>
//! ```
//! A `WireEntry::Step` is a step row without its timestamps: the k-th one takes the k-th row of
//! the packed timestamps.

use super::{times, Entry, RunEvent, RunHeader, RunSummary, StepRow, StepTimes};
use copilot_core::evaluator::StepRecord;
use serde::{Deserialize, Serialize};
use std::io::Read;
#[cfg(test)]
use std::io::Write;

/// Inflating a chunk stops here: more is corruption (a chunk of 1024 steps inflates to well under
/// a megabyte).
const MAX_RAW: u64 = 256 << 20;

/// [`Entry`] on the wire, borrowed for writing (variant order is the format: same as [`Owned`]).
#[cfg(test)]
#[derive(Serialize)]
enum Borrowed<'a> {
    Header(&'a RunHeader),
    Step(StepBody<&'a StepRecord>),
    Event(&'a RunEvent),
    Summary(&'a RunSummary),
}

#[derive(Deserialize)]
enum Owned {
    Header(RunHeader),
    Step(StepBody<StepRecord>),
    Event(RunEvent),
    Summary(RunSummary),
}

/// A step row but its timestamps (packed apart).
#[derive(Serialize, Deserialize)]
struct StepBody<R> {
    record: R,
    missed: u8,
    malformed: u8,
}

/// The deflated payload of `entries` (format 5: the tests write such files to read them).
#[cfg(test)]
pub(super) fn encode(entries: &[Entry], level: u32) -> Result<Vec<u8>, String> {
    let rows: Vec<&StepRow> = entries
        .iter()
        .filter_map(|e| match e {
            Entry::Step(s) => Some(s),
            _ => None,
        })
        .collect();
    let steps: Vec<_> = rows.iter().map(|r| r.times).collect();
    let wire: Vec<Borrowed<'_>> = entries
        .iter()
        .map(|e| match e {
            Entry::Header(h) => Borrowed::Header(h),
            Entry::Step(s) => Borrowed::Step(StepBody {
                record: &s.record,
                missed: s.missed,
                malformed: s.malformed,
            }),
            Entry::Event(e) => Borrowed::Event(e),
            Entry::Summary(s) => Borrowed::Summary(s),
        })
        .collect();
    let mut raw = Vec::with_capacity(64 * entries.len() + 64);
    times::put_varint(&mut raw, steps.len() as u64);
    times::encode(&steps, &mut raw);
    bincode::serde::encode_into_std_write(&wire, &mut raw, bincode::config::standard())
        .map_err(|e| e.to_string())?;
    let mut z = flate2::write::DeflateEncoder::new(
        Vec::with_capacity(raw.len() / 2),
        flate2::Compression::new(level),
    );
    z.write_all(&raw).map_err(|e| e.to_string())?;
    z.finish().map_err(|e| e.to_string())
}

/// The entries of a decoded chunk, each made whole (its timestamps put back) as it is taken:
/// no second copy of the chunk.
pub(super) struct Entries {
    wire: std::vec::IntoIter<Owned>,
    stamps: std::vec::IntoIter<StepTimes>,
}

impl Iterator for Entries {
    type Item = Entry;
    fn next(&mut self) -> Option<Entry> {
        Some(match self.wire.next()? {
            Owned::Header(h) => Entry::Header(h),
            Owned::Step(b) => Entry::Step(StepRow {
                record: b.record,
                // decode() checked that there is one row of timestamps per step row.
                times: self.stamps.next().unwrap_or_default(),
                missed: b.missed,
                malformed: b.malformed,
            }),
            Owned::Event(e) => Entry::Event(e),
            Owned::Summary(s) => Entry::Summary(s),
        })
    }
}

/// The entries of a payload; an error says what is wrong with it.
pub(super) fn decode(payload: &[u8]) -> Result<Entries, String> {
    let mut raw = Vec::with_capacity(payload.len().saturating_mul(16).min(1 << 24));
    flate2::read::DeflateDecoder::new(payload)
        .take(MAX_RAW + 1)
        .read_to_end(&mut raw)
        .map_err(|e| format!("does not inflate: {e}"))?;
    if raw.len() as u64 > MAX_RAW {
        return Err(format!("inflates to more than {MAX_RAW} bytes"));
    }
    let mut pos = 0;
    let n = times::get_varint(&raw, &mut pos).ok_or("no step count")?;
    // Every step row takes at least one byte of the raw payload: a larger count is corruption.
    let n = usize::try_from(n)
        .ok()
        .filter(|n| *n <= raw.len())
        .ok_or_else(|| format!("claims {n} step rows in {} bytes", raw.len()))?;
    let stamps = times::decode(&raw, &mut pos, n)?;
    // A chunk whose checksum matches can still claim a string of 2^60 bytes: decode with the
    // artifact reader's allocation limit (16x the payload).
    let (wire, used) = copilot_protocol::artifact::decode_payload::<Vec<Owned>>(&raw[pos..])
        .map_err(|e| format!("does not decode: {e}"))?;
    if pos + used != raw.len() {
        return Err(format!(
            "holds {} bytes after its entries",
            raw.len() - pos - used
        ));
    }
    let rows = wire.iter().filter(|w| matches!(w, Owned::Step(_))).count();
    if rows != stamps.len() {
        return Err(format!(
            "has {rows} step rows and {} rows of packed timestamps",
            stamps.len()
        ));
    }
    Ok(Entries {
        wire: wire.into_iter(),
        stamps: stamps.into_iter(),
    })
}
