//! GDF parser and the BCI IV 2a epoching on top of it, both sessions.
#![no_main]
use copilot_eeg_files::bci2a::{self, Session};
use copilot_eeg_files::gdf;
use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let src = Path::new("fuzz.gdf");
    if let Ok(g) = gdf::parse(data, src) {
        for c in 0..g.channels.len().min(64) {
            let n = g.n_samples(c);
            let _ = g.physical(c, 0);
            let _ = g.physical(c, n.saturating_sub(1));
            let _ = g.physical(c, n);
        }
    }
    let _ = bci2a::from_bytes(data, None, Session::Training, bci2a::DEFAULT_WINDOW, src);
    // Evaluation labels for up to 4 cues, in a valid MAT file.
    let _ = bci2a::from_bytes(
        data,
        Some(LABELS),
        Session::Evaluation,
        bci2a::DEFAULT_WINDOW,
        src,
    );
});

/// `classlabel = [1; 2]` as a MAT level-5 file (written by mat5_writer).
static LABELS: &[u8] = include_bytes!("../seeds/classlabel.mat");
