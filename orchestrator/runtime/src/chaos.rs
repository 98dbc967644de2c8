//! Fault schedules for `copilot chaos`: given (`--kill td3@500 --stop blocker@700+50
//! --term human@300`) or drawn from a seed (`--random N --seed S`), plus the figures a chaos run
//! reports.

use crate::supervised::{Fault, FaultKind, RunReport};
use copilot_protocol::frames::Role;
use copilot_protocol::seed;
use rand::Rng;
use thiserror::Error;

/// Why a `--kill`, `--term` or `--stop` value is not a fault.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum FaultSpecError {
    #[error("'{spec}': {help}")]
    Shape { spec: String, help: &'static str },
    #[error("'{spec}': {detail}")]
    Role { spec: String, detail: String },
    #[error("'{spec}': the orchestrator is the one that must survive")]
    Orchestrator { spec: String },
    #[error("'{spec}': '{number}' is not a step number; {help}")]
    Number {
        spec: String,
        number: String,
        help: &'static str,
    },
    #[error("'{spec}': a stop lasts at least one step")]
    EmptyStop { spec: String },
    #[error("'{spec}': faults start at step 1 (step 0 is start-up)")]
    StepZero { spec: String },
    #[error("unknown fault kind '{0}': kill, term or stop")]
    Kind(String),
}

/// Parse `ROLE@STEP` (kill, term) or `ROLE@STEP+STEPS` (stop).
pub fn parse_fault(s: &str, kind: &str) -> Result<Fault, FaultSpecError> {
    let help = match kind {
        "stop" => "expected ROLE@STEP+STEPS, e.g. blocker@700+50",
        _ => "expected ROLE@STEP, e.g. td3@500",
    };
    let spec = || s.to_string();
    let shape = || FaultSpecError::Shape { spec: spec(), help };
    let (role, at) = s.split_once('@').ok_or_else(shape)?;
    let role: Role = role.parse().map_err(|e| FaultSpecError::Role {
        spec: spec(),
        detail: format!("{e}"),
    })?;
    if role == Role::Orchestrator {
        return Err(FaultSpecError::Orchestrator { spec: spec() });
    }
    let num = |x: &str| -> Result<u64, FaultSpecError> {
        x.parse::<u64>().map_err(|_| FaultSpecError::Number {
            spec: spec(),
            number: x.to_string(),
            help,
        })
    };
    let (step, kind) = match kind {
        "kill" => (num(at)?, FaultKind::Kill),
        "term" => (num(at)?, FaultKind::Term),
        "stop" => {
            let (a, d) = at.split_once('+').ok_or_else(shape)?;
            let steps = num(d)?;
            if steps == 0 {
                return Err(FaultSpecError::EmptyStop { spec: spec() });
            }
            (num(a)?, FaultKind::Stop { steps })
        }
        other => return Err(FaultSpecError::Kind(other.to_string())),
    };
    if step == 0 {
        return Err(FaultSpecError::StepZero { spec: spec() });
    }
    Ok(Fault { role, step, kind })
}

/// `n` faults over the agents and the environment, at distinct steps in the middle 80% of the
/// run, each kind equally likely (a stop lasts 1-20 steps). Same seed, same schedule.
pub fn random_schedule(n: usize, steps: u64, seed_value: u64, with_env: bool) -> Vec<Fault> {
    let mut rng = seed::stream(seed_value, "chaos");
    let lo = (steps / 10).max(1);
    let hi = (steps * 9 / 10).max(lo + 1);
    let roles: &[Role] = if with_env {
        &[Role::Env, Role::Human, Role::Td3, Role::Blocker]
    } else {
        &[Role::Human, Role::Td3, Role::Blocker]
    };
    let mut used = std::collections::BTreeSet::new();
    let mut out = Vec::new();
    let span = hi - lo;
    let mut tries = 0;
    while out.len() < n && tries < 100 * (n + 1) {
        tries += 1;
        let step = lo + rng.random_range(0..span);
        if !used.insert(step) {
            continue;
        }
        let role = roles[rng.random_range(0..roles.len())];
        let kind = match rng.random_range(0..3u8) {
            0 => FaultKind::Kill,
            1 => FaultKind::Term,
            _ => FaultKind::Stop {
                steps: rng.random_range(1..=20),
            },
        };
        out.push(Fault { role, step, kind });
    }
    out.sort_by_key(|f| f.step);
    out
}

