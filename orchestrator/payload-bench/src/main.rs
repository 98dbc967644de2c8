//! `copilot-payload-bench`: one-way latency and throughput of an EEG block (an 80-byte
//! [`copilot_protocol::eeg::EegBlockHeader`] and `size` bytes of f32 samples) over a sweep of
//! payload sizes, between two processes, over
//! - iceoryx2: the project's `BlockSender`/`BlockReceiver` (written and read in place),
//! - a Unix domain socket (stream, length-prefixed header + payload, blocking reads),
//! - Zenoh in peer mode over TCP on localhost, without and with its shared memory.
//!
//! The invocation is the publisher; for every transport and size it starts itself again as the
//! subscriber (hidden subcommand `subscribe`), which reads each payload, checks its first and
//! last value and records `now_ns() - sent_ns`, and prints a JSON report on its stdout.

mod iox;
mod stats;
mod uds;
mod wire;
mod zen;

use anyhow::{anyhow, bail, Context, Result};
use clap::{Args, Parser, Subcommand, ValueEnum};
use serde::Serialize;
use stats::{Crossover, Receive, Report, Touch};
use std::io::{BufRead, BufReader, Write};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::Duration;

#[derive(Parser)]
#[command(
    name = "copilot-payload-bench",
    about = "Payload-size sweep: iceoryx2 loaned slices vs a Unix domain socket vs Zenoh",
    args_conflicts_with_subcommands = true
)]
struct Cli {
    #[command(subcommand)]
    child: Option<ChildCmd>,
    #[command(flatten)]
    bench: BenchArgs,
}

#[derive(Subcommand)]
enum ChildCmd {
    /// The subscriber process of one transport and size (started by the benchmark itself).
    #[command(hide = true)]
    Subscribe(ChildArgs),
    /// The publisher process of one Zenoh measurement (started by the benchmark itself).
    #[command(hide = true)]
    Publish(PubArgs),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, ValueEnum, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Transport {
    Iceoryx2,
    Uds,
    Zenoh,
    ZenohShm,
}

impl Transport {
    fn name(self) -> &'static str {
        match self {
            Transport::Iceoryx2 => "iceoryx2",
            Transport::Uds => "uds",
            Transport::Zenoh => "zenoh",
            Transport::ZenohShm => "zenoh-shm",
        }
    }
}

const ALL_TRANSPORTS: [Transport; 4] = [
    Transport::Iceoryx2,
    Transport::Uds,
    Transport::Zenoh,
    Transport::ZenohShm,
];

/// 256 B (1 sample x 64 channels), 1, 4, 16, 64 KiB, 160 KiB (4 s x 64 ch x 160 Hz), 4 MiB.
const DEFAULT_SIZES: [usize; 7] = [256, 1024, 4096, 16384, 65536, 163_840, 4 << 20];

#[derive(Args)]
struct BenchArgs {
    /// Payload sizes (bytes, or with KiB/MiB), comma-separated.
    #[arg(long, value_delimiter = ',', value_parser = stats::parse_size)]
    sizes: Option<Vec<usize>>,
    /// Transports to measure, comma-separated.
    #[arg(long, value_delimiter = ',')]
    transports: Option<Vec<Transport>>,
    /// Messages per size (the first tenth, at most --warmup, is not recorded).
    #[arg(long, default_value_t = 2000)]
    messages: u64,
    /// Messages per size for payloads of 1 MiB and more.
    #[arg(long, default_value_t = 200)]
    large_messages: u64,
    /// Most warm-up messages per size.
    #[arg(long, default_value_t = 100)]
    warmup: u64,
    /// Publisher pacing (messages per second).
    #[arg(long, default_value_t = 1000.0)]
    rate: f64,
    /// Skip the back-to-back (unpaced) throughput run of every size.
    #[arg(long)]
    no_unpaced: bool,
    /// How much of each payload the subscriber reads.
    #[arg(long, value_enum, default_value_t = Touch::Page)]
    touch: Touch,
    /// How the iceoryx2 and socket subscribers wait: `event` (sleep until woken, as the role
    /// processes do) or `spin` (poll; takes a core).
    #[arg(long, value_enum, default_value_t = Receive::Event)]
    receive: Receive,
    /// Write every figure to this JSON file.
    #[arg(long)]
    json: Option<std::path::PathBuf>,
}

