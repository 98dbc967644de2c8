//! The iceoryx2 nodes of a run, seen through the node registry: which are alive, and cleanup of
//! the stale resources of dead ones (a SIGKILLed process leaves its files behind until some
//! node removes them). Every query reads the user's namespace ([`crate::namespace`]) only.

use super::IpcError;
use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;

/// A node of the registry whose name starts with the prefix (the one registry view of the
/// project: the runtime's liveness, the conformance suite and `copilot run` all read it here).
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct NodeInfo {
    pub name: String,
    /// The process that registered the node.
    pub pid: i32,
    pub alive: bool,
}

/// Every registered node whose name starts with `prefix` (e.g. `copilot/<run>/`).
pub fn list(prefix: &str) -> Result<Vec<NodeInfo>, IpcError> {
    let mut out = Vec::new();
    Node::<ipc::Service>::list(crate::namespace::config()?, |state| {
        let (details, alive) = match &state {
            NodeState::Alive(v) => (v.details().clone(), true),
            NodeState::Dead(v) => (v.details().clone(), false),
            _ => (None, false),
        };
        if let Some(d) = details {
            let name = d.name().as_str().to_string();
            if name.starts_with(prefix) {
                out.push(NodeInfo {
                    name,
                    pid: d.process_id().value(),
                    alive,
                });
            }
        }
        CallbackProgression::Continue
    })
    .map_err(|e| IpcError::Registry {
        what: "listing the iceoryx2 nodes",
        source: e.into(),
    })?;
    Ok(out)
}

/// The names of every registered service whose name starts with `prefix`.
pub fn services(prefix: &str) -> Result<Vec<String>, IpcError> {
    let mut out = Vec::new();
    ipc::Service::list(crate::namespace::config()?, |s| {
        let name = s.static_details.name().as_str().to_string();
        if name.starts_with(prefix) {
            out.push(name);
        }
        CallbackProgression::Continue
    })
    .map_err(|e| IpcError::Registry {
        what: "listing the iceoryx2 services",
        source: e.into(),
    })?;
    Ok(out)
}

/// Remove the stale resources of every dead node whose name starts with `prefix`; returns how
/// many were cleaned.
pub fn cleanup_dead(prefix: &str) -> Result<usize, IpcError> {
    let mut dead = Vec::new();
    Node::<ipc::Service>::list(crate::namespace::config()?, |state| {
        if let NodeState::Dead(v) = state {
            let ours = v
                .details()
                .as_ref()
                .is_some_and(|d| d.name().to_string().starts_with(prefix));
            if ours {
                dead.push(v);
            }
        }
        CallbackProgression::Continue
    })
    .map_err(|e| IpcError::Registry {
        what: "listing the iceoryx2 nodes",
        source: e.into(),
    })?;
    let mut cleaned = 0;
    for v in dead {
        match v.try_remove_stale_resources() {
            Ok(()) => cleaned += 1,
            Err(e) => tracing::warn!(error = ?e, "could not remove a dead node's resources"),
        }
    }
    Ok(cleaned)
}
