//! REPORT.md: the paper's values beside ours, the per-scheme tables, d-index, correlations,
//! p-values and how the runs were executed.

use super::figures::env_label;
use super::paper_values::{PaperSet, PAPER, PAPER_D};
use super::*;
use crate::analysis::SubjectDIndex;
use crate::stats::dindex::TreePoint;
use crate::stats::paper_model::PaperPoint;
use crate::stats::Summary;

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

/// Where our dataset is not the paper's (another dataset, or a synthetic stand-in), the
/// side-by-side rows say so.
fn dataset_note(set: PaperSet, ours: Option<&DatasetResults>) -> String {
    let Some(d) = ours else {
        return "not run".into();
    };
    let name = d.source.name();
    match &d.source {
        crate::subjects::DatasetSource::Files { .. } if set.ours().contains(&name) => {
            format!("`{name}` (recordings)")
        }
        crate::subjects::DatasetSource::Files { .. } => {
            format!("`{name}` (**not the paper's dataset**)")
        }
        _ => format!("`{name}` (synthetic stand-in, not recordings)"),
    }
}

/// Within the paper's SD of its mean (or equal to a value reported without SD).
fn verdict(ours: f64, mean: f64, sd: Option<f64>) -> &'static str {
    if !ours.is_finite() {
        return "n/a";
    }
    match sd {
        Some(sd) if (ours - mean).abs() <= sd => "within SD",
        Some(_) => "outside SD",
        None if (ours - mean).abs() < 0.005 => "equal",
        None => "differs",
    }
}

pub(super) fn paper_table(res: &StudyResults) -> String {
    let mut s = String::from(
        "| § | the paper reports | paper's dataset | our dataset | our metric | env | ours | verdict |\n|---|---|---|---|---|---|---|---|\n",
    );
    for p in &PAPER {
        let set = match p.set {
            PaperSet::Main => res.main_set(),
            PaperSet::Low => res.low_set(),
        };
        let ours_metric = metric(p.metric).map(|m| m.label).unwrap_or(p.metric);
        let envs: Vec<EnvVariant> = match p.env {
            Some(e) => vec![e],
            None => ENVS.to_vec(),
        };
        for env in envs {
            let sum = set.and_then(|d| d.analysis.summary(env, p.scheme, p.metric));
            let (cell, v) = match sum {
                Some(x) => (x.pm(), verdict(x.mean, p.mean, p.sd)),
                None => ("not run".into(), "n/a"),
            };
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} | {}{} | {cell} | {v} |",
                p.section,
                p.what,
                p.set.describe(),
                dataset_note(p.set, set),
                ours_metric,
                env_label(env),
                if p.env.is_none() {
                    " (paper: not stated)"
                } else {
                    ""
                },
            );
        }
    }
    s
}

/// Mean and SD over subjects of one per-subject value (a fraction), in percent.
fn d_summary(a: &DatasetAnalysis, f: &dyn Fn(&SubjectDIndex) -> Option<f64>) -> Summary {
    let v: Vec<f64> = a.dindex.iter().filter_map(f).map(|x| 100.0 * x).collect();
    Summary::of(&v)
}

fn median_r(a: &DatasetAnalysis, model: DModel, y: &str) -> Option<f64> {
    crate::claims::median(
        d_grid()
            .into_iter()
            .filter_map(|d| a.correlation(model, d, y).and_then(|c| c.r))
            .collect(),
    )
}

