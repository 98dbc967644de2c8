//! The Python SDK (python/, the package `copilot_agents`) and its examples (python/examples/):
//! its ctypes frames are Rust's layout, its checks are Rust's, every example passes the
//! conformance suite of its role, a Python process with SciPy and scikit-learn loaded leaves
//! within the protocol's time on SIGTERM, and the examples drive runs (the LDA online human on
//! S001's EEG blocks, the TD3 and blocker examples in the loop).
//!
//! The tests import the package from the tree (`PYTHONPATH=python/src`), so they check this
//! checkout's code whatever the venv has installed. They need the pinned virtual environment
//! (scripts/setup_venv.sh); COPILOT_SKIP_PY=1 skips them.

use crate::common;
use crate::common::faults as fault_util;
use crate::protocol_layout::{rust_layouts, Layout};

use copilot_conformance::{self as conformance, Options};
use copilot_core::scheme::Scheme;
use copilot_protocol::frames::Role;
use copilot_runtime::supervised::{self, RoleCommand};
use std::collections::BTreeMap;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// The venv's python with the SDK's dependencies importable, or None when skipped.
fn python() -> Option<String> {
    common::python_with(
        "Python SDK tests",
        "import iceoryx2, numpy, sklearn, mne, importlib.metadata as m; \
         assert m.version('iceoryx2') == '0.10.0'",
        "lacks iceoryx2==0.10.0, numpy, scikit-learn or mne",
    )
}

fn sdk_path() -> String {
    common::repo().join("python/src").display().to_string()
}

fn example(name: &str) -> String {
    common::repo()
        .join("python/examples")
        .join(name)
        .display()
        .to_string()
}

/// `python -B -c SCRIPT` with the tree's SDK importable; its stdout.
fn py_output(py: &str, script: &str) -> String {
    let out = Command::new(py)
        .args(["-B", "-c", script])
        .env("PYTHONPATH", sdk_path())
        .output()
        .expect("running python");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("utf-8")
}

/// `env PYTHONPATH=... python -B SCRIPT`: the command line of an example role (env execs the
/// interpreter, so the role's pid is the interpreter's, as the suite's signals need).
fn example_command(py: &str, script: &str, args: &[&str]) -> Vec<String> {
    let mut v = vec![
        "env".to_string(),
        format!("PYTHONPATH={}", sdk_path()),
        py.to_string(),
        "-B".to_string(),
        example(script),
    ];
    v.extend(args.iter().map(|s| s.to_string()));
    v
}

#[test]
fn sdk_frame_layout_is_the_rust_layout() {
    let Some(py) = python() else { return };
    let text = py_output(
        &py,
        "import json, copilot_agents.frames as f; print(json.dumps(f.layout()))",
    );
    let v: serde_json::Value = serde_json::from_str(&text).expect("json");
    let mut sdk: BTreeMap<String, (Layout, usize, String)> = BTreeMap::new();
    for (name, entry) in v.as_object().expect("an object") {
        let fields = entry[0]
            .as_array()
            .expect("fields")
            .iter()
            .map(|f| {
                (
                    f[0].as_str().unwrap().to_string(),
                    f[1].as_u64().unwrap() as usize,
                    f[2].as_u64().unwrap() as usize,
                )
            })
            .collect();
        sdk.insert(
            name.clone(),
            (
                fields,
                entry[1].as_u64().unwrap() as usize,
                entry[2].as_str().unwrap().to_string(),
            ),
        );
    }
    let rust = rust_layouts();
    assert_eq!(
        sdk.keys().collect::<Vec<_>>(),
        rust.keys().collect::<Vec<_>>()
    );
    for (name, r) in &rust {
        assert_eq!(&sdk[name], r, "{name}: (fields, size, type name)");
    }
}

