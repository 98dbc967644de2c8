//! Checksum-valid nonsense: chunks encoded by the writer's own encoder (so framing, columns and
//! CRC are right) around values no run records. Each must read as damage naming the field.

use super::tests::header;
use super::tests_support::rows;
use super::*;
use copilot_protocol::agent::{BlockerOutput, HumanOutput};
use copilot_protocol::geometry::{Move, Pos};

/// A run file: the file header, the run header's chunk, then one chunk per `chunks`.
fn file_with(head: &RunHeader, chunks: &[Vec<Entry>]) -> Vec<u8> {
    let mut b = Vec::new();
    b.extend_from_slice(&MAGIC);
    b.extend_from_slice(&VERSION.to_le_bytes());
    b.extend_from_slice(&0u32.to_le_bytes());
    let all = std::iter::once(vec![Entry::Header(head.clone())]).chain(chunks.iter().cloned());
    let mut framer = writer::Framer::new();
    let mut chunk = Vec::new();
    for entries in all {
        framer.frame(&entries, &mut chunk).unwrap();
        b.extend_from_slice(&chunk);
    }
    b
}

/// A step row with a human, TD3 and blocker answer, all valid.
fn row() -> StepRow {
    let mut r = rows(1)[0];
    r.record.inputs.human = Some(HumanOutput {
        a_fc: Move::Up,
        a_bp: Move::Left,
        p_fc: [0.7, 0.1, 0.1, 0.1],
        p_bp: [0.25; 4],
        gives_input: false,
        intent: Move::Up,
    });
    r.record.inputs.blocker = Some(BlockerOutput::from_risk([0.9, 0.0, 0.2, 0.5], 0.5));
    r.record.step = 5;
    r
}

/// Reads a file whose second chunk holds a valid row and then `bad`: the valid row survives,
/// the read stops at `bad` with a message containing every one of `want`.
fn assert_damaged(bad: StepRow, want: &[&str]) {
    let f = read_all_from_bytes(
        file_with(
            &header(),
            &[vec![
                Entry::Step(row()),
                Entry::Step(bad),
                Entry::Step(row()),
            ]],
        ),
        Path::new("v.run"),
    )
    .unwrap();
    let d = f.damaged.as_deref().unwrap_or("");
    assert!(d.starts_with("invalid entry: step 5: "), "{d}");
    for w in want {
        assert!(d.contains(w), "{w:?} not in {d:?}");
    }
    // The reader stops at the invalid entry: the row after it is not read.
    assert_eq!(f.steps, vec![row()]);
    assert_eq!(f.summary, None);
}

#[test]
fn a_valid_file_of_every_answer_reads_clean() {
    let mut edge = row();
    // The limits themselves are valid.
    edge.record.inputs.td3.as_mut().unwrap().proto = [
        copilot_protocol::validate::PROTO_LIMIT,
        -copilot_protocol::validate::PROTO_LIMIT,
        0.0,
        1.0,
    ];
    edge.record.inputs.blocker = Some(BlockerOutput::from_risk([1.0, 0.0, 0.0, 0.0], 0.5));
    edge.missed = 0b111;
    edge.malformed = 0b101;
    edge.record.state.obs.player = Pos::new(15, 0);
    let f = read_all_from_bytes(
        file_with(&header(), &[vec![Entry::Step(row()), Entry::Step(edge)]]),
        Path::new("v.run"),
    )
    .unwrap();
    assert_eq!(f.damaged, None);
    assert_eq!(f.steps, vec![row(), edge]);
}

#[test]
fn runfile_grid_size_and_cells_off_the_grid_are_damage() {
    let mut bad = row();
    bad.record.state.obs.size = -12;
    assert_damaged(bad, &["state", "size -12", "grid coordinates out of range"]);
    let mut bad = row();
    bad.record.state.obs.player = Pos::new(16, 3);
    assert_damaged(bad, &["state", "player Pos { x: 16, y: 3 }"]);
    let mut bad = row();
    bad.record.state.invisible = Some(Pos::new(2, -1));
    assert_damaged(bad, &["state", "invisible Some(Pos { x: 2, y: -1 })"]);
    // A size the frames accept but not the run's grid.
    let mut bad = row();
    bad.record.state.obs.size = 32;
    assert_damaged(bad, &["state.obs.size = 32", "the run header's grid is 16"]);
}

#[test]
fn runfile_posteriors_out_of_range_or_not_summing_to_one_are_damage() {
    for (p, why) in [
        ([-1e27, 0.5, 0.5, 0.0], "posterior outside [0, 1]"),
        ([1.5, 0.0, 0.0, 0.0], "posterior outside [0, 1]"),
        ([0.2, 0.2, 0.2, 0.2], "not summing to 1"),
        ([f32::NAN, 0.5, 0.5, 0.0], "NaN or infinite"),
    ] {
        let mut bad = row();
        bad.record.inputs.human.as_mut().unwrap().p_bp = p;
        assert_damaged(bad, &["inputs.human", "p_bp [", why]);
    }
    let mut bad = row();
    bad.record.inputs.human.as_mut().unwrap().p_fc = [1.5, 0.0, 0.0, 0.0];
    assert_damaged(bad, &["inputs.human", "p_fc [1.5, 0.0, 0.0, 0.0]"]);
}

