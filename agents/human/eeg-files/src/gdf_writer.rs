//! A GDF writer for tests and fixtures (GDF 1.25 or 2.10, int16 or float32 channels, mode-3
//! event table). The tests check its files against MNE-Python's reader, so the reader in
//! [`super::gdf`] is verified against an independent implementation.

/// Samples of one channel, in digital units.
#[derive(Debug, Clone, PartialEq)]
pub enum Samples {
    I16(Vec<i16>),
    F32(Vec<f32>),
}

impl Samples {
    pub fn len(&self) -> usize {
        match self {
            Samples::I16(v) => v.len(),
            Samples::F32(v) => v.len(),
        }
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct WChannel {
    pub label: String,
    /// "uV" (GDF 2 code 4275) or anything else (code 0).
    pub unit: String,
    pub phys_min: f64,
    pub phys_max: f64,
    pub dig_min: f64,
    pub dig_max: f64,
    pub samples: Samples,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WEvent {
    /// 0-based sample position (written 1-based, as GDF stores it).
    pub pos: u32,
    pub typ: u16,
    pub chn: u16,
    pub dur: u32,
}

#[derive(Debug, Clone, PartialEq)]
pub struct GdfSpec {
    /// true: GDF 1.25; false: GDF 2.10.
    pub v1: bool,
    /// Sampling rate (integer Hz).
    pub fs: u32,
    /// Samples per record; every channel's length must be a multiple of it.
    pub spr: u32,
    pub channels: Vec<WChannel>,
    pub events: Vec<WEvent>,
}

/// Why a spec cannot be written.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("cannot write GDF: {0}")]
pub struct WriteError(pub String);

fn field(out: &mut Vec<u8>, s: &str, len: usize) {
    let mut b: Vec<u8> = s.bytes().take(len).collect();
    b.resize(len, b' ');
    out.extend_from_slice(&b);
}

/// The bytes of a GDF file for `spec`.
pub fn write(spec: &GdfSpec) -> Result<Vec<u8>, WriteError> {
    let ns = spec.channels.len();
    if ns == 0 || spec.spr == 0 || spec.fs == 0 {
        return Err(WriteError("need channels, spr > 0 and fs > 0".into()));
    }
    let n = spec.channels[0].samples.len();
    if spec.channels.iter().any(|c| c.samples.len() != n) || !n.is_multiple_of(spec.spr as usize) {
        return Err(WriteError(format!(
            "every channel needs the same length, a multiple of spr = {}",
            spec.spr
        )));
    }
    let spr = spec.spr as usize;
    let n_records = n / spr;
    let mut out = Vec::new();
    // Fixed header.
    if spec.v1 {
        field(&mut out, "GDF 1.25", 8);
        field(&mut out, "X copilot", 80);
        field(&mut out, "copilot test recording", 80);
        field(&mut out, "2024010112000000", 16);
        out.extend_from_slice(&(256 * (ns as i64 + 1)).to_le_bytes());
        out.extend_from_slice(&[0u8; 24]); // equipment, lab, technician
        out.extend_from_slice(&[0u8; 20]); // reserved
        out.extend_from_slice(&(n_records as i64).to_le_bytes());
        out.extend_from_slice(&spec.spr.to_le_bytes());
        out.extend_from_slice(&spec.fs.to_le_bytes());
        out.extend_from_slice(&(ns as u32).to_le_bytes());
    } else {
        field(&mut out, "GDF 2.10", 8);
        field(&mut out, "X copilot", 66);
        out.extend_from_slice(&[0u8; 10]); // reserved
        out.extend_from_slice(&[0u8; 4]); // smoking.., weight, height, gender..
        field(&mut out, "copilot test recording", 64);
        out.extend_from_slice(&[0u8; 16]); // location
        out.extend_from_slice(&0u64.to_le_bytes()); // start date: unknown
        out.extend_from_slice(&0u64.to_le_bytes()); // birthday
        out.extend_from_slice(&((ns as u16) + 1).to_le_bytes());
        out.extend_from_slice(&[0u8; 6]); // patient classification
        out.extend_from_slice(&[0u8; 8]); // equipment
        out.extend_from_slice(&[0u8; 6]); // ip
        out.extend_from_slice(&[0u8; 6]); // head size
        out.extend_from_slice(&[0u8; 24]); // ref, ground positions
        out.extend_from_slice(&(n_records as i64).to_le_bytes());
        out.extend_from_slice(&spec.spr.to_le_bytes());
        out.extend_from_slice(&spec.fs.to_le_bytes());
        out.extend_from_slice(&(ns as u16).to_le_bytes());
        out.extend_from_slice(&[0u8; 2]);
    }
    debug_assert_eq!(out.len(), 256);
    let chs = &spec.channels;
    for c in chs {
        field(&mut out, &c.label, 16);
    }
    for _ in chs {
        field(&mut out, "", 80);
    }
    for c in chs {
        field(&mut out, &c.unit, if spec.v1 { 8 } else { 6 });
    }
    if !spec.v1 {
        for c in chs {
            let code: u16 = if c.unit == "uV" { 4275 } else { 0 };
            out.extend_from_slice(&code.to_le_bytes());
        }
    }
    for c in chs {
        out.extend_from_slice(&c.phys_min.to_le_bytes());
    }
    for c in chs {
        out.extend_from_slice(&c.phys_max.to_le_bytes());
    }
    if spec.v1 {
        for c in chs {
            out.extend_from_slice(&(c.dig_min as i64).to_le_bytes());
        }
        for c in chs {
            out.extend_from_slice(&(c.dig_max as i64).to_le_bytes());
        }
        for _ in chs {
            field(&mut out, "", 80);
        }
    } else {
        for c in chs {
            out.extend_from_slice(&c.dig_min.to_le_bytes());
        }
        for c in chs {
            out.extend_from_slice(&c.dig_max.to_le_bytes());
        }
        for _ in chs {
            field(&mut out, "", 68);
        }
        for _ in 0..3 {
            for _ in chs {
                out.extend_from_slice(&0f32.to_le_bytes()); // lowpass, highpass, notch
            }
        }
    }
    for _ in chs {
        out.extend_from_slice(&spec.spr.to_le_bytes());
    }
    for c in chs {
        let t: u32 = match c.samples {
            Samples::I16(_) => 3,
            Samples::F32(_) => 16,
        };
        out.extend_from_slice(&t.to_le_bytes());
    }
    if spec.v1 {
        out.extend(std::iter::repeat_n(0u8, 32 * ns));
    } else {
        out.extend(std::iter::repeat_n(0u8, 32 * ns)); // xyz + impedance/reserved
    }
    debug_assert_eq!(out.len(), 256 * (ns + 1));
    for r in 0..n_records {
        for c in chs {
            let range = r * spr..(r + 1) * spr;
            match &c.samples {
                Samples::I16(v) => v[range]
                    .iter()
                    .for_each(|x| out.extend_from_slice(&x.to_le_bytes())),
                Samples::F32(v) => v[range]
                    .iter()
                    .for_each(|x| out.extend_from_slice(&x.to_le_bytes())),
            }
        }
    }
    // Event table, mode 3.
    let ne = spec.events.len() as u32;
    out.push(3);
    if spec.v1 {
        out.extend_from_slice(&spec.fs.to_le_bytes()[..3]);
        out.extend_from_slice(&ne.to_le_bytes());
    } else {
        out.extend_from_slice(&ne.to_le_bytes()[..3]);
        out.extend_from_slice(&(spec.fs as f32).to_le_bytes());
    }
    for e in &spec.events {
        out.extend_from_slice(&(e.pos + 1).to_le_bytes());
    }
    for e in &spec.events {
        out.extend_from_slice(&e.typ.to_le_bytes());
    }
    for e in &spec.events {
        out.extend_from_slice(&e.chn.to_le_bytes());
    }
    for e in &spec.events {
        out.extend_from_slice(&e.dur.to_le_bytes());
    }
    Ok(out)
}
