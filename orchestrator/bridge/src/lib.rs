//! `copilot bridge`: a run's frames between iceoryx2 on this host and Zenoh, both ways, so a
//! role process on another host joins the run. Two bridges make a link: one on the
//! orchestrator's host (`--side orchestrator`) and one on the role's (`--side role`), each
//! serving the same role of the same run. Frames cross unchanged (same bytes, checked again by
//! the receiver as any local frame); only when the two hosts' monotonic clocks differ are the
//! header's timestamps moved into the receiving host's clock ([`clock`]).
//!
//! To the orchestrator a bridged role is a role that joined by itself: the bridge's inbound
//! node carries the role's name, so the health check finds it in the node registry and
//! watches the bridge's process, and the role's answers arrive on the usual service. A lost
//! link shows as missing answers, caught by the deadline and handled by the fallback policy
//! like a hung local process.
//!
//! - [`routes`]: which services, which way, under which Zenoh keys (pure).
//! - [`link`]: the Zenoh session (peer by default, or a Zenoh configuration file).
//! - [`forward`]: the two directions, each a thread with its own iceoryx2 node.
//! - [`clock`]: clock domains and the offset between two hosts.

pub mod clock;
pub mod forward;
pub mod link;
pub mod routes;

use copilot_ipc::channel::{open_named_node, open_node};
use copilot_ipc::{now_ns, OrchestratorWatch};
use copilot_protocol::frames::Role;
use copilot_protocol::services::RunName;
use forward::{zerr, ClockShift, ForwardError, Inbound, RouteStats};
use routes::{Direction, Side};
use serde::Serialize;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::time::Duration;
use zenoh::sample::SampleKind;
use zenoh::Wait;

