//! REPORT.md: the paper's values beside ours, the per-scheme tables, d-index, correlations,
//! p-values and how the runs were executed.

use super::figures::env_label;
use super::*;

pub(super) fn claims_md(claims: &[Claim]) -> String {
    let mut s = String::from("| claim | holds here | evidence |\n|---|---|---|\n");
    for c in claims {
        let h = match c.holds {
            Some(true) => "yes",
            Some(false) => "**no**",
            None => "undecided",
        };
        let _ = writeln!(
            s,
            "| {} | {h} | {} |",
            c.claim,
            c.evidence.replace('|', "/")
        );
    }
    s
}

pub(super) fn paper_table(res: &StudyResults) -> String {
    let mut s = String::from(
        "| paper (quoted) | paper | ours, visible-only env | ours, env with invisible targets |\n|---|---|---|---|\n",
    );
    for p in &PAPER {
        let set = if p.low_set {
            res.low_set()
        } else {
            res.main_set()
        };
        let cell = |env| {
            set.and_then(|d| d.analysis.summary(env, p.scheme, p.metric))
                .map(|x| pm(x.mean, x.sd))
                .unwrap_or_else(|| "not run".into())
        };
        let paper = match p.sd {
            Some(sd) => format!("{:.2} +- {sd:.2}", p.mean),
            None => format!("~{:.0}", p.mean),
        };
        let ours_metric = metric(p.metric).map(|m| m.label).unwrap_or(p.metric);
        let _ = writeln!(
            s,
            "| {} [{} / {}] | {paper} | {} | {} |",
            p.quote,
            set.map(|d| d.analysis.dataset.as_str()).unwrap_or("-"),
            ours_metric,
            cell(EnvVariant::Visible),
            cell(EnvVariant::Invisible)
        );
    }
    s
}

pub(super) fn scheme_table(a: &DatasetAnalysis, env: EnvVariant, keys: &[&str]) -> String {
    let mut s = String::from("| scheme |");
    for k in keys {
        let m = metric(k);
        let _ = write!(
            s,
            " {} ({}) |",
            m.map(|m| m.label).unwrap_or(k),
            m.map(|m| m.unit).unwrap_or("")
        );
    }
    s.push_str("\n|---|");
    for _ in keys {
        s.push_str("---|");
    }
    s.push('\n');
    for sch in &a.schemes {
        let _ = write!(s, "| {} |", sch.label());
        for k in keys {
            let cell = a
                .summary(env, *sch, k)
                .map(|x| pm(x.mean, x.sd))
                .unwrap_or_default();
            let _ = write!(s, " {cell} |");
        }
        s.push('\n');
    }
    s
}

pub(super) fn dindex_table(a: &DatasetAnalysis) -> String {
    let mut s = String::from("| subject | Acc_fc | Acc_bp | Acc_pp | P(a_fc=a_bp) | Acc_e1 | Acc_e2 | P(b=1) | d measured (vis / inv) | Acc_c model at measured d (vis / inv) | Co-FB run accuracy (vis / inv) | EEG-NB run accuracy (vis / inv) | Acc_c d=0 / 0.5 / 1 |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    for d in &a.dindex {
        let c = &d.calibration;
        let two = |m: &std::collections::BTreeMap<String, f64>| {
            format!(
                "{:.3} / {:.3}",
                m.get("visible").copied().unwrap_or(f64::NAN),
                m.get("invisible").copied().unwrap_or(f64::NAN)
            )
        };
        let at = |k: usize| d.curve.get(k).map(|p| p.acc_c).unwrap_or(f64::NAN);
        let _ = writeln!(
            s,
            "| {} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.4} | {} | {} | {} | {} | {:.3} / {:.3} / {:.3} |",
            d.subject,
            c.acc_fc,
            c.acc_bp,
            c.acc_pp,
            c.p_agree,
            c.acc_e1,
            c.acc_e2,
            d.p_block,
            two(&d.measured_d),
            two(&d.model_acc_at_measured_d),
            two(&d.run_acc_co_fb),
            two(&d.run_acc_eeg_nb),
            at(0),
            at(5),
            at(10)
        );
    }
    s
}

