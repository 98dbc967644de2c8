//! The pure part of the benchmark: sizes, the payload pattern and its check, the latency
//! recorder and its summary, ratios, the crossover and the goals.

use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};

/// Parse a payload size: a byte count with an optional `B`, `K`/`KiB`, `M`/`MiB` suffix
/// (binary units), e.g. `256`, `4KiB`, `160k`, `4MiB`. The size must be a non-zero multiple of
/// 4 (a whole number of f32 values).
pub fn parse_size(s: &str) -> Result<usize, String> {
    let t = s.trim();
    let lower = t.to_ascii_lowercase();
    let (digits, mult) = if let Some(d) = lower
        .strip_suffix("mib")
        .or_else(|| lower.strip_suffix('m'))
    {
        (d, 1usize << 20)
    } else if let Some(d) = lower
        .strip_suffix("kib")
        .or_else(|| lower.strip_suffix('k'))
    {
        (d, 1usize << 10)
    } else {
        (lower.strip_suffix('b').unwrap_or(&lower), 1)
    };
    let n: usize = digits
        .trim()
        .parse()
        .map_err(|_| format!("'{t}' is not a size (e.g. 256, 4KiB, 160k, 4MiB)"))?;
    let bytes = n
        .checked_mul(mult)
        .ok_or_else(|| format!("'{t}' is too large"))?;
    if bytes == 0 || !bytes.is_multiple_of(4) {
        return Err(format!(
            "'{t}' = {bytes} B: a size must be a non-zero multiple of 4 bytes (f32 values)"
        ));
    }
    if bytes > 1 << 30 {
        return Err(format!("'{t}' = {bytes} B: at most 1 GiB"));
    }
    Ok(bytes)
}

/// A size for the table: `256 B`, `4 KiB`, `160 KiB`, `4 MiB`, or plain bytes.
pub fn size_label(bytes: usize) -> String {
    if bytes >= 1 << 20 && bytes.is_multiple_of(1 << 20) {
        format!("{} MiB", bytes >> 20)
    } else if bytes >= 1 << 10 && bytes.is_multiple_of(1 << 10) {
        format!("{} KiB", bytes >> 10)
    } else {
        format!("{bytes} B")
    }
}

/// Value `i` of block `seq`: exact in f32 (below 2^24), different in every position and block.
pub fn pattern(seq: u64, i: usize) -> f32 {
    ((seq as u32).wrapping_add(i as u32) & 0x00ff_ffff) as f32
}

/// How much of a received payload the subscriber reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Touch {
    /// The first and last value and one value per 4 KiB page (every page is touched).
    Page,
    /// Every value (a decoder's full read).
    All,
}

/// How the subscriber waits for the next payload.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Receive {
    /// Sleep until woken (iceoryx2: the block listener on a WaitSet; the socket: a blocking
    /// read), as every role process does.
    Event,
    /// Poll without sleeping (iceoryx2: the subscriber; the socket: non-blocking reads). Takes a
    /// core; Zenoh delivers from its own runtime threads either way.
    Spin,
}

impl Receive {
    pub fn name(self) -> &'static str {
        match self {
            Receive::Event => "event",
            Receive::Spin => "spin",
        }
    }
}

/// Values per 4 KiB page.
const PAGE_VALUES: usize = 1024;

/// What a subscriber read of one payload: `ok` when the first and last value are those the
/// publisher wrote for `seq`; `sum` keeps the reads from being optimised away.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Touched {
    pub ok: bool,
    pub sum: f32,
}

fn touched(seq: u64, n: usize, first: f32, last: f32, sum: f32) -> Touched {
    let ok = n > 0 && first == pattern(seq, 0) && last == pattern(seq, n - 1);
    Touched {
        ok,
        sum: std::hint::black_box(sum),
    }
}

/// Read a payload of f32 values where it lies (the iceoryx2 slice).
pub fn touch_values(seq: u64, v: &[f32], touch: Touch) -> Touched {
    let (Some(&first), Some(&last)) = (v.first(), v.last()) else {
        return touched(seq, 0, 0.0, 0.0, 0.0);
    };
    let sum = match touch {
        Touch::Page => v.iter().step_by(PAGE_VALUES).sum::<f32>() + last,
        Touch::All => v.iter().sum(),
    };
    touched(seq, v.len(), first, last, sum)
}

fn value_at(b: &[u8], i: usize) -> f32 {
    let mut w = [0u8; 4];
    w.copy_from_slice(&b[4 * i..4 * i + 4]);
    f32::from_ne_bytes(w)
}

