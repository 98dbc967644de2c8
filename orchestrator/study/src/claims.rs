//! The paper's claims (Sections 3.1-3.4), each evaluated on our numbers.
//!
//! Every claim is computed from the data and can come out false on other data (the test
//! `claims::tests::every_claim_can_fail` feeds results in which each one is false). A claim the
//! paper makes with "significantly" needs the Wilcoxon p-value below the paper's threshold, not
//! only the better mean. A claim the data cannot decide (a test undefined with too few subjects,
//! a dataset not run) is undecided, never "does not hold". Statements that hold for every input
//! by a model's algebra are not claims: the tree model's falling accuracy is such a property and
//! is said so in REPORT.md instead.

use crate::analysis::{fmt_p, DModel, DatasetAnalysis};
use crate::runner::ENVS;
use crate::stats::dindex::d_grid;
use copilot_core::scheme::Scheme;
use copilot_env::EnvVariant;
use serde::{Deserialize, Serialize};

/// One of the paper's claims, evaluated on our numbers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Claim {
    pub claim: String,
    /// `None` when the data cannot decide it (e.g. the dataset is absent).
    pub holds: Option<bool>,
    pub evidence: String,
}

fn fmt(v: f64) -> String {
    format!("{v:.2}")
}

fn undecided(c: &str, why: &str) -> Claim {
    Claim {
        claim: c.to_string(),
        holds: None,
        evidence: why.to_string(),
    }
}

/// The smallest two-sided p-value a Wilcoxon signed-rank test can give with `n` pairs (all
/// differences of one sign): 2 / 2^n for the exact and permutation branches SciPy uses up to
/// n = 50.
pub fn min_wilcoxon_p(n: usize) -> f64 {
    let n = i32::try_from(n).unwrap_or(i32::MAX);
    0.5f64.powi(n.max(1) - 1)
}

/// The median of finite values (`None` if there are none).
pub(crate) fn median(mut v: Vec<f64>) -> Option<f64> {
    v.retain(|x| x.is_finite());
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let m = v.len() / 2;
    Some(if v.len().is_multiple_of(2) {
        0.5 * (v[m - 1] + v[m])
    } else {
        v[m]
    })
}

/// The checklist of the paper's claims.
pub fn claims(main: Option<&DatasetAnalysis>, low: Option<&DatasetAnalysis>) -> Vec<Claim> {
    vec![
        best_adjusted(main),
        full_blocking_fails(main, low),
        workload(main),
        accuracy_above_eeg(main),
        accuracy_falls(main),
        authorities_fall(main),
        acc_pp_and_gain(main),
        acc_pp_and_authority(main),
        switching(low),
    ]
}

const ALPHA_STRONG: f64 = 0.001;
const ALPHA: f64 = 0.05;

fn best_adjusted(main: Option<&DatasetAnalysis>) -> Claim {
    let c = "Co-FB significantly outperforms the other five schemes in adjusted score, in both environments (Wilcoxon p < 0.001, as the paper states)";
    let Some(a) = main else {
        return undecided(c, "main dataset not run");
    };
    let missing: Vec<&str> = Scheme::MAIN
        .iter()
        .filter(|s| !a.schemes.contains(s))
        .map(|s| s.label())
        .collect();
    if !missing.is_empty() {
        return undecided(c, &format!("not run: {}", missing.join(", ")));
    }
    let floor = min_wilcoxon_p(a.n_subjects);
    let mut ok = true;
    let mut undefined = false;
    let mut ev = Vec::new();
    for env in ENVS {
        let Some(co) = a.summary(env, Scheme::CoFb, "adjusted") else {
            return undecided(c, "Co-FB not run");
        };
        let mut worst_p: Option<f64> = None;
        let mut beaten_by = Vec::new();
        for other in Scheme::MAIN.iter().filter(|s| **s != Scheme::CoFb) {
            let Some(o) = a.summary(env, *other, "adjusted") else {
                continue;
            };
            let p = a.pvalue(env, "adjusted", Scheme::CoFb, *other);
            undefined |= p.is_none();
            if co.mean <= o.mean {
                beaten_by.push(format!("{} {}", other.label(), fmt(o.mean)));
            }
            ok &= co.mean > o.mean && p.is_some_and(|p| p < ALPHA_STRONG);
            worst_p = match (worst_p, p) {
                (Some(w), Some(p)) => Some(w.max(p)),
                (None, p) => p,
                (w, None) => w,
            };
        }
        ev.push(format!(
            "{} env: Co-FB {}; schemes at or above it: [{}]; largest p against Co-FB {}",
            env.name(),
            fmt(co.mean),
            beaten_by.join(", "),
            fmt_p(worst_p)
        ));
    }
    let mut evidence = format!("{} set: {}", a.dataset, ev.join("; "));
    let holds = if floor >= ALPHA_STRONG {
        // No test with this few subjects can reach p < 0.001: the data cannot decide.
        evidence.push_str(&format!(
            "; with n = {} the smallest attainable p is {}, so p < 0.001 cannot be shown",
            a.n_subjects,
            fmt_p(Some(floor))
        ));
        None
    } else if undefined {
        None
    } else {
        Some(ok)
    };
    Claim {
        claim: c.into(),
        holds,
        evidence,
    }
}