pub(super) fn correlation_table(a: &DatasetAnalysis) -> String {
    let mut s =
        String::from("| d | r(Acc_pp, dAcc) | p | r(Acc_pp, Ath_r) | p |\n|---|---|---|---|---|\n");
    for d in d_grid() {
        let get = |y: &str| {
            a.correlations
                .iter()
                .find(|c| (c.d - d).abs() < 1e-9 && c.y == y)
                .map(|c| (c.r, c.p))
                .unwrap_or((None, None))
        };
        let (r1, p1) = get("delta_acc");
        let (r2, p2) = get("ath_r");
        let r = |v: Option<f64>| v.map(|v| format!("{v:.3}")).unwrap_or_else(|| "n/a".into());
        let _ = writeln!(
            s,
            "| {d:.1} | {} | {} | {} | {} |",
            r(r1),
            fmt_p(p1),
            r(r2),
            fmt_p(p2)
        );
    }
    s
}

pub(super) fn pvalue_rows(a: &DatasetAnalysis, env: EnvVariant) -> String {
    let mut s = String::from("| Co-FB vs | visible targets | approach score | invisible targets | fails | blocks | human action | workload | adjusted |\n|---|---|---|---|---|---|---|---|---|\n");
    for other in a.schemes.iter().filter(|s| **s != Scheme::CoFb) {
        let _ = write!(s, "| {} |", other.label());
        for k in [
            "visible_targets",
            "approach_score",
            "invisible_targets",
            "fails",
            "blocks",
            "human_action_pct",
            "workload_pct",
            "adjusted",
        ] {
            let _ = write!(s, " {} |", fmt_p(a.pvalue(env, k, Scheme::CoFb, *other)));
        }
        s.push('\n');
    }
    s
}

/// The provenance lines that say which runtime produced the numbers.
pub(super) fn runtime_md(res: &StudyResults) -> String {
    let r = &res.runtime;
    let mut s = format!(
        "- runtime: **{}**: {}; {} runs, total run time {:.2} s\n",
        r.runtime, r.description, r.runs, r.run_seconds
    );
    if let Some(i) = &r.ipc {
        let _ = writeln!(
            s,
            "- multi-process latency over all {} runs ({} steps with timestamps; step 0 of each run, which includes start-up, excluded): end-to-end (state published -> its action received by the environment) p50 {:.1} us, p99 {:.1} us, max {:.1} us; lockstep step cycle p50 {:.1} us, p99 {:.1} us; {} processes per run besides the orchestrator, {:.2} s of `copilot run` wall time summed over the runs; deadline misses {}, malformed frames {}, late frames {}",
            i.runs,
            i.latency_steps,
            i.end_to_end_p50_us,
            i.end_to_end_p99_us,
            i.end_to_end_max_us,
            i.step_p50_us,
            i.step_p99_us,
            i.processes_per_run,
            i.run_process_seconds,
            i.deadline_misses,
            i.malformed_frames,
            i.late_frames
        );
    }
    s
}

