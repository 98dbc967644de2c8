//! Kernels of the EEG decoder on the two benchmark shapes of `scripts/bench_eeg.sh`:
//! FC and BP features, and the 10-fold out-of-fold posteriors of each feature set, on one
//! thread.
//! `cargo bench -p copilot-human --bench features`.
use copilot_decoder::cv::{oof_posteriors, stratified_folds};
use copilot_decoder::features::{bp_features, fc_features};
use copilot_decoder::lda::Solver;
use copilot_decoder::Threads;
use copilot_human::synthetic::{generate, Preset};
use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;
use std::time::Duration;

fn kernels(c: &mut Criterion) {
    for (name, preset) in [("600x19x200", Preset::Kaya), ("288x22x750", Preset::Bci2a)] {
        let t = generate(preset, 1, 1);
        let fold = match stratified_folds(&t.labels, 10, 1) {
            Ok(f) => f,
            Err(e) => panic!("folds: {e}"),
        };
        let mut g = c.benchmark_group(name);
        g.bench_function("fc_features", |b| {
            b.iter(|| fc_features(black_box(&t), Threads::ONE))
        });
        g.bench_function("bp_features", |b| {
            b.iter(|| bp_features(black_box(&t), Threads::ONE))
        });
        let ffc = fc_features(&t, Threads::ONE);
        let fbp = bp_features(&t, Threads::ONE);
        for (what, f) in [("cv_fc", &ffc), ("cv_bp", &fbp)] {
            g.bench_function(what, |b| {
                b.iter(|| oof_posteriors(black_box(f), &t.labels, &fold, Solver::Svd, Threads::ONE))
            });
        }
        g.finish();
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .sample_size(20)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2));
    targets = kernels
}
criterion_main!(benches);
