use super::tests_support::rows;
use super::*;
use copilot_env::EnvVariant;

pub(super) fn header() -> RunHeader {
    RunHeader {
        run: "t".into(),
        scheme: Scheme::Td3,
        env: EnvConfig::new(EnvVariant::Visible),
        steps: 3000,
        seed: 1,
        subject: 1,
        tree: TreeConfig::default(),
        mode: RunMode::Lockstep,
        wait: "event".into(),
        commands: vec![("env".into(), vec!["copilot-env".into()])],
        started_unix_ms: 0,
        provenance: Provenance {
            version: "0.1.0".into(),
            commit: "0123abcd".into(),
            argv: vec!["copilot".into(), "run".into()],
            cwd: "/".into(),
            machine: Machine::this(),
            artifacts: vec![ArtifactRef {
                name: "td3_weights".into(),
                path: "/cache/td3.bin".into(),
                bytes: 3,
                sha256: "ba78".into(),
            }],
        },
        clock: ClockAnchor {
            monotonic_ns: 10,
            unix_ns: 1_700_000_000_000_000_000,
            uncertainty_ns: 40,
        },
    }
}

#[test]
fn round_trip_and_truncation_loses_at_most_the_last_chunk() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("r.run");
    let rs = rows(3000);
    let mut rec = Recorder::create(&path, header()).unwrap();
    for r in &rs {
        rec.step(*r).unwrap();
    }
    let ev = RunEvent {
        t_ns: 5,
        step: 7,
        role: Some(Role::Td3),
        kind: EventKind::Malformed {
            reason: Reason::BadPosterior,
        },
        detail: "sum 1.2".into(),
    };
    rec.event(ev.clone()).unwrap();
    let summary = RunSummary {
        steps_run: 3000,
        metrics: Metrics::default(),
        misses: [0, 1, 0],
        malformed: [0; 3],
        late: [0; 3],
        interrupted: false,
        degraded_steps: 1,
        lost_steps: 0,
        duplicated_steps: 0,
        restarts: [0, 0, 1, 0],
        clock_end: ClockAnchor {
            monotonic_ns: 99,
            unix_ns: 1_700_000_000_000_000_089,
            uncertainty_ns: 30,
        },
    };
    let out = rec.finish(summary).unwrap();
    let f = read_all(&out).unwrap();
    assert_eq!(f.header, header());
    assert_eq!(f.steps, rs);
    assert_eq!(f.events, vec![ev]);
    assert_eq!(f.summary, Some(summary));
    assert_eq!(f.damaged, None);

    // Cut the file in the middle of the last chunk: everything before it survives.
    let bytes = std::fs::read(&out).unwrap();
    let cut = dir.path().join("cut.run");
    std::fs::write(&cut, &bytes[..bytes.len() - 10]).unwrap();
    let g = read_all(&cut).unwrap();
    assert!(g.damaged.is_some());
    assert_eq!(g.steps.len(), 2048);
    assert_eq!(g.steps[..], rs[..2048]);

    let mut bad = bytes.clone();
    bad[0] = b'X';
    std::fs::write(&cut, &bad).unwrap();
    assert!(matches!(
        RunReader::open(&cut),
        Err(RecorderError::BadMagic { .. })
    ));
    let mut bad = bytes;
    bad[8] = 9;
    std::fs::write(&cut, &bad).unwrap();
    assert!(matches!(
        RunReader::open(&cut),
        Err(RecorderError::WrongVersion { found: 9, .. })
    ));
    // A file of the format before the fault events.
    bad[8] = 1;
    std::fs::write(&cut, &bad).unwrap();
    let e = RunReader::open(&cut).err().unwrap().to_string();
    assert!(
        e.contains("version 1") && e.contains("record the run again"),
        "{e}"
    );
}

/// A small finished run file (3 chunks: header, 1024 + 1 steps and an event, summary).
fn small_run(dir: &Path) -> Vec<u8> {
    let path = dir.join("s.run");
    let mut rec = Recorder::create(&path, header()).unwrap();
    for r in rows(CHUNK_ENTRIES as u64 + 1) {
        rec.step(r).unwrap();
    }
    rec.event(RunEvent {
        t_ns: 1,
        step: 2,
        role: Some(Role::Human),
        kind: EventKind::Died,
        detail: "signal 9".into(),
    })
    .unwrap();
    let summary = RunSummary {
        steps_run: CHUNK_ENTRIES as u64 + 1,
        metrics: Metrics::default(),
        misses: [0; 3],
        malformed: [0; 3],
        late: [0; 3],
        interrupted: false,
        degraded_steps: 0,
        lost_steps: 0,
        duplicated_steps: 0,
        restarts: [0; 4],
        clock_end: ClockAnchor::default(),
    };
    std::fs::read(rec.finish(summary).unwrap()).unwrap()
}

