//! A GDF (General Data Format for biosignals) reader, versions 1.x and 2.x, as used by
//! BCI Competition IV: fixed header, per-channel headers, data records of any GDF integer or
//! float type (int16 in BCI IV 2a), and the event table (mode 1 and mode 3).
//!
//! Layout follows the GDF 2 specification (Schlögl 2006/2013) and matches MNE-Python's
//! `read_raw_gdf`: event positions are stored 1-based and returned here 0-based; the
//! event-table layout of versions below 1.94 is the 1.x one (rate as 3 bytes, count as u32).
//! Calibration: physical = (digital - digmin) * (physmax - physmin) / (digmax - digmin) + physmin.

use super::{text, Bytes, IoError};
use std::path::Path;

const FORMAT: &str = "GDF";

/// One channel's header.
#[derive(Debug, Clone, PartialEq)]
pub struct Channel {
    pub label: String,
    /// Physical dimension text ("uV" ...), empty when absent.
    pub unit: String,
    /// GDF 2 physical dimension code (4275 = uV, 4274 = mV, 4256 = V); 0 in GDF 1.
    pub unit_code: u16,
    pub phys_min: f64,
    pub phys_max: f64,
    pub dig_min: f64,
    pub dig_max: f64,
    /// Samples per data record.
    pub spr: usize,
    /// GDF data type code (3 = int16, 16 = float32, ...).
    pub gdf_type: u32,
}

