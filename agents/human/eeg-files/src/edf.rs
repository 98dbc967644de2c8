//! An EDF / EDF+ reader (Kemp et al. 1992, Kemp & Olivan 2003): ASCII header, int16 data
//! records, and the time-stamped annotation lists (TALs) of the "EDF Annotations" signal.
//! EDF+D (discontinuous) files are refused: their annotation times are not sample offsets.
//!
//! Written here rather than taken from the `edfplus` crate because that crate only opens
//! paths (no byte entry point for fuzzing) and is a single early release; the tests check
//! this reader against `edfplus` on the real EEGMMIDB files.

use super::{text, Bytes, IoError};
use std::path::Path;

const FORMAT: &str = "EDF";

#[derive(Debug, Clone, PartialEq)]
pub struct Signal {
    pub label: String,
    pub unit: String,
    pub phys_min: f64,
    pub phys_max: f64,
    pub dig_min: i32,
    pub dig_max: i32,
    /// Samples per data record.
    pub spr: usize,
    /// True for the "EDF Annotations" signal.
    pub annotation: bool,
}

impl Signal {
    /// Factor from the physical unit to microvolts, when the unit is a voltage.
    pub fn to_microvolts(&self) -> Option<f64> {
        match self.unit.trim() {
            "uV" | "µV" | "\u{3bc}V" => Some(1.0),
            "mV" => Some(1e3),
            "V" => Some(1e6),
            "nV" => Some(1e-3),
            _ => None,
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct Annotation {
    /// Seconds from the start of the recording.
    pub onset: f64,
    pub duration: Option<f64>,
    pub text: String,
}

#[derive(Debug, Clone)]
pub struct EdfFile<'a> {
    /// "EDF+C", or "" for plain EDF.
    pub kind: String,
    pub signals: Vec<Signal>,
    pub n_records: usize,
    /// Seconds per data record.
    pub record_duration: f64,
    pub annotations: Vec<Annotation>,
    data: &'a [u8],
    record_bytes: usize,
    offsets: Vec<usize>,
}

impl<'a> EdfFile<'a> {
    pub fn fs(&self, s: usize) -> Option<f64> {
        self.signals
            .get(s)
            .map(|sig| sig.spr as f64 / self.record_duration)
    }

    pub fn n_samples(&self, s: usize) -> usize {
        self.signals
            .get(s)
            .map(|sig| sig.spr.saturating_mul(self.n_records))
            .unwrap_or(0)
    }

    pub fn digital(&self, s: usize, i: usize) -> Option<i16> {
        let sig = self.signals.get(s)?;
        if sig.spr == 0 {
            return None;
        }
        let (r, k) = (i / sig.spr, i % sig.spr);
        if r >= self.n_records {
            return None;
        }
        let at = r
            .checked_mul(self.record_bytes)?
            .checked_add(*self.offsets.get(s)?)?
            .checked_add(k.checked_mul(2)?)?;
        Bytes::le(self.data).i16(at)
    }

    /// Calibrated value of sample `i` of signal `s`, in the signal's unit.
    pub fn physical(&self, s: usize, i: usize) -> Option<f64> {
        let sig = self.signals.get(s)?;
        let d = self.digital(s, i)? as f64;
        let (dmin, dmax) = (sig.dig_min as f64, sig.dig_max as f64);
        Some((d - dmin) * (sig.phys_max - sig.phys_min) / (dmax - dmin) + sig.phys_min)
    }
}

fn num<T: std::str::FromStr>(raw: &[u8], what: &str, src: &Path) -> Result<T, IoError> {
    let t = text(raw);
    t.parse().map_err(|_| IoError::Format {
        path: src.to_path_buf(),
        format: FORMAT,
        detail: format!("{what} is {t:?}, not a number"),
    })
}

/// Parses an EDF/EDF+ file held in memory; `src` names it in errors.
pub fn parse<'a>(bytes: &'a [u8], src: &Path) -> Result<EdfFile<'a>, IoError> {
    let fmt = |detail: String| IoError::Format {
        path: src.to_path_buf(),
        format: FORMAT,
        detail,
    };
    let trunc = |detail: String| IoError::Truncated {
        path: src.to_path_buf(),
        detail,
    };
    // What the file is comes first: a file that is not EDF at all is not a truncated one.
    const MAGIC: &[u8; 8] = b"0       ";
    let head = &bytes[..bytes.len().min(8)];
    if head.first().is_some_and(|b| !b.is_ascii_digit()) || bytes.is_empty() {
        return Err(fmt(format!(
            "not an EDF file: it begins with {:?}, an EDF or EDF+ file with \"0\" and 7 spaces (a GDF, BDF or MAT file has its own --dataset)",
            String::from_utf8_lossy(head)
        )));
    }
    if bytes.len() < 256 {
        if head != &MAGIC[..head.len()] {
            return Err(IoError::Version {
                path: src.to_path_buf(),
                format: FORMAT,
                found: text(head),
                accepted: "\"0\" (EDF and EDF+)",
            });
        }
        return Err(trunc(format!(
            "{} bytes; the header alone is 256",
            bytes.len()
        )));
    }
    if &bytes[..8] != MAGIC {
        return Err(IoError::Version {
            path: src.to_path_buf(),
            format: FORMAT,
            found: text(&bytes[..8]),
            accepted: "\"0\" (EDF and EDF+)",
        });
    }
    let reserved = text(&bytes[192..236]);
    let kind = if reserved.starts_with("EDF+D") {
        return Err(fmt(
            "EDF+D (discontinuous) recordings are not supported".into()
        ));
    } else if reserved.starts_with("EDF+C") {
        "EDF+C".to_string()
    } else {
        String::new()
    };
    let header_len: usize = num(&bytes[184..192], "header length", src)?;
    let n_records_raw: i64 = num(&bytes[236..244], "number of data records", src)?;
    let record_duration: f64 = num(&bytes[244..252], "record duration", src)?;
    let ns: usize = num(&bytes[252..256], "number of signals", src)?;
    if ns == 0 || ns > 4096 {
        return Err(fmt(format!("{ns} signals")));
    }
    if header_len != 256 * (ns + 1) {
        return Err(fmt(format!(
            "header length {header_len} does not match {ns} signals ({})",
            256 * (ns + 1)
        )));
    }
    if bytes.len() < header_len {
        return Err(trunc(format!(
            "the header needs {header_len} bytes, the file holds {}",
            bytes.len()
        )));
    }
    let is_plus = !kind.is_empty();
    if !(record_duration.is_finite() && record_duration >= 0.0) {
        return Err(fmt(format!("record duration {record_duration}")));
    }
    let h = 256usize;
    let f = |off: usize, len: usize, s: usize| {
        &bytes[h + off * ns + len * s..h + off * ns + len * (s + 1)]
    };
    let mut signals = Vec::with_capacity(ns);
    for s in 0..ns {
        let label = text(f(0, 16, s));
        let annotation = is_plus && label == "EDF Annotations";
        let name = format!("signal {} ({label})", s + 1);
        let sig = Signal {
            unit: text(f(96, 8, s)),
            phys_min: num(f(104, 8, s), &format!("{name} physical minimum"), src)?,
            phys_max: num(f(112, 8, s), &format!("{name} physical maximum"), src)?,
            dig_min: num(f(120, 8, s), &format!("{name} digital minimum"), src)?,
            dig_max: num(f(128, 8, s), &format!("{name} digital maximum"), src)?,
            spr: num(f(216, 8, s), &format!("{name} samples per record"), src)?,
            label,
            annotation,
        };
        if !annotation
            && (!sig.phys_min.is_finite()
                || !sig.phys_max.is_finite()
                || sig.phys_min == sig.phys_max
                || sig.dig_min >= sig.dig_max)
        {
            return Err(fmt(format!(
                "{name}: calibration physical [{}, {}] digital [{}, {}] is degenerate",
                sig.phys_min, sig.phys_max, sig.dig_min, sig.dig_max
            )));
        }
        if sig.spr > 1 << 24 {
            return Err(fmt(format!("{name}: {} samples per record", sig.spr)));
        }
        signals.push(sig);
    }
    if record_duration == 0.0 && signals.iter().any(|s| !s.annotation && s.spr > 0) {
        return Err(fmt("record duration 0 with signal samples".into()));
    }
    let mut offsets = Vec::with_capacity(ns);
    let mut record_bytes = 0usize;
    for s in &signals {
        offsets.push(record_bytes);
        record_bytes = s
            .spr
            .checked_mul(2)
            .and_then(|x| record_bytes.checked_add(x))
            .ok_or_else(|| {
                fmt(format!(
                    "the data record size overflows at signal {} ({} samples per record)",
                    s.label, s.spr
                ))
            })?;
    }
    let avail = bytes.len() - header_len;
    let n_records = if n_records_raw == -1 {
        avail.checked_div(record_bytes).unwrap_or(0)
    } else if n_records_raw < 0 {
        return Err(fmt(format!("number of data records {n_records_raw}")));
    } else {
        usize::try_from(n_records_raw).map_err(|_| fmt(format!("{n_records_raw} data records")))?
    };
    // Records that do not fill the data exactly are a truncated file, unless one signal's
    // samples per record is the odd one out and the others' value fills it: then that field is
    // corrupt, and "download it again" would not help.
    if n_records_raw != -1 && n_records.checked_mul(record_bytes) != Some(avail) {
        if let Some(detail) = corrupt_samples_per_record(&signals, n_records, avail, record_bytes) {
            return Err(fmt(detail));
        }
    }
    let data_len = n_records
        .checked_mul(record_bytes)
        .filter(|&l| l <= avail)
        .ok_or_else(|| {
            trunc(format!(
                "{n_records} records of {record_bytes} bytes need more than the {avail} bytes after the header"
            ))
        })?;
    let data = &bytes[header_len..header_len + data_len];

