//! Synthetic per-subject results built so that each claim is false (and, as a control, true);
//! the checklist must say so, claim by claim.

use super::*;
use crate::analysis::{
    correlations, scheme_statistics, subject_dindex_of, DatasetAnalysis, SubjectDIndex,
    SubjectValue, METRICS,
};
use crate::stats::dindex::CalibrationCells;
use std::collections::BTreeMap;

const N: usize = 12;

fn ids() -> Vec<String> {
    (0..N).map(|i| format!("s{i:02}")).collect()
}

/// Per-subject values of every metric; `f(env, scheme, metric, subject)` overrides the default,
/// which is a little subject-dependent so that every Wilcoxon test is defined.
fn values(f: &dyn Fn(EnvVariant, Scheme, &str, usize) -> Option<f64>) -> Vec<SubjectValue> {
    let mut v = Vec::new();
    for (i, id) in ids().iter().enumerate() {
        for env in ENVS {
            for (si, &scheme) in Scheme::MAIN.iter().enumerate() {
                for m in METRICS.iter() {
                    let value = f(env, scheme, m.key, i)
                        .unwrap_or(10.0 * si as f64 + 0.37 * i as f64 + 1.0);
                    v.push(SubjectValue {
                        dataset: "synthetic".into(),
                        subject: id.clone(),
                        env,
                        scheme,
                        metric: m.key.to_string(),
                        value,
                    });
                }
            }
        }
    }
    v
}

fn dataset(values: &[SubjectValue], dindex: Vec<SubjectDIndex>) -> DatasetAnalysis {
    let (summaries, pvalues) = scheme_statistics(&Scheme::MAIN, &ids(), values);
    let correlations = correlations(&dindex);
    DatasetAnalysis {
        dataset: "synthetic".into(),
        low_accuracy: false,
        schemes: Scheme::MAIN.to_vec(),
        n_subjects: N,
        summaries,
        pvalues,
        dindex,
        correlations,
        rankings: Vec::new(),
    }
}

/// A subject's d-index from the paper's inputs (`W1e`, `Acc_e1`, `Acc_pp`) and `P(b = 1)`.
fn subject(i: usize, w1e: f64, acc_e1: f64, acc_pp: f64, p_block: f64) -> SubjectDIndex {
    let c = CalibrationCells {
        n_trials: 100,
        p_agree: w1e,
        acc_union: acc_e1,
        acc_pp,
        ..CalibrationCells::default()
    };
    let d: BTreeMap<String, f64> = ENVS.iter().map(|e| (e.name().to_string(), 0.3)).collect();
    let acc: BTreeMap<String, f64> = ENVS.iter().map(|e| (e.name().to_string(), 0.5)).collect();
    subject_dindex_of(&format!("s{i:02}"), c, p_block, d.clone(), acc.clone(), acc)
}

fn holds(claims: &[Claim], starts: &str) -> Option<bool> {
    let c = claims
        .iter()
        .find(|c| c.claim.starts_with(starts))
        .unwrap_or_else(|| panic!("no claim starting with {starts:?}"));
    c.holds
}