impl Channel {
    /// Factor from this channel's physical unit to microvolts, when the unit is a voltage.
    pub fn to_microvolts(&self) -> Option<f64> {
        match self.unit_code {
            4275 => return Some(1.0),
            4274 => return Some(1e3),
            4256 => return Some(1e6),
            4276 => return Some(1e-3),
            _ => {}
        }
        match self.unit.trim() {
            "uV" | "µV" | "\u{3bc}V" | "microV" => Some(1.0),
            "mV" => Some(1e3),
            "V" => Some(1e6),
            "nV" => Some(1e-3),
            _ => None,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Event {
    /// 0-based sample position (at the event table's rate).
    pub pos: u64,
    pub typ: u16,
    /// Channel (0 = all); 0 for mode-1 tables.
    pub chn: u16,
    /// Duration in samples; 0 for mode-1 tables.
    pub dur: u32,
}

/// A parsed GDF file; the samples stay in the borrowed bytes and are decoded on access.
#[derive(Debug, Clone)]
pub struct GdfFile<'a> {
    /// Version text, e.g. "GDF 2.10".
    pub version: String,
    /// Version number, e.g. 2.10.
    pub version_number: f64,
    pub channels: Vec<Channel>,
    pub n_records: usize,
    /// Duration of one data record in seconds.
    pub record_duration: f64,
    pub events: Vec<Event>,
    /// Sampling rate of the event positions (0 when the file does not say).
    pub event_rate: f64,
    data: &'a [u8],
    record_bytes: usize,
    offsets: Vec<usize>,
}

fn type_size(t: u32) -> Option<usize> {
    match t {
        1 | 2 => Some(1),
        3 | 4 => Some(2),
        5 | 6 | 16 => Some(4),
        7 | 8 | 17 => Some(8),
        _ => None,
    }
}

impl<'a> GdfFile<'a> {
    /// Sampling rate of channel `c` in Hz.
    pub fn fs(&self, c: usize) -> Option<f64> {
        self.channels
            .get(c)
            .map(|ch| ch.spr as f64 / self.record_duration)
    }

    /// Samples of channel `c` in the whole recording.
    pub fn n_samples(&self, c: usize) -> usize {
        self.channels
            .get(c)
            .map(|ch| ch.spr.saturating_mul(self.n_records))
            .unwrap_or(0)
    }

    /// The raw (digital) value of sample `i` of channel `c`.
    pub fn digital(&self, c: usize, i: usize) -> Option<f64> {
        let ch = self.channels.get(c)?;
        if ch.spr == 0 {
            return None;
        }
        let (r, k) = (i / ch.spr, i % ch.spr);
        if r >= self.n_records {
            return None;
        }
        let sz = type_size(ch.gdf_type)?;
        let at = r
            .checked_mul(self.record_bytes)?
            .checked_add(*self.offsets.get(c)?)?
            .checked_add(k.checked_mul(sz)?)?;
        let b = Bytes::le(self.data);
        Some(match ch.gdf_type {
            1 => b.u8(at)? as i8 as f64,
            2 => b.u8(at)? as f64,
            3 => b.i16(at)? as f64,
            4 => b.u16(at)? as f64,
            5 => b.i32(at)? as f64,
            6 => b.u32(at)? as f64,
            7 => b.i64(at)? as f64,
            8 => b.u64(at)? as f64,
            16 => b.f32(at)? as f64,
            17 => b.f64(at)?,
            _ => return None,
        })
    }

    /// The calibrated (physical) value of sample `i` of channel `c`, in the channel's unit.
    pub fn physical(&self, c: usize, i: usize) -> Option<f64> {
        let ch = self.channels.get(c)?;
        let d = self.digital(c, i)?;
        Some(
            (d - ch.dig_min) * (ch.phys_max - ch.phys_min) / (ch.dig_max - ch.dig_min)
                + ch.phys_min,
        )
    }
}

/// The samples-per-record field the data contradicts: a channel whose value differs from every
/// other channel's (all equal), where that value would make the `n_records` records end where
/// `fits_at` says the data can end. `None`: no such single field.
fn corrupt_samples_per_record(
    channels: &[Channel],
    n_records: usize,
    record_bytes: usize,
    fits_at: impl Fn(usize) -> bool,
) -> Option<String> {
    for (c, ch) in channels.iter().enumerate() {
        let mut others = channels
            .iter()
            .enumerate()
            .filter(|(o, _)| *o != c)
            .map(|(_, o)| o.spr);
        let Some(common) = others.next() else {
            continue;
        };
        if ch.spr == common || others.any(|v| v != common) {
            continue;
        }
        let size = type_size(ch.gdf_type)?;
        let fixed = record_bytes
            .checked_sub(ch.spr.checked_mul(size)?)?
            .checked_add(common.checked_mul(size)?)?;
        if n_records.checked_mul(fixed).is_some_and(&fits_at) {
            return Some(format!(
                "channel {} ({}) samples per record is {}, every other channel's {common}: with {common} the {n_records} data records end where the file or its event table does, so this samples-per-record field is corrupt",
                c + 1,
                ch.label,
                ch.spr
            ));
        }
    }
    None
}

/// Parses a GDF file held in memory; `src` names it in errors.
pub fn parse<'a>(bytes: &'a [u8], src: &Path) -> Result<GdfFile<'a>, IoError> {
    let fmt = |detail: String| IoError::Format {
        path: src.to_path_buf(),
        format: FORMAT,
        detail,
    };
    let trunc = |detail: String| IoError::Truncated {
        path: src.to_path_buf(),
        detail,
    };
    if bytes.len() < 256 {
        if bytes.len() >= 3 && &bytes[..3] != b"GDF" {
            return Err(fmt("does not start with \"GDF\"".into()));
        }
        return Err(trunc(format!(
            "{} bytes; the fixed header alone is 256",
            bytes.len()
        )));
    }
    if &bytes[..3] != b"GDF" {
        return Err(fmt("does not start with \"GDF\"".into()));
    }
    let version = text(&bytes[..8]);
    let number: f64 = text(&bytes[4..8]).parse().map_err(|_| IoError::Version {
        path: src.to_path_buf(),
        format: FORMAT,
        found: version.clone(),
        accepted: "GDF 1.x and 2.x",
    })?;
    if !(1.0..3.0).contains(&number) {
        return Err(IoError::Version {
            path: src.to_path_buf(),
            format: FORMAT,
            found: version,
            accepted: "GDF 1.x and 2.x",
        });
    }
    let v1 = number < 1.9;
    let b = Bytes::le(bytes);
    let ns = if v1 {
        b.u32(252).unwrap_or(0) as usize
    } else {
        b.u16(252).unwrap_or(0) as usize
    };
    if ns == 0 || ns > 65535 {
        return Err(fmt(format!("number of channels is {ns}")));
    }
    let header_len = if v1 {
        let h = b.i64(184).unwrap_or(-1);
        if h < 0 {
            return Err(fmt(format!("header length {h}")));
        }
        h as u64
    } else {
        b.u16(184).unwrap_or(0) as u64 * 256
    };
    let min_header = 256 * (ns as u64 + 1);
    if header_len < min_header {
        return Err(fmt(format!(
            "header length {header_len} bytes is shorter than the {min_header} that {ns} channels need"
        )));
    }
    if header_len > bytes.len() as u64 {
        return Err(trunc(format!(
            "the header declares {header_len} bytes, the file holds {}",
            bytes.len()
        )));
    }
    let header_len = header_len as usize;
    let n_records_raw = b.i64(236).unwrap_or(0);
    let (num, den) = (b.u32(244).unwrap_or(0), b.u32(248).unwrap_or(0));
    if num == 0 || den == 0 {
        return Err(fmt(format!(
            "record duration {num}/{den} s is not positive"
        )));
    }
    let record_duration = num as f64 / den as f64;