/// `raw` deflated, as a format-5 chunk's payload is.
fn deflated(raw: &[u8]) -> Vec<u8> {
    let mut z = flate2::write::DeflateEncoder::new(Vec::new(), flate2::Compression::fast());
    z.write_all(raw).unwrap();
    z.finish().unwrap()
}

/// The file header and one chunk framing `payload` with a correct checksum.
fn framed(payload: &[u8]) -> Vec<u8> {
    framed_as(VERSION, payload)
}

/// [`framed`] in format `version`.
fn framed_as(version: u32, payload: &[u8]) -> Vec<u8> {
    let mut b = Vec::new();
    b.extend_from_slice(&MAGIC);
    b.extend_from_slice(&version.to_le_bytes());
    b.extend_from_slice(&0u32.to_le_bytes());
    b.extend_from_slice(&(payload.len() as u32).to_le_bytes());
    b.extend_from_slice(&crc32fast::hash(payload).to_le_bytes());
    b.extend_from_slice(payload);
    b
}

#[test]
fn from_bytes_reads_what_the_file_reader_reads() {
    let dir = tempfile::tempdir().unwrap();
    let bytes = small_run(dir.path());
    let on_disk = read_all(&dir.path().join("s.run")).unwrap();
    let in_memory = read_all_from_bytes(bytes.clone(), Path::new("mem.run")).unwrap();
    assert_eq!(in_memory, on_disk);
    assert_eq!(in_memory.steps.len(), CHUNK_ENTRIES + 1);
    let e = RunReader::from_bytes(bytes[..10].to_vec(), Path::new("mem.run"))
        .err()
        .unwrap();
    assert!(e.to_string().contains("mem.run"), "{e}");
}

#[test]
fn runfile_huge_string_claim_in_a_valid_chunk_is_refused() {
    // Regression: a chunk whose CRC matches but whose payload claims a string of 2^40
    // bytes made bincode (no limit) try to allocate it: an abort, not an error.
    // No step rows (varint 0), then the other entries: a Vec of length 1, its place (0),
    // variant 0 (Header), `run` of length 2^40 (varint 0xfd + u64).
    let mut raw = vec![0u8, 1u8, 0u8, 0u8, 0xfd];
    raw.extend_from_slice(&(1u64 << 40).to_le_bytes());
    raw.extend_from_slice(b"abc");
    let e = RunReader::from_bytes(framed(&raw), Path::new("x.run"))
        .err()
        .unwrap();
    assert!(
        matches!(&e, RecorderError::NoHeader { detail, .. } if detail.contains("does not decode")),
        "{e}"
    );
    // Format 5's layout (deflated, entries without places) likewise.
    let mut raw = vec![0u8, 1u8, 0u8, 0xfd];
    raw.extend_from_slice(&(1u64 << 40).to_le_bytes());
    raw.extend_from_slice(b"abc");
    let e = RunReader::from_bytes(framed_as(5, &deflated(&raw)), Path::new("x.run"))
        .err()
        .unwrap();
    assert!(
        matches!(&e, RecorderError::NoHeader { detail, .. } if detail.contains("does not decode")),
        "{e}"
    );
}

#[test]
fn runfile_chunk_length_beyond_the_file_is_not_allocated() {
    // A 24-byte file whose chunk claims 256 MiB: reported as truncated (the reader used to
    // allocate the claimed length before reading).
    let mut b = framed(&[]);
    b[16..20].copy_from_slice(&MAX_CHUNK.to_le_bytes());
    let e = RunReader::from_bytes(b, Path::new("x.run")).err().unwrap();
    assert!(
        e.to_string()
            .contains("truncated chunk: 268435456 bytes expected, the file ends after 0"),
        "{e}"
    );
}

use proptest::prelude::*;