    let mut annotations = Vec::new();
    for (s, sig) in signals.iter().enumerate() {
        // An annotation signal without samples holds no TALs; skipping it also keeps a header
        // of 10^8 zero-byte records from looping 10^8 times over nothing.
        if !sig.annotation || sig.spr == 0 {
            continue;
        }
        for r in 0..n_records {
            // Inside `data` (n_records * record_bytes bytes), checked all the same.
            let raw = r
                .checked_mul(record_bytes)
                .and_then(|x| x.checked_add(offsets[s]))
                .and_then(|at| Some(at..at.checked_add(2 * sig.spr)?))
                .and_then(|range| data.get(range))
                .ok_or_else(|| {
                    trunc(format!(
                        "record {r} of the annotation signal {} is past the data",
                        s + 1
                    ))
                })?;
            parse_tals(raw, r, &mut annotations, src)?;
        }
    }
    Ok(EdfFile {
        kind,
        signals,
        n_records,
        record_duration,
        annotations,
        data,
        record_bytes,
        offsets,
    })
}

/// The samples-per-record field the data contradicts: a data signal whose value differs from
/// every other data signal's (all equal), where that value would make the `n_records` records
/// fill the `avail` bytes after the header exactly. `None`: no such single field.
fn corrupt_samples_per_record(
    signals: &[Signal],
    n_records: usize,
    avail: usize,
    record_bytes: usize,
) -> Option<String> {
    if n_records == 0 || !avail.is_multiple_of(n_records) {
        return None;
    }
    let actual = avail / n_records;
    let data: Vec<usize> = (0..signals.len())
        .filter(|&s| !signals[s].annotation)
        .collect();
    for &s in &data {
        let mut others = data.iter().filter(|&&o| o != s).map(|&o| signals[o].spr);
        let Some(common) = others.next() else {
            continue;
        };
        let spr = signals[s].spr;
        if spr == common || others.any(|v| v != common) {
            continue;
        }
        let fixed = record_bytes
            .checked_sub(spr.checked_mul(2)?)?
            .checked_add(common.checked_mul(2)?)?;
        if fixed == actual {
            return Some(format!(
                "signal {} ({}) samples per record is {spr}, every other signal's {common}: with {common} the {n_records} data records fill the file exactly, so this samples-per-record field is corrupt",
                s + 1,
                signals[s].label
            ));
        }
    }
    None
}