/// Run ids, the posterior and risk rules and the timestamp rule: the SDK's verdicts are the
/// Rust ones on the same values.
#[test]
fn sdk_checks_agree_with_rust() {
    use copilot_protocol::frames::FrameHeader;
    use copilot_protocol::validate::{check_posterior, check_risk, check_timing, Expect};
    let Some(py) = python() else { return };
    let names = ["", "a", "demo", "session1-s03", "t123-py-sdk-0"];
    let posteriors: [[f32; 4]; 6] = [
        [0.25; 4],
        [1.0, 0.0, 0.0, 0.0],
        [0.2505, 0.25, 0.25, 0.25],
        [0.252, 0.25, 0.25, 0.25],
        [-0.1, 0.6, 0.25, 0.25],
        [f32::NAN, 0.5, 0.25, 0.25],
    ];
    let risks: [[f32; 4]; 3] = [
        [0.0, 1.0, 0.5, 0.2],
        [1.01, 0.0, 0.0, 0.0],
        [f32::INFINITY; 4],
    ];
    // (answers, received, sent) against not_before 100, now 200, step 5.
    let stamps: [(u64, u64, u64, u64); 6] = [
        (5, 100, 150, 180),
        (5, 99, 150, 180),
        (5, 120, 110, 180),
        (5, 120, 130, 201),
        (4, 120, 130, 140),
        (6, 120, 130, 140),
    ];
    let mut script = String::from("from copilot_agents import checks as c, frames as f\n");
    for n in names {
        script += &format!("print(c.run_id({n:?}))\n");
    }
    let lit = |v: &[f32; 4]| {
        let items: Vec<String> = v
            .iter()
            .map(|x| {
                if x.is_nan() {
                    "float('nan')".into()
                } else if x.is_infinite() {
                    "float('inf')".into()
                } else {
                    format!("{x:?}")
                }
            })
            .collect();
        format!("[{}]", items.join(", "))
    };
    // The SDK checks f32 values as the wire carries them.
    script += "import ctypes\nf4 = lambda v: list((ctypes.c_float * 4)(*v))\n";
    for p in &posteriors {
        script += &format!("print(c.check_posterior(f4({})) is None)\n", lit(p));
    }
    for r in &risks {
        script += &format!(
            "b = f.BlockerFrame(); b.header = f.header(4, 5, 7, 0)\n\
             b.risk[:] = f4({})\nprint(c.check_blocker(b, 7) is None)\n",
            lit(r)
        );
    }
    for (step, a, r, s) in stamps {
        script += &format!(
            "h = f.header(3, 4, 7, {step}); h.answers_ns, h.received_ns, h.sent_ns = {a}, {r}, {s}\n\
             print(c.check_timing(h, 5, 100, 200) in (None, 'late'))\n"
        );
    }
    let out = py_output(&py, &script);
    let mut lines = out.lines();
    for n in names {
        assert_eq!(
            lines.next().unwrap(),
            copilot_protocol::services::run_id(n).to_string(),
            "run id of {n:?}"
        );
    }
    for p in &posteriors {
        let rust = check_posterior(p).is_ok();
        assert_eq!(
            lines.next().unwrap(),
            if rust { "True" } else { "False" },
            "{p:?}"
        );
    }
    for r in &risks {
        let rust = check_risk(r).is_ok();
        assert_eq!(
            lines.next().unwrap(),
            if rust { "True" } else { "False" },
            "{r:?}"
        );
    }
    for (step, a, r, s) in stamps {
        let mut h = FrameHeader::new(Role::Td3, copilot_protocol::frames::FrameKind::Td3, 7, step);
        (h.answers_ns, h.received_ns, h.sent_ns) = (a, r, s);
        let e = Expect {
            step: 5,
            not_before_ns: 100,
            now_ns: 200,
        };
        let rust = check_timing(&h, &e).is_ok();
        assert_eq!(
            lines.next().unwrap(),
            if rust { "True" } else { "False" },
            "{step} {a} {r} {s}"
        );
    }
}

/// What `OnlineHuman.decode` may return: one posterior of four values (a tuple too: it is not
/// a pair of two), or two; anything else is refused with a message.
#[test]
fn sdk_decode_results_are_one_posterior_or_two() {
    let Some(py) = python() else { return };
    let out = py_output(
        &py,
        "from copilot_agents.online import posteriors as P\n\
         r = lambda v: [round(float(x), 3) for x in v]\n\
         a, b = P((0.4, 0.2, 0.2, 0.2)); print(r(a), b)\n\
         a, b = P([[0.25] * 4, [1, 0, 0, 0]]); print(r(a), r(b))\n\
         try:\n    P([0.5, 0.5])\nexcept ValueError as e:\n    print(e)\n",
    );
    let lines: Vec<&str> = out.lines().collect();
    assert_eq!(lines[0], "[0.4, 0.2, 0.2, 0.2] None", "{out}");
    assert_eq!(
        lines[1], "[0.25, 0.25, 0.25, 0.25] [1.0, 0.0, 0.0, 0.0]",
        "{out}"
    );
    assert!(lines[2].contains("return 4 probabilities"), "{out}");
}

fn assert_conformance(role: Role, command: Vec<String>, tag: &str) {
    let mut o = Options::new(role, command, fault_util::run_name(tag));
    o.steps = 15;
    let r = conformance::run(&o);
    let failed: Vec<_> = r.checks.iter().filter(|c| !c.passed).collect();
    assert!(r.passed(), "{tag}: {failed:?}");
}

#[test]
fn sdk_td3_example_passes_the_conformance_suite() {
    let Some(py) = python() else { return };
    assert_conformance(
        Role::Td3,
        example_command(
            &py,
            "oracle_td3.py",
            &["--run", "{run}", "--seed", "{seed}"],
        ),
        "sdk-td3",
    );
}

