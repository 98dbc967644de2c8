//! The Zenoh session of a bridge: a peer (Zenoh's default mode) that listens and/or connects
//! on the given endpoints, or whatever a Zenoh configuration file says (json5, Zenoh's own
//! format, e.g. `mode: "client"` to go through a `zenohd` router). Multicast scouting is off
//! unless the file turns it on: a bridge links to the peers it is told about.

use crate::forward::{zerr, ForwardError};
use std::path::Path;
use zenoh::{Config, Wait};

/// Where the session listens and what it connects to.
#[derive(Debug, Clone, Default)]
pub struct LinkSpec {
    /// A Zenoh json5 configuration file; the endpoints below are added to it.
    pub config: Option<std::path::PathBuf>,
    pub listen: Vec<String>,
    pub connect: Vec<String>,
}

#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    #[error(
        "{path}: {detail} (a Zenoh json5 configuration file; see docs/DESIGN.md \"Deployment\")"
    )]
    Config { path: String, detail: String },
    #[error("Zenoh setting {key} = {value}: {detail}")]
    Setting {
        key: String,
        value: String,
        detail: String,
    },
    #[error("give --listen or --connect (a Zenoh endpoint such as tcp/192.0.2.1:7447), or --zenoh-config FILE")]
    NoEndpoint,
    #[error(transparent)]
    Open(#[from] ForwardError),
}

fn set(c: &mut Config, key: &str, value: &str) -> Result<(), LinkError> {
    c.insert_json5(key, value).map_err(|e| LinkError::Setting {
        key: key.into(),
        value: value.into(),
        detail: e.to_string(),
    })
}

/// The session's configuration.
pub fn config(spec: &LinkSpec) -> Result<Config, LinkError> {
    let mut c = match &spec.config {
        Some(p) => load(p)?,
        None => {
            if spec.listen.is_empty() && spec.connect.is_empty() {
                return Err(LinkError::NoEndpoint);
            }
            let mut c = Config::default();
            set(&mut c, "mode", r#""peer""#)?;
            set(&mut c, "scouting/multicast/enabled", "false")?;
            c
        }
    };
    let list = |v: &[String]| serde_json::to_string(v).unwrap_or_else(|_| "[]".into());
    if !spec.listen.is_empty() {
        set(&mut c, "listen/endpoints", &list(&spec.listen))?;
    }
    if !spec.connect.is_empty() {
        set(&mut c, "connect/endpoints", &list(&spec.connect))?;
    }
    Ok(c)
}

fn load(p: &Path) -> Result<Config, LinkError> {
    let bad = |detail: String| LinkError::Config {
        path: p.display().to_string(),
        detail,
    };
    if !p.is_file() {
        return Err(bad("no such file".into()));
    }
    Config::from_file(p).map_err(|e| bad(e.to_string()))
}

/// Open the session.
pub fn open(spec: &LinkSpec) -> Result<zenoh::Session, LinkError> {
    let cfg = config(spec)?;
    Ok(zenoh::open(cfg)
        .wait()
        .map_err(zerr("opening the session"))?)
}

/// The session's TCP (or other) locators, for the peer to connect to.
pub fn locators(session: &zenoh::Session) -> Vec<String> {
    session
        .info()
        .locators()
        .wait()
        .into_iter()
        .map(|l| l.to_string())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_session_needs_somewhere_to_talk() {
        assert!(matches!(
            config(&LinkSpec::default()),
            Err(LinkError::NoEndpoint)
        ));
        let c = config(&LinkSpec {
            listen: vec!["tcp/127.0.0.1:0".into()],
            ..LinkSpec::default()
        });
        assert!(c.is_ok());
    }

    #[test]
    fn a_bad_config_file_or_endpoint_is_named() {
        let d = std::env::temp_dir().join(format!("bridge-cfg-{}.json5", std::process::id()));
        std::fs::write(&d, "{ mode: ").unwrap();
        let e = config(&LinkSpec {
            config: Some(d.clone()),
            ..LinkSpec::default()
        })
        .unwrap_err()
        .to_string();
        assert!(e.contains(&d.display().to_string()), "{e}");
        let _ = std::fs::remove_file(&d);
        let missing = config(&LinkSpec {
            config: Some("/nonexistent/zenoh.json5".into()),
            ..LinkSpec::default()
        })
        .unwrap_err()
        .to_string();
        assert!(missing.contains("no such file"), "{missing}");
        let bad = config(&LinkSpec {
            connect: vec!["not an endpoint".into()],
            ..LinkSpec::default()
        });
        assert!(bad.is_err(), "an endpoint without a protocol is refused");
    }
}
