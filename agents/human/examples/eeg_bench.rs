//! Benchmark entry point of `scripts/bench_eeg.sh`.
//!
//! `eeg_bench export PRESET SUBJECT SEED DIR`: synthetic trials and their stratified folds, in
//! the peer's `--input DIR` format. `eeg_bench run DIR [svd|lsqr] [THREADS]`: decode those
//! trials on those folds with THREADS threads (default 1) and print one JSON line with the
//! accuracies and wall-clock seconds per stage (file reading excluded, as in the peer).
use copilot_decoder::cv::{accuracy, decode_with_folds, fuse, stratified_folds, DecoderConfig};
use copilot_decoder::lda::Solver;
use copilot_decoder::Threads;
use copilot_eeg_files::peer;
use copilot_human::synthetic::{generate, Preset};
use std::path::Path;
use std::process::ExitCode;

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("eeg_bench: {e}");
            ExitCode::FAILURE
        }
    }
}

fn run() -> Result<(), String> {
    // As `copilot calibrate` does (see copilot_ipc::memory).
    copilot_ipc::memory::keep_freed_memory();
    let a: Vec<String> = std::env::args().skip(1).collect();
    let arg = |i: usize| {
        a.get(i)
            .cloned()
            .ok_or("missing argument (see the doc comment)")
    };
    match a.first().map(String::as_str) {
        Some("export") => {
            let preset = Preset::from_name(&arg(1)?).ok_or("preset: kaya or bci2a")?;
            let subject: u32 = arg(2)?.parse().map_err(|_| "subject: a number")?;
            let seed: u64 = arg(3)?.parse().map_err(|_| "seed: a number")?;
            let t = generate(preset, subject, seed);
            let fold = stratified_folds(&t.labels, 10, seed).map_err(|e| e.to_string())?;
            peer::export(&t, Some(&fold), Path::new(&arg(4)?)).map_err(|e| e.to_string())
        }
        Some("run") => {
            let (t, fold) = peer::import(Path::new(&arg(1)?)).map_err(|e| e.to_string())?;
            let fold = fold.ok_or("no fold.i32 in the input folder")?;
            let solver = match a.get(2).map(String::as_str) {
                Some("lsqr") => Solver::LsqrLedoitWolf,
                _ => Solver::Svd,
            };
            let threads = match a.get(3) {
                Some(n) => n
                    .parse()
                    .ok()
                    .and_then(Threads::new)
                    .ok_or("THREADS: a whole number of at least 1")?,
                None => Threads::ONE,
            };
            let cfg = DecoderConfig {
                solver,
                ..DecoderConfig::default()
            };
            let r = decode_with_folds(&t, &cfg, fold, threads).map_err(|e| e.to_string())?;
            let fu = fuse(&r.p_fc, &r.p_bp);
            let s = r.timing;
            println!(
                "{{\"shape\": [{}, {}, {}], \"threads\": {}, \"accuracy\": {{\"fc\": {}, \"bp\": {}, \"fused\": {}}}, \"seconds\": {{\"features\": {}, \"cv_fc\": {}, \"cv_bp\": {}, \"total\": {}}}}}",
                t.n_trials(),
                t.n_channels(),
                t.n_samples,
                threads.get(),
                accuracy(&r.p_fc, &t.labels),
                accuracy(&r.p_bp, &t.labels),
                accuracy(&fu, &t.labels),
                s.features,
                s.cv_fc,
                s.cv_bp,
                s.total()
            );
            Ok(())
        }
        _ => Err(
            "usage: eeg_bench export PRESET SUBJECT SEED DIR | eeg_bench run DIR [svd|lsqr] [THREADS]".into(),
        ),
    }
}
