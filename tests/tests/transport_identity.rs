//! The two transports publish the same bytes. The UDS baseline's environment
//! (`copilot uds-role --role env`) and the iceoryx2 environment (`copilot role env`), started
//! with the same seed and sent the same actions, publish state and observation frames that are
//! byte-identical except for the header's run id and clocks. This is where the baseline once
//! leaked the invisible target's reward bonus to TD3 and the blocker, so the actions chase the
//! invisible target and the test asks for hits of it.

use crate::common;

use copilot_core::kernel::{Answering, Kernel};
use copilot_core::{Scheme, TreeConfig};
use copilot_ipc::{self as cipc, now_ns, Receiver, Sender};
use copilot_protocol::frames::{events, ActionFrame, Frame, ObservationFrame, Role, StateFrame};
use copilot_protocol::geometry::{FullState, Move, Pos};
use copilot_protocol::services::{self, RunName};
use rand::{Rng, SeedableRng};
use std::os::unix::net::UnixStream;
use std::process::{Child, Stdio};

const SEED: u64 = 11;
const STEPS: u64 = 2000;

/// The frame's bytes with the header's run id and clocks cleared (they differ by transport and
/// by run); everything else, the header's step, role and kind included, must match.
fn payload<F: Frame>(mut f: F) -> Vec<u8> {
    let h = f.header_mut();
    h.run_id = 0;
    h.sent_ns = 0;
    h.answers_ns = 0;
    h.received_ns = 0;
    // SAFETY: frames are #[repr(C)] plain old data without implicit padding (protocol_layout.rs
    // checks every offset), so all of their bytes are initialised.
    unsafe { std::slice::from_raw_parts((&f as *const F).cast::<u8>(), std::mem::size_of::<F>()) }
        .to_vec()
}

/// Toward the invisible target when there is one (its hits carry the bonus the observation must
/// not show), else toward the visible one, with a random move now and then.
fn next_move(full: &FullState, rng: &mut rand::rngs::StdRng) -> Option<Move> {
    if rng.random_bool(0.1) {
        return [None, Some(Move::Left), Some(Move::Right), Some(Move::Up)][rng.random_range(0..4)];
    }
    let to: Pos = full.invisible.unwrap_or(full.obs.target);
    let p = full.obs.player;
    Some(if to.x < p.x {
        Move::Left
    } else if to.x > p.x {
        Move::Right
    } else if to.y < p.y {
        Move::Up
    } else {
        Move::Down
    })
}

