//! Every shipped implementation of a role passes the conformance suite, and the suite fails an
//! implementation that breaks the protocol.

use crate::common::faults as fault_util;

use copilot_conformance::{self as conformance, Options};
use copilot_protocol::frames::Role;

fn check(test: &str, role: Role, cmd: &[&str]) -> conformance::Report {
    let mut argv = vec![fault_util::bin(cmd[0])];
    argv.extend(cmd[1..].iter().map(|s| s.to_string()));
    let mut o = Options::new(role, argv, fault_util::run_name(test));
    o.steps = 15;
    conformance::run(&o)
}

fn assert_passes(r: &conformance::Report) {
    let failed: Vec<_> = r.checks.iter().filter(|c| !c.passed).collect();
    assert!(
        r.passed(),
        "{} as {}: {failed:?}",
        r.command.join(" "),
        r.role
    );
    assert!(r.checks.len() >= 8, "{:?}", r.checks);
}

#[test]
fn env() {
    assert_passes(&check(
        "conf-env",
        Role::Env,
        &["copilot-env", "--env", "invisible"],
    ));
}

#[test]
fn human_scripted() {
    assert_passes(&check(
        "conf-human",
        Role::Human,
        &["copilot-human", "--mode", "scripted"],
    ));
}

#[test]
fn td3_oracle_and_random() {
    for p in ["oracle", "random"] {
        assert_passes(&check(
            "conf-td3",
            Role::Td3,
            &["copilot-td3", "--policy", p],
        ));
    }
}

#[test]
fn blocker_wall() {
    assert_passes(&check(
        "conf-blocker",
        Role::Blocker,
        &["copilot-blocker", "--model", "wall"],
    ));
}

#[test]
fn the_suite_fails_an_implementation_of_another_role() {
    // A blocker presented as TD3: its node has the wrong name and it answers on another
    // service, so `starts` (or everything after it) must fail.
    let r = check("conf-wrong", Role::Td3, &["copilot-blocker"]);
    assert!(!r.passed());
    let starts = r.checks.iter().find(|c| c.name == "starts").unwrap();
    assert!(!starts.passed, "{starts:?}");
}

#[test]
fn the_suite_fails_a_process_that_does_not_start() {
    let mut o = Options::new(
        Role::Td3,
        vec!["/nonexistent/copilot-td3".into()],
        fault_util::run_name("conf-missing"),
    );
    o.timeout_ms = 200;
    let r = conformance::run(&o);
    assert!(!r.passed());
    assert!(
        r.checks[0].detail.contains("cannot start"),
        "{:?}",
        r.checks
    );
}
