//! The artifact envelope (magic, kind, version, length, CRC, bincode payload), with the
//! epoched-trials payload as a representative serde value, and the environment's resume file.
#![no_main]
use copilot_decoder::Trials;
use copilot_protocol::artifact;
use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let src = Path::new("fuzz.artifact");
    let _ = artifact::decode::<Trials>(src, *b"TRLS", 1, data);
    // Random bytes rarely pass the checksum, so also wrap the input in a valid envelope:
    // then the bincode payload decoder itself sees arbitrary bytes.
    let mut env = Vec::with_capacity(32 + data.len());
    env.extend_from_slice(&artifact::MAGIC);
    env.extend_from_slice(b"TRLS");
    env.extend_from_slice(&1u32.to_le_bytes());
    env.extend_from_slice(&(data.len() as u64).to_le_bytes());
    env.extend_from_slice(&crc(data).to_le_bytes());
    env.extend_from_slice(&[0u8; 4]);
    env.extend_from_slice(data);
    let _ = artifact::decode::<Trials>(src, *b"TRLS", 1, &env);
    // The environment's resume file (an ENVS artifact) through the same envelope.
    let _ = copilot_protocol::snapshot::ResumeFile::decode(src, data);
    env[8..12].copy_from_slice(&copilot_protocol::snapshot::RESUME_KIND);
    let _ = copilot_protocol::snapshot::ResumeFile::decode(src, &env);
});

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