/// What the subscriber process is told.
#[derive(Args, Debug, Clone)]
pub struct ChildArgs {
    #[arg(long, value_enum)]
    transport: Transport,
    /// Name of this measurement (iceoryx2 run name, socket path, Zenoh key).
    #[arg(long)]
    name: String,
    #[arg(long)]
    size: usize,
    /// Messages the publisher sends, warm-up included.
    #[arg(long)]
    messages: u64,
    #[arg(long)]
    warmup: u64,
    #[arg(long, value_enum)]
    touch: Touch,
    #[arg(long, value_enum)]
    receive: Receive,
}

impl ChildArgs {
    fn to_args(&self) -> Vec<String> {
        let touch = match self.touch {
            Touch::Page => "page",
            Touch::All => "all",
        };
        [
            "subscribe",
            "--transport",
            self.transport.name(),
            "--name",
            &self.name,
            "--size",
            &self.size.to_string(),
            "--messages",
            &self.messages.to_string(),
            "--warmup",
            &self.warmup.to_string(),
            "--touch",
            touch,
            "--receive",
            self.receive.name(),
        ]
        .map(String::from)
        .to_vec()
    }
}

/// What a Zenoh publisher process is told. Zenoh publishes from a process of its own: a
/// process's Zenoh shared memory stays in /dev/shm after it exits, until another Zenoh process
/// removes it, and the benchmark does so once both processes of a measurement are gone.
#[derive(Args, Debug, Clone)]
pub struct PubArgs {
    #[arg(long)]
    shm: bool,
    #[arg(long)]
    name: String,
    #[arg(long)]
    size: usize,
    #[arg(long)]
    messages: u64,
    #[arg(long)]
    period_ns: u64,
    /// The subscriber's Zenoh endpoint.
    #[arg(long)]
    locator: String,
}

impl PubArgs {
    fn to_args(&self) -> Vec<String> {
        let mut v = [
            "publish",
            "--name",
            &self.name,
            "--size",
            &self.size.to_string(),
            "--messages",
            &self.messages.to_string(),
            "--period-ns",
            &self.period_ns.to_string(),
            "--locator",
            &self.locator,
        ]
        .map(String::from)
        .to_vec();
        if self.shm {
            v.push("--shm".into());
        }
        v
    }
}

/// The line a Zenoh publisher process prints once it sent every block.
const SENT: &str = "SENT";

fn publisher_child_main(a: PubArgs) -> Result<()> {
    let p = PubParams {
        name: a.name,
        size: a.size,
        messages: a.messages,
        period_ns: a.period_ns,
    };
    let session = zen::publish(&p, &a.locator, a.shm)?;
    let mut out = std::io::stdout().lock();
    writeln!(out, "{SENT}").context("writing to the benchmark")?;
    out.flush().context("writing to the benchmark")?;
    drop(out);
    // Keep the session (and its shared memory) until the benchmark closes our stdin: the
    // subscriber has reported, or the benchmark is gone.
    let mut sink = Vec::new();
    let _ = std::io::Read::read_to_end(&mut std::io::stdin().lock(), &mut sink);
    drop(session);
    Ok(())
}

/// How the publisher sends one measurement.
pub struct PubParams {
    pub name: String,
    pub size: usize,
    pub messages: u64,
    /// 0: back to back.
    pub period_ns: u64,
}

/// The line a subscriber prints once it can receive (followed by what the publisher needs to
/// reach it, e.g. Zenoh's locator).
const READY: &str = "READY";
const RESULT: &str = "RESULT";

/// Set by the subscriber's stdin thread once the publisher closed its end: nothing more comes.
static PUBLISHER_DONE: AtomicBool = AtomicBool::new(false);

/// How long a subscriber still waits for blocks after the publisher finished.
pub const GRACE_NS: u64 = 1_000_000_000;