/// Parses the TALs of one record's annotation bytes, skipping the empty time-keeping
/// annotation that opens each record.
fn parse_tals(
    raw: &[u8],
    record: usize,
    out: &mut Vec<Annotation>,
    src: &Path,
) -> Result<(), IoError> {
    let bad = |detail: String| IoError::Format {
        path: src.to_path_buf(),
        format: "EDF+",
        detail: format!("record {record}: annotation {detail}"),
    };
    for tal in raw.split(|&b| b == 0).filter(|t| !t.is_empty()) {
        let mut parts = tal.split(|&b| b == 0x14);
        let head = parts.next().unwrap_or(&[]);
        let (onset_raw, dur_raw) = match head.iter().position(|&b| b == 0x15) {
            Some(p) => (&head[..p], Some(&head[p + 1..])),
            None => (head, None),
        };
        let onset_s = String::from_utf8_lossy(onset_raw);
        if !(onset_s.starts_with('+') || onset_s.starts_with('-')) {
            return Err(bad(format!("onset {onset_s:?} does not start with + or -")));
        }
        let onset: f64 = onset_s
            .parse()
            .ok()
            .filter(|v: &f64| v.is_finite())
            .ok_or_else(|| bad(format!("onset {onset_s:?} is not a number")))?;
        let duration = match dur_raw {
            Some(d) => {
                let ds = String::from_utf8_lossy(d);
                Some(
                    ds.parse::<f64>()
                        .ok()
                        .filter(|v| v.is_finite() && *v >= 0.0)
                        .ok_or_else(|| bad(format!("duration {ds:?} is not a number")))?,
                )
            }
            None => None,
        };
        for t in parts.filter(|t| !t.is_empty()) {
            out.push(Annotation {
                onset,
                duration,
                text: String::from_utf8_lossy(t).into_owned(),
            });
        }
    }
    Ok(())
}
