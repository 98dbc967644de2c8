//! The run-file reader (`copilot_runfile::recorder`): file header, CRC-framed chunks of step
//! columns (bit-packed, against dictionaries carried from chunk to chunk) and bincode entries
//! (run header, events, summary), and what `copilot report` and
//! `copilot replay` compute from the entries (metrics, latency histograms, re-decisions).
#![no_main]
use copilot_core::{decide, Metrics};
use copilot_runfile::latency::Latency;
use copilot_runfile::recorder::{self, RunFile, MAGIC, VERSION};
use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let src = Path::new("fuzz.run");
    if let Ok(f) = recorder::read_all_from_bytes(data.to_vec(), src) {
        consume(&f);
    }
    // Random bytes rarely pass a chunk's checksum, so also frame the input as one valid chunk
    // after a valid file header: then the step count, the bincode decoder of the entries and
    // the column decoder see arbitrary bytes.
    let mut framed = Vec::with_capacity(24 + data.len());
    framed.extend_from_slice(&MAGIC);
    framed.extend_from_slice(&VERSION.to_le_bytes());
    framed.extend_from_slice(&0u32.to_le_bytes());
    framed.extend_from_slice(&(data.len() as u32).to_le_bytes());
    framed.extend_from_slice(&crc(data).to_le_bytes());
    framed.extend_from_slice(data);
    if let Ok(f) = recorder::read_all_from_bytes(framed, src) {
        consume(&f);
    }
});

fn consume(f: &RunFile) {
    let mut metrics = Metrics::default();
    let mut latency = Latency::new();
    for row in &f.steps {
        metrics.add(&row.record.decision, &row.record.info);
        latency.add(row);
        let _ = decide(f.header.scheme, &f.header.tree, &row.record.inputs);
    }
    let _ = metrics.figures();
    let _ = latency.table();
    for e in &f.events {
        let _ = (e.kind.name(), e.kind.is_detection());
    }
}

/// CRC-32 (IEEE), bitwise: the fuzz crate keeps its dependencies to the crates under test.
fn crc(data: &[u8]) -> u32 {
    let mut c = !0u32;
    for &b in data {
        c ^= b as u32;
        for _ in 0..8 {
            c = if c & 1 != 0 {
                (c >> 1) ^ 0xEDB8_8320
            } else {
                c >> 1
            };
        }
    }
    !c
}
