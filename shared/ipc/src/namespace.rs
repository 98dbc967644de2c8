//! The per-user iceoryx2 namespace: every node, service and shared-memory file of a copilot
//! process lives under a root folder and a file prefix of its own user, so runs of different
//! users never see each other (two users who both say `--run demo` do not collide, and `copilot
//! top --once` lists only the user's runs). iceoryx2's default root `/tmp/iceoryx2/` and prefix
//! `iox2_` are machine-wide: the first user to create the root owns it (mode 0750 here), and the
//! shared-memory files of `/dev/shm` are named by prefix and service name only.
//!
//! The rule (docs/PROTOCOL.md, "The iceoryx2 namespace"; a foreign agent applies the same):
//! - namespace `u<euid>` (the numeric effective user id), or `u<euid>-<token>` when
//!   `$COPILOT_IPC_NAMESPACE` is a non-empty token of 1-32 characters from `A-Z a-z 0-9 - _`
//!   (two namespaces of one user: parallel experiments, or the tests' two "users");
//! - root path `/tmp/copilot-iox2-<namespace>/`;
//! - file prefix: iceoryx2's own prefix (`iox2_`, or the one of the config file iceoryx2 loads)
//!   followed by `<namespace>_`, e.g. `iox2_u1000_`.
//!
//! Only the root and the prefix change: every other setting is iceoryx2's (its config file
//! included, which is how the bridge tests give a "remote host" a prefix of its own).

use iceoryx2::prelude::*;
use std::sync::OnceLock;
use thiserror::Error;

/// The environment variable that selects a second namespace of the same user.
pub const NAMESPACE_ENV: &str = "COPILOT_IPC_NAMESPACE";

/// Longest token accepted in [`NAMESPACE_ENV`]: keeps every shared-memory name far below the
/// 255-byte limit.
const MAX_TOKEN: usize = 32;

#[derive(Debug, Clone, Error, PartialEq, Eq)]
pub enum NamespaceError {
    #[error(
        "${NAMESPACE_ENV}='{0}' is not a namespace token: use 1-{MAX_TOKEN} characters from \
         A-Z a-z 0-9 - _ (or unset it for the user's default namespace)"
    )]
    Token(String),
    #[error(
        "the iceoryx2 root {path} of this user cannot be used: {why} (remove it, or choose \
         another namespace with ${NAMESPACE_ENV})"
    )]
    Root { path: String, why: String },
    #[error("iceoryx2 refused the {what} '{value}' of namespace {namespace}")]
    Setting {
        what: &'static str,
        value: String,
        namespace: String,
    },
}

/// The namespace of user `euid` with the optional token of [`NAMESPACE_ENV`] (empty = none).
pub fn namespace(euid: u32, token: Option<&str>) -> Result<String, NamespaceError> {
    match token.filter(|t| !t.is_empty()) {
        None => Ok(format!("u{euid}")),
        Some(t) => {
            let ok = t.len() <= MAX_TOKEN
                && t.bytes()
                    .all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_');
            if ok {
                Ok(format!("u{euid}-{t}"))
            } else {
                Err(NamespaceError::Token(t.to_string()))
            }
        }
    }
}

/// The iceoryx2 root folder of a namespace.
pub fn root_path(namespace: &str) -> String {
    format!("/tmp/copilot-iox2-{namespace}/")
}

/// The iceoryx2 file prefix of a namespace, after iceoryx2's own `base` prefix.
pub fn prefix(base: &str, namespace: &str) -> String {
    format!("{base}{namespace}_")
}

/// This process's namespace: its effective uid and [`NAMESPACE_ENV`].
pub fn current() -> Result<String, NamespaceError> {
    let token = std::env::var(NAMESPACE_ENV).ok();
    namespace(euid(), token.as_deref())
}

/// The iceoryx2 config of every node and registry query of this process: iceoryx2's own with
/// the namespace's root and prefix. Made once (the first call also creates and checks the
/// root folder); every process of a run inherits the environment, hence the namespace.
// iceoryx2's own config (its config file, if any) is the base: the one place that reads it.
#[allow(clippy::disallowed_methods)]
pub fn config() -> Result<&'static Config, NamespaceError> {
    static CONFIG: OnceLock<Result<Config, NamespaceError>> = OnceLock::new();
    CONFIG
        .get_or_init(|| {
            // Before iceoryx2's first call: it would warn that no config file was loaded.
            super::quiet_iceoryx2();
            let ns = current()?;
            let root = root_path(&ns);
            make_root(&root, euid())?;
            configured(Config::global_config(), &ns)
        })
        .as_ref()
        .map_err(Clone::clone)
}

/// The effective user id of this process (the `<euid>` of the namespace).
pub fn euid() -> u32 {
    // SAFETY: geteuid has no preconditions and cannot fail.
    unsafe { libc::geteuid() }
}

