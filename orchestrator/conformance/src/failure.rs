//! Why a conformance check failed: the implementation's fault, its exit, or the suite's own.

use std::fmt::Display;
use std::process::ExitStatus;

/// Why a conformance check failed. Its text is the `detail` of the failed check.
#[derive(Debug, thiserror::Error)]
pub enum CheckFailure {
    /// The implementation under test broke a rule of docs/PROTOCOL.md (wrong answer, wrong
    /// step, answered a bad input, ...).
    #[error("{0}")]
    Violation(String),
    /// The process under test ended while the check needed it.
    #[error("the process ended ({0})")]
    Exited(ExitStatus),
    /// The suite could not do its own part (starting the process, iceoryx2 ports, the
    /// registry): not the implementation's fault.
    #[error("the suite cannot {what}: {detail}")]
    Harness { what: &'static str, detail: String },
}

impl CheckFailure {
    /// A rule of docs/PROTOCOL.md the implementation broke.
    pub(crate) fn violation(reason: impl Into<String>) -> CheckFailure {
        CheckFailure::Violation(reason.into())
    }

    /// For `map_err`: the suite could not `what`, because of the error.
    pub(crate) fn harness<E: Display>(what: &'static str) -> impl FnOnce(E) -> CheckFailure {
        move |e| CheckFailure::Harness {
            what,
            detail: e.to_string(),
        }
    }

    /// `context` before the reason of a violation or an exit (after a bad input, the process
    /// ending is the implementation's doing too); a harness failure stays as it is.
    pub(crate) fn after(self, context: &str) -> CheckFailure {
        match self {
            CheckFailure::Harness { .. } => self,
            other => CheckFailure::Violation(format!("{context}: {other}")),
        }
    }

    /// All the failures of one check as one: the only one as it is, several as a violation
    /// listing them. `None` if there are none.
    pub(crate) fn joined(mut all: Vec<CheckFailure>) -> Option<CheckFailure> {
        match all.len() {
            0 => None,
            1 => all.pop(),
            _ => Some(CheckFailure::Violation(
                all.iter()
                    .map(ToString::to_string)
                    .collect::<Vec<_>>()
                    .join("; "),
            )),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::process::ExitStatusExt;

    #[test]
    fn the_texts_say_what_went_wrong_and_whose_fault_it_is() {
        assert_eq!(
            CheckFailure::violation("no answer to step 3 within 2000 ms").to_string(),
            "no answer to step 3 within 2000 ms"
        );
        assert_eq!(
            CheckFailure::Exited(ExitStatus::from_raw(3 << 8)).to_string(),
            "the process ended (exit status: 3)"
        );
        let e = CheckFailure::harness("start the command")("'x': not found");
        assert_eq!(
            e.to_string(),
            "the suite cannot start the command: 'x': not found"
        );
    }

    #[test]
    fn context_goes_on_the_implementations_failures_only() {
        let v = CheckFailure::violation("no answer").after("after the bad action");
        assert_eq!(v.to_string(), "after the bad action: no answer");
        assert!(matches!(v, CheckFailure::Violation(_)));
        let x = CheckFailure::Exited(ExitStatus::from_raw(9)).after("then");
        assert_eq!(
            x.to_string(),
            "then: the process ended (signal: 9 (SIGKILL))"
        );
        let h = CheckFailure::harness("send the action")("gone").after("then");
        assert_eq!(h.to_string(), "the suite cannot send the action: gone");
        assert!(matches!(h, CheckFailure::Harness { .. }));
    }

    #[test]
    fn several_failures_are_listed_and_one_keeps_its_kind() {
        assert!(CheckFailure::joined(Vec::new()).is_none());
        let one = CheckFailure::joined(vec![CheckFailure::Exited(ExitStatus::from_raw(0))]);
        assert!(matches!(one, Some(CheckFailure::Exited(_))));
        let two = CheckFailure::joined(vec![
            CheckFailure::violation("step 1: bad"),
            CheckFailure::violation("step 2: bad"),
        ]);
        assert_eq!(
            two.map(|e| e.to_string()).as_deref(),
            Some("step 1: bad; step 2: bad")
        );
    }
}