fn full_blocking_fails(main: Option<&DatasetAnalysis>, low: Option<&DatasetAnalysis>) -> Claim {
    let c = "Full blocking (EEG-FB, Co-FB) drives fails to 0";
    let sets: Vec<&DatasetAnalysis> = main.into_iter().chain(low).collect();
    if sets.is_empty() {
        return undecided(c, "no dataset run");
    }
    let mut worst = 0.0f64;
    for a in &sets {
        for env in ENVS {
            for s in [Scheme::EegFb, Scheme::CoFb] {
                if let Some(x) = a.summary(env, s, "fails") {
                    worst = worst.max(x.max);
                }
            }
        }
    }
    let nb = sets
        .iter()
        .filter_map(|a| a.summary(EnvVariant::Visible, Scheme::EegNb, "fails"))
        .map(|x| x.mean)
        .fold(0.0, f64::max);
    Claim {
        claim: c.into(),
        holds: Some(worst == 0.0),
        evidence: format!(
            "largest per-subject mean fails under EEG-FB/Co-FB: {}; EEG-NB (visible env) mean fails up to {}",
            fmt(worst),
            fmt(nb)
        ),
    }
}

fn workload(main: Option<&DatasetAnalysis>) -> Claim {
    let c = "Co-FB workload far below EEG-NB's (less than half, Wilcoxon p < 0.05), environment with invisible targets (the workload rule counts invisible targets; it is 0 for every scheme without them)";
    let Some(a) = main else {
        return undecided(c, "main dataset not run");
    };
    let env = EnvVariant::Invisible;
    let (Some(co), Some(eeg)) = (
        a.summary(env, Scheme::CoFb, "workload_pct"),
        a.summary(env, Scheme::EegNb, "workload_pct"),
    ) else {
        return undecided(c, "Co-FB or EEG-NB not run");
    };
    let p = a.pvalue(env, "workload_pct", Scheme::CoFb, Scheme::EegNb);
    Claim {
        claim: c.into(),
        // With too few subjects the test is undefined: the data cannot decide.
        holds: p.map(|p| co.mean < 0.5 * eeg.mean && p < ALPHA),
        evidence: format!(
            "Co-FB {}% +- {} vs EEG-NB {}% (p = {})",
            fmt(co.mean),
            co.sd_text(),
            fmt(eeg.mean),
            fmt_p(p)
        ),
    }
}

fn with_dindex(main: Option<&DatasetAnalysis>) -> Result<&DatasetAnalysis, &'static str> {
    match main {
        Some(a) if !a.dindex.is_empty() => Ok(a),
        Some(_) => Err("no subject has a d-index"),
        None => Err("main dataset not run"),
    }
}