proptest! {
    #![proptest_config(ProptestConfig {
        cases: std::env::var("PROPTEST_CASES").ok().and_then(|c| c.parse().ok()).unwrap_or(64),
        ..ProptestConfig::default()
    })]

    #[test]
    fn runfile_mutations_never_panic(
        flips in proptest::collection::vec((any::<usize>(), any::<u8>()), 0..8),
        cut in any::<usize>(),
        payload in proptest::collection::vec(any::<u8>(), 0..256),
    ) {
        // Whole files (checksums then mostly fail) and arbitrary payloads in valid chunks
        // (the bincode decoder itself sees the bytes).
        static RUN: std::sync::OnceLock<Vec<u8>> = std::sync::OnceLock::new();
        let mut bytes = RUN
            .get_or_init(|| small_run(tempfile::tempdir().unwrap().path()))
            .clone();
        for &(i, b) in &flips {
            let n = bytes.len();
            bytes[i % n] = b;
        }
        bytes.truncate(cut % (bytes.len() + 1));
        let _ = read_all_from_bytes(bytes, Path::new("p.run"));
        let _ = read_all_from_bytes(framed(&payload), Path::new("p.run"));
        // Format 7: a step count, no other entries, then arbitrary step columns (the header
        // chunk first, so the columns are decoded).
        static HEAD: std::sync::OnceLock<Vec<u8>> = std::sync::OnceLock::new();
        let head = HEAD.get_or_init(|| {
            let mut b = Vec::new();
            writer::Framer::new().frame(&[Entry::Header(header())], &mut b).unwrap();
            b
        });
        let mut counted = vec![3u8, 0];
        counted.extend_from_slice(&payload);
        let mut file = framed(&[]);
        file.truncate(16);
        file.extend_from_slice(head);
        file.extend_from_slice(&framed(&counted)[16..]);
        let _ = read_all_from_bytes(file, Path::new("p.run"));
        // Format 5: arbitrary bytes behind a valid deflate stream: the step count, the packed
        // timestamps and the bincode decoder see them.
        let _ = read_all_from_bytes(framed_as(5, &deflated(&payload)), Path::new("p.run"));
        let mut counted = vec![3u8, 0, 0, 0];
        counted.extend_from_slice(&payload);
        let _ = read_all_from_bytes(framed_as(5, &deflated(&counted)), Path::new("p.run"));
    }
}

#[test]
fn a_run_file_is_the_users_only_while_written_and_after() {
    use std::os::unix::fs::PermissionsExt as _;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("runs").join("r.run");
    let mode = |q: &Path| std::fs::metadata(q).unwrap().permissions().mode() & 0o777;
    let rec = Recorder::create(&path, header()).unwrap();
    let mut partial = path.as_os_str().to_owned();
    partial.push(".partial");
    assert_eq!(mode(Path::new(&partial)), 0o600);
    assert_eq!(mode(&dir.path().join("runs")), 0o700);
    let summary = RunSummary {
        steps_run: 0,
        metrics: Metrics::default(),
        misses: [0; 3],
        malformed: [0; 3],
        late: [0; 3],
        interrupted: false,
        degraded_steps: 0,
        lost_steps: 0,
        duplicated_steps: 0,
        restarts: [0; 4],
        clock_end: ClockAnchor::default(),
    };
    let out = rec.finish(summary).unwrap();
    assert_eq!(mode(&out), 0o600);
}

#[test]
fn a_recorder_dropped_without_finishing_keeps_every_step_in_its_partial_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("d.run");
    let rs = rows(1500);
    {
        let mut rec = Recorder::create(&path, header()).unwrap();
        for r in &rs {
            rec.step(*r).unwrap();
        }
    }
    assert!(!path.exists());
    let f = read_all(&path).unwrap();
    assert_eq!(f.steps, rs);
    assert_eq!(f.summary, None);
    assert_eq!(f.damaged, None);
}

#[test]
fn trailing_bytes_after_a_chunks_entries_are_damage() {
    // A valid header chunk, then a chunk whose raw payload has junk after its entries.
    let dir = tempfile::tempdir().unwrap();
    let bytes = small_run(dir.path());
    let mut raw = vec![0u8];
    raw.extend(
        bincode::serde::encode_to_vec(Vec::<u8>::new(), bincode::config::standard()).unwrap(),
    );
    raw.extend_from_slice(b"junk");
    let payload = raw;
    // Keep the file header and the first (header) chunk of the real file.
    let first = u32::from_le_bytes(bytes[16..20].try_into().unwrap()) as usize;
    let mut b = bytes[..16 + 8 + first].to_vec();
    b.extend_from_slice(&(payload.len() as u32).to_le_bytes());
    b.extend_from_slice(&crc32fast::hash(&payload).to_le_bytes());
    b.extend_from_slice(&payload);
    let f = read_all_from_bytes(b, Path::new("t.run")).unwrap();
    assert!(
        f.damaged
            .as_deref()
            .unwrap_or("")
            .contains("4 bytes after its entries"),
        "{:?}",
        f.damaged
    );
}