/// Read a payload of f32 values given as bytes (the socket's and Zenoh's buffers; no alignment
/// is assumed). A trailing partial value makes the payload fail its check.
pub fn touch_bytes(seq: u64, b: &[u8], touch: Touch) -> Touched {
    let n = b.len() / 4;
    if n == 0 || !b.len().is_multiple_of(4) {
        return touched(seq, 0, 0.0, 0.0, 0.0);
    }
    let first = value_at(b, 0);
    let last = value_at(b, n - 1);
    let sum = match touch {
        Touch::Page => {
            (0..n)
                .step_by(PAGE_VALUES)
                .map(|i| value_at(b, i))
                .sum::<f32>()
                + last
        }
        Touch::All => b
            .chunks_exact(4)
            .map(|c| f32::from_ne_bytes([c[0], c[1], c[2], c[3]]))
            .sum(),
    };
    touched(seq, n, first, last, sum)
}

/// Write block `seq` into `dst` as bytes (native endian), every value.
pub fn fill_bytes(dst: &mut [u8], seq: u64) {
    for (i, c) in dst.chunks_exact_mut(4).enumerate() {
        c.copy_from_slice(&pattern(seq, i).to_ne_bytes());
    }
}

/// Latencies one subscriber recorded, and what it received.
pub struct Recorder {
    hist: Histogram<u64>,
    warmup: u64,
    pub received: u64,
    pub bad: u64,
    /// Payloads Zenoh handed over in pieces, which the subscriber had to copy together.
    pub copies: u64,
    /// Payloads that arrived as a shared-memory buffer (Zenoh).
    pub shm: u64,
    bytes: u64,
    first_sent_ns: Option<u64>,
    last_recv_ns: u64,
}

/// Highest latency the histogram holds (60 s); longer ones are clamped to it.
const MAX_LATENCY_NS: u64 = 60_000_000_000;

impl Recorder {
    pub fn new(warmup: u64) -> Result<Recorder, String> {
        let hist = Histogram::new_with_bounds(1, MAX_LATENCY_NS, 3)
            .map_err(|e| format!("creating a histogram: {e}"))?;
        Ok(Recorder {
            hist,
            warmup,
            received: 0,
            bad: 0,
            copies: 0,
            shm: 0,
            bytes: 0,
            first_sent_ns: None,
            last_recv_ns: 0,
        })
    }

    /// One payload of `bytes` bytes, block `seq`, stamped `sent_ns`, read and checked by
    /// `recv_ns`. Blocks before `warmup` count as received but are not recorded.
    pub fn record(&mut self, seq: u64, sent_ns: u64, recv_ns: u64, t: Touched, bytes: usize) {
        self.received += 1;
        if !t.ok {
            self.bad += 1;
        }
        if seq < self.warmup {
            return;
        }
        self.first_sent_ns.get_or_insert(sent_ns);
        self.last_recv_ns = self.last_recv_ns.max(recv_ns);
        self.bytes += bytes as u64;
        let lat = recv_ns.saturating_sub(sent_ns).clamp(1, MAX_LATENCY_NS);
        // In bounds by the clamp: cannot fail.
        let _ = self.hist.record(lat);
    }

    pub fn report(&self, expected: u64) -> Report {
        let h = &self.hist;
        let n = h.len();
        let q = |p: f64| if n == 0 { 0 } else { h.value_at_quantile(p) };
        let elapsed_ns = self
            .first_sent_ns
            .map_or(0, |f| self.last_recv_ns.saturating_sub(f));
        Report {
            expected,
            received: self.received,
            recorded: n,
            bad: self.bad,
            copies: self.copies,
            shm: self.shm,
            min_ns: if n == 0 { 0 } else { h.min() },
            p50_ns: q(0.5),
            p99_ns: q(0.99),
            p999_ns: q(0.999),
            max_ns: if n == 0 { 0 } else { h.max() },
            mean_ns: if n == 0 { 0.0 } else { h.mean() },
            bytes: self.bytes,
            elapsed_ns,
        }
    }
}

/// What a subscriber process hands back (one JSON line).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Report {
    /// Blocks the publisher was asked to send (warm-up included).
    pub expected: u64,
    pub received: u64,
    /// Latencies recorded (received blocks after the warm-up).
    pub recorded: u64,
    /// Payloads whose first or last value was not the one written.
    pub bad: u64,
    pub copies: u64,
    pub shm: u64,
    pub min_ns: u64,
    pub p50_ns: u64,
    pub p99_ns: u64,
    pub p999_ns: u64,
    pub max_ns: u64,
    pub mean_ns: f64,
    /// Payload bytes of the recorded blocks.
    pub bytes: u64,
    /// From the first recorded block's stamp to the last one's receipt.
    pub elapsed_ns: u64,
}