/// Our value of one of the paper's d-index numbers under `model`.
fn d_value_cell(a: &DatasetAnalysis, key: &str, model: DModel) -> String {
    let at = |s: &SubjectDIndex, k: usize, y: &str| dvalue(s, model, k, y);
    let pct = |x: Summary| x.pm();
    let r = |v: Option<f64>| v.map(|v| format!("{v:.3}")).unwrap_or_else(|| "n/a".into());
    let extreme = |low: bool| {
        let pick = a.dindex.iter().min_by(|x, y| {
            let o = x.calibration.acc_pp.total_cmp(&y.calibration.acc_pp);
            if low {
                o
            } else {
                o.reverse()
            }
        });
        match pick {
            Some(s) => format!(
                "{}: Acc_pp {:.2}%, dAcc(0.5) {:.2}%",
                s.subject,
                100.0 * s.calibration.acc_pp,
                100.0 * at(s, 5, "delta_acc").unwrap_or(f64::NAN)
            ),
            None => "n/a".into(),
        }
    };
    match key {
        "delta_acc_d0" => pct(d_summary(a, &|s| at(s, 0, "delta_acc"))),
        "delta_acc_d1" => pct(d_summary(a, &|s| at(s, 10, "delta_acc"))),
        "ath_diff_d0" => pct(d_summary(a, &|s| {
            Some(at(s, 0, "ath_e")? - at(s, 0, "ath_r")?)
        })),
        "ath_diff_d1" => pct(d_summary(a, &|s| {
            Some(at(s, 10, "ath_e")? - at(s, 10, "ath_r")?)
        })),
        "r_acc_pp_delta_acc" => r(median_r(a, model, "delta_acc")),
        "r_acc_pp_ath_r" => {
            let c = a.correlation(model, 0.5, "ath_r");
            format!(
                "r = {}, p = {}",
                r(c.and_then(|c| c.r)),
                fmt_p(c.and_then(|c| c.p))
            )
        }
        "low_acc_pp_subject" => extreme(true),
        "high_acc_pp_subject" => extreme(false),
        _ => "n/a".into(),
    }
}

/// The paper's d-index numbers beside ours, under the paper's equations and the tree model.
pub(super) fn paper_d_table(res: &StudyResults) -> String {
    let mut s = String::from("| the paper reports (Section 3.3) | paper | ours, paper's equations | ours, tree model |\n|---|---|---|---|\n");
    for p in &PAPER_D {
        let paper = match p.sd {
            Some(sd) => format!("{:.2} +- {sd:.2}", p.mean),
            None => format!("{:.2}", p.mean),
        };
        let (ours_p, ours_t) = if p.key == "low_set_acc_pp" {
            let v = res
                .low_set()
                .map(|d| d_summary(&d.analysis, &|s| Some(s.calibration.acc_pp)).pm())
                .unwrap_or_else(|| "not run".into());
            (v.clone(), v)
        } else {
            match res.main_set() {
                Some(d) if !d.analysis.dindex.is_empty() => (
                    d_value_cell(&d.analysis, p.key, DModel::Paper),
                    d_value_cell(&d.analysis, p.key, DModel::Tree),
                ),
                _ => ("not run".into(), "not run".into()),
            }
        };
        let _ = writeln!(s, "| {} | {paper} | {ours_p} | {ours_t} |", p.what);
    }
    s.push_str("\nAuthority difference = Ath_e - Ath_r (the paper does not give its sign). Every value is in percent except the correlations.\n");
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
            let cell = a.summary(env, *sch, k).map(|x| x.pm()).unwrap_or_default();
            let _ = write!(s, " {cell} |");
        }
        s.push('\n');
    }
    s
}

fn two(m: &std::collections::BTreeMap<String, f64>) -> String {
    format!(
        "{:.3} / {:.3}",
        m.get("visible").copied().unwrap_or(f64::NAN),
        m.get("invisible").copied().unwrap_or(f64::NAN)
    )
}

/// Per subject: the paper's inputs and its equations at d = 0, 0.5, 1 and at the measured d.
pub(super) fn dindex_paper_table(a: &DatasetAnalysis) -> String {
    let mut s = String::from("| subject | Acc_pp | W1e = P(a_fc = a_bp) | Acc_e1 = P(a_fc = k or a_bp = k) | Acc_e2 = P(a_pp = k) | P(b=1) | d measured (vis / inv) | Acc_c at measured d (vis / inv) | Acc_c d=0 / 0.5 / 1 | dAcc d=0 / 1 | Ath_e d=0 / 1 | Ath_r d=0 / 1 |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    for d in &a.dindex {
        let c = &d.calibration;
        let at = |k: usize, f: fn(&PaperPoint) -> f64| d.paper.get(k).map(f).unwrap_or(f64::NAN);
        let _ = writeln!(
            s,
            "| {} | {:.3} | {:.3} | {:.3} | {:.3} | {:.4} | {} | {} | {:.3} / {:.3} / {:.3} | {:.3} / {:.3} | {:.3} / {:.3} | {:.3} / {:.3} |",
            d.subject,
            c.acc_pp,
            c.p_agree,
            c.acc_union,
            c.acc_pp,
            d.p_block,
            two(&d.measured_d),
            two(&d.paper_acc_at_measured_d),
            at(0, |p| p.acc_c),
            at(5, |p| p.acc_c),
            at(10, |p| p.acc_c),
            at(0, |p| p.delta_acc),
            at(10, |p| p.delta_acc),
            at(0, |p| p.ath_e),
            at(10, |p| p.ath_e),
            at(0, |p| p.ath_r),
            at(10, |p| p.ath_r),
        );
    }
    s
}