fn accuracy_above_eeg(main: Option<&DatasetAnalysis>) -> Claim {
    let c = "Co-FB accuracy Acc_c above the EEG-only accuracy Acc_pp for every subject, at every d = 0, 0.1, ..., 1 and at the measured d (the paper's equations)";
    let a = match with_dindex(main) {
        Ok(a) => a,
        Err(why) => return undecided(c, why),
    };
    let mut below = Vec::new();
    let mut tree_below = Vec::new();
    let mut run_below = Vec::new();
    for s in &a.dindex {
        let acc_pp = s.calibration.acc_pp;
        let grid: Vec<String> = s
            .paper
            .iter()
            .filter(|p| p.acc_c <= acc_pp)
            .map(|p| format!("{:.1}", p.d))
            .collect();
        if !grid.is_empty() {
            below.push(format!("{} at d = {}", s.subject, grid.join("/")));
        }
        for (env, acc) in &s.paper_acc_at_measured_d {
            // NaN (no runs in that environment) is not above either.
            if acc.partial_cmp(&acc_pp) != Some(std::cmp::Ordering::Greater) {
                below.push(format!("{} at the measured d ({env})", s.subject));
            }
        }
        if s.tree.iter().any(|p| p.acc_c <= acc_pp) {
            tree_below.push(s.subject.clone());
        }
        for (env, acc) in &s.run_acc_co_fb {
            let eeg = s.run_acc_eeg_nb.get(env).copied().unwrap_or(f64::NAN);
            if acc.partial_cmp(&eeg) != Some(std::cmp::Ordering::Greater) {
                run_below.push(format!("{} ({env})", s.subject));
            }
        }
    }
    Claim {
        claim: c.into(),
        holds: Some(below.is_empty()),
        evidence: format!(
            "{} subjects; at or below Acc_pp: [{}]; the tree model at or below Acc_pp somewhere on the grid: [{}]; in the runs, Co-FB executed-move accuracy at or below EEG-NB's: [{}]",
            a.dindex.len(),
            below.join(", "),
            tree_below.join(", "),
            run_below.join(", ")
        ),
    }
}

fn accuracy_falls(main: Option<&DatasetAnalysis>) -> Claim {
    let c = "Co-FB accuracy falls as d grows, for every subject (the paper's equations: it falls exactly when Acc_e1 > Acc_e2 and the decoders sometimes disagree)";
    let a = match with_dindex(main) {
        Ok(a) => a,
        Err(why) => return undecided(c, why),
    };
    let not_falling: Vec<String> = a
        .dindex
        .iter()
        .filter(|s| s.paper.windows(2).any(|w| w[1].acc_c >= w[0].acc_c))
        .map(|s| s.subject.clone())
        .collect();
    let span: Vec<String> = a
        .dindex
        .iter()
        .filter_map(|s| Some((s.paper.first()?.acc_c, s.paper.last()?.acc_c)))
        .map(|(a0, a1)| format!("{a0:.2}->{a1:.2}"))
        .collect();
    Claim {
        claim: c.into(),
        holds: Some(not_falling.is_empty()),
        evidence: format!(
            "Acc_c(d=0)->Acc_c(d=1) per subject: {}; not strictly falling: [{}]",
            span.join(", "),
            not_falling.join(", ")
        ),
    }
}

fn authorities_fall(main: Option<&DatasetAnalysis>) -> Claim {
    let c = "Both control authorities, Ath_e and Ath_r, fall as d grows, for every subject (Fig. 5b; the paper's equations)";
    let a = match with_dindex(main) {
        Ok(a) => a,
        Err(why) => return undecided(c, why),
    };
    let falls = |v: &[f64]| v.windows(2).all(|w| w[1] < w[0]);
    let mut not = Vec::new();
    for s in &a.dindex {
        let e: Vec<f64> = s.paper.iter().map(|p| p.ath_e).collect();
        let r: Vec<f64> = s.paper.iter().map(|p| p.ath_r).collect();
        if !falls(&e) {
            not.push(format!("{} (Ath_e)", s.subject));
        }
        if !falls(&r) {
            not.push(format!("{} (Ath_r)", s.subject));
        }
    }
    let mean_at = |k: usize, f: fn(&crate::stats::paper_model::PaperPoint) -> f64| {
        let v: Vec<f64> = a
            .dindex
            .iter()
            .filter_map(|s| s.paper.get(k).map(f))
            .collect();
        v.iter().sum::<f64>() / v.len().max(1) as f64
    };
    Claim {
        claim: c.into(),
        holds: Some(not.is_empty()),
        evidence: format!(
            "mean Ath_e {:.3} -> {:.3}, mean Ath_r {:.3} -> {:.3} from d = 0 to 1; not strictly falling: [{}] (in the tree model Ath_e + Ath_r = 1, so both cannot fall)",
            mean_at(0, |p| p.ath_e),
            mean_at(10, |p| p.ath_e),
            mean_at(0, |p| p.ath_r),
            mean_at(10, |p| p.ath_r),
            not.join(", ")
        ),
    }
}

