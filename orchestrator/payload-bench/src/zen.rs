//! Zenoh: two peer sessions on this host, the subscriber listening on an ephemeral TCP port of
//! 127.0.0.1 and the publisher connecting to it (no scouting, so it needs no multicast). The
//! publication is the 80-byte header followed by the payload, reliable, blocking on congestion
//! and express (not batched: Zenoh's low-latency setting).
//!
//! Without shared memory the publisher builds a `Vec` per block (a put takes its payload by
//! value) and shared memory is disabled in both sessions (otherwise Zenoh would copy payloads of
//! 3 KiB and more into shared memory on its own). With shared memory the publisher allocates the
//! block from a POSIX shared-memory provider and writes it in place; Zenoh's implicit copy into
//! shared memory stays off, so only these buffers travel by shared memory. The subscriber's
//! callback (on Zenoh's receiving thread) reads the payload where Zenoh holds it; it counts
//! how many payloads came as a shared-memory buffer and how many in pieces it had to join.

use crate::stats::{self, Recorder, Report};
use crate::wire::{self, HEADER};
use crate::{ChildArgs, PubParams};
use anyhow::{anyhow, bail, Result};
use copilot_ipc::now_ns;
use copilot_protocol::services::run_id;
use std::borrow::Cow;
use std::sync::{mpsc, Arc, Mutex};
use std::time::Duration;
use zenoh::qos::CongestionControl;
use zenoh::shm::{BlockOn, GarbageCollect, ShmProviderBuilder};
use zenoh::{Config, Wait};

fn zerr(what: &str) -> impl Fn(zenoh::Error) -> anyhow::Error + '_ {
    move |e| anyhow!("{what}: {e}")
}