#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    #[error(transparent)]
    Route(#[from] routes::RouteError),
    #[error(transparent)]
    Link(#[from] link::LinkError),
    #[error(transparent)]
    Forward(#[from] ForwardError),
    #[error("the outbound thread: {0}")]
    Thread(String),
}

/// What to bridge.
#[derive(Debug, Clone)]
pub struct BridgeSpec {
    pub run: RunName,
    pub role: Role,
    pub side: Side,
    pub link: link::LinkSpec,
    /// Clock probes to the peer (the one with the shortest round trip counts).
    pub probes: u32,
}

/// How the two clocks were related.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct ClockReport {
    /// Both sides run under one kernel: timestamps are passed on unchanged.
    pub same_kernel: bool,
    /// Otherwise: the peer's clock minus ours, and the round trip it was measured with.
    pub offset_ns: Option<i64>,
    pub rtt_ns: Option<u64>,
}

/// What a bridge did, printed at exit and written with `--json`.
#[derive(Debug, Clone, Serialize)]
pub struct BridgeReport {
    pub run: String,
    pub role: &'static str,
    pub side: &'static str,
    pub locators: Vec<String>,
    pub peer_seen: bool,
    pub peer_lost: bool,
    pub clock: Option<ClockReport>,
    pub routes: Vec<RouteStats>,
}

/// The peer's liveliness as this bridge saw it.
#[derive(Debug, Default)]
struct Peer {
    seen: AtomicBool,
    gone: AtomicBool,
}

/// Ask the peer's clock `n` times: its boot id and the probes.
fn probe_clock(
    session: &zenoh::Session,
    key: &str,
    n: u32,
) -> Result<Option<(String, Vec<clock::Probe>)>, ForwardError> {
    let mut id = None;
    let mut probes = Vec::new();
    for _ in 0..n {
        let t0 = now_ns();
        let replies = session
            .get(key)
            .timeout(Duration::from_secs(2))
            .wait()
            .map_err(zerr(format!("querying {key}")))?;
        while let Ok(reply) = replies.recv() {
            let t1 = now_ns();
            let Ok(sample) = reply.result() else { continue };
            let text = sample.payload().try_to_string().ok().map(|s| s.to_string());
            if let Some((boot, remote)) = text.as_deref().and_then(clock::decode_reply) {
                id = Some(boot);
                probes.push(clock::Probe { t0, remote, t1 });
            }
        }
    }
    Ok(id.map(|id| (id, probes)))
}

/// Run the bridge until SIGINT/SIGTERM, the orchestrator's end (orchestrator side) or the
/// peer bridge's end (role side). `ready` gets the session's locators once every port is up.
pub fn run(spec: &BridgeSpec, ready: impl FnOnce(&[String])) -> Result<BridgeReport, BridgeError> {
    let routes = routes::routes(spec.role, spec.side)?;
    let session = link::open(&spec.link)?;
    let run = spec.run.clone();

    // This bridge's clock, for the peer to compare with its own.
    let boot = clock::boot_id();
    let reply_boot = boot.clone();
    let _clock = session
        .declare_queryable(routes::clock_key(&run, spec.role, spec.side))
        .callback(move |q| {
            let payload = clock::encode_reply(&reply_boot, now_ns());
            if let Err(e) = q.reply(q.key_expr().clone(), payload).wait() {
                tracing::warn!("answering a clock query: {e}");
            }
        })
        .wait()
        .map_err(zerr("declaring the clock queryable"))?;
    let _token = session
        .liveliness()
        .declare_token(routes::token(&run, spec.role, spec.side))
        .wait()
        .map_err(zerr("declaring the liveliness token"))?;
    let peer = Arc::new(Peer::default());
    let seen_by_cb = Arc::clone(&peer);
    let _peer_sub = session
        .liveliness()
        .declare_subscriber(routes::token(&run, spec.role, spec.side.peer()))
        .history(true)
        .callback(move |s| match s.kind() {
            SampleKind::Put => seen_by_cb.seen.store(true, Ordering::Release),
            SampleKind::Delete => seen_by_cb.gone.store(true, Ordering::Release),
        })
        .wait()
        .map_err(zerr("subscribing to the peer's liveliness"))?;

    // Inbound: iceoryx2 publishers first, then the Zenoh subscribers that feed them.
    let in_role = match spec.side {
        Side::Orchestrator => spec.role,
        Side::Role => Role::Orchestrator,
    };
    let in_node = open_node(&run, in_role).map_err(ForwardError::from)?;
    let mut inbound = Inbound::open(&in_node, &run, &routes)?;
    let (tx, rx) = mpsc::channel::<(usize, Vec<u8>)>();
    let mut subs = Vec::new();
    for (i, r) in routes
        .iter()
        .filter(|r| r.direction == Direction::In)
        .enumerate()
    {
        let tx = tx.clone();
        let key = routes::key(&run, &r.spec);
        subs.push(
            session
                .declare_subscriber(key.clone())
                .callback(move |s| {
                    let _ = tx.send((i, s.payload().to_bytes().into_owned()));
                })
                .wait()
                .map_err(zerr(format!("subscribing to {key}")))?,
        );
    }
    drop(tx);

    // Outbound on its own thread and node.
    let stop = Arc::new(AtomicBool::new(false));
    let out = {
        let (stop, session, run, routes) = (
            Arc::clone(&stop),
            session.clone(),
            run.clone(),
            routes.clone(),
        );
        let name = routes::outbound_node(&run, spec.role, spec.side);
        std::thread::Builder::new()
            .name("bridge-out".into())
            .spawn(move || -> Result<Vec<RouteStats>, ForwardError> {
                let node = open_named_node(&name)?;
                let r = forward::run_out(&node, &run, &session, &routes, &stop);
                // Whatever ended this thread ends the bridge.
                stop.store(true, Ordering::Release);
                r
            })
            .map_err(|e| BridgeError::Thread(e.to_string()))?
    };

    let locators = link::locators(&session);
    ready(&locators);

    let shift = Arc::new(ClockShift::default());
    let mut clock_report: Option<ClockReport> = None;
    // Every 10 ms (a scan costs about 0.5 ms): a whole lockstep run can be shorter than the
    // roles' 200 ms.
    let mut watch = OrchestratorWatch::scanning_every(&run, 10_000_000);
    let mut probe_error: Option<ForwardError> = None;
    let inbound_stats = inbound.run(&rx, &shift, || {
        if stop.load(Ordering::Acquire) {
            return true;
        }
        if clock_report.is_none() && peer.seen.load(Ordering::Acquire) {
            let key = routes::clock_key(&run, spec.role, spec.side.peer());
            match probe_clock(&session, &key, spec.probes.max(1)) {
                Ok(Some((id, probes))) => {
                    let same = !id.is_empty() && id == boot;
                    let best = probes
                        .iter()
                        .filter(|p| p.t1 >= p.t0)
                        .map(|p| p.t1 - p.t0)
                        .min();
                    let offset = (!same).then(|| clock::offset_ns(&probes)).flatten();
                    shift.set(offset);
                    tracing::info!(same_kernel = same, ?offset, "peer clock");
                    clock_report = Some(ClockReport {
                        same_kernel: same,
                        offset_ns: offset,
                        rtt_ns: best,
                    });
                }
                Ok(None) => {}
                Err(e) => {
                    probe_error = Some(e);
                    return true;
                }
            }
        }
        match spec.side {
            // The run is over when its orchestrator is gone.
            Side::Orchestrator => watch.orphaned(now_ns()),
            // The orchestrator's side went away: the role here ends with this bridge.
            Side::Role => peer.gone.load(Ordering::Acquire),
        }
    });
    stop.store(true, Ordering::Release);
    let out_stats = out
        .join()
        .map_err(|_| BridgeError::Thread("panicked".into()))?;
    if let Some(e) = probe_error {
        return Err(e.into());
    }
    let mut all = inbound_stats?;
    all.extend(out_stats?);
    drop(subs);
    Ok(BridgeReport {
        run: run.to_string(),
        role: spec.role.name(),
        side: spec.side.name(),
        locators,
        peer_seen: peer.seen.load(Ordering::Acquire),
        peer_lost: peer.gone.load(Ordering::Acquire),
        clock: clock_report,
        routes: all,
    })
}
