//! A small MAT level-5 writer for tests, fixtures and fuzz seeds (the datasets are read-only;
//! the project never ships MAT files). Little-endian, optionally zlib-compressed variables.

use std::io::Write;

/// A value to write.
#[derive(Debug, Clone, PartialEq)]
pub enum MatValue {
    /// Column-major doubles with `dims` (rows, cols).
    Double { dims: [usize; 2], data: Vec<f64> },
    /// Column-major uint8 (stored as class mxUINT8).
    U8 { dims: [usize; 2], data: Vec<u8> },
    /// A double array stored compactly as miUINT8 elements, the way MATLAB writes
    /// integer-valued doubles; every value must be an integer in 0..=255.
    DoubleAsU8 { dims: [usize; 2], data: Vec<u8> },
    /// A 1 x n char array.
    Str(String),
    /// An n x 1 cell.
    Cell(Vec<MatValue>),
    /// A 1 x 1 struct with fields in order.
    Struct(Vec<(String, MatValue)>),
}

fn pad8(v: &mut Vec<u8>) {
    while !v.len().is_multiple_of(8) {
        v.push(0);
    }
}

fn element(out: &mut Vec<u8>, ty: u32, data: &[u8]) {
    out.extend_from_slice(&ty.to_le_bytes());
    out.extend_from_slice(&(data.len() as u32).to_le_bytes());
    out.extend_from_slice(data);
    pad8(out);
}

fn matrix(name: &str, v: &MatValue) -> Vec<u8> {
    let mut body = Vec::new();
    let (class, dims): (u8, Vec<i32>) = match v {
        MatValue::Double { dims, .. } | MatValue::DoubleAsU8 { dims, .. } => {
            (6, dims.iter().map(|&d| d as i32).collect())
        }
        MatValue::U8 { dims, .. } => (9, dims.iter().map(|&d| d as i32).collect()),
        MatValue::Str(s) => (4, vec![1, s.encode_utf16().count() as i32]),
        MatValue::Cell(items) => (1, vec![items.len() as i32, 1]),
        MatValue::Struct(_) => (2, vec![1, 1]),
    };
    let mut flags = Vec::new();
    flags.extend_from_slice(&(class as u32).to_le_bytes());
    flags.extend_from_slice(&0u32.to_le_bytes());
    element(&mut body, 6, &flags);
    let dbytes: Vec<u8> = dims.iter().flat_map(|d| d.to_le_bytes()).collect();
    element(&mut body, 5, &dbytes);
    element(&mut body, 1, name.as_bytes());
    match v {
        MatValue::Double { data, .. } => {
            let b: Vec<u8> = data.iter().flat_map(|x| x.to_le_bytes()).collect();
            element(&mut body, 9, &b);
        }
        MatValue::U8 { data, .. } | MatValue::DoubleAsU8 { data, .. } => {
            element(&mut body, 2, data)
        }
        MatValue::Str(s) => {
            let b: Vec<u8> = s.encode_utf16().flat_map(|u| u.to_le_bytes()).collect();
            element(&mut body, 4, &b);
        }
        MatValue::Cell(items) => {
            for it in items {
                body.extend_from_slice(&matrix("", it));
            }
        }
        MatValue::Struct(fields) => {
            let len = fields.iter().map(|(n, _)| n.len() + 1).max().unwrap_or(1);
            element(&mut body, 5, &(len as i32).to_le_bytes());
            let mut names = Vec::new();
            for (n, _) in fields {
                let mut f = n.as_bytes().to_vec();
                f.resize(len, 0);
                names.extend_from_slice(&f);
            }
            element(&mut body, 1, &names);
            for (_, fv) in fields {
                body.extend_from_slice(&matrix("", fv));
            }
        }
    }
    let mut out = Vec::new();
    element(&mut out, 14, &body);
    out
}

/// The bytes of a MAT file holding `vars`.
pub fn write(vars: &[(&str, MatValue)], compress: bool) -> Vec<u8> {
    let mut out = Vec::new();
    let mut text = b"MATLAB 5.0 MAT-file, written by copilot tests".to_vec();
    text.resize(116, b' ');
    out.extend_from_slice(&text);
    out.extend_from_slice(&[0u8; 8]);
    out.extend_from_slice(&0x0100u16.to_le_bytes());
    out.extend_from_slice(b"IM");
    for (name, v) in vars {
        let m = matrix(name, v);
        if compress {
            let mut enc =
                flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::default());
            // Writing into a Vec cannot fail.
            let z = enc
                .write_all(&m)
                .and_then(|_| enc.finish())
                .unwrap_or_default();
            out.extend_from_slice(&15u32.to_le_bytes());
            out.extend_from_slice(&(z.len() as u32).to_le_bytes());
            out.extend_from_slice(&z);
        } else {
            out.extend_from_slice(&m);
        }
    }
    out
}
