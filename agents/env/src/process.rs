//! `copilot-env`: owns the grid of one run. Publishes the full state (for the human) and the
//! observation (for TD3 and the blocker), applies each step's action from the orchestrator and
//! publishes the next state, at once or at the action's `release_at_ns` (paced runs). After
//! every state it publishes its snapshot (`env/snapshot`); started with `COPILOT_ENV_RESUME`
//! naming a resume file of its run and seed, it resumes at that file's step instead of step 0.
//!
//! The `copilot-env` binary and `copilot role env` (what the default launch files start, so one
//! build of `copilot` runs every process) both call [`main`].

use crate::{EnvConfig, EnvVariant, GridEnv, StepInfo};
use anyhow::{Context, Result};
use clap::Parser;
use copilot_ipc::{self as ipc, wait, Receiver, RoleArgs, Sender, WaitOutcome, WaitStrategy};
use copilot_protocol::frames::{
    ActionFrame, Frame, ObservationFrame, Role, SnapshotFrame, StateFrame,
};
use copilot_protocol::seed;
use copilot_protocol::services;
use copilot_protocol::snapshot::{ResumeFile, RESUME_VAR};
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
    snapshot: &'a Sender<SnapshotFrame>,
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
        // Off the step's critical path: the answers are already on their way.
        let snap = env.snapshot(s.reward, s.events);
        self.snapshot
            .send(SnapshotFrame::new(self.run_id, &snap, env.config().size))?;
        Ok(())
    }
}

/// Runs the process with arguments already parsed (`copilot role env` and the `copilot-env`
/// binary both end here).
pub fn run(a: Args) -> Result<()> {
    ipc::init_role_process();
    let run_id = a.role.run.run_id();
    let grid_seed = seed::derive(a.role.seed, "env");
    let (mut env, mut step, first) = match resume_file(run_id, a.role.seed) {
        Some(r) => {
            let env = GridEnv::resume(EnvConfig::new(a.env), grid_seed, &r.snapshot)
                .context("resuming the environment from its snapshot")?;
            let info = StepInfo::from_events(r.snapshot.reward, r.snapshot.events);
            tracing::info!(step = r.snapshot.step, "resuming from the snapshot");
            (env, r.snapshot.step, info)
        }
        None => (
            GridEnv::new(EnvConfig::new(a.env), grid_seed)
                .context("configuring the environment")?,
            0,
            StepInfo::default(),
        ),
    };
    let node = ipc::open_node(&a.role.run, Role::Env)?;
    let actions = Receiver::<ActionFrame>::open(&node, &a.role.run, &services::ACTION)?;
    let state = Sender::<StateFrame>::open(&node, &a.role.run, &services::STATE)?;
    let obs = Sender::<ObservationFrame>::open(&node, &a.role.run, &services::OBSERVATION)?;
    let snapshot = Sender::<SnapshotFrame>::open(&node, &a.role.run, &services::ENV_SNAPSHOT)?;
    let publish = Publish {
        run_id,
        state: &state,
        obs: &obs,
        snapshot: &snapshot,
    };
    let ws = wait::waitset()?;
    let guard = ws
        .attach_notification(actions.listener())
        .map_err(|e| anyhow::anyhow!("attaching the action listener: {e:?}"))?;
    let attached = [(&guard, actions.listener())];
    let mut watch = ipc::OrchestratorWatch::new(&a.role.run);

    publish.send(&env, step, &first, (0, 0))?;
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
            if watch.orphaned(ipc::now_ns()) {
                tracing::info!(step, "the orchestrator is gone: shutting down");
                return Ok(());
            }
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

/// The resume file named by `COPILOT_ENV_RESUME`, when it is there and belongs to this run and
/// seed. Anything else starts the grid at step 0 (with a warning): the orchestrator then
/// fast-forwards it, so a missing or stale snapshot costs time, never correctness.
fn resume_file(run_id: u64, seed: u64) -> Option<ResumeFile> {
    let path = std::env::var_os(RESUME_VAR)?;
    let path = std::path::Path::new(&path);
    match ResumeFile::load(path) {
        Ok(r) if r.run_id == run_id && r.seed == seed => Some(r),
        Ok(r) => {
            tracing::warn!(
                file = %path.display(),
                file_run = r.run_id,
                file_seed = r.seed,
                "the resume file is of another run or seed: starting at step 0"
            );
            None
        }
        Err(e) => {
            tracing::warn!(error = %e, "no usable resume file: starting at step 0");
            None
        }
    }
}

/// The process's entry point: parses the command line of `copilot-env`.
pub fn main() -> Result<()> {
    run(Args::parse())
}