    let h = 256usize;
    let mut channels = Vec::with_capacity(ns);
    for c in 0..ns {
        let field = |off: usize, len: usize| b.get(h + off * ns + len * c, len).unwrap_or(&[]);
        let label = text(field(0, 16));
        let ch = if v1 {
            Channel {
                label,
                unit: text(field(96, 8)),
                unit_code: 0,
                phys_min: b.f64(h + 104 * ns + 8 * c).unwrap_or(f64::NAN),
                phys_max: b.f64(h + 112 * ns + 8 * c).unwrap_or(f64::NAN),
                dig_min: b.i64(h + 120 * ns + 8 * c).unwrap_or(0) as f64,
                dig_max: b.i64(h + 128 * ns + 8 * c).unwrap_or(0) as f64,
                spr: b.u32(h + 216 * ns + 4 * c).unwrap_or(0) as usize,
                gdf_type: b.u32(h + 220 * ns + 4 * c).unwrap_or(0),
            }
        } else {
            Channel {
                label,
                unit: text(field(96, 6)),
                unit_code: b.u16(h + 102 * ns + 2 * c).unwrap_or(0),
                phys_min: b.f64(h + 104 * ns + 8 * c).unwrap_or(f64::NAN),
                phys_max: b.f64(h + 112 * ns + 8 * c).unwrap_or(f64::NAN),
                dig_min: b.f64(h + 120 * ns + 8 * c).unwrap_or(f64::NAN),
                dig_max: b.f64(h + 128 * ns + 8 * c).unwrap_or(f64::NAN),
                spr: b.u32(h + 216 * ns + 4 * c).unwrap_or(0) as usize,
                gdf_type: b.u32(h + 220 * ns + 4 * c).unwrap_or(0),
            }
        };
        let name = if ch.label.is_empty() {
            format!("#{}", c + 1)
        } else {
            ch.label.clone()
        };
        if type_size(ch.gdf_type).is_none() {
            return Err(fmt(format!(
                "channel {name}: unsupported GDF data type {}",
                ch.gdf_type
            )));
        }
        if !(ch.phys_min.is_finite()
            && ch.phys_max.is_finite()
            && ch.dig_min.is_finite()
            && ch.dig_max.is_finite())
            || ch.dig_max == ch.dig_min
            || ch.phys_max == ch.phys_min
        {
            return Err(fmt(format!(
                "channel {name}: calibration physical [{}, {}] digital [{}, {}] is degenerate",
                ch.phys_min, ch.phys_max, ch.dig_min, ch.dig_max
            )));
        }
        if ch.spr > 1 << 24 {
            return Err(fmt(format!(
                "channel {name}: {} samples per record",
                ch.spr
            )));
        }
        channels.push(ch);
    }

