//! The run file, format 7 (step rows as predicted, bit-packed columns, a writer thread) against
//! the peer, format 4 (each chunk the plain bincode of its entries, written on the caller's thread),
//! on the same 10 240 steps: the time to write a whole file (create, every step, finish) and to
//! read it back, and the bytes per step of each. `scripts/bench_runfile.sh` prints the ratios.
//!
//! The rows are a default run's: the grid, TD3-like proto-actions and blocker risks that depend
//! on the state only, human posteriors that change every step, and a lockstep loop's timestamps
//! with tens of microseconds of jitter (seeded).

use copilot_core::decision_tree::{decide, StepInputs, TreeConfig};
use copilot_core::evaluator::StepRecord;
use copilot_core::Scheme;
use copilot_env::{EnvConfig, EnvVariant, GridEnv, OraclePolicy};
use copilot_protocol::agent::{BlockerOutput, HumanOutput, MachineOutput};
use copilot_protocol::geometry::Move;
use copilot_runfile::recorder::{
    read_all, Entry, Recorder, RunHeader, RunMode, RunSummary, StepRow, StepTimes, CHUNK_ENTRIES,
    MAGIC,
};
use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use rand::{Rng, SeedableRng};
use std::io::{Read, Write};
use std::path::Path;

const STEPS: usize = 10 * CHUNK_ENTRIES;

fn rows() -> Vec<StepRow> {
    let mut rng = rand::rngs::StdRng::seed_from_u64(7);
    let mut env = GridEnv::new(EnvConfig::new(EnvVariant::Visible), 3).unwrap();
    let mut t = 10_000_000_000_000u64;
    let jitter = |rng: &mut rand::rngs::StdRng, base: u64| base + rng.random_range(0..20_000);
    (0..STEPS as u64)
        .map(|step| {
            let state = env.full_state();
            let o = state.obs;
            let a = OraclePolicy::decide(&o);
            // Depends on the state only, as a trained network's output does.
            let f =
                |k: i32| ((o.player.x * 31 + o.player.y * 17 + o.target.x * 7 + k) as f32).sin();
            let mut p = [0f32; 4];
            for x in &mut p {
                *x = rng.random::<f32>();
            }
            let sum: f32 = p.iter().sum();
            let p = p.map(|x| x / sum);
            let inputs = StepInputs {
                human: Some(HumanOutput {
                    a_fc: a,
                    a_bp: Move::ALL[rng.random_range(0..4)],
                    p_fc: p,
                    p_bp: [p[1], p[0], p[3], p[2]],
                    gives_input: false,
                    intent: a,
                }),
                td3: Some(MachineOutput {
                    action: a,
                    proto: [f(0), f(1), f(2), f(3)],
                }),
                blocker: Some(BlockerOutput {
                    risk: [f(4).abs() * 1e-3, 0.0, 0.0, f(5).abs() * 1e-3],
                    risky: [false; 4],
                }),
            };
            let decision = decide(Scheme::CoFb, &TreeConfig::default(), &inputs);
            let info = env.step_action(decision.executed);
            let s = jitter(&mut rng, t);
            let state_in = jitter(&mut rng, s + 15_000);
            let obs_sent = s - 60_000 - rng.random_range(0..10_000);
            let recv = [
                jitter(&mut rng, s + 20_000),
                jitter(&mut rng, obs_sent + 30_000),
                jitter(&mut rng, s + 20_000),
            ];
            let sent = recv.map(|r| r + 5_000 + rng.random_range(0..10_000));
            let inn = sent.map(|x| x + 40_000 + rng.random_range(0..20_000));
            let action = inn.iter().max().copied().unwrap_or(0) + 10_000;
            let env_recv = jitter(&mut rng, action + 30_000);
            t = jitter(&mut rng, env_recv + 60_000);
            StepRow {
                record: StepRecord {
                    step,
                    state,
                    inputs,
                    decision,
                    info,
                },
                times: StepTimes {
                    state_sent: s,
                    state_in,
                    agent_recv: recv,
                    agent_sent: sent,
                    agent_input_sent: [s, obs_sent, obs_sent],
                    agent_in: inn,
                    decide_ns: 1_500 + rng.random_range(0..1_000),
                    action_sent: action,
                    env_recv,
                    next_state_sent: t,
                    scheduled: 0,
                    human_source_ns: 0,
                },
                missed: 0,
                malformed: 0,
            }
        })
        .collect()
}

