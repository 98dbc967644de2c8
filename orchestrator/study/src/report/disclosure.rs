//! REPORT.md's disclosure of the machine side: the TD3 actually used (its configuration as
//! stored in its weights, every change from the paper's Section 2.3 and from the TD3 reference
//! defaults, and the attempts / updates / seconds of its training) and the blocker against the
//! paper. Every value of ours comes from the configuration and summary objects read back from
//! the weights files ([`MachineTraining`]); the paper's side is quoted from the paper verbatim.

use super::StudyResults;
use crate::agents::{
    BlockerRecord, BlockerSpec, MachineConfig, MachineRecord, MachineSpec, MachineTraining,
    NetShape,
};
use crate::Training;
use copilot_td3::config::{ActionMapping, ActorGradient, CriticAction, StateEncoding};
use copilot_td3::{DqnConfig, Td3Config, TrainSummary};
use std::fmt::Write as _;

/// Section 2.3, verbatim.
const Q_NETS: &str = "Both actors, critics, and blockers comprised 1 input layer, 2 hidden layers with 16 and eight nodes, respectively, and 1 output layer.";
const Q_INPUTS: &str = "The input for the actor was the minimally crafted states, whereas the input for the critic and blocker was both the states and actions taken by the actor.";
const Q_ADAM: &str = "All three networks were optimized using Adam with a learning rate of 0.0003";
const Q_CLIPPED: &str = "The TD3 algorithm introduced a clipped double Q-learning method to reduce the overestimation error";
const Q_DELAYED: &str =
    "a delayed policy update approach was adopted to update the target actor and critic networks";
const Q_REPLAY: &str = "The TD3 algorithm was trained using experience replay.";
const Q_BLOCKER_LOSS: &str = "The blocker network was trained with a root mean squared error";
const Q_HIDDEN: &str = "2 hidden layers with 16 and eight nodes";
/// Section 2.5, verbatim.
const Q_MOVES: &str = "The player agent was allowed to perform four commands, left, right, up, and down, to approach the targets.";
const Q_STATE: &str = "Four-dimensional states, including the horizontal and vertical locations of the player agent and target, were generated as the input environment.";

/// The paper's stated values (Sections 2.3 and 2.5, quoted above).
const PAPER_HIDDEN: [usize; 2] = [16, 8];
const PAPER_LR: f32 = 0.0003;
const PAPER_STATE_DIM: usize = 4;

/// The TD3 reference implementation's defaults (sfujim/TD3), from which docs/TD3.md's
/// "Changes from the straightforward port" are counted; the paper states none of them.
struct Reference {
    discount: f32,
    tau: f32,
    policy_noise: f32,
    noise_clip: f32,
    policy_delay: u32,
    lr: f32,
    batch_size: usize,
    exploration_noise: f32,
}

const REFERENCE: Reference = Reference {
    discount: 0.99,
    tau: 0.005,
    policy_noise: 0.2,
    noise_clip: 0.5,
    policy_delay: 2,
    lr: 3e-4,
    batch_size: 256,
    exploration_noise: 0.1,
};

const TD3_DOC: &str = "[docs/TD3.md](../docs/TD3.md)";

/// What fills the TD3 role.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Filled {
    StandIn,
    Td3,
    Dqn,
}

/// The section: TD3 role, then blocker.
// Called by `report_md` (markdown.rs) where the sections of REPORT.md are assembled.
pub(super) fn disclosure_section(res: &StudyResults) -> String {
    let filled = match res.machine.machine {
        MachineSpec::Oracle => Filled::StandIn,
        MachineSpec::Td3 { .. } => Filled::Td3,
        MachineSpec::Dqn { .. } => Filled::Dqn,
    };
    let blocker_stand_in = matches!(res.machine.blocker, BlockerSpec::Wall);
    render(
        filled,
        blocker_stand_in,
        &res.machine_training,
        &res.config.training,
    )
}

fn render(
    filled: Filled,
    blocker_stand_in: bool,
    rec: &MachineTraining,
    training: &Training,
) -> String {
    let mut s = String::from("\n## The machine agents used (TD3 role and blocker)\n\n");
    s.push_str("Ours: the configuration and the training summary stored in each weights file the runs used (read back from the file, so the same whether it was trained in this study or loaded from the cache). The paper: Sections 2.3 and 2.5, quoted verbatim; where the paper states no value, it says so.\n\n");
    s.push_str("### TD3 role\n\n");
    match (filled, rec.machine.first()) {
        (Filled::StandIn, _) => s.push_str("**Stand-in, not TD3.** The TD3 role is filled by the oracle (`copilot_env::OraclePolicy`: the shortest path to the visible target). No TD3 network was trained or used in this study, so there is no TD3 configuration, change from the paper or training to disclose.\n\n"),
        (_, None) => s.push_str("The weights of the TD3 role could not be read back, so their configuration and training are not disclosed here.\n\n"),
        (Filled::Td3, Some(first)) => td3_md(&mut s, first, &rec.machine, &training.td3),
        (Filled::Dqn, Some(first)) => dqn_md(&mut s, first, &rec.machine, &training.dqn),
    }
    s.push_str("### Blocker\n\n");
    match rec.blocker.first() {
        _ if blocker_stand_in => s.push_str("**Stand-in, not the learned blocker.** The blocker is the exact wall rule (`copilot_env::WallBlocker`: a move is risky if and only if it crosses the boundary). It has no network, so there is no architecture or learning rate to compare with the paper's.\n\n"),
        None => s.push_str("The blocker's weights could not be read back, so its configuration is not disclosed here.\n\n"),
        Some(first) => blocker_md(&mut s, first, &rec.blocker, &training.blocker),
    }
    s
}

