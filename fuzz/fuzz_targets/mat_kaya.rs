//! MAT level-5 parser, the Kaya reader, and the BCI IV 2a label reader.
#![no_main]
use copilot_eeg_files::{bci2a, kaya, mat5};
use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let src = Path::new("fuzz.mat");
    if let Ok(vars) = mat5::parse(data, src) {
        for v in &vars {
            let _ = v.value.kind();
            let _ = v.value.as_text();
            if let mat5::MatArray::Numeric(n) = &v.value {
                let _ = n.get(n.len().saturating_sub(1));
                let _ = n.scalar();
            }
        }
    }
    let _ = kaya::from_bytes(data, src);
    let _ = bci2a::labels_from_bytes(data, src);
});
