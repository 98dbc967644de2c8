//! The EEGMMIDB epoching (`eegmmidb::run_from_bytes`) on EDF+ runs, with the trial windows and
//! channel selections the `edf` target does not try: windows before and after the annotation
//! onset (negative offsets take the other side of every bounds check), both run kinds, and a
//! selection by the names found in the file itself. The reader takes its events from the EDF+
//! annotations only (PhysioNet's separate `.edf.event` files are not read), so the annotation
//! TALs are the event input here.
#![no_main]
use copilot_eeg_files::{edf, eegmmidb, Window};
use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let src = Path::new("fuzz_R04.edf");
    // Channel names as the file has them (cleaned), reversed: a selection that resolves.
    let names: Option<Vec<String>> = edf::parse(data, src).ok().map(|f| {
        f.signals
            .iter()
            .filter(|s| !s.annotation)
            .map(|s| eegmmidb::clean_label(&s.label))
            .rev()
            .take(8)
            .collect()
    });
    for (offset_s, length_s) in [(0.0, 4.0), (-0.5, 1.0), (0.5, 0.25), (-1e6, 1.0)] {
        for fists_feet_run in [false, true] {
            let all = eegmmidb::Options {
                window: Window { offset_s, length_s },
                channels: None,
            };
            if let Ok(t) = eegmmidb::run_from_bytes(data, fists_feet_run, &all, src) {
                check(&t);
            }
            if let Some(n) = &names {
                let sub = eegmmidb::Options {
                    window: all.window,
                    channels: Some(n.clone()),
                };
                if let Ok(t) = eegmmidb::run_from_bytes(data, fists_feet_run, &sub, src) {
                    check(&t);
                }
            }
        }
    }
});

/// What every reader promises of its trials (consumers index them by these numbers).
fn check(t: &copilot_decoder::Trials) {
    assert!(t.n_samples > 0 && t.n_channels() > 0 && t.n_trials() > 0);
    assert_eq!(t.data.len(), t.n_trials() * t.n_channels() * t.n_samples);
    for i in 0..t.n_trials() {
        let _ = t.channel(i, t.n_channels() - 1);
    }
}
