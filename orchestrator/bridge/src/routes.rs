//! Which services a bridge forwards, in which direction, under which Zenoh key: pure rules, so
//! both sides of a link agree by construction.
//!
//! A bridge serves one role that runs on the other side of the link. On the orchestrator's
//! host (`Side::Orchestrator`) it sends that role its inputs (the services the role subscribes
//! to) and brings its outputs (the services it publishes) back; on the role's host
//! (`Side::Role`) it does the reverse. The Zenoh key of a service is its iceoryx2 service name
//! (`copilot/<run>/<path>`), so one Zenoh network can carry several runs.

use copilot_protocol::frames::Role;
use copilot_protocol::services::{self, RunName, ServiceSpec};

/// Where a bridge runs, relative to the role it serves.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Side {
    /// The host of the orchestrator (and the other roles); the served role is remote.
    Orchestrator,
    /// The host of the served role; the orchestrator is remote.
    Role,
}

impl Side {
    pub fn name(self) -> &'static str {
        match self {
            Side::Orchestrator => "orchestrator",
            Side::Role => "role",
        }
    }

    pub fn peer(self) -> Side {
        match self {
            Side::Orchestrator => Side::Role,
            Side::Role => Side::Orchestrator,
        }
    }
}

/// Which way a service's frames travel through this bridge.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// iceoryx2 subscriber here -> Zenoh publisher.
    Out,
    /// Zenoh subscriber -> iceoryx2 publisher here.
    In,
}

/// The frame type a service carries (the bridge opens the iceoryx2 service with it: type name
/// and size must match the other processes').
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameType {
    State,
    Observation,
    Human,
    Td3,
    Blocker,
    Action,
    Snapshot,
}

/// One forwarded service.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Route {
    pub spec: ServiceSpec,
    pub frame: FrameType,
    pub direction: Direction,
}

/// The frame services of a run (the EEG block service is a slice service, not bridged yet;
/// telemetry goes to monitors on the orchestrator's host).
const FRAME_SERVICES: [(ServiceSpec, FrameType); 7] = [
    (services::STATE, FrameType::State),
    (services::OBSERVATION, FrameType::Observation),
    (services::HUMAN, FrameType::Human),
    (services::TD3, FrameType::Td3),
    (services::BLOCKER, FrameType::Blocker),
    (services::ACTION, FrameType::Action),
    (services::ENV_SNAPSHOT, FrameType::Snapshot),
];

/// The roles a bridge can serve: the agents and the environment.
pub const BRIDGEABLE: [Role; 4] = [Role::Env, Role::Human, Role::Td3, Role::Blocker];

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RouteError {
    #[error("role {0} cannot be bridged: choose one of env, human, td3, blocker (the EEG source's block service is not bridged yet; the orchestrator does not run remotely)")]
    NotBridgeable(Role),
}

/// The services of `role` a bridge on `side` forwards: the role's inputs go towards the role,
/// its outputs away from it. Inputs first, in [`FRAME_SERVICES`] order.
pub fn routes(role: Role, side: Side) -> Result<Vec<Route>, RouteError> {
    if !BRIDGEABLE.contains(&role) {
        return Err(RouteError::NotBridgeable(role));
    }
    let towards_role = match side {
        Side::Orchestrator => Direction::Out,
        Side::Role => Direction::In,
    };
    let away_from_role = match side {
        Side::Orchestrator => Direction::In,
        Side::Role => Direction::Out,
    };
    let inputs = FRAME_SERVICES
        .iter()
        .filter(|(s, _)| s.subscribers.contains(&role))
        .map(|&(spec, frame)| Route {
            spec,
            frame,
            direction: towards_role,
        });
    let outputs = FRAME_SERVICES
        .iter()
        .filter(|(s, _)| s.publisher == role)
        .map(|&(spec, frame)| Route {
            spec,
            frame,
            direction: away_from_role,
        });
    Ok(inputs.chain(outputs).collect())
}

/// The Zenoh key of a service: its iceoryx2 name.
pub fn key(run: &RunName, spec: &ServiceSpec) -> String {
    run.service(spec)
}