fn same_f32(a: f32, b: f32) -> bool {
    (a - b).abs() <= 1e-9 * b.abs().max(1.0)
}

fn mapping_md(m: ActionMapping) -> &'static str {
    match m {
        ActionMapping::Argmax4 => "a 4-D tanh proto-action, one entry per move; the executed move is its argmax (`mapping = \"argmax4\"`)",
        ActionMapping::Dir2 => "a 2-D tanh output; the executed move is the larger axis and its sign (`mapping = \"dir2\"`)",
    }
}

fn critic_action_md(c: &Td3Config) -> String {
    match c.critic_action {
        CriticAction::Softmax => format!(
            "the state and `softmax(proto / {})` of the actor's proto-action, close to the one-hot of the executed move (`critic_action = \"softmax\"`, `critic_temperature = {}`)",
            c.critic_temperature, c.critic_temperature
        ),
        CriticAction::Proto => {
            "the state and the actor's proto-action itself (`critic_action = \"proto\"`)".into()
        }
    }
}

/// Every change of a TD3 agent from what Section 2.3 (and 2.5) states.
fn td3_paper_changes(c: &Td3Config, r: &MachineRecord) -> Vec<String> {
    let mut v = Vec::new();
    let hidden = r.policy_net.hidden();
    let critic_hidden = r
        .critic_net
        .as_ref()
        .map(NetShape::hidden)
        .unwrap_or(hidden);
    if hidden != PAPER_HIDDEN || critic_hidden != PAPER_HIDDEN {
        v.push(format!(
            "hidden layers: actor {hidden:?}, critics {critic_hidden:?} instead of the paper's 16 and 8 (\"{Q_HIDDEN}\")"
        ));
    }
    if !same_f32(c.actor_lr, PAPER_LR) || !same_f32(c.critic_lr, PAPER_LR) {
        v.push(format!(
            "Adam learning rate: `actor_lr = {}`, `critic_lr = {}` instead of the paper's 0.0003 (\"{Q_ADAM}\"); docs/TD3.md, change 4",
            c.actor_lr, c.critic_lr
        ));
    }
    if c.critic_action == CriticAction::Softmax {
        v.push(format!(
            "what the critics see of the action: `softmax(proto / {})` of the actor's proto-action, not the action itself (the paper: \"{Q_INPUTS}\"); docs/TD3.md, change 1",
            c.critic_temperature
        ));
    }
    if r.policy_net.sizes.first() != Some(&PAPER_STATE_DIM) {
        v.push(format!(
            "actor input: {:?} features instead of the paper's four-dimensional state (\"{Q_STATE}\")",
            r.policy_net.sizes.first()
        ));
    }
    v
}