/// `base` with the root and prefix of `namespace`.
pub fn configured(base: &Config, namespace: &str) -> Result<Config, NamespaceError> {
    let mut c = base.clone();
    let setting = |what: &'static str, value: &str| NamespaceError::Setting {
        what,
        value: value.to_string(),
        namespace: namespace.to_string(),
    };
    let root = root_path(namespace);
    let path = Path::new(root.as_bytes()).map_err(|_| setting("root path", &root))?;
    c.global.set_root_path(&path);
    let p = prefix(c.global.prefix.as_str(), namespace);
    c.global.prefix = FileName::new(p.as_bytes()).map_err(|_| setting("file prefix", &p))?;
    Ok(c)
}

/// Create the root folder (mode 0700) unless it exists, and refuse one that another user could
/// have planted or can write into: `/tmp` is shared, and whoever controls the folder controls
/// the run's services.
pub fn make_root(root: &str, euid: u32) -> Result<(), NamespaceError> {
    use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
    let bad = |why: String| NamespaceError::Root {
        path: root.to_string(),
        why,
    };
    match std::fs::DirBuilder::new().mode(0o700).create(root) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
        Err(e) => return Err(bad(format!("creating it: {e}"))),
    }
    let m = std::fs::symlink_metadata(root).map_err(|e| bad(format!("reading it: {e}")))?;
    if !m.file_type().is_dir() {
        return Err(bad("it is not a folder (a symbolic link or a file)".into()));
    }
    if m.uid() != euid {
        return Err(bad(format!(
            "it belongs to uid {}, not to this user (uid {euid})",
            m.uid()
        )));
    }
    let mode = m.permissions().mode() & 0o777;
    if mode & 0o022 != 0 {
        return Err(bad(format!(
            "other users may write into it (mode {mode:o})"
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_namespace_is_the_numeric_uid_with_an_optional_token() {
        assert_eq!(namespace(1000, None).unwrap(), "u1000");
        assert_eq!(namespace(1000, Some("")).unwrap(), "u1000");
        assert_eq!(namespace(0, Some("exp-2_b")).unwrap(), "u0-exp-2_b");
        assert_eq!(root_path("u1000"), "/tmp/copilot-iox2-u1000/");
        assert_eq!(prefix("iox2_", "u1000"), "iox2_u1000_");
        // Two users, or two namespaces of one user, never share a root or a prefix.
        assert_ne!(root_path("u1000"), root_path("u1001"));
        assert_ne!(prefix("iox2_", "u1000"), prefix("iox2_", "u1000-b"));
    }

    #[test]
    fn a_bad_token_is_refused_and_says_how_to_fix_it() {
        for t in ["a/b", "a b", "..", &"x".repeat(33), "é"] {
            let e = namespace(1, Some(t)).unwrap_err();
            assert_eq!(e, NamespaceError::Token(t.to_string()));
            assert!(e.to_string().contains("A-Z a-z 0-9 - _"), "{e}");
        }
        assert!(namespace(1, Some(&"x".repeat(32))).is_ok());
    }

    #[test]
    fn the_config_has_the_namespace_root_and_prefix_and_keeps_the_rest() {
        let base = Config::default();
        let c = configured(&base, "u42-t").unwrap();
        assert_eq!(c.global.root_path().as_str(), "/tmp/copilot-iox2-u42-t/");
        assert_eq!(c.global.prefix.as_str(), "iox2_u42-t_");
        assert_eq!(c.defaults, base.defaults);
        assert_eq!(c.global.node, base.global.node);
    }

    #[test]
    fn a_root_of_another_user_or_writable_by_others_is_refused() {
        use std::os::unix::fs::PermissionsExt;
        // No tempfile crate here: a folder of this test's own, removed at the end.
        let d = std::env::temp_dir().join(format!("copilot-ns-test-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir(&d).unwrap();
        let euid = euid();
        let root = d.join("r");
        let root = root.to_str().unwrap();
        make_root(root, euid).unwrap();
        let mode = std::fs::metadata(root).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o700);
        // Again: an existing folder of this user is fine.
        make_root(root, euid).unwrap();
        let e = make_root(root, euid.wrapping_add(1)).unwrap_err();
        assert!(e.to_string().contains("not to this user"), "{e}");
        std::fs::set_permissions(root, std::fs::Permissions::from_mode(0o777)).unwrap();
        let e = make_root(root, euid).unwrap_err();
        assert!(e.to_string().contains("may write into it"), "{e}");
        let link = d.join("l");
        std::os::unix::fs::symlink(root, &link).unwrap();
        let e = make_root(link.to_str().unwrap(), euid).unwrap_err();
        assert!(e.to_string().contains("not a folder"), "{e}");
        std::fs::remove_dir_all(&d).unwrap();
    }
}
