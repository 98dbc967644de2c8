//! The Unix-domain-socket baseline: a stream socket carrying, per block, a 4-byte length, the
//! 80-byte header and the payload, written with one `write_all` from a reused buffer; the
//! subscriber reads each block with blocking reads (`--receive spin`: non-blocking reads,
//! polled) into its own reused buffer.

use crate::stats::{self, Receive, Recorder, Report};
use crate::wire::{self, HEADER};
use crate::{ChildArgs, PubParams};
use anyhow::{anyhow, bail, Context, Result};
use copilot_ipc::now_ns;
use copilot_protocol::services::run_id;
use std::io::{ErrorKind, Read, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::PathBuf;

pub fn socket_path(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("copilot-{name}.sock"))
}

/// Remove the socket file of `name` if a subscriber left it behind (it removes it itself once
/// the publisher is connected).
pub fn cleanup(name: &str) {
    let _ = std::fs::remove_file(socket_path(name));
}

/// Publish the blocks; the returned socket stays open until the subscriber reported.
pub fn publish(p: &PubParams) -> Result<Box<dyn std::any::Any>> {
    let path = socket_path(&p.name);
    let mut s =
        UnixStream::connect(&path).with_context(|| format!("connecting to {}", path.display()))?;
    let frame = HEADER + p.size;
    let prefix = u32::try_from(frame).map_err(|_| anyhow!("a {frame}-byte frame is too large"))?;
    let mut buf = vec![0u8; 4 + frame];
    buf[..4].copy_from_slice(&prefix.to_le_bytes());
    let id = run_id(&p.name);
    crate::pace(p, |seq| {
        stats::fill_bytes(&mut buf[4 + HEADER..], seq);
        let mut h = wire::header(id, seq, p.size / 4);
        h.header.sent_ns = now_ns();
        wire::put_header(&mut buf[4..], &h);
        s.write_all(&buf).context("writing to the socket")
    })?;
    s.flush().context("writing to the socket")?;
    Ok(Box::new(s))
}

pub fn subscribe(a: &ChildArgs) -> Result<Report> {
    let path = socket_path(&a.name);
    let _ = std::fs::remove_file(&path);
    let listener =
        UnixListener::bind(&path).with_context(|| format!("binding {}", path.display()))?;
    crate::announce_ready(&path.display().to_string())?;
    let (mut s, _) = listener.accept().context("accepting the publisher")?;
    let _ = std::fs::remove_file(&path);
    let spin = a.receive == Receive::Spin;
    s.set_nonblocking(spin)
        .context("setting the socket's blocking mode")?;
    let mut rec = Recorder::new(a.warmup).map_err(|e| anyhow!(e))?;
    let mut buf = vec![0u8; HEADER + a.size];
    while rec.received < a.messages {
        let mut len = [0u8; 4];
        match read_full(&mut s, &mut len) {
            Ok(()) => {}
            // The publisher closed the socket: nothing more comes.
            Err(e) if e.kind() == ErrorKind::UnexpectedEof => break,
            Err(e) => return Err(e).context("reading from the socket"),
        }
        let n = u32::from_le_bytes(len) as usize;
        if !(HEADER..=HEADER + a.size).contains(&n) {
            bail!(
                "a frame of {n} bytes (expected at most {})",
                HEADER + a.size
            );
        }
        read_full(&mut s, &mut buf[..n]).context("reading from the socket")?;
        let h = wire::get_header(&buf[..n]).ok_or_else(|| anyhow!("a short frame"))?;
        let t = stats::touch_bytes(h.header.step, &buf[HEADER..n], a.touch);
        let now = now_ns();
        rec.record(h.header.step, h.header.sent_ns, now, t, n - HEADER);
    }
    Ok(rec.report(a.messages))
}

/// `read_exact` that, on a non-blocking socket, polls until the bytes are there.
fn read_full(s: &mut UnixStream, mut buf: &mut [u8]) -> std::io::Result<()> {
    while !buf.is_empty() {
        match s.read(buf) {
            Ok(0) => return Err(ErrorKind::UnexpectedEof.into()),
            Ok(n) => buf = &mut buf[n..],
            Err(e) if e.kind() == ErrorKind::WouldBlock => std::hint::spin_loop(),
            Err(e) if e.kind() == ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(())
}
