//! The artifacts `copilot run` uses when none are given: TD3 and blocker weights trained on the
//! embedded defaults and a calibrated synthetic (Kaya-like) EEG subject. Each is made once and
//! cached under the cache directory, keyed by everything that determines it, so the README's
//! main command works on a fresh machine and is fast from the second run on.

use copilot_blocker::{BlockerConfig, BlockerWeights};
use copilot_env::EnvVariant;
use copilot_human::calibration::Provenance;
use copilot_human::synthetic::{self, Preset};
use copilot_human::{calibrate, Calibration, DecoderConfig};
use copilot_shared::seed;
use copilot_td3::{Td3Config, Td3Weights};
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Master seed of the default artifacts (independent of a run's seed, so every run reuses them).
pub const ARTIFACT_SEED: u64 = 1;

#[derive(Debug, Error)]
pub enum DefaultsError {
    #[error("preparing the default {what}: {detail}")]
    Prepare { what: String, detail: String },
}

/// Paths of the three artifacts the default launch file names.
#[derive(Debug, Clone)]
pub struct DefaultArtifacts {
    pub td3_weights: PathBuf,
    pub blocker_weights: PathBuf,
    pub calibration: PathBuf,
}

fn tag(parts: &str) -> String {
    format!("{:016x}", seed::derive(0xdef_a017, parts))
}

fn err(what: &str) -> impl Fn(String) -> DefaultsError + '_ {
    move |detail| DefaultsError::Prepare {
        what: what.to_string(),
        detail,
    }
}

/// Make (or find in `cache`) the artifacts for `variant` and EEG `subject` (1-based, synthetic
/// Kaya-like preset). `say` receives one line per artifact made or reused.
pub fn prepare(
    cache: &Path,
    variant: EnvVariant,
    subject: u32,
    say: &mut dyn FnMut(String),
) -> Result<DefaultArtifacts, DefaultsError> {
    let version = env!("CARGO_PKG_VERSION");
    let v = variant.name();

    let cfg = Td3Config::default();
    let td3_seed = seed::derive(ARTIFACT_SEED, &format!("machine:{v}"));
    let td3_weights = cache.join(format!(
        "td3-{v}-{}.td3w",
        tag(&format!("td3|{v}|{td3_seed}|{cfg:?}|{version}"))
    ));
    if Td3Weights::load(&td3_weights).is_ok() {
        say(format!("TD3 ({v}): cached {}", td3_weights.display()));
    } else {
        say(format!(
            "TD3 ({v}): training on the embedded defaults (once; cached afterwards)..."
        ));
        let (w, s) = copilot_td3::train_td3(&cfg, variant, td3_seed)
            .map_err(|e| err("TD3 weights")(e.to_string()))?;
        w.save(&td3_weights)
            .map_err(|e| err("TD3 weights")(e.to_string()))?;
        say(format!(
            "TD3 ({v}): trained, {} env steps in {:.1} s -> {}",
            s.env_steps,
            s.train_seconds,
            td3_weights.display()
        ));
    }

    let bcfg = BlockerConfig::default();
    let b_seed = seed::derive(ARTIFACT_SEED, &format!("blocker:{v}"));
    let blocker_weights = cache.join(format!(
        "blocker-{v}-{}.blkw",
        tag(&format!("blocker|{v}|{b_seed}|{bcfg:?}|{version}"))
    ));
    if BlockerWeights::load(&blocker_weights).is_ok() {
        say(format!(
            "blocker ({v}): cached {}",
            blocker_weights.display()
        ));
    } else {
        let (w, s) = copilot_blocker::train_blocker(&bcfg, variant, b_seed)
            .map_err(|e| err("blocker weights")(e.to_string()))?;
        w.save(&blocker_weights)
            .map_err(|e| err("blocker weights")(e.to_string()))?;
        say(format!(
            "blocker ({v}): trained, recall {:.3}, false-block rate {:.4} -> {}",
            s.verification.recall,
            s.verification.false_block_rate,
            blocker_weights.display()
        ));
    }

    let dcfg = DecoderConfig::default();
    let gen_seed = seed::derive(ARTIFACT_SEED, "synthetic:kaya");
    let cv_seed = seed::derive_index(ARTIFACT_SEED, "cv:kaya", u64::from(subject));
    let calibration = cache.join(format!(
        "calibration/default-kaya-s{subject:02}-{}.calb",
        tag(&format!(
            "kaya|{subject}|{gen_seed}|{cv_seed}|{dcfg:?}|{version}"
        ))
    ));
    if Calibration::load(&calibration).is_ok() {
        say(format!(
            "EEG subject {subject}: cached {}",
            calibration.display()
        ));
    } else {
        let info = Preset::Kaya.info();
        if subject == 0 || subject as usize > info.n_subjects {
            return Err(err("calibration")(format!(
                "subject {subject} does not exist in the synthetic Kaya-like set: choose 1..={}",
                info.n_subjects
            )));
        }
        let trials = synthetic::generate(Preset::Kaya, subject, gen_seed);
        let prov = Provenance {
            dataset: "synthetic-kaya".into(),
            subject,
            files: Vec::new(),
            class_names: info.class_names.iter().map(|c| c.to_string()).collect(),
        };
        let cal = calibrate(&trials, &dcfg, cv_seed, prov)
            .map_err(|e| err("calibration")(e.to_string()))?;
        cal.save(&calibration)
            .map_err(|e| err("calibration")(e.to_string()))?;
        say(format!(
            "EEG subject {subject}: calibrated (synthetic Kaya-like) -> {}",
            calibration.display()
        ));
    }
    Ok(DefaultArtifacts {
        td3_weights,
        blocker_weights,
        calibration,
    })
}