    let mut offsets = Vec::with_capacity(ns);
    let mut record_bytes = 0usize;
    for ch in &channels {
        offsets.push(record_bytes);
        record_bytes = ch
            .spr
            .checked_mul(type_size(ch.gdf_type).unwrap_or(0))
            .and_then(|x| record_bytes.checked_add(x))
            .ok_or_else(|| {
                fmt(format!(
                    "the data record size overflows at channel {} ({} samples per record)",
                    ch.label, ch.spr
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
    // Records that overrun the file, or end where no event table starts, are a truncated file
    // unless one channel's samples per record is the odd one out and the others' value makes the
    // data end at the file's end or at an event table: then that field is corrupt.
    let fits_at = |len: usize| {
        len == avail
            || (len < avail
                && bytes
                    .get(header_len + len)
                    .is_some_and(|m| matches!(m, 1 | 3)))
    };
    if n_records_raw != -1 && !n_records.checked_mul(record_bytes).is_some_and(fits_at) {
        if let Some(detail) =
            corrupt_samples_per_record(&channels, n_records, record_bytes, fits_at)
        {
            return Err(fmt(detail));
        }
    }
    let data_len = n_records
        .checked_mul(record_bytes)
        .filter(|&l| l <= avail)
        .ok_or_else(|| {
            trunc(format!(
                "{n_records} records of {record_bytes} bytes do not fit in the {avail} bytes after the header"
            ))
        })?;
    let data = &bytes[header_len..header_len + data_len];

    // Event table (optional: a file may end with the data).
    let et = header_len + data_len;
    let mut events = Vec::new();
    let mut event_rate = 0.0;
    if et < bytes.len() {
        let mode = b.u8(et).unwrap_or(0);
        if mode != 1 && mode != 3 {
            return Err(fmt(format!(
                "event table at byte {et} has mode {mode}; expected 1 or 3"
            )));
        }
        let (n, rate) = if number < 1.94 {
            let r = b
                .get(et + 1, 3)
                .ok_or_else(|| trunc("event table header cut off".into()))?;
            let rate = r[0] as u32 | (r[1] as u32) << 8 | (r[2] as u32) << 16;
            let n = b
                .u32(et + 4)
                .ok_or_else(|| trunc("event table header cut off".into()))?;
            (n as usize, rate as f64)
        } else {
            let r = b
                .get(et + 1, 3)
                .ok_or_else(|| trunc("event table header cut off".into()))?;
            let n = r[0] as u32 | (r[1] as u32) << 8 | (r[2] as u32) << 16;
            let rate = b
                .f32(et + 4)
                .ok_or_else(|| trunc("event table header cut off".into()))?;
            (n as usize, rate as f64)
        };
        let per = if mode == 3 { 12 } else { 6 };
        let remain = bytes.len() - et;
        let need = n.checked_mul(per).and_then(|x| x.checked_add(8));
        if need.is_none_or(|need| need > remain) {
            return Err(trunc(format!(
                "event table at byte {et} announces {n} events of {per} bytes, {remain} bytes remain"
            )));
        }
        if !rate.is_finite() || rate < 0.0 {
            return Err(fmt(format!("event table sampling rate {rate}")));
        }
        event_rate = rate;
        // Every offset below is inside the `need` bytes checked above.
        let p0 = et + 8;
        let t0 = p0 + 4 * n;
        let c0 = t0 + 2 * n;
        let d0 = c0 + 2 * n;
        events.reserve(n);
        for k in 0..n {
            let raw = b.u32(p0 + 4 * k).unwrap_or(0) as u64;
            let (chn, dur) = if mode == 3 {
                (
                    b.u16(c0 + 2 * k).unwrap_or(0),
                    b.u32(d0 + 4 * k).unwrap_or(0),
                )
            } else {
                (0, 0)
            };
            events.push(Event {
                pos: raw.saturating_sub(1),
                typ: b.u16(t0 + 2 * k).unwrap_or(0),
                chn,
                dur,
            });
        }
    }

    Ok(GdfFile {
        version,
        version_number: number,
        channels,
        n_records,
        record_duration,
        events,
        event_rate,
        data,
        record_bytes,
        offsets,
    })
}