/// REPORT.md.
pub fn report_md(res: &StudyResults, command: &str, figures: &[PathBuf]) -> String {
    let mut s = String::new();
    let cfg = &res.config;
    let _ = writeln!(
        s,
        "# Reproduction of Phang & Hirata: multiagent copilot for shared autonomy\n"
    );
    let stand_in = res.machine.machine.is_stand_in()
        || res.machine.blocker.is_stand_in()
        || res
            .datasets
            .iter()
            .any(|d| d.subjects.iter().any(|x| x.human.is_stand_in()));
    if stand_in {
        let _ = writeln!(
            s,
            "> **Stand-in agents.** At least one role below is a stand-in, not the paper's agent. Numbers from a stand-in say how the copilot tree behaves with that stand-in; they are not a reproduction of the paper's agent. In particular, results labelled \"TD3\" as a *scheme* use whatever policy fills the TD3 role: here **{}**.\n",
            res.machine.machine.short()
        );
    }
    let _ = writeln!(s, "## Configuration and provenance\n");
    let _ = writeln!(s, "- command: `{command}`");
    let _ = writeln!(s, "- software: copilot {}", env!("CARGO_PKG_VERSION"));
    let _ = writeln!(
        s,
        "- master seed {}, {} seed(s) per subject, {} steps per run, {} {}",
        cfg.master_seed,
        cfg.seeds_per_subject,
        cfg.steps,
        cfg.workers,
        if res.runtime.ipc.is_some() {
            "concurrent runs"
        } else {
            "worker threads"
        }
    );
    s.push_str(&runtime_md(res));
    for d in &res.datasets {
        let _ = writeln!(
            s,
            "- dataset `{}`: {}; {} subjects; schemes: {}; {} runs",
            d.analysis.dataset,
            d.source.describe(),
            d.subjects.len(),
            d.analysis
                .schemes
                .iter()
                .map(|x| x.label())
                .collect::<Vec<_>>()
                .join(", "),
            d.rows.len()
        );
    }
    let humans: std::collections::BTreeSet<&str> = res
        .datasets
        .iter()
        .flat_map(|d| d.subjects.iter().map(|x| x.human.kind()))
        .collect();
    let _ = writeln!(
        s,
        "- human agent: {}",
        humans.into_iter().collect::<Vec<_>>().join("; ")
    );
    let _ = writeln!(s, "- TD3 role: {}", res.machine.machine.kind());
    let _ = writeln!(s, "- blocker: {}", res.machine.blocker.kind());
    for n in &res.machine.notes {
        let _ = writeln!(s, "- note: {n}");
    }
    let _ = writeln!(
        s,
        "- seeds: every run's environment and agent streams derive from (master seed, dataset, subject, repetition, environment), not from the scheme: all schemes of a subject see the same targets and decoder noise (paired design)."
    );
    let _ = writeln!(s, "\n## Metric definitions\n");
    let _ = writeln!(s, "- **Visible score** is reported two ways: *targets reached* (`visible_targets`) and the *target-approaching score* (`approach_score` = closer moves + targets; a move onto the target counts as both). The paper's TD3 visible score of ~1068 in 1000 steps exceeds the ~93 targets an oracle can reach, so the paper's visible score is the approach score.");
    let _ = writeln!(s, "- human action = 100 N_human / (N_human + N_td3), a step where the executed move had shared authority counts for both; workload = 100 x (steps decided by the human's decoded command alone) / steps (TD3 0 %, EEG-NB 100 %).");
    let _ = writeln!(s, "- aggregated = 1 x visible targets + 10 x invisible targets - 10 x fails - 5 x blocks; score_human_action = aggregated x (1 + human action fraction); score_workload = aggregated x (2 - workload fraction); **adjusted = mean of the two**.");
    let _ = writeln!(s, "- Mean +- SD over subjects (sample SD, n - 1), each subject the mean over its repetitions. Statistics: two-sided Wilcoxon signed-rank across subjects with SciPy 1.17.1 defaults; Pearson r with its t-test p.\n");
    let _ = writeln!(s, "## Paper vs ours\n");
    let _ = writeln!(s, "The paper does not state for each figure which environment it comes from, so both are shown.\n");
    s.push_str(&paper_table(res));
    let _ = writeln!(s, "\n## The paper's qualitative claims, evaluated here\n");
    s.push_str(&claims_md(&res.claims));
    for d in &res.datasets {
        let a = &d.analysis;
        let _ = writeln!(
            s,
            "\n## Dataset `{}` ({} subjects)\n",
            a.dataset, a.n_subjects
        );
        for env in ENVS {
            let _ = writeln!(s, "### Metrics, {}\n", env_label(env));
            s.push_str(&scheme_table(
                a,
                env,
                &[
                    "approach_score",
                    "visible_targets",
                    "invisible_targets",
                    "fails",
                    "blocks",
                    "human_action_pct",
                    "workload_pct",
                ],
            ));
            let _ = writeln!(s, "\n### Scores, {}\n", env_label(env));
            s.push_str(&scheme_table(
                a,
                env,
                &[
                    "aggregated",
                    "score_human_action",
                    "score_workload",
                    "adjusted",
                ],
            ));
            let _ = writeln!(
                s,
                "\n### Wilcoxon p-values of Co-FB against each scheme, {}\n",
                env_label(env)
            );
            s.push_str(&pvalue_rows(a, env));
            s.push('\n');
        }
        let _ = writeln!(s, "### d-index (Section 2.6; model in docs/STUDY.md)\n");
        s.push_str(&dindex_table(a));
        let _ = writeln!(s, "\nPearson correlation across subjects:\n");
        s.push_str(&correlation_table(a));
    }
    let _ = writeln!(s, "\n## Files\n");
    let _ = writeln!(s, "- `runs.csv`: one row per run; `summary.csv`: tidy (dataset, subject, env, scheme, metric, value), subject means over repetitions; `statistics.json`: everything above including every p-value matrix and d-index curve.");
    for f in figures {
        if let Some(n) = f.file_name() {
            let _ = writeln!(s, "- `{}`", n.to_string_lossy());
        }
    }
    let _ = writeln!(s, "\n## Timings\n");
    for t in &res.timings {
        let _ = writeln!(s, "- {}: {:.2} s", t.phase, t.seconds);
    }
    s
}
