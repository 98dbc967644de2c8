//! A small EDF+C writer for tests and fuzz seeds: int16 signals plus one annotation signal.

use super::edf::Annotation;

#[derive(Debug, Clone, PartialEq)]
pub struct EdfSignal {
    pub label: String,
    pub unit: String,
    pub phys_min: f64,
    pub phys_max: f64,
    pub dig_min: i32,
    pub dig_max: i32,
    pub samples: Vec<i16>,
}

fn field(out: &mut Vec<u8>, s: &str, len: usize) {
    let mut b: Vec<u8> = s.bytes().take(len).collect();
    b.resize(len, b' ');
    out.extend_from_slice(&b);
}

/// Bytes of an EDF+C file with 1-s records at `fs` Hz (every signal `fs` samples per record;
/// lengths must be a multiple of `fs`). Annotations go in the first record's TAL block, which
/// is sized to hold them.
pub fn write(fs: usize, signals: &[EdfSignal], annotations: &[Annotation]) -> Vec<u8> {
    let n = signals.first().map(|s| s.samples.len()).unwrap_or(0);
    let n_records = n.checked_div(fs).unwrap_or(0);
    let mut tals: Vec<Vec<u8>> = (0..n_records.max(1))
        .map(|r| format!("+{r}\x14\x14\0").into_bytes())
        .collect();
    for a in annotations {
        let mut t = format!("+{}", a.onset);
        if let Some(d) = a.duration {
            t.push_str(&format!("\x15{d}"));
        }
        t.push_str(&format!("\x14{}\x14\0", a.text));
        tals[0].extend_from_slice(t.as_bytes());
    }
    let ann_spr = tals.iter().map(|t| t.len().div_ceil(2)).max().unwrap_or(1);
    let ns = signals.len() + 1;
    let mut out = Vec::new();
    field(&mut out, "0", 8);
    field(&mut out, "X X X X", 80);
    field(&mut out, "Startdate X X X X", 80);
    field(&mut out, "01.01.24", 8);
    field(&mut out, "12.00.00", 8);
    field(&mut out, &(256 * (ns + 1)).to_string(), 8);
    field(&mut out, "EDF+C", 44);
    field(&mut out, &n_records.to_string(), 8);
    field(&mut out, "1", 8);
    field(&mut out, &ns.to_string(), 4);
    let labels: Vec<String> = signals
        .iter()
        .map(|s| s.label.clone())
        .chain(["EDF Annotations".to_string()])
        .collect();
    for l in &labels {
        field(&mut out, l, 16);
    }
    for _ in 0..ns {
        field(&mut out, "", 80);
    }
    for s in signals {
        field(&mut out, &s.unit, 8);
    }
    field(&mut out, "", 8);
    for s in signals {
        field(&mut out, &s.phys_min.to_string(), 8);
    }
    field(&mut out, "-1", 8);
    for s in signals {
        field(&mut out, &s.phys_max.to_string(), 8);
    }
    field(&mut out, "1", 8);
    for s in signals {
        field(&mut out, &s.dig_min.to_string(), 8);
    }
    field(&mut out, "-32768", 8);
    for s in signals {
        field(&mut out, &s.dig_max.to_string(), 8);
    }
    field(&mut out, "32767", 8);
    for _ in 0..ns {
        field(&mut out, "", 80);
    }
    for _ in signals {
        field(&mut out, &fs.to_string(), 8);
    }
    field(&mut out, &ann_spr.to_string(), 8);
    for _ in 0..ns {
        field(&mut out, "", 32);
    }
    for (r, tal) in tals.iter().enumerate().take(n_records) {
        for s in signals {
            for x in &s.samples[r * fs..(r + 1) * fs] {
                out.extend_from_slice(&x.to_le_bytes());
            }
        }
        let mut t = tal.clone();
        t.resize(2 * ann_spr, 0);
        out.extend_from_slice(&t);
    }
    out
}