/// The liveliness token a bridge holds while it runs: `copilot/<run>/bridge/<role>/<side>`.
pub fn token(run: &RunName, role: Role, side: Side) -> String {
    format!("{}bridge/{}/{}", run.prefix(), role.name(), side.name())
}

/// The Zenoh key of a bridge's clock (answers with its monotonic time and boot id).
pub fn clock_key(run: &RunName, role: Role, side: Side) -> String {
    format!("{}/clock", token(run, role, side))
}

/// The iceoryx2 node of the thread that publishes what arrives from Zenoh. On the
/// orchestrator's host it carries the served role's name, so the orchestrator finds it in the
/// node registry as that role joining (and watches this process's liveness); on the role's
/// host it carries the orchestrator's name, so the role ends when the bridge does.
pub fn inbound_node(run: &RunName, role: Role, side: Side) -> String {
    match side {
        Side::Orchestrator => run.node_name(role),
        Side::Role => run.node_name(Role::Orchestrator),
    }
}

/// The iceoryx2 node of the thread that sends frames to Zenoh.
pub fn outbound_node(run: &RunName, role: Role, side: Side) -> String {
    format!("{}bridge-{}-{}", run.prefix(), role.name(), side.name())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(r: &[Route], d: Direction) -> Vec<&'static str> {
        r.iter()
            .filter(|x| x.direction == d)
            .map(|x| x.spec.path)
            .collect()
    }

    #[test]
    fn a_remote_td3_gets_the_observation_and_sends_its_action() {
        let here = routes(Role::Td3, Side::Orchestrator).unwrap();
        assert_eq!(names(&here, Direction::Out), ["env/observation"]);
        assert_eq!(names(&here, Direction::In), ["td3/action"]);
        let there = routes(Role::Td3, Side::Role).unwrap();
        assert_eq!(names(&there, Direction::In), ["env/observation"]);
        assert_eq!(names(&there, Direction::Out), ["td3/action"]);
    }

    #[test]
    fn the_two_sides_of_every_role_mirror_each_other() {
        for role in BRIDGEABLE {
            let a = routes(role, Side::Orchestrator).unwrap();
            let b = routes(role, Side::Role).unwrap();
            assert_eq!(a.len(), b.len(), "{role}");
            assert!(!a.is_empty(), "{role}");
            for (x, y) in a.iter().zip(&b) {
                assert_eq!((x.spec, x.frame), (y.spec, y.frame));
                assert_ne!(x.direction, y.direction, "{role} {}", x.spec.path);
            }
        }
        let env = routes(Role::Env, Side::Role).unwrap();
        assert_eq!(names(&env, Direction::In), ["orchestrator/action"]);
        assert_eq!(
            names(&env, Direction::Out),
            ["env/state", "env/observation", "env/snapshot"]
        );
        let human = routes(Role::Human, Side::Orchestrator).unwrap();
        assert_eq!(names(&human, Direction::Out), ["env/state"]);
        assert_eq!(names(&human, Direction::In), ["human/command"]);
    }

    #[test]
    fn the_eeg_source_and_the_orchestrator_are_not_bridged() {
        for role in [Role::Eeg, Role::Orchestrator] {
            assert_eq!(
                routes(role, Side::Orchestrator),
                Err(RouteError::NotBridgeable(role))
            );
        }
    }

    #[test]
    fn keys_and_nodes_live_under_the_run() {
        let run = RunName::new("r1").unwrap();
        assert_eq!(key(&run, &services::TD3), "copilot/r1/td3/action");
        assert_eq!(
            token(&run, Role::Td3, Side::Role),
            "copilot/r1/bridge/td3/role"
        );
        assert_eq!(
            clock_key(&run, Role::Td3, Side::Orchestrator),
            "copilot/r1/bridge/td3/orchestrator/clock"
        );
        assert_eq!(
            inbound_node(&run, Role::Td3, Side::Orchestrator),
            "copilot/r1/td3"
        );
        assert_eq!(
            inbound_node(&run, Role::Td3, Side::Role),
            "copilot/r1/orchestrator"
        );
        assert!(outbound_node(&run, Role::Td3, Side::Role).starts_with(&run.prefix()));
        assert_ne!(
            outbound_node(&run, Role::Td3, Side::Role),
            outbound_node(&run, Role::Td3, Side::Orchestrator)
        );
    }
}