/// Every difference of a TD3 configuration from the TD3 reference defaults that the paper does
/// not state either way (docs/TD3.md, "Changes from the straightforward port").
fn td3_reference_changes(c: &Td3Config) -> Vec<String> {
    let r = &REFERENCE;
    let mut v = Vec::new();
    let mut num = |key: &str, ours: f32, theirs: f32, note: &str| {
        if !same_f32(ours, theirs) {
            v.push(format!("`{key} = {ours}` (reference {theirs}){note}"));
        }
    };
    num(
        "discount",
        c.discount,
        r.discount,
        "; docs/TD3.md, change 2",
    );
    num("actor_lr", c.actor_lr, r.lr, "; docs/TD3.md, change 4");
    num("critic_lr", c.critic_lr, r.lr, "; docs/TD3.md, change 4");
    num("tau", c.tau, r.tau, "");
    num("policy_noise", c.policy_noise, r.policy_noise, "");
    num("noise_clip", c.noise_clip, r.noise_clip, "");
    num(
        "exploration_noise",
        c.exploration_noise,
        r.exploration_noise,
        "",
    );
    if c.random_action_prob > 0.0 {
        v.push(format!(
            "uniform exploration: `random_action_prob = {}` (the reference explores with Gaussian noise only); docs/TD3.md, change 3",
            c.random_action_prob
        ));
    }
    if c.critic_action == CriticAction::Softmax {
        v.push(format!(
            "`critic_action = \"softmax\"` (temperature {}; the reference feeds the critics the action itself); docs/TD3.md, change 1",
            c.critic_temperature
        ));
    }
    if c.state != StateEncoding::Unit {
        v.push(format!(
            "`state = \"{}\"`: the paper's four coordinates, scaled {} (the reference scales them to [0, 1]; the paper states the coordinates, not their scale); docs/TD3.md, change 6",
            state_name(c.state),
            state_scale_md(c.state)
        ));
    }
    if c.actor_gradient == ActorGradient::StraightThrough {
        v.push(
            "`actor_gradient = \"straight_through\"` (the reference differentiates exactly)".into(),
        );
    }
    if c.policy_delay != r.policy_delay {
        v.push(format!(
            "`policy_delay = {}` (reference {})",
            c.policy_delay, r.policy_delay
        ));
    }
    if c.batch_size != r.batch_size {
        v.push(format!(
            "`batch_size = {}` (reference {})",
            c.batch_size, r.batch_size
        ));
    }
    if c.keep_best || c.early_stop_ratio > 0.0 || c.max_attempts > 1 {
        v.push(format!(
            "validation-based model selection with restarts (the reference trains once and keeps the last weights): `keep_best = {}`, `early_stop_ratio = {}`, `max_attempts = {}`; docs/TD3.md, change 5",
            c.keep_best, c.early_stop_ratio, c.max_attempts
        ));
    }
    v
}

fn state_name(e: StateEncoding) -> &'static str {
    match e {
        StateEncoding::Unit => "unit",
        StateEncoding::Centered => "centered",
        StateEncoding::Cells => "cells",
    }
}

fn state_scale_md(e: StateEncoding) -> &'static str {
    match e {
        StateEncoding::Unit => "to [0, 1] (coordinate / 15)",
        StateEncoding::Centered => "to [-1, 1] ((coordinate - 7.5) / 7.5)",
        StateEncoding::Cells => "in cells from the centre (coordinate - 7.5, in [-7.5, 7.5])",
    }
}

fn list_md(s: &mut String, items: &[String]) {
    if items.is_empty() {
        s.push_str("- none\n");
    }
    for i in items {
        let _ = writeln!(s, "- {i}");
    }
    s.push('\n');
}

fn cell(x: &str) -> String {
    x.replace('|', "/")
}