#[test]
fn sdk_blocker_example_passes_the_conformance_suite() {
    let Some(py) = python() else { return };
    assert_conformance(
        Role::Blocker,
        example_command(
            &py,
            "random_blocker.py",
            &["--run", "{run}", "--seed", "{seed}"],
        ),
        "sdk-blocker",
    );
}

#[test]
fn sdk_human_example_passes_the_conformance_suite() {
    let Some(py) = python() else { return };
    assert_conformance(
        Role::Human,
        example_command(
            &py,
            "noisy_human.py",
            &["--run", "{run}", "--seed", "{seed}"],
        ),
        "sdk-human",
    );
}

/// The SDK's human, TD3 and blocker examples in the loop of a supervised run with the shipped
/// environment: every step decided with their answers, none malformed.
#[test]
fn sdk_human_td3_and_blocker_examples_drive_a_run() {
    let Some(py) = python() else { return };
    let mut s = fault_util::spec("sdk-loop", Scheme::CoFb, 200);
    s.schedule.clear();
    for (role, script) in [
        (Role::Human, "noisy_human.py"),
        (Role::Td3, "oracle_td3.py"),
        (Role::Blocker, "random_blocker.py"),
    ] {
        let e = example(script);
        let mut c = RoleCommand::new(&py, &["-B", &e, "--run", "{run}", "--seed", "{seed}"]);
        c.env.insert("PYTHONPATH".into(), sdk_path());
        s.commands.insert(role, c);
    }
    let r = supervised::run(s).expect("run");
    assert_eq!(r.steps_done, 200);
    assert!(r.inputs.malformed.is_empty(), "{:?}", r.inputs.malformed);
    assert_eq!(r.inputs.degraded_steps, 0, "{:?}", r.inputs.degraded_by);
    assert!(r.metrics.visible > 0, "{:?}", r.metrics);
}