#[test]
fn every_claim_can_fail() {
    // Scheme metrics: EEG-NB beats Co-FB in adjusted score, Co-FB fails once, Co-FB's workload
    // is 80 % of EEG-NB's, Co-FB-SP (low set) scores below Co-FB.
    let v = values(&|env, scheme, metric, i| match (scheme, metric) {
        (Scheme::EegNb, "adjusted") => Some(500.0 + i as f64),
        (Scheme::CoFb, "adjusted") => Some(400.0 + 2.0 * i as f64),
        (Scheme::CoFb, "fails") => Some(if i == 3 { 1.0 } else { 0.0 }),
        (Scheme::EegFb, "fails") => Some(0.0),
        (Scheme::EegNb, "workload_pct") => Some(50.0 + i as f64),
        (Scheme::CoFb, "workload_pct") => Some(0.8 * (50.0 + i as f64)),
        _ if env == EnvVariant::Visible && metric == "fails" => None,
        _ => None,
    });
    // d-index B: Acc_e1 below Acc_pp (accuracy rises with d and stays below Acc_pp), no blocks
    // (Ath_e = 1 at every d), and a gain that grows with Acc_pp.
    let b: Vec<SubjectDIndex> = (0..N)
        .map(|i| {
            let pp = 0.3 + 0.03 * i as f64;
            subject(i, 0.5, pp - 0.2 + 0.01 * i as f64, pp, 0.0)
        })
        .collect();
    let main = dataset(&v, b);
    let low = dataset(
        &values(&|_, scheme, metric, i| match (scheme, metric) {
            (Scheme::CoFb, "adjusted") => Some(100.0 + i as f64),
            _ => None,
        }),
        Vec::new(),
    );
    let mut low = low;
    // The low set runs Co-FB-SP too: scores below Co-FB.
    low.schemes.push(Scheme::CoFbSp);
    for env in ENVS {
        low.summaries.push(crate::analysis::SchemeSummary {
            env,
            scheme: Scheme::CoFbSp,
            metric: "adjusted".into(),
            summary: crate::stats::Summary::of(&[50.0, 60.0, 70.0]),
        });
    }
    let c = claims(Some(&main), Some(&low));
    assert_eq!(c.len(), 9);
    for start in [
        "Co-FB significantly outperforms",
        "Full blocking",
        "Co-FB workload far below",
        "Co-FB accuracy Acc_c above",
        "Co-FB accuracy falls",
        "Both control authorities",
        "Acc_pp and the gain",
        "On the low-accuracy set",
    ] {
        assert_eq!(holds(&c, start), Some(false), "{start}: {:?}", c);
    }
    // d-index C: the TD3 authority grows with Acc_pp (more blocks for better decoders).
    let cset: Vec<SubjectDIndex> = (0..N)
        .map(|i| {
            let pp = 0.3 + 0.03 * i as f64;
            subject(i, 0.5, pp + 0.1, pp, 0.01 + 0.01 * i as f64)
        })
        .collect();
    let main = dataset(&v, cset);
    let c = claims(Some(&main), None);
    assert_eq!(
        holds(&c, "Acc_pp significantly negatively correlated"),
        Some(false),
        "{c:?}"
    );
    assert_eq!(holds(&c, "On the low-accuracy set"), None);
}

#[test]
fn every_claim_can_hold() {
    // Co-FB best by a margin for every subject; no fails under full blocking; workload a fifth of
    // EEG-NB's.
    let v = values(&|_, scheme, metric, i| match (scheme, metric) {
        (Scheme::CoFb, "adjusted") => Some(1000.0 + i as f64),
        (_, "fails") if matches!(scheme, Scheme::EegFb | Scheme::CoFb) => Some(0.0),
        (Scheme::EegNb, "workload_pct") => Some(50.0 + i as f64),
        (Scheme::CoFb, "workload_pct") => Some(0.2 * (50.0 + i as f64)),
        _ => None,
    });
    // Better decoders agree more and gain less; the block rate keeps the human's authority
    // (almost) the same for every subject.
    let di: Vec<SubjectDIndex> = (0..N)
        .map(|i| {
            let pp = 0.3 + 0.04 * i as f64;
            let w1e = 0.3 + 0.04 * i as f64;
            let wiggle = if i % 4 == 0 || i % 4 == 3 { 1.0 } else { -1.0 };
            let p_block = 0.01 / (0.5 + 0.5 * w1e) + 0.0005 * wiggle;
            subject(i, w1e, pp + 0.25 - 0.015 * i as f64, pp, p_block)
        })
        .collect();
    let main = dataset(&v, di);
    let c = claims(Some(&main), None);
    for start in [
        "Co-FB significantly outperforms",
        "Full blocking",
        "Co-FB workload far below",
        "Co-FB accuracy Acc_c above",
        "Co-FB accuracy falls",
        "Both control authorities",
        "Acc_pp and the gain",
        "Acc_pp significantly negatively correlated",
    ] {
        assert_eq!(holds(&c, start), Some(true), "{start}: {c:#?}");
    }
}

#[test]
fn too_few_subjects_cannot_show_p_below_0_001() {
    assert_eq!(min_wilcoxon_p(12), 2.0 / 4096.0);
    assert!(min_wilcoxon_p(10) > 0.001 && min_wilcoxon_p(11) < 0.001);
    assert_eq!(min_wilcoxon_p(1), 1.0);
    assert_eq!(min_wilcoxon_p(0), 1.0);
}
