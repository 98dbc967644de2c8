//! After a run with deaths: no zombie processes, and no iceoryx2 node or service of the run
//! left in the registry (the stale resources of SIGKILLed processes are removed).

mod fault_util;

use copilot_core::scheme::Scheme;
use copilot_protocol::frames::Role;
use copilot_runtime::supervised::{self, Fault, FaultKind};

#[test]
fn nothing_left_behind_after_kills() {
    let mut s = fault_util::spec("cleanup", Scheme::CoFb, 300);
    let run = s.run.clone();
    for (role, step) in [(Role::Td3, 50), (Role::Human, 100), (Role::Env, 150)] {
        s.schedule.push(Fault {
            role,
            step,
            kind: FaultKind::Kill,
        });
    }
    // The blocker is killed and not restarted: only the orchestrator can clean it up.
    s.faults = s.faults.clone();
    s.faults
        .roles
        .get_mut(&Role::Blocker)
        .expect("blocker settings")
        .restart = copilot_runtime::supervisor::RestartPolicy::Never;
    s.schedule.push(Fault {
        role: Role::Blocker,
        step: 200,
        kind: FaultKind::Kill,
    });
    let r = supervised::run(s).expect("run");
    assert_eq!(r.steps_done, 300);
    assert!(
        fault_util::zombie_children().is_empty(),
        "zombies: {:?}",
        fault_util::zombie_children()
    );
    let (services, nodes) = fault_util::leftovers(&run);
    assert!(nodes.is_empty(), "nodes left: {nodes:?}");
    assert!(services.is_empty(), "services left: {services:?}");
}
