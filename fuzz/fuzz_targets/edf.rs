//! EDF/EDF+ parser and the EEGMMIDB epoching on top of it.
#![no_main]
use copilot_eeg_files::{edf, eegmmidb, Window};
use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let src = Path::new("fuzz.edf");
    if let Ok(f) = edf::parse(data, src) {
        for s in 0..f.signals.len().min(64) {
            let n = f.n_samples(s);
            let _ = f.physical(s, n.saturating_sub(1));
            let _ = f.physical(s, n);
        }
    }
    let short = eegmmidb::Options {
        window: Window {
            offset_s: 0.0,
            length_s: 1.0,
        },
        channels: None,
    };
    let _ = eegmmidb::run_from_bytes(data, false, &short, src);
    let sub = eegmmidb::Options {
        window: eegmmidb::DEFAULT_WINDOW,
        channels: Some(vec!["C3".into(), "Cz".into()]),
    };
    let _ = eegmmidb::run_from_bytes(data, true, &sub, src);
});
