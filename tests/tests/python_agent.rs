//! The TD3 role played by a Python process (scripts/agents/td3_agent.py, PyPI iceoryx2==0.10.0,
//! frames from docs/PROTOCOL.md): it passes the conformance suite, runs in the loop, is seen
//! dead when SIGKILLed, and is restarted.
//!
//! Needs the pinned virtual environment (scripts/test.sh creates it at
//! ${COPILOT_VENV:-$HOME/.cache/copilot/venv}); COPILOT_SKIP_PY=1 skips these tests.

use crate::common::faults as fault_util;

use copilot_conformance::{self as conformance, Options};
use copilot_core::scheme::Scheme;
use copilot_protocol::frames::Role;
use copilot_runtime::supervised::{self, Fault, FaultKind, RoleCommand};
use std::process::Command;

/// The venv's python with iceoryx2 importable, or None when skipped.
fn python() -> Option<String> {
    crate::common::python_with(
        "Python agent tests",
        "import iceoryx2, importlib.metadata as m; assert m.version('iceoryx2') == '0.10.0'",
        "has no iceoryx2==0.10.0",
    )
}

fn agent() -> String {
    fault_util::repo()
        .join("scripts/agents/td3_agent.py")
        .display()
        .to_string()
}

#[test]
fn python_td3_agent_passes_the_conformance_suite() {
    let Some(py) = python() else { return };
    let mut o = Options::new(
        Role::Td3,
        vec![py, agent()],
        fault_util::run_name("py-conf"),
    );
    o.steps = 15;
    let r = conformance::run(&o);
    let failed: Vec<_> = r.checks.iter().filter(|c| !c.passed).collect();
    assert!(r.passed(), "{failed:?}");
}

#[test]
fn python_td3_agent_in_the_loop_survives_a_kill() {
    let Some(py) = python() else { return };
    let mut s = fault_util::spec("py-loop", Scheme::Td3, 400);
    s.commands.insert(
        Role::Td3,
        RoleCommand::new(py, &[&agent(), "--run", "{run}", "--policy", "oracle"]),
    );
    s.schedule.push(Fault {
        role: Role::Td3,
        step: 150,
        kind: FaultKind::Kill,
    });
    let r = supervised::run(s).expect("run");
    assert_eq!(r.steps_done, 400);
    assert_eq!((r.recovery.lost_steps, r.recovery.duplicated_steps), (0, 0));
    let f = &r.faults[0];
    assert_eq!(f.how_detected, "pidfd", "{f:?}");
    assert!(f.back_in_loop_us.is_some(), "{f:?}");
    assert_eq!(r.recovery.restarts.get("td3"), Some(&1));
    // With the oracle in the TD3 role and the visible target, the TD3 scheme keeps approaching.
    assert!(r.metrics.visible > 0, "{:?}", r.metrics);
    assert!(r.inputs.malformed.is_empty(), "{:?}", r.inputs.malformed);
}

#[test]
fn python_frame_layout_matches_rust() {
    use copilot_protocol::frames::{ObservationFrame, Td3Frame};
    use std::mem::{offset_of, size_of};
    let Some(py) = python() else { return };
    let dir = fault_util::repo().join("scripts/agents");
    let out = Command::new(py)
        .current_dir(&dir)
        .args([
            "-c",
            "import td3_agent as a, json; print(json.dumps(a.layout()))",
        ])
        .output()
        .expect("running python");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    let o = &v["ObservationFrame"];
    assert_eq!(o[0], size_of::<ObservationFrame>());
    assert_eq!(o[1], offset_of!(ObservationFrame, reward));
    assert_eq!(o[2], offset_of!(ObservationFrame, episode));
    let t = &v["Td3Frame"];
    assert_eq!(t[0], size_of::<Td3Frame>());
    assert_eq!(t[1], offset_of!(Td3Frame, action));
    assert_eq!(t[2], offset_of!(Td3Frame, proto));
}

/// The Python agent's iceoryx2 namespace is the Rust rule's (copilot_ipc::namespace): the same
/// root and prefix, with and without a token, and a bad token refused.
#[test]
fn python_agent_applies_the_iceoryx2_namespace_rule() {
    use copilot_ipc::namespace;
    let Some(py) = python() else { return };
    let dir = fault_util::repo().join("scripts/agents");
    let script = "import td3_agent as t, iceoryx2 as x\n\
                  x.set_log_level(x.LogLevel.Error)\n\
                  g = t.iceoryx2_config().global_cfg\n\
                  print(g.root_path.to_string()); print(g.prefix.to_string())";
    let euid = namespace::euid();
    for token in [None, Some("py-ns_1")] {
        let mut c = Command::new(&py);
        // -B: no __pycache__ in the tree.
        c.args(["-B", "-c", script]).current_dir(&dir);
        match token {
            Some(t) => c.env(namespace::NAMESPACE_ENV, t),
            None => c.env_remove(namespace::NAMESPACE_ENV),
        };
        let o = c.output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let ns = namespace::namespace(euid, token).unwrap();
        assert_eq!(
            String::from_utf8_lossy(&o.stdout),
            format!(
                "{}\n{}\n",
                namespace::root_path(&ns),
                namespace::prefix("iox2_", &ns)
            )
        );
    }
    let o = Command::new(&py)
        .args(["-B", "-c", script])
        .current_dir(&dir)
        .env(namespace::NAMESPACE_ENV, "a/b")
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("not a namespace token"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
}