fn td3_md(s: &mut String, first: &MachineRecord, all: &[MachineRecord], study: &Td3Config) {
    let MachineConfig::Td3(c) = &first.config else {
        s.push_str("The weights of the TD3 role are not TD3 weights; nothing to disclose.\n\n");
        return;
    };
    let _ = writeln!(
        s,
        "TD3 (`copilot_td3`), trained per grid. Why each change from the paper and from the reference implementation was made, with the evidence: {TD3_DOC}.\n"
    );
    config_consistency(
        s,
        all,
        &first.config,
        &MachineConfig::Td3(study.clone()),
        "[td3]",
    );
    let critic = first
        .critic_net
        .as_ref()
        .map(NetShape::describe)
        .unwrap_or_else(|| "-".into());
    s.push_str("| item | ours (`[td3]` keys) | the paper (Section 2.3 unless noted), quoted |\n|---|---|---|\n");
    let rows: Vec<(&str, String, String)> = vec![
        (
            "networks",
            format!(
                "actor {}; twin critics {} each; target copies of all three (`hidden = {:?}`)",
                first.policy_net.describe(),
                critic,
                c.hidden
            ),
            format!("\"{Q_NETS}\""),
        ),
        (
            "actor input",
            format!(
                "the state (px, py, tx, ty) scaled {}: {} features",
                state_scale_md(c.state),
                first.policy_net.sizes.first().copied().unwrap_or(0)
            ),
            format!("\"{Q_STATE}\" (Section 2.5)"),
        ),
        ("critic input", critic_action_md(c), format!("\"{Q_INPUTS}\"")),
        (
            "actions",
            mapping_md(c.mapping).to_string(),
            format!("\"{Q_MOVES}\" (Section 2.5)"),
        ),
        (
            "optimiser",
            format!(
                "Adam, `actor_lr = {}`, `critic_lr = {}`",
                c.actor_lr, c.critic_lr
            ),
            format!("\"{Q_ADAM}\""),
        ),
        (
            "TD target",
            format!(
                "clipped double Q (the smaller of the two target critics); target policy smoothing `policy_noise = {}` clipped at `noise_clip = {}`; `discount = {}`",
                c.policy_noise, c.noise_clip, c.discount
            ),
            format!("\"{Q_CLIPPED}\"; no smoothing noise and no value of the discount stated"),
        ),
        (
            "delayed updates",
            format!(
                "actor and soft target updates every `policy_delay = {}` critic updates, `tau = {}`",
                c.policy_delay, c.tau
            ),
            format!("\"{Q_DELAYED}\"; no delay and no value of the update weight stated"),
        ),
        (
            "replay",
            format!(
                "`buffer_capacity = {}`, `batch_size = {}`, `updates_per_step = {}`",
                c.buffer_capacity, c.batch_size, c.updates_per_step
            ),
            format!("\"{Q_REPLAY}\"; no buffer or minibatch size stated"),
        ),
        (
            "exploration",
            format!(
                "`warmup_steps = {}` uniformly random steps, then Gaussian noise `exploration_noise = {}` and, with `random_action_prob = {}`, a uniform proto-action instead",
                c.warmup_steps, c.exploration_noise, c.random_action_prob
            ),
            "not stated".into(),
        ),
        (
            "training length",
            format!(
                "`total_steps = {}` environment steps per attempt (warm-up included), `episode_limit = {}`, `reward_scale = {}`",
                c.total_steps, c.episode_limit, c.reward_scale
            ),
            "not stated".into(),
        ),
        (
            "validation and restarts",
            format!(
                "a greedy validation every `eval_every = {}` updates on `eval_seeds = {}` worlds x `eval_steps = {}` steps seeded from the training seed (never the evaluation worlds); `keep_best = {}`; training stops at a validation with `early_stop_ratio = {}` of the oracle's targets and no fail that also passes the confirmation worlds (disjoint from both; their number is fixed in `copilot_td3`, not configured); an attempt that never gets there is followed by a freshly initialised one, up to `max_attempts = {}`",
                c.eval_every, c.eval_seeds, c.eval_steps, c.keep_best, c.early_stop_ratio, c.max_attempts
            ),
            "not stated".into(),
        ),
    ];
    for (item, ours, paper) in rows {
        let _ = writeln!(s, "| {item} | {} | {} |", cell(&ours), cell(&paper));
    }
    s.push_str("\n**Changes from the paper's stated setup** (Sections 2.3 and 2.5):\n\n");
    list_md(s, &td3_paper_changes(c, first));
    s.push_str("**Changes from the TD3 reference defaults (sfujim/TD3), which the paper does not state either way** (docs/TD3.md, \"Changes from the straightforward port\"):\n\n");
    list_md(s, &td3_reference_changes(c));
    summary_table(s, all);
}

fn dqn_md(s: &mut String, first: &MachineRecord, all: &[MachineRecord], study: &DqnConfig) {
    let MachineConfig::Dqn(c) = &first.config else {
        s.push_str("The weights of the TD3 role are not DQN weights; nothing to disclose.\n\n");
        return;
    };
    let _ = writeln!(
        s,
        "**Not TD3.** The TD3 role is filled by the Double-DQN control implementation (`copilot_td3::DqnPolicy`): one Q network and its target, no actor, no twin critics, no delayed policy updates ({TD3_DOC}).\n"
    );
    config_consistency(
        s,
        all,
        &first.config,
        &MachineConfig::Dqn(study.clone()),
        "[dqn]",
    );
    let _ = writeln!(
        s,
        "Configuration (`[dqn]` keys): Q network {} (`hidden = {:?}`); Adam `lr = {}`; `discount = {}`; `batch_size = {}`, `buffer_capacity = {}`, `updates_per_step = {}`; target `tau = {}`; epsilon-greedy from `eps_start = {}` to `eps_end = {}` over `eps_decay_steps = {}` after `warmup_steps = {}`; `huber_delta = {}`; `double = {}`; `total_steps = {}`; validation every `eval_every = {}` updates on `eval_seeds = {}` worlds x `eval_steps = {}` steps, `keep_best = {}`, `early_stop_ratio = {}`.\n",
        first.policy_net.describe(),
        c.hidden,
        c.lr,
        c.discount,
        c.batch_size,
        c.buffer_capacity,
        c.updates_per_step,
        c.tau,
        c.eps_start,
        c.eps_end,
        c.eps_decay_steps,
        c.warmup_steps,
        c.huber_delta,
        c.double,
        c.total_steps,
        c.eval_every,
        c.eval_seeds,
        c.eval_steps,
        c.keep_best,
        c.early_stop_ratio
    );
    let mut changes =
        vec!["the algorithm: a Double DQN instead of the paper's TD3 (actor, twin critics, delayed policy updates)".to_string()];
    if c.hidden != PAPER_HIDDEN {
        changes.push(format!(
            "hidden layers {:?} instead of the paper's 16 and 8",
            c.hidden
        ));
    }
    if !same_f32(c.lr, PAPER_LR) {
        changes.push(format!(
            "Adam learning rate `lr = {}` instead of the paper's 0.0003 (\"{Q_ADAM}\")",
            c.lr
        ));
    }
    s.push_str("**Changes from the paper's stated setup** (Section 2.3):\n\n");
    list_md(s, &changes);
    summary_table(s, all);
}