fn header() -> RunHeader {
    RunHeader {
        run: "bench".into(),
        scheme: Scheme::CoFb,
        env: EnvConfig::new(EnvVariant::Visible),
        steps: STEPS as u64,
        seed: 1,
        subject: 1,
        tree: TreeConfig::default(),
        mode: RunMode::Lockstep,
        wait: "event".into(),
        commands: Vec::new(),
        started_unix_ms: 0,
        provenance: Default::default(),
        clock: Default::default(),
    }
}

/// The peer: format 4's writer (each chunk the bincode of its entries, on this thread).
fn write_v4(path: &Path, rows: &[StepRow]) {
    let mut f = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    f.write_all(&MAGIC).unwrap();
    f.write_all(&4u32.to_le_bytes()).unwrap();
    f.write_all(&0u32.to_le_bytes()).unwrap();
    let chunk = |entries: &[Entry], f: &mut std::io::BufWriter<std::fs::File>| {
        let payload = bincode::serde::encode_to_vec(entries, bincode::config::standard()).unwrap();
        f.write_all(&(payload.len() as u32).to_le_bytes()).unwrap();
        f.write_all(&crc32fast::hash(&payload).to_le_bytes())
            .unwrap();
        f.write_all(&payload).unwrap();
    };
    chunk(&[Entry::Header(header())], &mut f);
    let mut pending = Vec::with_capacity(CHUNK_ENTRIES);
    for r in rows {
        pending.push(Entry::Step(*r));
        if pending.len() == CHUNK_ENTRIES {
            chunk(&pending, &mut f);
            pending.clear();
        }
    }
    pending.push(Entry::Summary(RunSummary::default()));
    chunk(&pending, &mut f);
    f.into_inner().unwrap().sync_all().unwrap();
}

/// The peer: format 4's reader.
fn read_v4(path: &Path) -> usize {
    let mut b = Vec::new();
    std::fs::File::open(path)
        .unwrap()
        .read_to_end(&mut b)
        .unwrap();
    let mut pos = 16;
    let mut steps = 0;
    while pos + 8 <= b.len() {
        let n = u32::from_le_bytes(b[pos..pos + 4].try_into().unwrap()) as usize;
        let crc = u32::from_le_bytes(b[pos + 4..pos + 8].try_into().unwrap());
        let payload = &b[pos + 8..pos + 8 + n];
        assert_eq!(crc32fast::hash(payload), crc);
        let (v, _): (Vec<Entry>, usize) =
            copilot_protocol::artifact::decode_payload(payload).unwrap();
        steps += v.iter().filter(|e| matches!(e, Entry::Step(_))).count();
        pos += 8 + n;
    }
    steps
}

fn write_v7(path: &Path, rows: &[StepRow]) -> std::path::PathBuf {
    let mut rec = Recorder::create(path, header()).unwrap();
    for r in rows {
        rec.step(*r).unwrap();
    }
    rec.finish(RunSummary::default()).unwrap()
}

fn bench(c: &mut Criterion) {
    let rows = rows();
    let dir = tempfile::tempdir().unwrap();
    let v4 = dir.path().join("v4.run");
    let v7 = dir.path().join("v7.run");
    write_v4(&v4, &rows);
    write_v7(&v7, &rows);
    assert_eq!(read_all(&v7).unwrap().steps, rows);
    assert_eq!(read_v4(&v4), STEPS);
    let size = |p: &Path| std::fs::metadata(p).unwrap().len() as f64 / STEPS as f64;
    println!(
        "bytes per step: format 4 {:.1}, format 7 {:.1} ({STEPS} steps)",
        size(&v4),
        size(&v7)
    );
    let mut g = c.benchmark_group("runfile");
    g.throughput(Throughput::Elements(STEPS as u64));
    g.sample_size(10);
    g.bench_function("write/format4-peer", |b| b.iter(|| write_v4(&v4, &rows)));
    g.bench_function("write/format7", |b| b.iter(|| write_v7(&v7, &rows)));
    g.bench_function("read/format4-peer", |b| b.iter(|| read_v4(&v4)));
    g.bench_function("read/format7", |b| {
        b.iter(|| read_all(&v7).unwrap().steps.len())
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