fn acc_pp_and_gain(main: Option<&DatasetAnalysis>) -> Claim {
    let c = "Acc_pp and the gain dAcc = Acc_c - Acc_pp significantly negatively correlated at every d of the grid (Pearson, p < 0.05; the paper reports a median r of -0.94; the paper's equations)";
    let a = match with_dindex(main) {
        Ok(a) => a,
        Err(why) => return undecided(c, why),
    };
    let rs: Vec<_> = d_grid()
        .into_iter()
        .filter_map(|d| a.correlation(DModel::Paper, d, "delta_acc"))
        .collect();
    let undefined = rs.is_empty() || rs.iter().any(|c| c.r.is_none() || c.p.is_none());
    let all = rs
        .iter()
        .all(|c| c.r.is_some_and(|r| r < 0.0) && c.p.is_some_and(|p| p < ALPHA));
    let sig = rs
        .iter()
        .filter(|c| c.r.is_some_and(|r| r < 0.0) && c.p.is_some_and(|p| p < ALPHA))
        .count();
    let med = median(rs.iter().filter_map(|c| c.r).collect());
    let tree_med = median(
        d_grid()
            .into_iter()
            .filter_map(|d| {
                a.correlation(DModel::Tree, d, "delta_acc")
                    .and_then(|c| c.r)
            })
            .collect(),
    );
    let r = |v: Option<f64>| v.map(|v| format!("{v:.3}")).unwrap_or_else(|| "n/a".into());
    Claim {
        claim: c.into(),
        holds: if undefined { None } else { Some(all) },
        evidence: format!(
            "n = {} subjects; median r {} over d = 0..1; r < 0 with p < 0.05 at {sig} of {} d values; tree model median r {}",
            a.dindex.len(),
            r(med),
            rs.len(),
            r(tree_med)
        ),
    }
}

fn acc_pp_and_authority(main: Option<&DatasetAnalysis>) -> Claim {
    let c = "Acc_pp significantly negatively correlated with the TD3 authority Ath_r (the paper: r = -0.93, p < 0.001) and not significantly with the human authority Ath_e, at d = 0.5 (the paper does not say at which d; the paper's equations)";
    let a = match with_dindex(main) {
        Ok(a) => a,
        Err(why) => return undecided(c, why),
    };
    let (Some(r_r), Some(r_e)) = (
        a.correlation(DModel::Paper, 0.5, "ath_r"),
        a.correlation(DModel::Paper, 0.5, "ath_e"),
    ) else {
        return undecided(c, "no correlation at d = 0.5");
    };
    let holds = match (r_r.r, r_r.p, r_e.p) {
        (Some(r), Some(p), Some(pe)) => Some(r < 0.0 && p < ALPHA_STRONG && pe >= ALPHA),
        _ => None,
    };
    let r = |v: Option<f64>| v.map(|v| format!("{v:.3}")).unwrap_or_else(|| "n/a".into());
    Claim {
        claim: c.into(),
        holds,
        evidence: format!(
            "n = {}; Ath_r: r = {}, p = {}; Ath_e: r = {}, p = {}",
            r_r.n,
            r(r_r.r),
            fmt_p(r_r.p),
            r(r_e.r),
            fmt_p(r_e.p)
        ),
    }
}

fn switching(low: Option<&DatasetAnalysis>) -> Claim {
    let c = "On the low-accuracy set Co-FB-SP beats Co-FB (adjusted score, invisible env)";
    let Some(a) = low else {
        return undecided(c, "low-accuracy dataset not run");
    };
    let sp = a.summary(EnvVariant::Invisible, Scheme::CoFbSp, "adjusted");
    let fb = a.summary(EnvVariant::Invisible, Scheme::CoFb, "adjusted");
    let p = a.pvalue(
        EnvVariant::Invisible,
        "adjusted",
        Scheme::CoFbSp,
        Scheme::CoFb,
    );
    match (sp, fb) {
        (Some(sp), Some(fb)) => Claim {
            claim: c.into(),
            holds: Some(sp.mean > fb.mean),
            evidence: format!(
                "{} set: Co-FB-SP {} +- {} vs Co-FB {} +- {} (p = {})",
                a.dataset,
                fmt(sp.mean),
                sp.sd_text(),
                fmt(fb.mean),
                fb.sd_text(),
                fmt_p(p)
            ),
        },
        _ => undecided(c, "switching schemes not run"),
    }
}

#[cfg(test)]
mod tests;
