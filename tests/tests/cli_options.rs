//! One CLI convention: `--steps` and `--rate` are checked the same way by every command, with
//! the same words; `--env` has one default; `--agents` one vocabulary.

mod common;

fn run(args: &[&str]) -> (bool, String) {
    let out = common::copilot()
        .args(args)
        .env("RUST_BACKTRACE", "1")
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn steps_must_be_positive_in_every_command() {
    for cmd in ["run", "eval", "chaos", "reproduce", "conformance"] {
        for bad in ["-5", "0"] {
            let (ok, err) = run(&[cmd, "--steps", bad]);
            assert!(!ok, "{cmd} --steps {bad} was accepted");
            assert!(
                err.contains("must be positive") && err.contains(bad),
                "{cmd} --steps {bad}: {err}"
            );
            assert!(!err.contains("unexpected argument"), "{cmd}: {err}");
        }
        let (ok, err) = run(&[cmd, "--steps", "1000000000000"]);
        assert!(
            !ok && err.contains("at most 100000000 steps"),
            "{cmd}: {err}"
        );
        let (ok, err) = run(&[cmd, "--steps", "ten"]);
        assert!(!ok && err.contains("not a whole number"), "{cmd}: {err}");
    }
}

#[test]
fn every_pacing_command_checks_the_rate_the_same_way() {
    for cmd in ["run", "chaos"] {
        for bad in ["0", "-100"] {
            let (ok, err) = run(&[cmd, "--rate", bad, "--steps", "10"]);
            assert!(!ok, "{cmd} --rate {bad} was accepted");
            assert!(err.contains("--rate"), "{cmd} --rate {bad}: {err}");
            assert!(!err.contains("'-1'"), "{cmd}: {err}");
        }
    }
}

#[test]
fn one_env_default_and_one_agents_vocabulary() {
    for cmd in ["run", "eval", "chaos"] {
        let out = common::copilot().args([cmd, "--help"]).output().unwrap();
        let help = String::from_utf8_lossy(&out.stdout).into_owned();
        let env = help
            .split("--env <ENV>")
            .nth(1)
            .unwrap_or_else(|| panic!("{cmd} --help has no --env: {help}"));
        let default = env.split("[default: ").nth(1).unwrap_or_default();
        assert!(default.starts_with("invisible]"), "{cmd}: {env}");
    }
    for cmd in ["run", "reproduce"] {
        let out = common::copilot().args([cmd, "--help"]).output().unwrap();
        let help = String::from_utf8_lossy(&out.stdout).into_owned();
        assert!(
            help.contains("stand-in") && help.contains("trained"),
            "{cmd}: {help}"
        );
    }
    // The old words still parse (an invalid value would be a usage error naming it).
    let (_, err) = run(&["reproduce", "--agents", "real", "--steps", "0"]);
    assert!(!err.contains("invalid value 'real'"), "{err}");
    let (_, err) = run(&["run", "--agents", "builtin", "--steps", "0"]);
    assert!(!err.contains("invalid value 'builtin'"), "{err}");
}