/// The `Rejected` event (appended to the event kinds in version 6) round-trips, and a version
/// before the oldest read is refused with the range read.
#[test]
fn rejected_events_round_trip_and_older_versions_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("rej.run");
    let mut rec = Recorder::create(&path, header()).unwrap();
    let ev = RunEvent {
        t_ns: 9,
        step: 3,
        role: Some(Role::Td3),
        kind: EventKind::Rejected {
            reason: Reason::WrongRun,
            sender: 4242,
            frames: 17,
        },
        detail: "wrong-run: 17 frame(s) claiming step 3 from pid 4242".into(),
    };
    rec.event(ev.clone()).unwrap();
    let out = rec.finish(RunSummary::default()).unwrap();
    assert_eq!(read_all(&out).unwrap().events, vec![ev]);
    assert_eq!(
        EventKind::Rejected {
            reason: Reason::WrongRun,
            sender: 0,
            frames: 1
        }
        .name(),
        "rejected"
    );
    let mut old = small_run(dir.path());
    assert_eq!(old[8..12], VERSION.to_le_bytes());
    old[8..12].copy_from_slice(&4u32.to_le_bytes());
    let p4 = dir.path().join("v4.run");
    std::fs::write(&p4, &old).unwrap();
    let e = RunReader::open(&p4).err().unwrap().to_string();
    assert!(e.contains("versions 5 to 7"), "{e}");
}

#[test]
fn format_5_and_6_files_are_still_read() {
    // Written as format 5's (and 6's) writer did: deflated chunks, the header alone in the first.
    for version in [5u32, 6] {
        let rs = rows(CHUNK_ENTRIES as u64 + 7);
        let ev = RunEvent {
            t_ns: 9,
            step: 3,
            role: None,
            kind: EventKind::Cleanup,
            detail: "x".into(),
        };
        let mut b = Vec::new();
        b.extend_from_slice(&MAGIC);
        b.extend_from_slice(&version.to_le_bytes());
        b.extend_from_slice(&0u32.to_le_bytes());
        let mut second: Vec<Entry> = rs[CHUNK_ENTRIES..]
            .iter()
            .map(|r| Entry::Step(*r))
            .collect();
        second.insert(2, Entry::Event(ev.clone()));
        second.push(Entry::Summary(RunSummary::default()));
        let chunks = [
            vec![Entry::Header(header())],
            rs[..CHUNK_ENTRIES]
                .iter()
                .map(|r| Entry::Step(*r))
                .collect(),
            second,
        ];
        for c in &chunks {
            let payload = v5::encode(c, 1).unwrap();
            b.extend_from_slice(&(payload.len() as u32).to_le_bytes());
            b.extend_from_slice(&crc32fast::hash(&payload).to_le_bytes());
            b.extend_from_slice(&payload);
        }
        let f = read_all_from_bytes(b, Path::new("v5.run")).unwrap();
        assert_eq!(f.header, header());
        assert_eq!(f.steps, rs);
        assert_eq!(f.events, vec![ev]);
        assert_eq!(f.summary, Some(RunSummary::default()));
        assert_eq!(f.damaged, None);
    }
}

#[test]
fn events_keep_their_place_among_the_steps() {
    // An event between two step rows comes back between them.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("e.run");
    let rs = rows(5);
    let ev = |step| RunEvent {
        t_ns: step,
        step,
        role: Some(Role::Blocker),
        kind: EventKind::DeadlineMiss,
        detail: String::new(),
    };
    let mut rec = Recorder::create(&path, header()).unwrap();
    rec.event(ev(0)).unwrap();
    for r in &rs[..2] {
        rec.step(*r).unwrap();
    }
    rec.event(ev(2)).unwrap();
    for r in &rs[2..] {
        rec.step(*r).unwrap();
    }
    rec.event(ev(5)).unwrap();
    let out = rec.finish(RunSummary::default()).unwrap();
    let (_, reader) = RunReader::open(&out).unwrap();
    let order: Vec<String> = reader
        .map(|e| match e {
            Entry::Step(s) => format!("s{}", s.record.step),
            Entry::Event(e) => format!("e{}", e.step),
            Entry::Summary(_) => "summary".into(),
            Entry::Header(_) => "header".into(),
        })
        .collect();
    assert_eq!(
        order,
        ["e0", "s0", "s1", "e2", "s2", "s3", "s4", "e5", "summary"]
    );
}
