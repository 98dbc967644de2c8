//! `copilot-env`: owns the grid of one run. Publishes the full state (for the human) and the
//! observation (for TD3 and the blocker), applies each step's action from the orchestrator and
//! publishes the next state, at once or at the action's `release_at_ns` (paced runs).
//!
//! The `copilot-env` binary and `copilot role env` (what the default launch files start, so one
//! build of `copilot` runs every process) both call [`main`].

use crate::{EnvConfig, EnvVariant, GridEnv, StepInfo};
use anyhow::{Context, Result};
use clap::Parser;
use copilot_ipc::{self as ipc, wait, Receiver, RoleArgs, Sender, WaitOutcome, WaitStrategy};
use copilot_protocol::frames::{ActionFrame, Frame, ObservationFrame, Role, StateFrame};
use copilot_protocol::seed;
use copilot_protocol::services;
use copilot_protocol::step::step_frames;

#[derive(Parser)]
#[command(
    name = "copilot-env",
    version,
    about = "The grid environment process of a copilot run"
)]
pub struct Args {
    #[command(flatten)]
    role: RoleArgs,
    /// visible or invisible.
    #[arg(long, default_value = "visible")]
    env: EnvVariant,
}

struct Publish<'a> {
    run_id: u64,
    state: &'a Sender<StateFrame>,
    obs: &'a Sender<ObservationFrame>,
}

impl Publish<'_> {
    fn send(&self, env: &GridEnv, step: u64, info: &StepInfo, answers: (u64, u64)) -> Result<()> {
        let (mut s, mut o) = step_frames(
            self.run_id,
            step,
            &env.full_state(),
            info,
            env.config().invisible_reward,
            env.episode(),
        );
        for h in [s.header_mut(), o.header_mut()] {
            h.answers_ns = answers.0;
            h.received_ns = answers.1;
        }
        // Observation first: TD3 and the blocker are usually the slower answers.
        self.obs.send(o)?;
        self.state.send(s)?;
        Ok(())
    }
}

/// Runs the process with arguments already parsed (`copilot role env` and the `copilot-env`
/// binary both end here).
pub fn run(a: Args) -> Result<()> {
    ipc::init_role_process();
    let run_id = a.role.run.run_id();
    let mut env = GridEnv::new(EnvConfig::new(a.env), seed::derive(a.role.seed, "env"))
        .context("configuring the environment")?;
    let node = ipc::open_node(&a.role.run, Role::Env)?;
    let actions = Receiver::<ActionFrame>::open(&node, &a.role.run, &services::ACTION)?;
    let state = Sender::<StateFrame>::open(&node, &a.role.run, &services::STATE)?;
    let obs = Sender::<ObservationFrame>::open(&node, &a.role.run, &services::OBSERVATION)?;
    let publish = Publish {
        run_id,
        state: &state,
        obs: &obs,
    };
    let ws = wait::waitset()?;
    let guard = ws
        .attach_notification(actions.listener())
        .map_err(|e| anyhow::anyhow!("attaching the action listener: {e:?}"))?;
    let attached = [(&guard, actions.listener())];

    let mut step = 0u64;
    publish.send(&env, step, &StepInfo::default(), (0, 0))?;
    loop {
        let mut got: Option<(ActionFrame, u64)> = None;
        let idle_end = ipc::now_ns().saturating_add(ipc::serve::REFRESH_NS);
        let outcome = wait::wait_until(&ws, &attached, a.role.wait, idle_end, || {
            actions.drain(|f| {
                // A malformed action (another run, version or sender, a bad move code) is
                // ignored, not executed as a hold: an injected frame must not advance the grid.
                if f.header.step == step && got.is_none() && f.executed(run_id).is_ok() {
                    got = Some((f, ipc::now_ns()));
                }
            })?;
            Ok(got.is_some())
        })?;
        if outcome == WaitOutcome::Shutdown {
            tracing::info!(step, "shutting down");
            return Ok(());
        }
        let Some((action, t_recv)) = got else {
            // Idle: a subscriber that joined late (a restarted agent) gets the last state now.
            state.refresh()?;
            obs.refresh()?;
            continue;
        };
        let executed = match action.executed(run_id) {
            Ok(m) => m,
            Err(e) => {
                // Nothing malformed is executed: hold still and let the orchestrator see it.
                tracing::warn!(step, error = %e, "malformed action frame: holding still");
                None
            }
        };
        let info = env.step_action(executed);
        step += 1;
        if action.release_at_ns > 0 {
            match a.role.wait {
                WaitStrategy::Event => ipc::clock::sleep_until(action.release_at_ns),
                _ => {
                    while ipc::now_ns() < action.release_at_ns {
                        std::hint::spin_loop();
                    }
                }
            }
        }
        publish.send(&env, step, &info, (action.header.sent_ns, t_recv))?;
    }
}

/// The process's entry point: parses the command line of `copilot-env`.
pub fn main() -> Result<()> {
    run(Args::parse())
}