/// A note when the variants' stored configurations differ from each other or from the study's.
fn config_consistency(
    s: &mut String,
    all: &[MachineRecord],
    first: &MachineConfig,
    study: &MachineConfig,
    table: &str,
) {
    for r in all.iter().skip(1) {
        if &r.config != first {
            let _ = writeln!(
                s,
                "**Note:** the {} grid's weights were trained with another configuration than the {} grid's shown here: {:?}\n",
                r.variant.name(),
                all[0].variant.name(),
                r.config
            );
        }
    }
    if first != study {
        let _ = writeln!(
            s,
            "**Note:** the weights were trained with a configuration other than this study's `{table}` table; the values below are the weights' own.\n"
        );
    }
}

fn summary_table(s: &mut String, all: &[MachineRecord]) {
    s.push_str("**The agents used** (the training summary stored in each weights file; times are wall-clock of the run that trained it):\n\n");
    s.push_str("| grid | agent | attempts | gradient updates | environment steps | training s | stopped at the bar | weights returned | first validation at the bar | weights file |\n|---|---|---:|---:|---:|---:|---|---|---|---|\n");
    for r in all {
        let x = &r.summary;
        let attempts = match &r.config {
            MachineConfig::Td3(c) => format!("{} of at most {}", x.attempts, c.max_attempts),
            MachineConfig::Dqn(_) => x.attempts.to_string(),
        };
        let _ = writeln!(
            s,
            "| {} | {} | {attempts} | {} | {} | {:.1} | {} | {} | {} | `{}` |",
            r.variant.name(),
            x.agent,
            x.updates,
            x.env_steps,
            x.train_seconds,
            if x.stopped_early { "yes" } else { "no" },
            chosen_md(x),
            x.time_to_bar_s
                .map(|t| format!("{t:.1} s"))
                .unwrap_or_else(|| "never".into()),
            r.file
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default()
        );
    }
    s.push('\n');
}

fn chosen_md(x: &TrainSummary) -> String {
    match x.chosen_point.and_then(|i| x.curve.get(i)) {
        Some(p) => format!(
            "the best validation, at {} updates: {:.1} targets per 1000 steps vs the oracle's {:.1}, {} fails",
            p.updates, p.visible_per_1000, p.oracle_per_1000, p.fails
        ),
        None => "the last weights".into(),
    }
}

fn blocker_md(
    s: &mut String,
    first: &BlockerRecord,
    all: &[BlockerRecord],
    study: &copilot_blocker::BlockerConfig,
) {
    let c = &first.config;
    let _ = writeln!(
        s,
        "The learned blocker (`copilot_blocker::BlockerNet`), trained per grid ({TD3_DOC}, \"Blocker\").\n"
    );
    for r in all.iter().skip(1) {
        if r.config != *c {
            let _ = writeln!(
                s,
                "**Note:** the {} grid's blocker was trained with another configuration than the {} grid's shown here: {:?}\n",
                r.variant.name(),
                first.variant.name(),
                r.config
            );
        }
    }
    if c != study {
        s.push_str("**Note:** the blocker weights were trained with a configuration other than this study's `[blocker]` table; the values below are the weights' own.\n\n");
    }
    let mark = |changed: bool| if changed { " (**changed**)" } else { "" };
    let hidden = first.net.hidden();
    s.push_str("| | paper (Section 2.3), quoted | ours (`[blocker]` keys) |\n|---|---|---|\n");
    let rows: Vec<(&str, String, String)> = vec![
        (
            "architecture",
            format!("\"{Q_HIDDEN}\""),
            format!(
                "{} (`hidden = {:?}`){}",
                first.net.describe(),
                c.hidden,
                mark(hidden != PAPER_HIDDEN)
            ),
        ),
        (
            "learning rate",
            format!("\"{Q_ADAM}\""),
            format!("Adam, `lr = {}`{}", c.lr, mark(!same_f32(c.lr, PAPER_LR))),
        ),
        (
            "input",
            format!("\"{Q_INPUTS}\""),
            format!(
                "the normalised state and the one-hot of the move being judged ({} inputs)",
                first.net.sizes.first().copied().unwrap_or(0)
            ),
        ),
        (
            "loss",
            format!("\"{Q_BLOCKER_LOSS}\" (its equation is the mean of the squared errors against the failed reward)"),
            "mean squared error against 1 for a move across the boundary (the failure reward normalised) and 0 for any other move".into(),
        ),
        (
            "veto",
            "b = 1 (no threshold stated)".into(),
            format!("risk >= `threshold = {}` (stored: {})", c.threshold, first.threshold),
        ),
        (
            "training",
            "not stated".into(),
            format!(
                "`updates = {}` of `batch_size = {}`, a `labelled_fraction = {}` of each batch from `labelled_pairs = {}` labelled (state, move) pairs (`border_fraction = {}` on a border cell), the rest from `replay_steps = {}` steps of a uniformly random walk",
                c.updates, c.batch_size, c.labelled_fraction, c.labelled_pairs, c.border_fraction, c.replay_steps
            ),
        ),
    ];
    for (item, paper, ours) in rows {
        let _ = writeln!(s, "| {item} | {} | {} |", cell(&paper), cell(&ours));
    }
    s.push('\n');
    for r in all {
        let x = &r.summary;
        let v = &x.verification;
        let _ = writeln!(
            s,
            "- {}: {} updates in {:.1} s, final loss {:.5}; exhaustive verification over {} cases: recall {:.4}, false-block rate {:.4} (`{}`)",
            r.variant.name(),
            x.updates,
            x.train_seconds,
            x.final_loss,
            v.cases,
            v.recall,
            v.false_block_rate,
            r.file
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default()
        );
    }
    s.push('\n');
}