/// Send `p.messages` blocks with `send(seq)`, one per period (back to back when it is 0). Stops
/// with an error on SIGINT/SIGTERM, so that the caller kills its subscriber.
pub fn pace(p: &PubParams, mut send: impl FnMut(u64) -> Result<()>) -> Result<()> {
    let mut next = copilot_ipc::now_ns();
    for seq in 0..p.messages {
        if copilot_ipc::signals::shutdown_requested() {
            bail!("interrupted");
        }
        if p.period_ns > 0 {
            copilot_ipc::clock::sleep_until(next);
        }
        send(seq)?;
        next = stats::next_send(next, p.period_ns, copilot_ipc::now_ns());
    }
    Ok(())
}

pub fn publisher_done() -> bool {
    PUBLISHER_DONE.load(Ordering::Relaxed)
}

/// In the subscriber: tell the publisher we are ready.
pub fn announce_ready(info: &str) -> Result<()> {
    let mut out = std::io::stdout().lock();
    writeln!(out, "{READY} {info}").context("writing to the benchmark")?;
    out.flush().context("writing to the benchmark")
}

fn child_main(args: ChildArgs) -> Result<()> {
    // The publisher closes our stdin when it is done (or when it dies).
    std::thread::spawn(|| {
        let mut sink = Vec::new();
        let _ = std::io::Read::read_to_end(&mut std::io::stdin().lock(), &mut sink);
        PUBLISHER_DONE.store(true, Ordering::Relaxed);
    });
    let report = match args.transport {
        Transport::Iceoryx2 => iox::subscribe(&args)?,
        Transport::Uds => uds::subscribe(&args)?,
        Transport::Zenoh => zen::subscribe(&args, false)?,
        Transport::ZenohShm => zen::subscribe(&args, true)?,
    };
    let line = serde_json::to_string(&report)?;
    let mut out = std::io::stdout().lock();
    writeln!(out, "{RESULT} {line}").context("writing the report")?;
    out.flush().context("writing the report")
}

/// A subscriber process: killed and reaped when dropped before it finished.
struct ChildGuard {
    child: Option<Child>,
    stdin: Option<ChildStdin>,
    lines: mpsc::Receiver<String>,
}

