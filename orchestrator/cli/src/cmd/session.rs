//! `copilot session PROTOCOL.toml`: a whole study session from one protocol file. Every block
//! is a `copilot run` built by the one run plan (`run_options::prepare`, `copilot run`'s
//! defaults) from the file's `[run]` options and the block's scheme, grid, steps and seed, run in
//! the participant's counterbalanced order and recorded in the session folder with its index
//! (`copilot_runtime::study_session`). Run again after a crash or Ctrl-C, it resumes at the
//! next unfinished block.

use anyhow::{bail, Context, Result};
use clap::{Args, Parser};
use copilot_protocol::services::RunName;
use copilot_runfile::json::write_json;
use copilot_runtime::session;
use copilot_runtime::study_session::{BlockFound, Order, Pause, Protocol, SessionFolder};
use std::path::{Path, PathBuf};

#[derive(Debug, Args)]
pub struct SessionArgs {
    /// The protocol file: participant, artifacts and options, blocks, order, pauses
    /// (config/session.example.toml explains every key).
    pub protocol: PathBuf,
    /// The folder the session folder is made in (default: the runs folder, <cache>/runs, of
    /// the protocol's `cache` or the default cache).
    #[arg(long)]
    pub dir: Option<PathBuf>,
    /// No pauses between blocks, whatever the protocol says.
    #[arg(long)]
    pub no_pause: bool,
    /// Check the protocol file and print the session's order and runs; run nothing.
    #[arg(long)]
    pub check: bool,
    /// No progress bars.
    #[arg(long)]
    pub quiet: bool,
    /// Also write the session's index (blocks, order, states, run files) as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

/// A block's words parsed as `copilot run` parses its own: the same options, the same checks.
#[derive(Parser)]
struct BlockWords {
    #[command(flatten)]
    o: super::run_options::RunOptions,
}

/// The run options of block `b`: the protocol's `[run]` words, the block's, its name and file.
fn block_options(
    p: &Protocol,
    b: &copilot_runtime::study_session::Block,
    record: Option<(&Path, String)>,
) -> Result<super::run_options::RunOptions> {
    let mut words: Vec<String> = vec!["copilot session".into()];
    words.extend(p.run_args.iter().cloned());
    words.extend(b.run_args());
    let run = match &record {
        Some((_, run)) => run.clone(),
        None => p.run_name(b)?.to_string(),
    };
    words.extend(["--run".into(), run]);
    let record = record.map(|(r, _)| r);
    if let Some(r) = record {
        words.extend(["--record".into(), r.display().to_string()]);
    }
    BlockWords::try_parse_from(&words)
        .map(|w| w.o)
        .map_err(|e| {
            anyhow::anyhow!(
                "protocol file {}, block {}: {}",
                p.path.display(),
                b.name,
                e.to_string().trim()
            )
        })
}

pub fn run(a: SessionArgs) -> Result<()> {
    copilot_ipc::init();
    let p = Protocol::load(&a.protocol)?;
    // Every block's options checked before anything runs.
    let first = block_options(&p, &p.blocks[0], None)?;
    for b in &p.blocks[1..] {
        block_options(&p, b, None)?;
    }
    let runs_dir = match &a.dir {
        Some(d) => d.clone(),
        None => first.cache.runs_dir(),
    };
    print_plan(&p, &runs_dir);
    if a.check {
        return Ok(());
    }
    // One session process at a time: the session's name is claimed as a run's is.
    let name = RunName::new(&p.name)?;
    let _claim =
        copilot_runtime::supervised::claim(&name).with_context(|| format!("session {}", p.name))?;
    let mut folder = SessionFolder::open(&p, &runs_dir, a.dir.is_none())?;
    outln!("session folder: {}", folder.dir.display());
    let result = run_blocks(&a, &p, &mut folder);
    if let Some(j) = &a.json {
        write_json(j, &folder.index)?;
    }
    result?;
    print_index(&folder);
    Ok(())
}

/// Every block not yet done, in the session's order; the pause between two.
fn run_blocks(a: &SessionArgs, p: &Protocol, folder: &mut SessionFolder) -> Result<()> {
    let ordered = p.ordered();
    let mut ran = false;
    for (i, b) in ordered.iter().enumerate() {
        if let BlockFound::Done { steps } = folder.settle(i)? {
            outln!("block {} ({}): done ({steps} steps), kept", i + 1, b.name);
            folder.record(i, "complete", steps)?;
            continue;
        }
        if ran && !a.no_pause {
            pause(p.pause, &b.name)?;
        }
        ran = true;
        let file = folder.run_file(i);
        let run = folder
            .next_run_name(i)
            .map_or_else(|| p.run_name(b).map(|r| r.to_string()), Ok)?;
        let opts = block_options(p, b, Some((&file, run)))?;
        outln!(
            "block {} of {} ({}): {} on the {} grid, {} steps, seed {}",
            i + 1,
            ordered.len(),
            b.name,
            b.scheme.label(),
            b.env.name(),
            b.steps,
            b.seed
        );
        folder.record(i, "running", 0)?;
        let outcome = run_block(a, &opts);
        let resume = format!(
            "run `copilot session {}` again to resume at this block",
            a.protocol.display()
        );
        match outcome {
            Err(e) => {
                folder.record(i, "failed", 0)?;
                return Err(e.context(format!("block {} failed; {resume}", b.name)));
            }
            Ok(out) if out.output.interrupted => {
                let n = out.output.summary.steps_run;
                folder.record(i, "interrupted", n)?;
                bail!("session interrupted in block {} after {n} of {} steps; {resume} (the block is run again)", b.name, b.steps);
            }
            Ok(out) => {
                folder.record(i, "complete", out.output.summary.steps_run)?;
                outln!("  run file: {}", out.run_file.display());
            }
        }
    }
    Ok(())
}

/// One block's run: the one run plan with `copilot run`'s defaults.
fn run_block(
    a: &SessionArgs,
    opts: &super::run_options::RunOptions,
) -> Result<session::SessionOutcome> {
    let run = super::run::run_name(opts)?;
    let say = &mut |line: String| eprintln!("{line}");
    let prepared = super::run_options::prepare(
        opts,
        run,
        &mut super::run_options::Command {
            defaults: session::RUN_DEFAULTS,
            overrides: Vec::new(),
            progress: !a.quiet,
            say,
        },
    )?;
    super::run_options::print_roles(&prepared, "  roles (as started):");
    Ok(prepared.run()?)
}

/// The pause before block `next`: seconds (Ctrl-C ends it and the session), or until Enter.
fn pause(p: Pause, next: &str) -> Result<()> {
    match p {
        Pause::Seconds(0) => Ok(()),
        Pause::Seconds(s) => {
            outln!("pause: {s} s before block {next} (Ctrl-C stops the session)");
            let until = std::time::Instant::now() + std::time::Duration::from_secs(s);
            while std::time::Instant::now() < until {
                if copilot_ipc::signals::shutdown_requested() {
                    bail!("session stopped during the pause before block {next}; run it again to resume");
                }
                std::thread::sleep(std::time::Duration::from_millis(100));
            }
            Ok(())
        }
        Pause::Enter => {
            outln!("pause: press Enter to start block {next}");
            let mut line = String::new();
            // End of input (no terminal) starts the block too.
            std::io::stdin()
                .read_line(&mut line)
                .context("reading the Enter of the pause")?;
            if copilot_ipc::signals::shutdown_requested() {
                bail!(
                    "session stopped during the pause before block {next}; run it again to resume"
                );
            }
            Ok(())
        }
    }
}

/// The order and the runs, before anything runs.
fn print_plan(p: &Protocol, runs_dir: &Path) {
    let how = match p.order {
        Order::LatinSquare => format!(
            "balanced Latin square of {} blocks, row {} (participant {})",
            p.blocks.len(),
            (p.participant as usize - 1)
                % copilot_runtime::study_session::latin::period(p.blocks.len())
                + 1,
            p.participant
        ),
        Order::AsListed => "as listed".to_string(),
    };
    outln!(
        "session {} (participant {}{}): {} blocks, order {how}; folder {}",
        p.name,
        p.participant,
        p.subject
            .map_or(String::new(), |s| format!(", subject {s}")),
        p.blocks.len(),
        runs_dir.join(&p.name).display()
    );
    for (i, b) in p.ordered().iter().enumerate() {
        outln!(
            "  {:>2}. {:<16} {:<10} {:<9} {:>8} steps  seed {}",
            i + 1,
            b.name,
            b.scheme.name(),
            b.env.name(),
            b.steps,
            b.seed
        );
    }
}

/// Every block's state at the end.
fn print_index(f: &SessionFolder) {
    outln!("session {} complete:", f.index.session);
    for b in &f.index.block {
        outln!(
            "  {:>2}. {:<16} {:<11} {:>8} steps  {}",
            b.position,
            b.name,
            b.state,
            b.steps_run,
            f.dir.join(&b.file).display()
        );
    }
}
