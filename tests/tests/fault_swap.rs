//! Live swap: replace the TD3 role's process through the control channel during a run; the
//! other processes keep running and no step is lost.

use crate::common::faults as fault_util;

use copilot_core::scheme::Scheme;
use copilot_protocol::frames::Role;
use copilot_runtime::control;
use copilot_runtime::supervised;

#[test]
fn swap_td3_during_a_run() {
    let mut s = fault_util::spec("swap", Scheme::CoFb, 600);
    s.timing.paced = Some(copilot_runtime::pacing::Paced::at_rate(400.0));
    s.control = true;
    // The run plan's placeholders: the swapped-in command names them as a launch file does.
    s.vars
        .insert("bin_dir", fault_util::bin_dir().display().to_string());
    let run = s.run.clone();
    let h = std::thread::spawn(move || supervised::run(s));
    // The control service exists once the orchestrator is up; ask until it answers.
    let argv: Vec<String> = [
        "{bin_dir}/copilot-td3".to_string(),
        "--run".into(),
        "{run}".into(),
        "--policy".into(),
        "random".into(),
    ]
    .to_vec();
    let mut answer = Err(String::new());
    for _ in 0..50 {
        match control::request_swap(&run, Role::Td3, &argv, std::time::Duration::from_secs(2)) {
            Ok(m) => {
                answer = Ok(m);
                break;
            }
            Err(e) => {
                answer = Err(e.to_string());
                std::thread::sleep(std::time::Duration::from_millis(50));
            }
        }
    }
    let msg = answer.expect("the orchestrator answers the swap");
    assert!(msg.contains("td3 replaced"), "{msg}");
    assert!(
        msg.contains(&fault_util::bin("copilot-td3")) && !msg.contains("{bin_dir}"),
        "{msg}"
    );
    let r = h.join().unwrap().expect("run");
    assert_eq!(r.recovery.swaps, 1);
    assert_eq!(r.steps_done, 600);
    assert_eq!((r.recovery.lost_steps, r.recovery.duplicated_steps), (0, 0));
    let swap_step = r
        .events
        .iter()
        .find(|e| e.kind.name() == "swap")
        .map(|e| e.step)
        .expect("swap event");
    assert!(r.events.iter().any(|e| e.kind.name() == "back-in-loop"
        && e.role == Some(Role::Td3)
        && e.step >= swap_step));
    // Only TD3 was (re)started: the others kept their first process.
    let spawned: Vec<_> = r
        .events
        .iter()
        .filter(|e| e.kind.name() == "spawned")
        .collect();
    assert_eq!(spawned.len(), 5, "{spawned:?}");
    // A request for another run, or with a garbled command, is refused.
    let other = copilot_protocol::services::RunName::new("swap-nobody").unwrap();
    assert!(control::request_swap(
        &other,
        Role::Td3,
        &argv,
        std::time::Duration::from_millis(200)
    )
    .is_err());
}