impl ChildGuard {
    /// Start this binary with `args` (a hidden subcommand and its options).
    fn spawn(args: &[String]) -> Result<ChildGuard> {
        let exe = std::env::current_exe().context("locating the benchmark's own binary")?;
        let mut child = Command::new(exe)
            .args(args)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .with_context(|| format!("starting the child process {}", args.join(" ")))?;
        let stdin = child.stdin.take();
        let stdout = child.stdout.take();
        let mut guard = ChildGuard {
            child: Some(child),
            stdin,
            lines: mpsc::channel().1,
        };
        let stdout = stdout.ok_or_else(|| anyhow!("the subscriber has no stdout"))?;
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines() {
                let Ok(line) = line else { break };
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        guard.lines = rx;
        Ok(guard)
    }

    /// The rest of the next line that starts with `tag`, within `timeout`.
    fn expect(&self, tag: &str, timeout: Duration) -> Result<String> {
        let end = std::time::Instant::now() + timeout;
        loop {
            let left = end.saturating_duration_since(std::time::Instant::now());
            match self.lines.recv_timeout(left) {
                Ok(line) => {
                    if let Some(rest) = line.strip_prefix(tag) {
                        return Ok(rest.trim().to_string());
                    }
                    eprintln!("subscriber: {line}");
                }
                Err(mpsc::RecvTimeoutError::Timeout) => {
                    bail!("the subscriber printed no {tag} line within {timeout:?}")
                }
                Err(mpsc::RecvTimeoutError::Disconnected) => {
                    bail!("the subscriber exited before its {tag} line")
                }
            }
        }
    }

    /// Tell the subscriber nothing more comes (close its stdin).
    fn publisher_done(&mut self) {
        self.stdin.take();
    }

    /// Wait for the subscriber to exit; an error unless it succeeded.
    fn finish(mut self) -> Result<()> {
        self.stdin.take();
        if let Some(mut c) = self.child.take() {
            let st = c.wait().context("waiting for the subscriber")?;
            if !st.success() {
                bail!("the subscriber failed: {st}");
            }
        }
        Ok(())
    }
}

impl Drop for ChildGuard {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// One measured transport, size and mode.
#[derive(Debug, Clone, Serialize)]
struct Row {
    transport: Transport,
    /// `paced` (at --rate) or `unpaced` (back to back).
    mode: &'static str,
    size: usize,
    report: Report,
    p50_us: f64,
    p99_us: f64,
    p999_us: f64,
    max_us: f64,
    mb_per_s: f64,
}

fn measure(
    transport: Transport,
    size: usize,
    messages: u64,
    warmup: u64,
    period_ns: u64,
    (touch, receive): (Touch, Receive),
    tag: &str,
) -> Result<Report> {
    let name = format!("pb{}-{tag}-{}-{size}", std::process::id(), transport.name());
    let args = ChildArgs {
        transport,
        name: name.clone(),
        size,
        messages,
        warmup,
        touch,
        receive,
    };
    let report = run_pair(&args, period_ns);
    match transport {
        Transport::Uds => uds::cleanup(&name),
        // Zenoh leaves the shared memory of a process that exited in /dev/shm until some Zenoh
        // process cleans up (only segments whose owner is gone are removed).
        Transport::Zenoh | Transport::ZenohShm => zen::cleanup(),
        Transport::Iceoryx2 => {}
    }
    let report = report?;
    if report.bad > 0 {
        bail!(
            "{}: {} of {} payloads of {size} B read back wrong",
            transport.name(),
            report.bad,
            report.received
        );
    }
    Ok(report)
}

/// Start the subscriber of `args`, publish to it, collect its report. On any error the
/// subscriber is killed and reaped (the guard's drop).
fn run_pair(args: &ChildArgs, period_ns: u64) -> Result<Report> {
    let mut child = ChildGuard::spawn(&args.to_args())?;
    let info = child.expect(READY, Duration::from_secs(30))?;
    let p = PubParams {
        name: args.name.clone(),
        size: args.size,
        messages: args.messages,
        period_ns,
    };
    let zenoh_pub = |shm: bool| -> Result<Box<dyn std::any::Any>> {
        let pa = PubArgs {
            shm,
            name: p.name.clone(),
            size: p.size,
            messages: p.messages,
            period_ns,
            locator: info.clone(),
        };
        let publisher = ChildGuard::spawn(&pa.to_args())?;
        let budget = Duration::from_nanos(p.messages.saturating_mul(period_ns));
        publisher.expect(SENT, budget + Duration::from_secs(120))?;
        Ok(Box::new(publisher))
    };
    let publisher = match args.transport {
        Transport::Iceoryx2 => iox::publish(&p)?,
        Transport::Uds => uds::publish(&p)?,
        Transport::Zenoh => zenoh_pub(false)?,
        Transport::ZenohShm => zenoh_pub(true)?,
    };
    child.publisher_done();
    // Generous: a slow receiver may still be working through a backlog.
    let line = child.expect(RESULT, Duration::from_secs(120))?;
    let report: Report =
        serde_json::from_str(&line).with_context(|| format!("reading the report '{line}'"))?;
    child.finish()?;
    if let Ok(publisher) = publisher.downcast::<ChildGuard>() {
        publisher.finish()?;
    }
    Ok(report)
}

fn us(ns: u64) -> f64 {
    ns as f64 / 1000.0
}

fn row(transport: Transport, mode: &'static str, size: usize, report: Report) -> Row {
    Row {
        transport,
        mode,
        size,
        p50_us: us(report.p50_ns),
        p99_us: us(report.p99_ns),
        p999_us: us(report.p999_ns),
        max_us: us(report.max_ns),
        mb_per_s: report.mb_per_s(),
        report,
    }
}

fn p99_of(rows: &[Row], t: Transport, mode: &str, size: usize) -> Option<u64> {
    rows.iter()
        .find(|r| r.transport == t && r.mode == mode && r.size == size && r.report.recorded > 0)
        .map(|r| r.report.p99_ns)
}

#[derive(Serialize)]
struct SizeRatios {
    size: usize,
    uds_over_iceoryx2_p99: Option<f64>,
    zenoh_over_iceoryx2_p99: Option<f64>,
    zenoh_shm_over_iceoryx2_p99: Option<f64>,
}

#[derive(Serialize)]
struct Goals {
    /// iceoryx2 p99 at least 3x lower than UDS at every size >= 64 KiB.
    uds_3x_from_64k: Option<bool>,
    /// iceoryx2 p99 at least 5x lower than Zenoh (without SHM) at every size.
    zenoh_5x_every_size: Option<bool>,
    /// The same against Zenoh with its shared memory.
    zenoh_shm_5x_every_size: Option<bool>,
}

fn print_table(rows: &[Row], mode: &str) {
    println!(
        "{:>9} {:>10} {:>10} {:>10} {:>10} {:>10} {:>10} {:>6}",
        "size", "transport", "p50 us", "p99 us", "p99.9 us", "max us", "MB/s", "lost"
    );
    for r in rows.iter().filter(|r| r.mode == mode) {
        println!(
            "{:>9} {:>10} {:>10.1} {:>10.1} {:>10.1} {:>10.1} {:>10.1} {:>6}",
            stats::size_label(r.size),
            r.transport.name(),
            r.p50_us,
            r.p99_us,
            r.p999_us,
            r.max_us,
            r.mb_per_s,
            r.report.expected.saturating_sub(r.report.received)
        );
    }
}

fn fmt_ratio(r: Option<f64>) -> String {
    r.map_or_else(|| "-".to_string(), |r| format!("{r:.2}x"))
}

fn fmt_size(s: Option<usize>) -> String {
    s.map_or_else(|| "none".to_string(), stats::size_label)
}

fn fmt_goal(g: Option<bool>) -> &'static str {
    match g {
        Some(true) => "met",
        Some(false) => "NOT met",
        None => "not measured",
    }
}

fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_default()
}