/// Per subject: the tree model's cells, its Acc_c, and the runs' own accuracies.
pub(super) fn dindex_tree_table(a: &DatasetAnalysis) -> String {
    let mut s = String::from("| subject | Acc_fc | Acc_bp | Acc_pp | P(a_fc = a_bp) | P(a_fc = I given agreement) | P(a_pp = I given disagreement) | Acc_c at measured d (vis / inv) | Co-FB run accuracy (vis / inv) | EEG-NB run accuracy (vis / inv) | Acc_c d=0 / 0.5 / 1 | Ath_r d=0 / 1 |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    for d in &a.dindex {
        let c = &d.calibration;
        let at = |k: usize, f: fn(&TreePoint) -> f64| d.tree.get(k).map(f).unwrap_or(f64::NAN);
        let _ = writeln!(
            s,
            "| {} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {} | {} | {} | {:.3} / {:.3} / {:.3} | {:.3} / {:.3} |",
            d.subject,
            c.acc_fc,
            c.acc_bp,
            c.acc_pp,
            c.p_agree,
            c.acc_agree,
            c.acc_pp_disagree,
            two(&d.tree_acc_at_measured_d),
            two(&d.run_acc_co_fb),
            two(&d.run_acc_eeg_nb),
            at(0, |p| p.acc_c),
            at(5, |p| p.acc_c),
            at(10, |p| p.acc_c),
            at(0, |p| p.ath_r),
            at(10, |p| p.ath_r),
        );
    }
    s
}

/// One sentence on where the two curves disagree, from the numbers.
pub(super) fn dindex_disagreement(a: &DatasetAnalysis) -> String {
    let mean = |f: &dyn Fn(&SubjectDIndex) -> Option<f64>| {
        let v: Vec<f64> = a.dindex.iter().filter_map(f).collect();
        v.iter().sum::<f64>() / v.len().max(1) as f64
    };
    let p0 = mean(&|s| dvalue(s, DModel::Paper, 0, "acc_c"));
    let p1 = mean(&|s| dvalue(s, DModel::Paper, 10, "acc_c"));
    let t0 = mean(&|s| dvalue(s, DModel::Tree, 0, "acc_c"));
    let t1 = mean(&|s| dvalue(s, DModel::Tree, 10, "acc_c"));
    let sum0 = mean(&|s| {
        Some(dvalue(s, DModel::Paper, 0, "ath_e")? + dvalue(s, DModel::Paper, 0, "ath_r")?)
    });
    format!(
        "The two curves disagree: the mean Acc_c goes from {p0:.3} (d = 0) to {p1:.3} (d = 1) under the paper's equations and from {t0:.3} to {t1:.3} in the tree model, because the paper credits the human with Acc_e1 = P(a_fc = k or a_bp = k) wherever TD3 agrees with a decoder while the tree model lets a wrong a_r pick the wrong decoder; and the paper's authorities are not shares (mean Ath_e + Ath_r = {sum0:.3} at d = 0) where the tree model's sum to 1 by construction, so in the tree model the two authorities cannot both fall. The tree model's accuracy falls with d for every calibration (a property of the model, not a result), so it is not a claim.\n"
    )
}

pub(super) fn correlation_table(a: &DatasetAnalysis) -> String {
    let mut s = String::from("| d | paper: r(Acc_pp, dAcc) | p | r(Acc_pp, Ath_r) | p | r(Acc_pp, Ath_e) | p | tree model: r(Acc_pp, dAcc) | p | r(Acc_pp, Ath_r) | p |\n|---|---|---|---|---|---|---|---|---|---|---|\n");
    let r = |v: Option<f64>| v.map(|v| format!("{v:.3}")).unwrap_or_else(|| "n/a".into());
    for d in d_grid() {
        let _ = write!(s, "| {d:.1} |");
        for (model, y) in [
            (DModel::Paper, "delta_acc"),
            (DModel::Paper, "ath_r"),
            (DModel::Paper, "ath_e"),
            (DModel::Tree, "delta_acc"),
            (DModel::Tree, "ath_r"),
        ] {
            let c = a.correlation(model, d, y);
            let _ = write!(
                s,
                " {} | {} |",
                r(c.and_then(|c| c.r)),
                fmt_p(c.and_then(|c| c.p))
            );
        }
        s.push('\n');
    }
    s
}