#[cfg(test)]
mod tests {
    use super::*;
    use copilot_blocker::{BlockerConfig, BlockerSummary, Verification};
    use copilot_env::EnvVariant;
    use copilot_nn::Activation;
    use copilot_td3::CurvePoint;
    use std::path::PathBuf;

    fn shape(sizes: &[usize], out: Activation) -> NetShape {
        let mut activations = vec![Activation::Relu; sizes.len() - 2];
        activations.push(out);
        NetShape {
            sizes: sizes.to_vec(),
            activations,
        }
    }

    fn summary(v: EnvVariant) -> TrainSummary {
        TrainSummary {
            agent: "td3".into(),
            variant: v,
            seed: 9,
            env_steps: 123_456,
            updates: 98_765,
            episodes: 3,
            train_fails: 2,
            train_visible: 400,
            train_seconds: 41.25,
            curve: vec![CurvePoint {
                updates: 47_500,
                env_steps: 57_500,
                train_seconds: 40.0,
                visible_per_1000: 93.9,
                oracle_per_1000: 94.5,
                fails: 0,
                closer_per_1000: 900.0,
            }],
            chosen_point: Some(0),
            time_to_bar_s: Some(40.0),
            stopped_early: true,
            attempts: 7,
        }
    }

    fn records(td3: &Td3Config, blocker: &BlockerConfig) -> MachineTraining {
        let hidden = |n_in: usize, n_out: usize, out| {
            let mut sz = vec![n_in];
            sz.extend(&td3.hidden);
            sz.push(n_out);
            shape(&sz, out)
        };
        let machine = [EnvVariant::Visible, EnvVariant::Invisible]
            .into_iter()
            .map(|v| MachineRecord {
                variant: v,
                file: PathBuf::from(format!("/cache/td3-{}-0.td3w", v.name())),
                config: MachineConfig::Td3(td3.clone()),
                policy_net: hidden(4, 4, Activation::Tanh),
                critic_net: Some(hidden(8, 1, Activation::Identity)),
                summary: summary(v),
            })
            .collect();
        let mut bsz = vec![8];
        bsz.extend(&blocker.hidden);
        bsz.push(1);
        let blocker = vec![BlockerRecord {
            variant: EnvVariant::Visible,
            file: PathBuf::from("/cache/blocker-visible-0.blkw"),
            config: blocker.clone(),
            net: shape(&bsz, Activation::Identity),
            threshold: blocker.threshold,
            summary: BlockerSummary {
                variant: EnvVariant::Visible,
                seed: 1,
                updates: blocker.updates,
                replay_transitions: 50_000,
                replay_fails: 573,
                labelled_pairs: 50_000,
                labelled_risky: 8_500,
                final_loss: 0.001,
                train_seconds: 3.0,
                verification: Verification {
                    threshold: blocker.threshold,
                    cases: 32_768,
                    true_blocks: 2_048,
                    missed: 0,
                    false_blocks: 0,
                    allowed: 30_720,
                    recall: 1.0,
                    false_block_rate: 0.0,
                    min_risky: 0.99,
                    max_safe: 0.01,
                },
            },
        }];
        MachineTraining { machine, blocker }
    }

    fn training(td3: &Td3Config, blocker: &BlockerConfig) -> Training {
        Training {
            td3: td3.clone(),
            blocker: blocker.clone(),
            ..Training::default()
        }
    }

    /// The text between a heading and the next blank-line-terminated list.
    fn paper_changes(md: &str) -> &str {
        let start = md
            .find("**Changes from the paper's stated setup**")
            .expect("no paper changes list");
        let rest = &md[start..];
        let end = rest
            .find("**Changes from the TD3 reference")
            .unwrap_or(rest.len());
        &rest[..end]
    }

