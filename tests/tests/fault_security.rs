//! A process of another run, or of another protocol version or frame type, can neither join nor
//! inject into a run.

use crate::common::faults as fault_util;

use copilot_core::scheme::Scheme;
use copilot_ipc::{self as cipc, Receiver, Sender};
use copilot_protocol::frames::{Frame, Role, StateFrame, Td3Frame};
use copilot_protocol::services::{self, RunName};
use copilot_runtime::supervised::{self, Fault, FaultKind};
use iceoryx2::prelude::*;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// Same size and alignment as `Td3Frame`, another protocol version's type name.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("CopilotTd3FrameV2")]
#[repr(C)]
struct Td3FrameV2 {
    bytes: [u64; 9],
}

#[test]
fn another_type_or_version_cannot_open_the_service() {
    cipc::init();
    let run = fault_util::run_name("sec-type");
    let node = cipc::open_node(&run, Role::Orchestrator).unwrap();
    let _rx = Receiver::<Td3Frame>::open(&node, &run, &services::TD3).unwrap();
    assert_eq!(
        std::mem::size_of::<Td3FrameV2>(),
        std::mem::size_of::<Td3Frame>()
    );
    let rogue = cipc::node_builder()
        .unwrap()
        .create::<ipc::Service>()
        .unwrap();
    let name = ServiceName::new(&run.service(&services::TD3)).unwrap();
    let r = rogue
        .service_builder(&name)
        .publish_subscribe::<Td3FrameV2>()
        .history_size(services::qos::HISTORY)
        .subscriber_max_buffer_size(services::qos::SUBSCRIBER_BUFFER)
        .max_publishers(services::qos::MAX_PUBLISHERS)
        .max_subscribers(services::qos::MAX_SUBSCRIBERS)
        .max_nodes(services::qos::MAX_NODES)
        .open();
    let Err(e) = r else {
        panic!("a V2 frame type must not open a V1 service");
    };
    assert!(format!("{e:?}").contains("IncompatibleTypes"), "{e:?}");
}

#[test]
fn another_runs_services_are_disjoint() {
    let a = RunName::new("sec-a").unwrap();
    let b = RunName::new("sec-b").unwrap();
    for spec in services::ALL {
        assert_ne!(a.service(&spec), b.service(&spec));
    }
    assert_ne!(a.run_id(), b.run_id());
}

/// Publishes forged TD3 answers into the run for every state it sees: another run's id, an
/// unknown version, a bad magic, NaN, an out-of-range move, a future step, an answer to an
/// input older than the step, in turn.
fn injector(run: RunName, stop: Arc<AtomicBool>) -> u64 {
    let node = copilot_ipc::node_builder()
        .unwrap()
        .create::<ipc::Service>()
        .unwrap();
    let states = Receiver::<StateFrame>::open(&node, &run, &services::STATE).unwrap();
    let tx = Sender::<Td3Frame>::open(&node, &run, &services::TD3).unwrap();
    let id = run.run_id();
    let mut sent = 0u64;
    let mut k = 0u64;
    while !stop.load(Ordering::SeqCst) {
        let mut steps = Vec::new();
        states
            .drain(|s| steps.push((s.header.step, s.header.sent_ns)))
            .unwrap();
        for (step, state_sent) in steps {
            let m = copilot_protocol::agent::MachineOutput {
                action: copilot_protocol::geometry::Move::Up,
                proto: [0.0, 0.0, 1.0, 0.0],
            };
            let mut f = Td3Frame::new(id, step, &m);
            // Plausible timestamps: only the forged field is wrong.
            f.header.answers_ns = state_sent;
            f.header.received_ns = state_sent;
            match k % 7 {
                0 => f.header.run_id = copilot_protocol::services::run_id("another-run"),
                1 => f.header.version = 2,
                2 => f.header.magic = 0,
                3 => f.proto[1] = f32::NAN,
                4 => f.action = 9,
                5 => f.header_mut().step = step + 5,
                _ => f.header.answers_ns = 1,
            }
            k += 1;
            tx.send(f).unwrap();
            sent += 1;
        }
        let _ = states
            .listener()
            .timed_wait(|_| {}, std::time::Duration::from_millis(20));
    }
    sent
}

