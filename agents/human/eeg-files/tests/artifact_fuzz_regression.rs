//! Regression for the cargo-fuzz `artifact` finding: a checksum-valid payload whose string
//! length prefix claims ~4 GB must be refused, not allocated.

use copilot_eeg_files::Trials;
use copilot_protocol::artifact::{self, ArtifactError, MAGIC};
use std::path::Path;

/// CRC-32 (IEEE), bitwise, as the envelope stores it.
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

fn envelope(payload: &[u8]) -> Vec<u8> {
    let mut env = Vec::new();
    env.extend_from_slice(&MAGIC);
    env.extend_from_slice(b"TRLS");
    env.extend_from_slice(&1u32.to_le_bytes());
    env.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    env.extend_from_slice(&crc(payload).to_le_bytes());
    env.extend_from_slice(&[0u8; 4]);
    env.extend_from_slice(payload);
    env
}

#[test]
fn huge_string_claim_in_a_valid_envelope_is_a_decode_error() {
    // Trials { fs: f64, channels: Vec<String>, ... }: fs, then 1 channel whose length is the
    // varint 0xFC + u32 0xFCFC_FCFC (about 4.2 GB), then nothing.
    let mut payload = 5.0f64.to_le_bytes().to_vec();
    payload.push(1);
    payload.push(0xFC);
    payload.extend_from_slice(&0xFCFC_FCFCu32.to_le_bytes());
    let e = artifact::decode::<Trials>(Path::new("x.art"), *b"TRLS", 1, &envelope(&payload))
        .unwrap_err();
    // Refused by the decode limit, before allocating (an unlimited decode would allocate the
    // 4 GB and only then fail with an unexpected end).
    assert!(matches!(e, ArtifactError::Decode { .. }), "{e}");
    assert!(format!("{e:?}").contains("LimitExceeded"), "{e:?}");
    let fuzz = include_bytes!("../src/testdata/fuzz-artifact-oom-78f0253a.bin");
    let _ = artifact::decode::<Trials>(Path::new("x.art"), *b"TRLS", 1, &envelope(fuzz));
}

#[test]
fn valid_trials_still_roundtrip() {
    let t = Trials {
        fs: 160.0,
        channels: vec!["C3".into(), "Cz".into()],
        n_samples: 4,
        data: (0..16).map(|i| i as f32).collect(),
        labels: vec![0, 3],
    };
    let bytes = artifact::encode(*b"TRLS", 1, &t).unwrap();
    let back: Trials = artifact::decode(Path::new("x.art"), *b"TRLS", 1, &bytes).unwrap();
    assert_eq!(back, t);
}