struct Killed(Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// The orchestrator's side of the UDS environment, plus the agents' sockets it sends to.
struct Uds {
    orch: UnixStream,
    human: UnixStream,
    td3: UnixStream,
    blocker: UnixStream,
}

impl Uds {
    fn step(&mut self) -> (StateFrame, ObservationFrame) {
        let o: ObservationFrame = copilot_uds::recv(&mut self.td3).unwrap();
        let o2: ObservationFrame = copilot_uds::recv(&mut self.blocker).unwrap();
        let s2: StateFrame = copilot_uds::recv(&mut self.human).unwrap();
        let s: StateFrame = copilot_uds::recv(&mut self.orch).unwrap();
        assert_eq!(
            payload(o),
            payload(o2),
            "td3 and the blocker see one observation"
        );
        assert_eq!(
            payload(s),
            payload(s2),
            "the human and the orchestrator see one state"
        );
        (s, o)
    }
}

/// The orchestrator's side of the iceoryx2 environment.
struct Ice {
    state: Receiver<StateFrame>,
    obs: Receiver<ObservationFrame>,
    action: Sender<ActionFrame>,
}

impl Ice {
    fn step(&self, step: u64, env: &mut Child) -> (StateFrame, ObservationFrame) {
        let until = now_ns() + 20_000_000_000;
        let (mut st, mut ob) = (None, None);
        loop {
            self.state
                .drain(|f| {
                    if f.header.step == step {
                        st = Some(f);
                    }
                })
                .unwrap();
            self.obs
                .drain(|f| {
                    if f.header.step == step {
                        ob = Some(f);
                    }
                })
                .unwrap();
            if let (Some(s), Some(o)) = (st, ob) {
                return (s, o);
            }
            assert!(
                env.try_wait().unwrap().is_none(),
                "the iceoryx2 environment exited"
            );
            let now = now_ns();
            assert!(now < until, "no state of step {step} within 20 s");
            cipc::wait::listener_wait(self.state.listener(), until - now, 20_000_000).unwrap();
            self.obs.consume_events().unwrap();
        }
    }
}

#[test]
fn uds_and_iceoryx2_environments_publish_identical_frames() {
    cipc::init();
    let copilot = common::bin_dir().join("copilot");
    let run = RunName::new(&common::run_name("transport-identity")).unwrap();
    let dir = tempfile::tempdir().unwrap();

    // iceoryx2: the orchestrator's ports first, then the environment.
    let node = cipc::open_node(&run, Role::Orchestrator).unwrap();
    let ice = Ice {
        state: Receiver::open(&node, &run, &services::STATE).unwrap(),
        obs: Receiver::open(&node, &run, &services::OBSERVATION).unwrap(),
        action: Sender::open(&node, &run, &services::ACTION).unwrap(),
    };
    let mut ice_env = Killed(
        std::process::Command::new(&copilot)
            .args([
                "role",
                "env",
                "--run",
                run.as_str(),
                "--seed",
                &SEED.to_string(),
            ])
            .args(["--env", "invisible"])
            .stdin(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let _uds_env = Killed(
        std::process::Command::new(&copilot)
            .args(["uds-role", "--role", "env", "--dir"])
            .arg(dir.path())
            .args(["--env", "invisible", "--seed", &SEED.to_string()])
            .stdin(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let sock = dir.path().join("env.sock");
    let mut uds = Uds {
        human: copilot_uds::connect(&sock, Role::Human).unwrap(),
        td3: copilot_uds::connect(&sock, Role::Td3).unwrap(),
        blocker: copilot_uds::connect(&sock, Role::Blocker).unwrap(),
        orch: copilot_uds::connect(&sock, Role::Orchestrator).unwrap(),
    };

    let ice_kernel = Kernel {
        run_id: run.run_id(),
        scheme: Scheme::Td3,
        tree: TreeConfig::default(),
    };
    let uds_kernel = Kernel {
        run_id: 0,
        ..ice_kernel
    };
    let mut rng = rand::rngs::StdRng::seed_from_u64(SEED);
    let (mut invisible_hits, mut episodes) = (0u64, 0u64);
    for step in 0..=STEPS {
        let (us, uo) = uds.step();
        let (is, io) = ice.step(step, &mut ice_env.0);
        assert_eq!(
            payload(us),
            payload(is),
            "state of step {step}: {us:?} vs {is:?}"
        );
        assert_eq!(
            payload(uo),
            payload(io),
            "observation of step {step}: {uo:?} vs {io:?}"
        );
        if is.events & events::INVISIBLE_HIT != 0 {
            invisible_hits += 1;
            // The machine sees the step's reward without the invisible bonus.
            assert!(io.reward < is.reward, "step {step}: {io:?} vs {is:?}");
            assert_eq!(io.events & events::INVISIBLE_HIT, 0);
        }
        episodes = episodes.max(is.episode);
        if step == STEPS {
            break;
        }
        let full = is.full_state(run.run_id()).unwrap();
        let code = ActionFrame::encode_move(next_move(&full, &mut rng));
        let at = |s| Answering {
            state: s,
            received_ns: 0,
        };
        ice.action
            .send(ice_kernel.action(step, code, None, 0, at(&is), 0))
            .unwrap();
        copilot_uds::send(
            &mut uds.orch,
            uds_kernel.action(step, code, None, 0, at(&us), 0),
        )
        .unwrap();
    }
    assert!(
        invisible_hits >= 5,
        "only {invisible_hits} invisible hits in {STEPS} steps ({episodes} episodes): the check saw too little"
    );
}