#[test]
fn forged_frames_are_rejected_by_reason_and_never_executed() {
    let steps = 400;
    let mut s = fault_util::spec("sec-inject", Scheme::CoFb, steps);
    let run = s.run.clone();
    // The real TD3 dies early and stays down: from then on every TD3 frame is forged.
    s.faults = s
        .faults
        .with_restart(copilot_runtime::supervisor::RestartPolicy::Never);
    s.schedule.push(Fault {
        role: Role::Td3,
        step: 10,
        kind: FaultKind::Kill,
    });
    let stop = Arc::new(AtomicBool::new(false));
    let (r2, s2) = (run.clone(), stop.clone());
    let inj = std::thread::spawn(move || injector(r2, s2));
    let r = supervised::run(s).expect("run");
    stop.store(true, Ordering::SeqCst);
    let sent = inj.join().unwrap();
    assert!(sent > 100, "injector sent {sent}");
    let td3 = r.inputs.malformed.get("td3").cloned().unwrap_or_default();
    for reason in [
        "wrong-run",
        "wrong-version",
        "bad-magic",
        "not-finite",
        "out-of-range",
        "wrong-step",
        "stale-timestamp",
    ] {
        assert!(
            td3.get(reason).copied().unwrap_or(0) > 0,
            "{reason}: {td3:?}"
        );
    }
    // Not one step after the kill used a TD3 answer: every one is degraded with TD3 missing
    // (the real agent may still have answered step 10 itself just before the SIGKILL). A step
    // whose forged frame came before the death was seen counts as malformed: missing at once.
    let count = |why: &str| r.inputs.degraded_by.get(why).copied().unwrap_or(0);
    let missing = count("td3:dead") + count("td3:malformed");
    assert!(
        missing >= steps - 11,
        "td3 missing on {missing} steps: {:?}",
        r.inputs.degraded_by
    );
}

#[test]
fn shared_memory_and_registry_files_are_private_to_the_user() {
    use std::os::unix::fs::MetadataExt;
    cipc::init();
    let run = fault_util::run_name("sec-perm");
    let node = cipc::open_node(&run, Role::Orchestrator).unwrap();
    let _tx = Sender::<Td3Frame>::open(&node, &run, &services::TD3).unwrap();
    let _rx = Receiver::<Td3Frame>::open(&node, &run, &services::TD3).unwrap();
    // SAFETY: geteuid has no preconditions.
    let uid = unsafe { libc_geteuid() };
    let mut seen = 0;
    let mut open_to_others = Vec::new();
    // The user's iceoryx2 namespace: its prefix in /dev/shm, its registry under its root.
    let cfg = cipc::namespace::config().unwrap();
    let prefix = cfg.global.prefix.as_str();
    let dirs = [
        "/dev/shm".to_string(),
        cfg.global.service_dir().to_string(),
        cfg.global.node_dir().to_string(),
    ];
    for dir in dirs {
        let Ok(rd) = std::fs::read_dir(&dir) else {
            continue;
        };
        for e in rd.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            if !name.starts_with(prefix) {
                continue;
            }
            let Ok(m) = e.metadata() else { continue };
            if m.uid() != uid || !m.is_file() {
                continue;
            }
            seen += 1;
            // The per-prefix 16-byte management file is shared by design (see DESIGN.md).
            if m.mode() & 0o077 != 0 && !name.ends_with(".global_mgmt") {
                open_to_others.push(format!("{dir}/{name} {:o}", m.mode() & 0o777));
            }
        }
    }
    assert!(seen > 0, "no iceoryx2 files found");
    assert!(open_to_others.is_empty(), "{open_to_others:?}");
}

extern "C" {
    #[link_name = "geteuid"]
    fn libc_geteuid() -> u32;
}

/// A malformed answer is missing at once: the step is decided by the fallback without waiting
/// for the deadline, under every restart policy, and counted by reason.
#[test]
fn a_malformed_answer_is_missing_at_once() {
    let mut s = fault_util::spec("sec-badmagic", Scheme::CoFb, 300);
    s.commands.insert(
        Role::Td3,
        fault_util::td3_with(&["--bad-magic-every", "10"]),
    );
    // restart-and-wait (chaos.toml): even the waiting policy does not wait for a malformed one.
    assert!(s.faults.roles.values().all(|c| c.restart.waits()));
    s.faults.input_timeout_ms = 60_000;
    let r = copilot_runtime::supervised::run(s).expect("run");
    assert_eq!(r.steps_done, 300);
    assert_eq!(
        r.inputs.malformed["td3"]["bad-magic"], 30,
        "{:?}",
        r.inputs.malformed
    );
    assert_eq!(r.inputs.degraded_by.get("td3:malformed"), Some(&30));
    // 30 deadlines of 60 s would be 30 minutes: the steps did not wait.
    assert!(r.elapsed_s < 120.0, "{} s", r.elapsed_s);
    assert_eq!(r.recovery.restarts.values().sum::<u32>(), 0);
}