    #[test]
    fn a_non_default_value_appears_and_the_change_from_the_paper_is_listed() {
        let td3 = Td3Config {
            actor_lr: 0.0042,
            max_attempts: 11,
            ..Td3Config::default()
        };
        let blocker = BlockerConfig::default();
        let md = render(
            Filled::Td3,
            false,
            &records(&td3, &blocker),
            &training(&td3, &blocker),
        );
        assert!(md.contains("`actor_lr = 0.0042`"), "{md}");
        let changes = paper_changes(&md);
        assert!(
            changes.contains("Adam learning rate") && changes.contains("0.0042"),
            "{changes}"
        );
        // The summary stored in the weights: attempts of the budget, updates, seconds.
        assert!(
            md.contains("| 7 of at most 11 | 98765 | 123456 | 41.2 |"),
            "{md}"
        );
        assert!(md.contains("td3-invisible-0.td3w"));
        assert!(!md.contains("**Note:**"), "{md}");

        // With the paper's learning rate, a proto critic and the paper's layers nothing is
        // changed from the paper, and the reference list still names the discount.
        let paper_like = Td3Config {
            actor_lr: 0.0003,
            critic_lr: 0.0003,
            critic_action: CriticAction::Proto,
            ..Td3Config::default()
        };
        let md = render(
            Filled::Td3,
            false,
            &records(&paper_like, &blocker),
            &training(&paper_like, &blocker),
        );
        let changes = paper_changes(&md);
        assert!(changes.contains("- none"), "{changes}");
        assert!(!changes.contains("Adam learning rate"), "{changes}");
        assert!(md.contains("`discount = 0.5` (reference 0.99)"), "{md}");
    }

    #[test]
    fn the_defaults_list_every_documented_change_and_the_blocker_table() {
        let td3 = Td3Config::default();
        let blocker = BlockerConfig {
            lr: 0.0003,
            ..BlockerConfig::default()
        };
        let study = training(&td3, &BlockerConfig::default());
        let md = render(Filled::Td3, false, &records(&td3, &blocker), &study);
        let changes = paper_changes(&md);
        assert!(changes.contains("Adam learning rate"), "{changes}");
        assert!(changes.contains("softmax(proto / 0.1)"), "{changes}");
        assert!(!changes.contains("hidden layers"), "{changes}");
        for key in [
            "`discount = 0.5`",
            "`random_action_prob = 0.2`",
            "`critic_action = \"softmax\"`",
            "`max_attempts = 32`",
        ] {
            assert!(md.contains(key), "{key} missing:\n{md}");
        }
        // Blocker at the paper's learning rate: not marked changed; its architecture is the
        // stored net's.
        assert!(md.contains("| learning rate |"), "{md}");
        assert!(md.contains("Adam, `lr = 0.0003` |"), "{md}");
        assert!(md.contains("8 -> 16 relu -> 8 relu -> 1 linear"), "{md}");
        // The stored blocker config differs from the study's: said so.
        assert!(md.contains("other than this study's `[blocker]`"), "{md}");
        let changed = render(
            Filled::Td3,
            false,
            &records(&td3, &BlockerConfig::default()),
            &training(&td3, &BlockerConfig::default()),
        );
        assert!(
            changed.contains("Adam, `lr = 0.001` (**changed**)"),
            "{changed}"
        );
    }

    #[test]
    fn the_dqn_control_is_not_called_td3() {
        let dqn = DqnConfig {
            lr: 0.0007,
            ..DqnConfig::default()
        };
        let mut rec = records(&Td3Config::default(), &BlockerConfig::default());
        for r in &mut rec.machine {
            r.config = MachineConfig::Dqn(dqn.clone());
            r.critic_net = None;
            r.summary.agent = "dqn".into();
        }
        let study = Training {
            dqn: dqn.clone(),
            ..Training::default()
        };
        let md = render(Filled::Dqn, false, &rec, &study);
        assert!(md.contains("**Not TD3.**"), "{md}");
        let changes = paper_changes(&md);
        assert!(
            changes.contains("Double DQN instead of the paper's TD3"),
            "{changes}"
        );
        assert!(changes.contains("`lr = 0.0007`"), "{changes}");
        assert!(!md.contains("actor_lr"), "{md}");
    }