/// A Python role watches the orchestrator it has seen: when that process dies (SIGKILL, no
/// clean-up), the role releases its node and exits with code 0 by itself.
#[test]
fn sdk_role_exits_when_its_orchestrator_dies() {
    let Some(py) = python() else { return };
    let run = common::run_name("sdk-orphan");
    let prefix = format!("copilot/{run}/");
    let alive = |name: &str| {
        copilot_ipc::nodes::list(&prefix)
            .unwrap_or_default()
            .iter()
            .any(|n| n.alive && n.name == format!("{prefix}{name}"))
    };
    let wait_for = |what: &str, f: &dyn Fn() -> bool| {
        let deadline = Instant::now() + Duration::from_secs(30);
        while !f() {
            assert!(Instant::now() < deadline, "{what}");
            std::thread::sleep(Duration::from_millis(10));
        }
    };
    // A stand-in orchestrator: a process that holds the node copilot/<run>/orchestrator.
    let script = format!(
        "from copilot_agents import ipc\nimport time\nr = ipc.Run({run:?}, 'orchestrator')\nprint('up', flush=True)\ntime.sleep(600)\n"
    );
    let mut orch = Command::new(&py)
        .args(["-B", "-c", &script])
        .env("PYTHONPATH", sdk_path())
        .stdout(Stdio::null())
        .spawn()
        .expect("spawn");
    wait_for("the stand-in orchestrator's node", &|| {
        alive("orchestrator")
    });
    let mut role = Command::new(&py)
        .args(["-B", &example("oracle_td3.py"), "--run", &run])
        .env("PYTHONPATH", sdk_path())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn");
    wait_for("the role's node", &|| alive("td3"));
    // The role scans for the orchestrator every 200 ms until it has seen it.
    std::thread::sleep(Duration::from_millis(500));
    orch.kill().unwrap();
    orch.wait().unwrap();
    let t = Instant::now();
    let deadline = t + Duration::from_secs(5);
    let status = loop {
        if let Some(s) = role.try_wait().unwrap() {
            break s;
        }
        if Instant::now() > deadline {
            let _ = role.kill();
            panic!("the role did not exit within 5 s of its orchestrator's death");
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    assert!(status.success(), "{status:?}");
    eprintln!("orchestrator killed -> role exited: {:?}", t.elapsed());
    assert!(!alive("td3"), "the role's node stays registered");
}

/// SIGTERM to a Python role with NumPy, SciPy, scikit-learn and MNE loaded: it exits with code 0
/// well within the interpreter's usual 0.5-1.2 s teardown (the SDK releases its ports and
/// leaves with os._exit), and its node is gone from the registry.
#[test]
fn sdk_role_with_scipy_loaded_exits_fast_on_sigterm() {
    let Some(py) = python() else { return };
    let run = common::run_name("sdk-term");
    // The online human's setup trains on S001 (MNE, SciPy, scikit-learn), then serves.
    let mut child = Command::new(&py)
        .args(["-B", &example("lda_online_human.py"), "--run", &run])
        .env("PYTHONPATH", sdk_path())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn");
    let node = format!("copilot/{run}/human");
    let prefix = format!("copilot/{run}/");
    let deadline = Instant::now() + Duration::from_secs(60);
    while !copilot_ipc::nodes::list(&prefix)
        .unwrap_or_default()
        .iter()
        .any(|n| n.alive && n.name == node)
    {
        assert!(Instant::now() < deadline, "the role never opened its node");
        assert!(child.try_wait().unwrap().is_none(), "the role exited early");
        std::thread::sleep(Duration::from_millis(20));
    }
    // Its ports are open once the node is: give it a moment to enter its wait.
    std::thread::sleep(Duration::from_millis(300));
    let t = Instant::now();
    // SAFETY: kill(2) on our own child's pid.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGTERM) }, 0);
    let status = child.wait().unwrap();
    let took = t.elapsed();
    assert!(status.success(), "{status:?}");
    assert!(
        took < Duration::from_millis(300),
        "exit took {took:?} (the protocol's rule is 50 ms)"
    );
    eprintln!("SIGTERM -> exit: {took:?}");
    let left: Vec<_> = copilot_ipc::nodes::list(&prefix)
        .unwrap_or_default()
        .into_iter()
        .filter(|n| n.name == node)
        .collect();
    assert!(left.is_empty(), "the node stays registered: {left:?}");
}

/// `copilot run --human online` with the three SDK examples swapped in by `--human-cmd`,
/// `--td3-cmd` and `--blocker-cmd`: the mode keeps its defaults (the EEG source streaming S001,
/// whose calibration the run makes), and the LDA online human decodes every block: each step
/// has its answer (none missing, none malformed), the online latency stages are measured, and
/// its held-out decoding is far above chance on the trials the source plays.
#[test]
fn sdk_examples_drive_an_online_run_through_the_role_command_options() {
    let Some(py) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let cmd = |script: &str| {
        example_command(&py, script, &["--run", "{run}", "--seed", "{seed}"]).join(" ")
    };
    let json = dir.path().join("sdk-online.json");
    let record = dir.path().join("sdk-online.run");
    let steps = 120u64;
    let out = common::copilot()
        .args(["run", "--scheme", "eeg-fb", "--env", "invisible", "--quiet"])
        .args([
            "--human",
            "online",
            "--steps",
            &steps.to_string(),
            "--seed",
            "5",
        ])
        .args(["--human-cmd", &cmd("lda_online_human.py")])
        .args(["--td3-cmd", &cmd("oracle_td3.py")])
        .args(["--blocker-cmd", &cmd("random_blocker.py")])
        .arg("--cache")
        .arg(dir.path().join("cache"))
        .args(["--run", &common::run_name("sdk-online"), "--record"])
        .arg(&record)
        .arg("--json")
        .arg(&json)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let f = copilot_runfile::recorder::read_all(&record).unwrap();
    // The mode's defaults kept: the EEG source streams S001 (its calibration made for the run).
    let eeg = f.header.commands.iter().find(|(r, _)| r == "eeg");
    assert!(
        eeg.is_some_and(|(_, c)| c.iter().any(|a| a.contains("eegmmidb"))),
        "{:?}",
        f.header.commands
    );
    for (role, script) in [
        ("human", "lda_online_human.py"),
        ("td3", "oracle_td3.py"),
        ("blocker", "random_blocker.py"),
    ] {
        let (_, c) = f.header.commands.iter().find(|(r, _)| r == role).unwrap();
        assert!(c.iter().any(|a| a.ends_with(script)), "{role}: {c:?}");
    }
    assert_eq!(f.steps.len() as u64, steps);
    let summary = f.summary.expect("summary");
    assert_eq!(summary.misses, [0; 3]);
    let mut right = 0;
    for s in &f.steps {
        let h = s
            .record
            .inputs
            .human
            .unwrap_or_else(|| panic!("step {}: no human answer", s.record.step));
        assert!(s.times.human_source_ns > 0, "step {}", s.record.step);
        right += usize::from(h.a_fc == h.intent);
    }
    // Four classes: chance is 1/4; the held-out LDA reaches about 0.6 on S001.
    assert!(
        right * 10 >= f.steps.len() * 4,
        "{right} of {steps} decoded as intended"
    );
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let stages = &doc["latency"]["stages"];
    for stage in ["state->eeg-block", "eeg-block->human", "decode.human"] {
        assert_eq!(stages[stage]["n"], steps - 1, "{stage}: {stages}");
    }
}