impl Report {
    /// Payload megabytes (10^6 B) delivered per second.
    pub fn mb_per_s(&self) -> f64 {
        throughput_mb_s(self.bytes, self.elapsed_ns)
    }
}

/// `bytes` over `elapsed_ns`, in MB/s (10^6 bytes); 0 when nothing elapsed.
pub fn throughput_mb_s(bytes: u64, elapsed_ns: u64) -> f64 {
    if elapsed_ns == 0 {
        0.0
    } else {
        bytes as f64 * 1e3 / elapsed_ns as f64
    }
}

/// `other / base`, when both are measured and `base` is not zero.
pub fn ratio(other: Option<u64>, base: Option<u64>) -> Option<f64> {
    match (other, base) {
        (Some(o), Some(b)) if b > 0 => Some(o as f64 / b as f64),
        _ => None,
    }
}

/// Where iceoryx2 starts to beat another transport: over `(size, iceoryx2 p99, other p99)`
/// in ascending size, `first` is the smallest size at which iceoryx2's p99 is strictly lower,
/// `from` the smallest size from which it is lower at every larger measured size too.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Crossover {
    pub first: Option<usize>,
    pub from: Option<usize>,
}

pub fn crossover(rows: &[(usize, u64, u64)]) -> Crossover {
    let mut sorted = rows.to_vec();
    sorted.sort_by_key(|r| r.0);
    let beats = |r: &(usize, u64, u64)| r.1 < r.2;
    let first = sorted.iter().find(|r| beats(r)).map(|r| r.0);
    let mut from = None;
    for r in sorted.iter().rev() {
        if beats(r) {
            from = Some(r.0);
        } else {
            break;
        }
    }
    Crossover { first, from }
}

/// A goal over the sizes it applies to: met when every such size has a ratio of at least
/// `factor`; `None` when no size it applies to was measured.
pub fn goal_met(ratios: &[(usize, Option<f64>)], min_size: usize, factor: f64) -> Option<bool> {
    let applicable: Vec<Option<f64>> = ratios
        .iter()
        .filter(|(s, _)| *s >= min_size)
        .map(|(_, r)| *r)
        .collect();
    if applicable.is_empty() || applicable.iter().any(Option::is_none) {
        return None;
    }
    Some(applicable.iter().all(|r| r.is_some_and(|r| r >= factor)))
}

/// Messages to send at `size`: `large` for payloads of 1 MiB and more (each costs milliseconds
/// at the receiver), `normal` otherwise; the warm-up is a tenth of them, at most `warmup`.
pub fn messages_for(size: usize, normal: u64, large: u64, warmup: u64) -> (u64, u64) {
    let n = if size >= 1 << 20 { large } else { normal };
    (n, (n / 10).min(warmup))
}