/// The wall time within which a chaos run of `steps` steps with `faults` faults must end
/// (its watchdog): start-up, a generous 5 ms per step (or the period when paced), and per fault
/// the environment's timeout plus the longest restart backoff.
pub fn time_bound_ms(steps: u64, faults: usize, period_ns: Option<u64>, per_fault_ms: u64) -> u64 {
    let step_ns = period_ns.unwrap_or(0).max(5_000_000);
    let faults = u64::try_from(faults).unwrap_or(u64::MAX);
    30_000u64
        .saturating_add(steps.saturating_mul(step_ns) / 1_000_000)
        .saturating_add(faults.saturating_mul(per_fault_ms))
}

/// Whether a chaos run kept its promises: nothing lost, nothing executed twice, the
/// orchestrator alive, every injected fault detected.
pub fn verdict(r: &RunReport) -> Vec<String> {
    let mut bad = Vec::new();
    if !r.orchestrator_survived {
        bad.push("the orchestrator did not survive".into());
    }
    if r.recovery.lost_steps != 0 {
        bad.push(format!("{} steps lost", r.recovery.lost_steps));
    }
    if r.recovery.duplicated_steps != 0 {
        bad.push(format!(
            "{} steps executed twice",
            r.recovery.duplicated_steps
        ));
    }
    if r.recovery.env_resume_mismatches != 0 {
        bad.push(format!(
            "{} environment resumes reached a different state",
            r.recovery.env_resume_mismatches
        ));
    }
    for f in &r.faults {
        if f.injected && f.detection_us.is_none() && !matches!(f.fault.kind, FaultKind::Stop { .. })
        {
            bad.push(format!(
                "{:?} of {} at step {} never detected",
                f.fault.kind, f.fault.role, f.fault.step
            ));
        }
    }
    bad
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn parses_the_documented_forms() {
        assert_eq!(
            parse_fault("td3@500", "kill"),
            Ok(Fault {
                role: Role::Td3,
                step: 500,
                kind: FaultKind::Kill
            })
        );
        assert_eq!(
            parse_fault("blocker@700+50", "stop"),
            Ok(Fault {
                role: Role::Blocker,
                step: 700,
                kind: FaultKind::Stop { steps: 50 }
            })
        );
        assert_eq!(
            parse_fault("human@300", "term").unwrap().kind,
            FaultKind::Term
        );
        assert!(parse_fault("td3", "kill")
            .unwrap_err()
            .to_string()
            .contains("ROLE@STEP"));
        assert!(parse_fault("pilot@3", "kill")
            .unwrap_err()
            .to_string()
            .contains("pilot"));
        assert!(parse_fault("td3@x", "kill")
            .unwrap_err()
            .to_string()
            .contains("'x'"));
        assert!(matches!(
            parse_fault("td3@5", "stop"),
            Err(FaultSpecError::Shape { .. })
        ));
        assert!(matches!(
            parse_fault("td3@5+0", "stop"),
            Err(FaultSpecError::EmptyStop { .. })
        ));
        assert!(matches!(
            parse_fault("td3@0", "kill"),
            Err(FaultSpecError::StepZero { .. })
        ));
        assert!(matches!(
            parse_fault("orchestrator@5", "kill"),
            Err(FaultSpecError::Orchestrator { .. })
        ));
        assert_eq!(
            parse_fault("td3@5", "poke"),
            Err(FaultSpecError::Kind("poke".into()))
        );
    }

    #[test]
    fn the_time_bound_grows_with_steps_faults_and_period() {
        assert_eq!(time_bound_ms(0, 0, None, 6_000), 30_000);
        assert_eq!(time_bound_ms(1000, 0, None, 6_000), 35_000);
        assert_eq!(time_bound_ms(1000, 2, None, 6_000), 47_000);
        // Paced at 10 Hz: 100 ms a step.
        assert_eq!(time_bound_ms(100, 0, Some(100_000_000), 6_000), 40_000);
        assert_eq!(
            time_bound_ms(u64::MAX, usize::MAX, None, u64::MAX),
            u64::MAX
        );
    }

    #[test]
    fn random_schedules_are_seeded() {
        let a = random_schedule(8, 1000, 7, true);
        assert_eq!(a, random_schedule(8, 1000, 7, true));
        assert_ne!(a, random_schedule(8, 1000, 8, true));
        assert_eq!(a.len(), 8);
        assert!(a.iter().all(|f| (100..900).contains(&f.step)));
        assert!(random_schedule(5, 1000, 1, false)
            .iter()
            .all(|f| f.role != Role::Env));
        // The environment is stopped too.
        assert!(random_schedule(200, 10_000, 3, true)
            .iter()
            .any(|f| f.role == Role::Env && matches!(f.kind, FaultKind::Stop { .. })));
    }

    proptest! {
        #[test]
        fn fault_parser_never_panics(s in "\\PC{0,30}") {
            let _ = parse_fault(&s, "kill");
            let _ = parse_fault(&s, "stop");
        }
    }
}