/// Every subject's calibration under the names `copilot calibrate` prints, with its fold seed.
pub(crate) fn calibration_table(d: &DatasetResults) -> String {
    let mut s = String::from("### Calibration of every subject\n\n10-fold out-of-fold accuracies of the two LDA decoders and their fused posterior, as `copilot calibrate` prints them; `copilot calibrate --seed <fold seed>` on the same files gives the same numbers.\n\n| subject | trials | fold seed | FC | BP | fused | source |\n|---|---|---|---|---|---|---|\n");
    for x in &d.subjects {
        let c = &x.calibration;
        let _ = writeln!(
            s,
            "| {} | {} | {} | {:.3} | {:.3} | {:.3} | {} |",
            x.id,
            c.n_trials,
            x.fold_seed
                .map(|v| v.to_string())
                .unwrap_or_else(|| "- (stand-in: no folds)".into()),
            c.acc_fc,
            c.acc_bp,
            c.acc_pp,
            x.calibration_source.replace('|', "/")
        );
    }
    s.push('\n');
    for x in &d.subjects {
        if let Some(c) = &x.run_kind_control {
            let _ = writeln!(
                s,
                "**Run-kind control, {}** (EEGMMIDB's four classes come from two kinds of runs; the same features, LDA and folds):\n\n| problem | trials (class 0 / 1) | FC | BP | fused | chance |\n|---|---|---|---|---|---|",
                x.id
            );
            for (what, a) in [
                ("run kind from the rest (T0) periods", &c.run_kind),
                ("left vs right fist (R04/R08/R12 trials)", &c.left_right),
                (
                    "both fists vs both feet (R06/R10/R14 trials)",
                    &c.fists_feet,
                ),
            ] {
                let _ = writeln!(
                    s,
                    "| {what} | {} ({} / {}) | {:.3} | {:.3} | {:.3} | {:.3} |",
                    a.n_trials,
                    a.trials_per_class[0],
                    a.trials_per_class[1],
                    a.fc,
                    a.bp,
                    a.fused,
                    a.chance
                );
            }
            let _ = writeln!(s, "\n{}\n", c.verdict);
        }
    }
    s
}