/// The publisher's next send time: one period after the previous one, but never in the past
/// (a publisher that fell behind does not burst to catch up).
pub fn next_send(prev_ns: u64, period_ns: u64, now_ns: u64) -> u64 {
    prev_ns.saturating_add(period_ns).max(now_ns)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_parse_in_binary_units_and_reject_partial_values() {
        assert_eq!(parse_size("256"), Ok(256));
        assert_eq!(parse_size("256B"), Ok(256));
        assert_eq!(parse_size("4KiB"), Ok(4096));
        assert_eq!(parse_size("160k"), Ok(163_840));
        assert_eq!(parse_size("4MiB"), Ok(4 << 20));
        assert!(parse_size("0").is_err());
        assert!(parse_size("6").is_err());
        assert!(parse_size("4GiB").is_err());
        assert!(parse_size("lots").is_err());
        assert_eq!(size_label(163_840), "160 KiB");
        assert_eq!(size_label(4 << 20), "4 MiB");
        assert_eq!(size_label(260), "260 B");
    }

    #[test]
    fn a_payload_reads_back_as_written_and_a_wrong_block_fails() {
        let mut b = vec![0u8; 163_840];
        fill_bytes(&mut b, 7);
        for touch in [Touch::Page, Touch::All] {
            assert!(touch_bytes(7, &b, touch).ok);
            assert!(!touch_bytes(8, &b, touch).ok);
        }
        let v: Vec<f32> = (0..b.len() / 4).map(|i| pattern(7, i)).collect();
        assert!(touch_values(7, &v, Touch::All).ok);
        assert_eq!(
            touch_values(7, &v, Touch::All).sum,
            touch_bytes(7, &b, Touch::All).sum
        );
        assert_eq!(
            touch_values(7, &v, Touch::Page).sum,
            touch_bytes(7, &b, Touch::Page).sum
        );
        // A payload that lost its first value starts on another one.
        assert!(!touch_bytes(7, &b[4..], Touch::Page).ok);
        assert!(!touch_values(7, &v[1..], Touch::All).ok);
        assert!(!touch_bytes(7, &b[..b.len() - 1], Touch::Page).ok);
        assert!(!touch_values(7, &[], Touch::Page).ok);
    }

    #[test]
    fn percentiles_skip_the_warm_up_and_throughput_is_bytes_over_elapsed() {
        let mut r = Recorder::new(2).unwrap();
        let ok = Touched { ok: true, sum: 0.0 };
        // Warm-up: slow, not recorded.
        r.record(0, 0, 5_000_000, ok, 1000);
        r.record(1, 0, 5_000_000, ok, 1000);
        // 100 blocks of 1..=100 us, sent 1 ms apart.
        for i in 0..100u64 {
            let sent = 10_000_000 + i * 1_000_000;
            r.record(2 + i, sent, sent + (i + 1) * 1000, ok, 1000);
        }
        r.record(
            102,
            0,
            1,
            Touched {
                ok: false,
                sum: 0.0,
            },
            1000,
        );
        let rep = r.report(110);
        assert_eq!(rep.received, 103);
        assert_eq!(rep.recorded, 101);
        assert_eq!(rep.bad, 1);
        // 101 values: 1 ns and 1..=100 us; the median is 50 us (3 significant digits).
        assert!((49_900..=50_100).contains(&rep.p50_ns), "{}", rep.p50_ns);
        assert!((99_000..=100_100).contains(&rep.p99_ns), "{}", rep.p99_ns);
        assert!(rep.max_ns >= 100_000 && rep.max_ns <= 100_100);
        // 101 recorded blocks of 1000 B; the first recorded stamp is 10 ms, the last receipt
        // 10 ms + 99 ms + 100 us (the bad block's early stamp comes after the first one).
        assert_eq!(rep.elapsed_ns, 99_100_000);
        assert!((rep.mb_per_s() - 101_000.0 * 1e3 / 99_100_000.0).abs() < 1e-9);
        assert_eq!(throughput_mb_s(1_000_000, 1_000_000_000), 1.0);
        assert_eq!(throughput_mb_s(5, 0), 0.0);
    }

    #[test]
    fn ratios_and_crossover() {
        assert_eq!(ratio(Some(30), Some(10)), Some(3.0));
        assert_eq!(ratio(Some(30), Some(0)), None);
        assert_eq!(ratio(None, Some(10)), None);
        // iceoryx2 loses at 256 B, wins at 1 KiB, loses at 4 KiB, wins from 16 KiB on.
        let rows = [
            (16384, 20, 40),
            (256, 30, 10),
            (1024, 20, 25),
            (4096, 30, 29),
            (65536, 20, 80),
        ];
        assert_eq!(
            crossover(&rows),
            Crossover {
                first: Some(1024),
                from: Some(16384)
            }
        );
        assert_eq!(
            crossover(&[(256, 10, 10), (1024, 11, 10)]),
            Crossover {
                first: None,
                from: None
            }
        );
        // Losing at the largest size means there is no size from which it always wins.
        assert_eq!(crossover(&[(256, 5, 10), (1024, 11, 10)]).from, None);
    }

    #[test]
    fn goals_hold_only_when_every_applicable_size_meets_the_factor() {
        let r = [(256, Some(1.5)), (65536, Some(3.2)), (163_840, Some(3.0))];
        assert_eq!(goal_met(&r, 65536, 3.0), Some(true));
        assert_eq!(goal_met(&r, 0, 3.0), Some(false));
        assert_eq!(goal_met(&r, 1 << 20, 3.0), None);
        assert_eq!(goal_met(&[(65536, None)], 65536, 3.0), None);
    }

    #[test]
    fn message_counts_and_pacing() {
        assert_eq!(messages_for(256, 2000, 200, 100), (2000, 100));
        assert_eq!(messages_for(4 << 20, 2000, 200, 100), (200, 20));
        assert_eq!(next_send(1000, 500, 1200), 1500);
        assert_eq!(next_send(1000, 500, 9000), 9000);
    }
}