    #[test]
    fn the_configuration_and_summary_are_read_back_from_the_weights_files() {
        use crate::agents::{MachineSide, VariantFiles};
        use copilot_blocker::{BlockerNet, BlockerWeights};
        use copilot_nn::Mlp;
        use copilot_td3::{Td3Policy, Td3Weights};
        let dir = tempfile::tempdir().unwrap();
        let td3 = Td3Config {
            critic_lr: 0.0025,
            ..Td3Config::default()
        };
        let blocker = BlockerConfig::default();
        let mut rng = copilot_protocol::seed::rng(5);
        let mut mlp =
            |sizes: &[usize], out| Mlp::new(sizes, Activation::Relu, out, &mut rng).unwrap();
        let (actor, critic) = (
            mlp(&[4, 16, 8, 4], Activation::Tanh),
            mlp(&[8, 16, 8, 1], Activation::Identity),
        );
        let bnet = mlp(&[8, 16, 8, 1], Activation::Identity);
        let rec = records(&td3, &blocker);
        let file = |name: &str| dir.path().join(name);
        for (v, name) in [
            (EnvVariant::Visible, "t-vis.td3w"),
            (EnvVariant::Invisible, "t-inv.td3w"),
        ] {
            Td3Weights {
                config: td3.clone(),
                variant: v,
                actor: actor.clone(),
                critic1: critic.clone(),
                critic2: critic.clone(),
                summary: summary(v),
            }
            .save(&file(name))
            .unwrap();
        }
        for (v, name) in [
            (EnvVariant::Visible, "b-vis.blkw"),
            (EnvVariant::Invisible, "b-inv.blkw"),
        ] {
            BlockerWeights {
                config: blocker.clone(),
                variant: v,
                net: bnet.clone(),
                threshold: blocker.threshold,
                summary: rec.blocker[0].summary.clone(),
            }
            .save(&file(name))
            .unwrap();
        }
        let policy = Box::new(Td3Policy::from_mlp(
            actor.clone(),
            ActionMapping::Argmax4,
            copilot_td3::StateEncoding::Unit,
        ));
        let net = Box::new(BlockerNet::from_mlp(bnet.clone(), blocker.threshold));
        let side = MachineSide {
            machine: MachineSpec::Td3 {
                visible: policy.clone(),
                invisible: policy,
            },
            blocker: BlockerSpec::Net {
                visible: net.clone(),
                invisible: net,
            },
            notes: Vec::new(),
            machine_files: Some(VariantFiles {
                visible: file("t-vis.td3w"),
                invisible: file("t-inv.td3w"),
            }),
            blocker_files: Some(VariantFiles {
                visible: file("b-vis.blkw"),
                invisible: file("b-inv.blkw"),
            }),
        };
        let got = side.training().unwrap();
        assert_eq!(got.machine.len(), 2);
        assert_eq!(got.blocker.len(), 2);
        assert_eq!(got.machine[1].summary, summary(EnvVariant::Invisible));
        assert_eq!(got.machine[0].config, MachineConfig::Td3(td3.clone()));
        assert_eq!(got.machine[0].policy_net.sizes, vec![4, 16, 8, 4]);
        let md = render(Filled::Td3, false, &got, &training(&td3, &blocker));
        assert!(md.contains("`critic_lr = 0.0025`"), "{md}");
        assert!(md.contains("| 7 of at most 32 |"), "{md}");
        assert!(
            md.contains("`t-inv.td3w`") && md.contains("`b-vis.blkw`"),
            "{md}"
        );
        // A file that does not load is an error, not a silent omission.
        std::fs::write(file("t-vis.td3w"), b"garbage").unwrap();
        assert!(side.training().is_err());
    }

    #[test]
    fn a_stand_in_study_discloses_its_stand_ins() {
        let dir = tempfile::tempdir().unwrap();
        let cfg = crate::StudyConfig {
            datasets: vec![crate::subjects::DatasetSource::SyntheticKaya],
            master_seed: 3,
            seeds_per_subject: 1,
            steps: 20,
            out_dir: dir.path().to_path_buf(),
            workers: 1,
            progress: false,
            agents: crate::AgentChoice::StandIn,
            cache_dir: dir.path().join("cache"),
            subjects: Some(2),
            training: Training::default(),
            runtime: crate::RuntimeChoice::InProcess,
            schemes: None,
        };
        let res = crate::run_study(&cfg).unwrap();
        assert_eq!(res.machine_training, MachineTraining::default());
        let md = disclosure_section(&res);
        assert!(md.contains("**Stand-in, not TD3.**"), "{md}");
        assert!(
            md.contains("**Stand-in, not the learned blocker.**"),
            "{md}"
        );
    }

    #[test]
    fn stand_ins_are_said_to_be_stand_ins() {
        let md = render(
            Filled::StandIn,
            true,
            &MachineTraining::default(),
            &Training::default(),
        );
        assert!(md.contains("**Stand-in, not TD3.**"), "{md}");
        assert!(
            md.contains("**Stand-in, not the learned blocker.**"),
            "{md}"
        );
        assert!(!md.contains("actor_lr"), "{md}");
        assert!(!md.contains("| learning rate |"), "{md}");
    }
}