fn config(shm: bool, listen: &[&str], connect: &[&str]) -> Result<Config> {
    let list =
        |v: &[&str]| serde_json::to_string(v).map_err(|e| anyhow!("encoding the endpoints: {e}"));
    let mut c = Config::default();
    let set = |c: &mut Config, key: &str, value: &str| {
        c.insert_json5(key, value)
            .map_err(|e| anyhow!("Zenoh config {key} = {value}: {e}"))
    };
    set(&mut c, "mode", r#""peer""#)?;
    set(&mut c, "listen/endpoints", &list(listen)?)?;
    set(&mut c, "connect/endpoints", &list(connect)?)?;
    set(&mut c, "scouting/multicast/enabled", "false")?;
    set(&mut c, "scouting/gossip/enabled", "false")?;
    set(
        &mut c,
        "transport/shared_memory/enabled",
        if shm { "true" } else { "false" },
    )?;
    if shm {
        // Set up the shared-memory machinery when the session opens, not on the first block.
        set(&mut c, "transport/shared_memory/mode", r#""init""#)?;
        set(
            &mut c,
            "transport/shared_memory/transport_optimization/enabled",
            "false",
        )?;
    }
    Ok(c)
}

/// Remove the shared-memory segments of Zenoh processes that are gone.
pub fn cleanup() {
    zenoh::shm::cleanup_orphaned_shm_segments();
}

fn key(name: &str) -> String {
    format!("copilot/payload-bench/{name}")
}

/// The subscriber's shared state: the recorder, and who to tell that all blocks are in.
struct Sink {
    rec: Recorder,
    expected: u64,
    all_in: Option<mpsc::Sender<()>>,
}

pub fn subscribe(a: &ChildArgs, shm: bool) -> Result<Report> {
    let cfg = config(shm, &["tcp/127.0.0.1:0"], &[])?;
    let session = zenoh::open(cfg)
        .wait()
        .map_err(zerr("opening a Zenoh session"))?;
    let locator = session
        .info()
        .locators()
        .wait()
        .into_iter()
        .map(|l| l.to_string())
        .find(|l| l.starts_with("tcp/"))
        .ok_or_else(|| anyhow!("the Zenoh session listens on no TCP endpoint"))?;
    let (tx, rx) = mpsc::channel();
    let sink = Arc::new(Mutex::new(Sink {
        rec: Recorder::new(a.warmup).map_err(|e| anyhow!(e))?,
        expected: a.messages,
        all_in: Some(tx),
    }));
    let cb_sink = Arc::clone(&sink);
    let touch = a.touch;
    let sub = session
        .declare_subscriber(key(&a.name))
        .callback(move |sample| {
            let payload = sample.payload();
            let is_shm = payload.as_shm().is_some();
            let bytes = payload.to_bytes();
            let copied = matches!(bytes, Cow::Owned(_));
            let read = wire::get_header(&bytes).map(|h| {
                let t = stats::touch_bytes(h.header.step, &bytes[HEADER..], touch);
                (h, t, now_ns())
            });
            let Ok(mut s) = cb_sink.lock() else { return };
            match read {
                Some((h, t, now)) => s.rec.record(
                    h.header.step,
                    h.header.sent_ns,
                    now,
                    t,
                    bytes.len() - HEADER,
                ),
                None => {
                    s.rec.received += 1;
                    s.rec.bad += 1;
                }
            }
            s.rec.copies += u64::from(copied);
            s.rec.shm += u64::from(is_shm);
            if s.rec.received >= s.expected {
                if let Some(tx) = s.all_in.take() {
                    let _ = tx.send(());
                }
            }
        })
        .wait()
        .map_err(zerr("declaring the subscriber"))?;
    crate::announce_ready(&locator)?;
    let mut done_at: Option<u64> = None;
    loop {
        match rx.recv_timeout(Duration::from_millis(20)) {
            Ok(()) | Err(mpsc::RecvTimeoutError::Disconnected) => break,
            Err(mpsc::RecvTimeoutError::Timeout) => {}
        }
        if copilot_ipc::signals::shutdown_requested() {
            bail!("interrupted");
        }
        if crate::publisher_done() {
            let t = *done_at.get_or_insert_with(now_ns);
            if now_ns().saturating_sub(t) > crate::GRACE_NS {
                break;
            }
        }
    }
    sub.undeclare()
        .wait()
        .map_err(zerr("undeclaring the subscriber"))?;
    let report = sink
        .lock()
        .map_err(|_| anyhow!("the subscriber's callback panicked"))?
        .rec
        .report(a.messages);
    session
        .close()
        .wait()
        .map_err(zerr("closing the Zenoh session"))?;
    Ok(report)
}

/// Shared-memory pool of the publisher: room for 16 blocks in flight, at least 1 MiB.
fn pool_bytes(frame: usize) -> usize {
    (frame.next_power_of_two() * 16).max(1 << 20)
}

/// Publish the blocks to the subscriber at `locator`. The returned session is kept open until
/// the subscriber reported: closing it at once could drop blocks still queued.
pub fn publish(p: &PubParams, locator: &str, shm: bool) -> Result<Box<dyn std::any::Any>> {
    let cfg = config(shm, &[], &[locator])?;
    let session = zenoh::open(cfg)
        .wait()
        .map_err(zerr("opening a Zenoh session"))?;
    let publisher = session
        .declare_publisher(key(&p.name))
        .congestion_control(CongestionControl::Block)
        .express(true)
        .wait()
        .map_err(zerr("declaring the publisher"))?;
    // Wait for the subscriber's declaration to reach us, or the first blocks go nowhere.
    let end = now_ns() + 10_000_000_000;
    loop {
        let matching = publisher
            .matching_status()
            .wait()
            .map_err(zerr("asking for matching subscribers"))?
            .matching();
        if matching {
            break;
        }
        if now_ns() > end {
            bail!("no Zenoh subscriber matched within 10 s (connecting to {locator})");
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    let frame = HEADER + p.size;
    let id = run_id(&p.name);
    if shm {
        let provider = ShmProviderBuilder::default_backend(pool_bytes(frame))
            .wait()
            .map_err(zerr("creating the shared-memory provider"))?;
        {
            let layout = provider
                .alloc_layout(frame)
                .map_err(|e| anyhow!("a shared-memory layout of {frame} bytes: {e:?}"))?;
            crate::pace(p, |seq| {
                let mut buf = layout
                    .alloc()
                    .with_policy::<BlockOn<GarbageCollect>>()
                    .wait()
                    .map_err(|e| anyhow!("allocating {frame} bytes of shared memory: {e:?}"))?;
                stats::fill_bytes(&mut buf[HEADER..], seq);
                let mut h = wire::header(id, seq, p.size / 4);
                h.header.sent_ns = now_ns();
                wire::put_header(&mut buf, &h);
                publisher.put(buf).wait().map_err(zerr("publishing"))
            })?;
        }
        // The provider must outlive the blocks the subscriber still holds.
        return Ok(Box::new((publisher, provider, session)));
    }
    crate::pace(p, |seq| {
        let mut buf = vec![0u8; frame];
        stats::fill_bytes(&mut buf[HEADER..], seq);
        let mut h = wire::header(id, seq, p.size / 4);
        h.header.sent_ns = now_ns();
        wire::put_header(&mut buf, &h);
        publisher.put(buf).wait().map_err(zerr("publishing"))
    })?;
    Ok(Box::new((publisher, session)))
}