fn bench_main(a: BenchArgs) -> Result<()> {
    copilot_ipc::init();
    let sizes = a.sizes.clone().unwrap_or_else(|| DEFAULT_SIZES.to_vec());
    let transports = a
        .transports
        .clone()
        .unwrap_or_else(|| ALL_TRANSPORTS.to_vec());
    if a.messages == 0 || a.large_messages == 0 {
        bail!("--messages and --large-messages must be at least 1");
    }
    if !(a.rate.is_finite() && a.rate > 0.0 && a.rate <= 1e6) {
        bail!("--rate must be in (0, 1e6] messages per second");
    }
    let period_ns = (1e9 / a.rate).round() as u64;
    let load_before = load_average();
    let mut modes: Vec<(&'static str, u64)> = vec![("paced", period_ns)];
    if !a.no_unpaced {
        modes.push(("unpaced", 0));
    }
    let started = std::time::Instant::now();
    let mut rows = Vec::new();
    for &(mode, period) in &modes {
        for &size in &sizes {
            let (messages, warmup) =
                stats::messages_for(size, a.messages, a.large_messages, a.warmup);
            for &t in &transports {
                eprintln!(
                    "== {mode} {} {} x {messages}",
                    t.name(),
                    stats::size_label(size)
                );
                let rep = measure(
                    t,
                    size,
                    messages,
                    warmup,
                    period,
                    (a.touch, a.receive),
                    &mode[..1],
                )
                .with_context(|| format!("{} {mode} at {size} B", t.name()))?;
                rows.push(row(t, mode, size, rep));
            }
        }
    }
    let wall_s = started.elapsed().as_secs_f64();

    let ratios: Vec<SizeRatios> = sizes
        .iter()
        .map(|&s| {
            let ice = p99_of(&rows, Transport::Iceoryx2, "paced", s);
            SizeRatios {
                size: s,
                uds_over_iceoryx2_p99: stats::ratio(p99_of(&rows, Transport::Uds, "paced", s), ice),
                zenoh_over_iceoryx2_p99: stats::ratio(
                    p99_of(&rows, Transport::Zenoh, "paced", s),
                    ice,
                ),
                zenoh_shm_over_iceoryx2_p99: stats::ratio(
                    p99_of(&rows, Transport::ZenohShm, "paced", s),
                    ice,
                ),
            }
        })
        .collect();
    let pairs = |t: Transport| -> Vec<(usize, u64, u64)> {
        sizes
            .iter()
            .filter_map(|&s| {
                Some((
                    s,
                    p99_of(&rows, Transport::Iceoryx2, "paced", s)?,
                    p99_of(&rows, t, "paced", s)?,
                ))
            })
            .collect()
    };
    let cross_uds: Crossover = stats::crossover(&pairs(Transport::Uds));
    let goals = Goals {
        uds_3x_from_64k: stats::goal_met(
            &ratios
                .iter()
                .map(|r| (r.size, r.uds_over_iceoryx2_p99))
                .collect::<Vec<_>>(),
            65536,
            3.0,
        ),
        zenoh_5x_every_size: stats::goal_met(
            &ratios
                .iter()
                .map(|r| (r.size, r.zenoh_over_iceoryx2_p99))
                .collect::<Vec<_>>(),
            0,
            5.0,
        ),
        zenoh_shm_5x_every_size: stats::goal_met(
            &ratios
                .iter()
                .map(|r| (r.size, r.zenoh_shm_over_iceoryx2_p99))
                .collect::<Vec<_>>(),
            0,
            5.0,
        ),
    };

    println!(
        "\none-way latency, paced at {} Hz (receive -> payload read and checked; subscribers {})",
        a.rate,
        match a.receive {
            Receive::Event => "sleep until woken",
            Receive::Spin => "spin (Zenoh: its own threads)",
        }
    );
    print_table(&rows, "paced");
    if !a.no_unpaced {
        println!("\nback to back (unpaced): throughput; latency includes queueing");
        print_table(&rows, "unpaced");
    }
    println!(
        "\n{:>9} {:>14} {:>16} {:>20}",
        "size", "UDS/iox2 p99", "Zenoh/iox2 p99", "Zenoh-SHM/iox2 p99"
    );
    for r in &ratios {
        println!(
            "{:>9} {:>14} {:>16} {:>20}",
            stats::size_label(r.size),
            fmt_ratio(r.uds_over_iceoryx2_p99),
            fmt_ratio(r.zenoh_over_iceoryx2_p99),
            fmt_ratio(r.zenoh_shm_over_iceoryx2_p99)
        );
    }
    println!(
        "\ncrossover (iceoryx2 p99 < UDS p99): first at {}, at every size from {}",
        fmt_size(cross_uds.first),
        fmt_size(cross_uds.from)
    );
    println!(
        "goal iceoryx2 p99 >= 3x lower than UDS at >= 64 KiB: {}",
        fmt_goal(goals.uds_3x_from_64k)
    );
    println!(
        "goal iceoryx2 p99 >= 5x lower than Zenoh at every size: {} (Zenoh-SHM: {})",
        fmt_goal(goals.zenoh_5x_every_size),
        fmt_goal(goals.zenoh_shm_5x_every_size)
    );
    println!(
        "load average before: {load_before}, after: {}; wall {wall_s:.1} s",
        load_average()
    );

    if let Some(path) = &a.json {
        let doc = serde_json::json!({
            "config": {
                "sizes": sizes,
                "transports": transports,
                "messages": a.messages,
                "large_messages": a.large_messages,
                "warmup_max": a.warmup,
                "rate_hz": a.rate,
                "unpaced": !a.no_unpaced,
                "touch": a.touch,
                "receive": a.receive,
                "header_bytes": std::mem::size_of::<copilot_protocol::eeg::EegBlockHeader>(),
            },
            "machine": {
                "cores": std::thread::available_parallelism().map(|n| n.get()).unwrap_or(0),
                "load_average_before": load_before,
                "load_average_after": load_average(),
            },
            "wall_s": wall_s,
            "rows": rows,
            "ratios_paced_p99": ratios,
            "crossover_iceoryx2_beats_uds_p99": cross_uds,
            "goals": goals,
        });
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        }
        let tmp = path.with_extension("json.tmp");
        std::fs::write(&tmp, serde_json::to_vec_pretty(&doc)?)
            .with_context(|| format!("writing {}", tmp.display()))?;
        std::fs::rename(&tmp, path).with_context(|| format!("writing {}", path.display()))?;
        println!("written: {}", path.display());
    }
    Ok(())
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    match cli.child {
        Some(ChildCmd::Subscribe(args)) => {
            copilot_ipc::init();
            child_main(args)
        }
        Some(ChildCmd::Publish(args)) => {
            copilot_ipc::init();
            publisher_child_main(args)
        }
        None => bench_main(cli.bench),
    }
}