/// The scheme ranking by mean adjusted score under every pair of human-action and workload rules.
pub(super) fn rankings_md(a: &DatasetAnalysis) -> String {
    let mut s = String::from("| human action rule | workload rule | env | ranking by mean adjusted score |\n|---|---|---|---|\n");
    for r in &a.rankings {
        let chosen =
            r.human_action == HumanActionRule::CHOSEN && r.workload == WorkloadRule::CHOSEN;
        let order: Vec<String> = r
            .order
            .iter()
            .map(|(sch, v)| format!("{} {v:.1}", sch.label()))
            .collect();
        let _ = writeln!(
            s,
            "| {}{} | {} | {} | {} |",
            r.human_action.name(),
            if chosen { " (used)" } else { "" },
            r.workload.name(),
            r.env.name(),
            order.join(" > ")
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
    for d in &res.datasets {
        let n = d.analysis.n_subjects;
        if n < crate::analysis::MIN_CORRELATED {
            let _ = writeln!(
                s,
                "> **Too few subjects for the statistics.** Dataset `{}` has n = {n} subject(s): SDs need n >= 2, Wilcoxon p-values n >= {} (p < 0.05 can only be reached with n >= 6, p < 0.001 with n >= 11), Pearson correlations n >= {}. Below they are \"n/a\", grey in the figures and null in statistics.json, and the claims that need them are undecided.\n",
                d.analysis.dataset,
                crate::analysis::MIN_PAIRED,
                crate::analysis::MIN_CORRELATED
            );
        }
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
    s.push_str(&super::disclosure::disclosure_section(res));
    let _ = writeln!(s, "\n## Metric definitions\n");
    let _ = writeln!(s, "- **Visible score** is reported two ways: *targets reached* (`visible_targets`) and the *target-approaching score* (`approach_score` = closer moves + targets; a move onto the target counts as both). The paper's TD3 visible score of ~1068 in 1000 steps exceeds the ~93 targets an oracle can reach, so the paper's visible score is the approach score.");
    let _ = writeln!(s, "- **Human action** (`human_action_pct`, the paper's rule, used in the scores): 100 N_ae / (N_ae + N_ar) where every step the copilot tree or the EEG decoder decides (agreement, arbitration, fused layers) is a human action and only a veto's TD3 replacement and a step the scheme gives to TD3 count for TD3 (fallbacks for neither). It reproduces the paper's Co-FB 99.56% = 100 - 4.42 blocks / 10 and its Co-NB similar to EEG-NB. Second rule, `human_action_authority_pct`: by the executed move's authority, a shared step for both.");
    let _ = writeln!(s, "- **Human workload** (`workload_pct`, used in the scores): 100 N_iv / (N_v + N_iv), the printed formula with the two counts swapped (N_v visible, N_iv invisible targets reached); on the paper's Co-FB means it gives 10.6% against the reported 10.81%, where the printed 100 N_v / (N_v + N_iv) (`workload_printed_pct`) gives 89.4%. Third rule, `workload_steps_pct`: steps decided by the human's command alone over all steps (the only rule that gives the paper's TD3 0% and EEG-NB 100% by construction). docs/STUDY.md compares the three on the paper's numbers.");
    let _ = writeln!(s, "- aggregated = 1 x visible targets + 10 x invisible targets - 10 x fails - 5 x blocks; score_human_action = aggregated x (1 + human action fraction); score_workload = aggregated x (2 - workload fraction); **adjusted = mean of the two**.");
    let _ = writeln!(s, "- Mean +- SD over subjects (sample SD, n - 1), each subject the mean over its repetitions. Statistics: two-sided Wilcoxon signed-rank across subjects with SciPy 1.17.1 defaults; Pearson r with its t-test p.\n");
    let _ = writeln!(s, "## Paper vs ours\n");
    let _ = writeln!(s, "Every number the paper reports for the metrics of Sections 3.1-3.4. A pair printed for the environments with and without invisible targets is read as (visible-only, invisible) (docs/STUDY.md); a value given without an environment is compared with both. Verdict: within the paper's SD of its mean, or equal to a value printed without SD.\n");
    s.push_str(&paper_table(res));
    let _ = writeln!(s, "\n### d-index values (Section 3.3)\n");
    s.push_str(&paper_d_table(res));
    let _ = writeln!(s, "\n## The paper's qualitative claims, evaluated here\n");
    s.push_str(&claims_md(&res.claims));
    for d in &res.datasets {
        let a = &d.analysis;
        let _ = writeln!(
            s,
            "\n## Dataset `{}` ({} subjects)\n",
            a.dataset, a.n_subjects
        );
        s.push_str(&calibration_table(d));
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
            let _ = writeln!(
                s,
                "\n### Human action, workload and agreement under every rule, {}\n",
                env_label(env)
            );
            s.push_str(&scheme_table(
                a,
                env,
                &[
                    "human_action_pct",
                    "human_action_authority_pct",
                    "workload_pct",
                    "workload_printed_pct",
                    "workload_steps_pct",
                    "exec_accuracy",
                    "exec_accuracy_shortest",
                    "disparity",
                    "disparity_shortest",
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
        let _ = writeln!(s, "### Scheme ranking under each rule\n");
        let _ = writeln!(s, "What depends on the rules for human action and workload: the schemes by mean adjusted score when the scores use each pair of rules.\n");
        s.push_str(&rankings_md(a));
        if !a.dindex.is_empty() {
            let _ = writeln!(s, "\n### d-index, the paper's equations (Section 2.6)\n");
            s.push_str(&dindex_paper_table(a));
            let _ = writeln!(s, "\n### d-index, tree model (docs/STUDY.md)\n");
            s.push_str(&dindex_tree_table(a));
            s.push('\n');
            s.push_str(&dindex_disagreement(a));
            let _ = writeln!(s, "\nPearson correlation across subjects:\n");
            s.push_str(&correlation_table(a));
        }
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