#[test]
fn runfile_masks_beyond_the_three_agents_are_damage() {
    for m in [8u8, 219] {
        let mut bad = row();
        bad.malformed = m;
        assert_damaged(bad, &[&format!("malformed = {m}"), "bits"]);
        let mut bad = row();
        bad.missed = m;
        assert_damaged(bad, &[&format!("missed = {m}")]);
    }
}

#[test]
fn runfile_protos_risks_and_rewards_out_of_range_are_damage() {
    for (v, why) in [
        (1.2e24, "proto-action beyond"),
        (f32::NAN, "NaN or infinite"),
    ] {
        let mut bad = row();
        bad.record.inputs.td3.as_mut().unwrap().proto[1] = v;
        assert_damaged(bad, &["inputs.td3.proto", why]);
    }
    for (v, why) in [
        (1.5, "risk outside [0, 1]"),
        (f32::INFINITY, "NaN or infinite"),
    ] {
        let mut bad = row();
        bad.record.inputs.blocker.as_mut().unwrap().risk[3] = v;
        assert_damaged(bad, &["inputs.blocker.risk", why]);
    }
    let mut bad = row();
    bad.record.info.reward = f32::NAN;
    assert_damaged(bad, &["info.reward = NaN", "not finite"]);
}

#[test]
fn runfile_an_event_mask_beyond_the_agents_is_damage() {
    let ev = RunEvent {
        t_ns: 1,
        step: 9,
        role: None,
        kind: EventKind::Fallback {
            missing: 9,
            halted: false,
            unguarded: false,
        },
        detail: String::new(),
    };
    let f = read_all_from_bytes(
        file_with(&header(), &[vec![Entry::Step(row()), Entry::Event(ev)]]),
        Path::new("v.run"),
    )
    .unwrap();
    let d = f.damaged.unwrap_or_default();
    assert!(d.contains("event at step 9: fallback.missing = 9"), "{d}");
    assert!(f.events.is_empty());
}

#[test]
fn runfile_catch_up_events_are_read_back_and_a_skip_of_no_period_is_damage() {
    let ev = |kind| RunEvent {
        t_ns: 1,
        step: 9,
        role: None,
        kind,
        detail: "d".into(),
    };
    let good = [
        ev(EventKind::Reanchored { late_ns: 7_000 }),
        ev(EventKind::Skipped {
            late_ns: 7_000,
            periods: 3,
        }),
    ];
    let entries: Vec<Entry> = std::iter::once(Entry::Step(row()))
        .chain(good.iter().cloned().map(Entry::Event))
        .collect();
    let f = read_all_from_bytes(file_with(&header(), &[entries]), Path::new("c.run")).unwrap();
    assert_eq!(f.damaged, None);
    assert_eq!(f.events, good);
    assert_eq!(
        f.events.iter().map(|e| e.kind.name()).collect::<Vec<_>>(),
        ["re-anchored", "skipped-periods"]
    );
    let bad = ev(EventKind::Skipped {
        late_ns: 7_000,
        periods: 0,
    });
    let f = read_all_from_bytes(
        file_with(&header(), &[vec![Entry::Step(row()), Entry::Event(bad)]]),
        Path::new("c.run"),
    )
    .unwrap();
    let d = f.damaged.unwrap_or_default();
    assert!(
        d.contains("event at step 9: skipped-periods.periods = 0"),
        "{d}"
    );
    assert!(f.events.is_empty());
}

#[test]
fn runfile_an_invalid_run_header_is_refused() {
    let mut h = header();
    h.env.size = -12;
    let e = RunReader::from_bytes(file_with(&h, &[]), Path::new("h.run"))
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("h.run: the first chunk holds no run header: invalid entry: run header: env: ")
            && e.contains("size -12 must be in 2..=1024"),
        "{e}"
    );
    let mut h = header();
    h.mode = RunMode::Paced {
        rate_hz: f64::NAN,
        deadlines_ns: [1; 3],
    };
    let e = RunReader::from_bytes(file_with(&h, &[]), Path::new("h.run"))
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("mode.rate_hz = NaN"), "{e}");
}

#[test]
fn runfile_nonzero_reserved_header_bytes_are_refused() {
    let mut b = file_with(&header(), &[vec![Entry::Step(row())]]);
    assert!(read_all_from_bytes(b.clone(), Path::new("r.run")).is_ok());
    b[14] = 1;
    let e = RunReader::from_bytes(b, Path::new("r.run")).err().unwrap();
    assert!(
        matches!(
            e,
            RecorderError::Reserved {
                found: 0x0001_0000,
                ..
            }
        ),
        "{e}"
    );
    assert!(
        e.to_string().contains("reserved bytes") && e.to_string().contains("0x00010000"),
        "{e}"
    );
}
