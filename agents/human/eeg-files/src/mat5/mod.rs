//! A MATLAB level-5 MAT-file reader (the format MATLAB writes with `-v6`/`-v7` and
//! `scipy.io.savemat` writes by default), limited to what the datasets use: numeric, char,
//! cell and struct arrays, optionally zlib-compressed (`miCOMPRESSED`), either byte order.
//!
//! Why not the `matrw` crate directly: it rejects scipy's header text ("MATLAB 5.0 MAT-file
//! Platform: ..." lacks the comma it expects), panics on some truncated inputs (its header
//! endian parser and zlib path `unwrap`), and copies every array while converting. Here
//! numeric data is never copied: [`parse`] borrows it from the bytes in memory, and
//! [`parse_file`] reads one top-level variable at a time (inflating a compressed one straight
//! from the file), so a 110 MB Kaya file peaks at about 1.15x its size. The tests
//! cross-check this reader against `matrw` on scipy-written files.

use super::{Bytes, IoError};
use std::io::Read;
use std::ops::Range;
use std::path::Path;
use std::sync::Arc;

mod parser;

use parser::Parser;

const FORMAT: &str = "MATLAB level-5 MAT";
const HEADER_LEN: usize = 128;
/// Nesting deeper than this (cells in cells ...) is refused rather than risking the stack.
const MAX_DEPTH: usize = 32;
/// A compressed variable may not inflate beyond this: a corrupt stream must not exhaust memory.
const MAX_INFLATED: u64 = 4 << 30;

const MI_INT8: u32 = 1;
const MI_UINT8: u32 = 2;
const MI_INT16: u32 = 3;
const MI_UINT16: u32 = 4;
const MI_INT32: u32 = 5;
const MI_UINT32: u32 = 6;
const MI_SINGLE: u32 = 7;
const MI_DOUBLE: u32 = 9;
const MI_INT64: u32 = 12;
const MI_UINT64: u32 = 13;
const MI_MATRIX: u32 = 14;
const MI_COMPRESSED: u32 = 15;
const MI_UTF8: u32 = 16;
const MI_UTF16: u32 = 17;
const MI_UTF32: u32 = 18;

pub const MX_CELL: u8 = 1;
pub const MX_STRUCT: u8 = 2;
pub const MX_CHAR: u8 = 4;
pub const MX_DOUBLE: u8 = 6;
pub const MX_SINGLE: u8 = 7;
pub const MX_UINT64: u8 = 15;

/// A numeric array; the elements keep the storage type of the file (MATLAB stores a double
/// array of small integers as `miUINT8`, for instance) and are converted on access.
#[derive(Debug, Clone, PartialEq)]
pub struct Numeric<'a> {
    pub dims: Vec<usize>,
    /// The MATLAB class (mxDOUBLE_CLASS = 6, ...).
    pub class: u8,
    pub complex: bool,
    ty: u32,
    big_endian: bool,
    data: NumData<'a>,
}

/// Element bytes: borrowed from the file, or a range of a shared inflated buffer (so a
/// compressed variable's data is never copied out of the buffer it was inflated into).
#[derive(Debug, Clone, PartialEq)]
enum NumData<'a> {
    Borrowed(&'a [u8]),
    Shared(Arc<Vec<u8>>, Range<usize>),
}

impl NumData<'_> {
    fn bytes(&self) -> &[u8] {
        match self {
            NumData::Borrowed(b) => b,
            NumData::Shared(buf, r) => buf.get(r.clone()).unwrap_or(&[]),
        }
    }
}

fn elem_size(ty: u32) -> Option<usize> {
    match ty {
        MI_INT8 | MI_UINT8 | MI_UTF8 => Some(1),
        MI_INT16 | MI_UINT16 | MI_UTF16 => Some(2),
        MI_INT32 | MI_UINT32 | MI_SINGLE | MI_UTF32 => Some(4),
        MI_DOUBLE | MI_INT64 | MI_UINT64 => Some(8),
        _ => None,
    }
}

impl<'a> Numeric<'a> {
    pub fn len(&self) -> usize {
        let sz = elem_size(self.ty).unwrap_or(1);
        self.data.bytes().len() / sz
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Element `i` (column-major) as f64; None past the end.
    pub fn get(&self, i: usize) -> Option<f64> {
        let sz = elem_size(self.ty)?;
        let b = Bytes {
            data: self.data.bytes(),
            big_endian: self.big_endian,
        };
        let at = i.checked_mul(sz)?;
        Some(match self.ty {
            MI_INT8 => b.u8(at)? as i8 as f64,
            MI_UINT8 | MI_UTF8 => b.u8(at)? as f64,
            MI_INT16 => b.i16(at)? as f64,
            MI_UINT16 | MI_UTF16 => b.u16(at)? as f64,
            MI_INT32 => b.i32(at)? as f64,
            MI_UINT32 | MI_UTF32 => b.u32(at)? as f64,
            MI_SINGLE => b.f32(at)? as f64,
            MI_DOUBLE => b.f64(at)?,
            MI_INT64 => b.i64(at)? as f64,
            MI_UINT64 => b.u64(at)? as f64,
            _ => return None,
        })
    }

    /// The single value of a scalar (1x1) array.
    pub fn scalar(&self) -> Option<f64> {
        if self.len() == 1 {
            self.get(0)
        } else {
            None
        }
    }

    /// Re-homes borrowed data into `buf`, the buffer it was parsed from.
    fn share(self, buf: &Arc<Vec<u8>>) -> Numeric<'static> {
        let data = match self.data {
            NumData::Borrowed(b) => {
                let start = (b.as_ptr() as usize).saturating_sub(buf.as_ptr() as usize);
                NumData::Shared(Arc::clone(buf), start..start.saturating_add(b.len()))
            }
            NumData::Shared(a, r) => NumData::Shared(a, r),
        };
        Numeric {
            dims: self.dims,
            class: self.class,
            complex: self.complex,
            ty: self.ty,
            big_endian: self.big_endian,
            data,
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub enum MatArray<'a> {
    Numeric(Numeric<'a>),
    /// Characters in column-major order.
    Char {
        dims: Vec<usize>,
        chars: Vec<char>,
    },
    Cell {
        dims: Vec<usize>,
        items: Vec<MatArray<'a>>,
    },
    /// `values[element * fields.len() + field]`.
    Struct {
        dims: Vec<usize>,
        fields: Vec<String>,
        values: Vec<MatArray<'a>>,
    },
    /// A class this reader does not interpret (sparse, object, function handle ...).
    Unsupported {
        class: u8,
    },
    /// A zero-byte matrix element (MATLAB writes empty cells this way).
    Empty,
}

impl<'a> MatArray<'a> {
    pub fn kind(&self) -> String {
        match self {
            MatArray::Numeric(n) => format!("numeric array (class {}) of {:?}", n.class, n.dims),
            MatArray::Char { dims, .. } => format!("char array of {dims:?}"),
            MatArray::Cell { dims, .. } => format!("cell array of {dims:?}"),
            MatArray::Struct { dims, .. } => format!("struct array of {dims:?}"),
            MatArray::Unsupported { class } => format!("unsupported array class {class}"),
            MatArray::Empty => "empty matrix".to_string(),
        }
    }

    /// Field `name` of element 0 of a struct.
    pub fn field(&self, name: &str) -> Option<&MatArray<'a>> {
        match self {
            MatArray::Struct { fields, values, .. } => {
                let i = fields.iter().position(|f| f == name)?;
                values.get(i)
            }
            _ => None,
        }
    }

    /// A char array as text; a multi-row array yields its rows joined by '\n'.
    pub fn as_text(&self) -> Option<String> {
        match self {
            MatArray::Char { dims, chars } => {
                let rows = dims.first().copied().unwrap_or(0);
                // Dimensions that do not tile the characters (possible in a corrupt file)
                // yield the characters as one line rather than a huge list of empty rows.
                if rows <= 1 || !chars.len().is_multiple_of(rows) || chars.len() < rows {
                    return Some(chars.iter().collect());
                }
                let cols = chars.len() / rows;
                let lines: Vec<String> = (0..rows)
                    .map(|r| (0..cols).filter_map(|c| chars.get(r + c * rows)).collect())
                    .collect();
                Some(lines.join("\n"))
            }
            MatArray::Empty => Some(String::new()),
            _ => None,
        }
    }

    fn share(self, buf: &Arc<Vec<u8>>) -> MatArray<'static> {
        match self {
            MatArray::Numeric(n) => MatArray::Numeric(n.share(buf)),
            MatArray::Char { dims, chars } => MatArray::Char { dims, chars },
            MatArray::Cell { dims, items } => MatArray::Cell {
                dims,
                items: items.into_iter().map(|i| i.share(buf)).collect(),
            },
            MatArray::Struct {
                dims,
                fields,
                values,
            } => MatArray::Struct {
                dims,
                fields,
                values: values.into_iter().map(|v| v.share(buf)).collect(),
            },
            MatArray::Unsupported { class } => MatArray::Unsupported { class },
            MatArray::Empty => MatArray::Empty,
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct Variable<'a> {
    pub name: String,
    pub value: MatArray<'a>,
}

/// Checks the 128-byte header; returns whether the file is big-endian.
fn header(bytes: &[u8], src: &Path) -> Result<bool, IoError> {
    if bytes.len() < HEADER_LEN {
        return Err(IoError::Truncated {
            path: src.to_path_buf(),
            detail: format!(
                "{} bytes; a MAT-file header alone is {HEADER_LEN}",
                bytes.len()
            ),
        });
    }
    let text = &bytes[..116];
    if text.starts_with(b"MATLAB 7.3 MAT-file") {
        return Err(IoError::Version {
            path: src.to_path_buf(),
            format: FORMAT,
            found: "7.3 (HDF5)".into(),
            accepted: "level 5 (MATLAB -v6/-v7, scipy.io.savemat); re-save with save(..., '-v7')",
        });
    }
    if !text.starts_with(b"MATLAB 5.0 MAT-file") {
        return Err(IoError::Format {
            path: src.to_path_buf(),
            format: FORMAT,
            detail: "the header does not start with \"MATLAB 5.0 MAT-file\"".into(),
        });
    }
    let big_endian = match &bytes[126..128] {
        b"IM" => false,
        b"MI" => true,
        other => {
            return Err(IoError::Format {
                path: src.to_path_buf(),
                format: FORMAT,
                detail: format!("endian indicator {other:?} is neither \"IM\" nor \"MI\""),
            })
        }
    };
    let version = Bytes {
        data: bytes,
        big_endian,
    }
    .u16(124)
    .unwrap_or(0);
    if version != 0x0100 {
        return Err(IoError::Version {
            path: src.to_path_buf(),
            format: FORMAT,
            found: format!("0x{version:04x}"),
            accepted: "0x0100 (level 5)",
        });
    }
    Ok(big_endian)
}

/// Parses a whole MAT file held in memory. Uncompressed numeric data borrows from `bytes`.
pub fn parse<'a>(bytes: &'a [u8], src: &Path) -> Result<Vec<Variable<'a>>, IoError> {
    let big_endian = header(bytes, src)?;
    let p = Parser { src, big_endian };
    let mut vars = Vec::new();
    let mut at = HEADER_LEN;
    while at < bytes.len() {
        let t = p.tag(bytes, at, "top level")?;
        match t.ty {
            MI_MATRIX => {
                let (name, value) = p.matrix(&bytes[t.start..t.start + t.len], 0, "variable")?;
                vars.push(Variable { name, value });
            }
            MI_COMPRESSED => {
                let inflated = Arc::new(inflate(&bytes[t.start..t.start + t.len], src)?);
                let it = p.tag(&inflated, 0, "compressed variable")?;
                if it.ty != MI_MATRIX {
                    return Err(p.fmt(format!(
                        "compressed element at byte {at} holds element type {}, expected miMATRIX",
                        it.ty
                    )));
                }
                let (name, value) =
                    p.matrix(&inflated[it.start..it.start + it.len], 0, "variable")?;
                let value = value.share(&inflated);
                vars.push(Variable { name, value });
            }
            other => {
                return Err(p.fmt(format!(
                    "top-level element at byte {at} has type {other}; expected miMATRIX or miCOMPRESSED"
                )))
            }
        }
        if t.next <= at {
            break;
        }
        at = t.next;
    }
    Ok(vars)
}

/// Parses a MAT file from disk one top-level variable at a time, so the peak memory is the
/// largest variable (inflated, when compressed) rather than the file plus its variables.
pub fn parse_file(path: &Path) -> Result<Vec<Variable<'static>>, IoError> {
    let open_err = |source| IoError::Open {
        path: path.to_path_buf(),
        source,
    };
    let trunc = |detail: String| IoError::Truncated {
        path: path.to_path_buf(),
        detail,
    };
    let f = std::fs::File::open(path).map_err(open_err)?;
    let len = f.metadata().map_err(open_err)?.len();
    let mut r = std::io::BufReader::new(f);
    let mut head = vec![0u8; usize::try_from(len).unwrap_or(usize::MAX).min(HEADER_LEN)];
    r.read_exact(&mut head).map_err(open_err)?;
    let big_endian = header(&head, path)?;
    let p = Parser {
        src: path,
        big_endian,
    };
    let mut vars = Vec::new();
    let mut pos = HEADER_LEN as u64;
    while pos < len {
        if len - pos < 8 {
            return Err(trunc(format!("element tag at byte {pos} is cut off")));
        }
        let mut tag = [0u8; 8];
        r.read_exact(&mut tag).map_err(open_err)?;
        let b = Bytes {
            data: &tag,
            big_endian,
        };
        let (ty, n) = (b.u32(0).unwrap_or(0), b.u32(4).unwrap_or(0) as u64);
        if n > len - pos - 8 {
            return Err(trunc(format!(
                "element at byte {pos} declares {n} bytes, only {} remain",
                len - pos - 8
            )));
        }
        let mut body = (&mut r).take(n);
        let mut skip = 0u64;
        match ty {
            MI_MATRIX => {
                let mut buf = Vec::with_capacity(n as usize);
                body.read_to_end(&mut buf).map_err(open_err)?;
                let buf = Arc::new(buf);
                let (name, value) = p.matrix(&buf, 0, "variable")?;
                let value = value.share(&buf);
                vars.push(Variable { name, value });
                skip = (8 - n % 8) % 8;
            }
            MI_COMPRESSED => {
                let inflated = Arc::new(inflate_from(&mut body, path)?);
                std::io::copy(&mut body, &mut std::io::sink()).map_err(open_err)?;
                let it = p.tag(&inflated, 0, "compressed variable")?;
                if it.ty != MI_MATRIX {
                    return Err(p.fmt(format!(
                        "compressed element at byte {pos} holds element type {}, expected miMATRIX",
                        it.ty
                    )));
                }
                let (name, value) =
                    p.matrix(&inflated[it.start..it.start + it.len], 0, "variable")?;
                let value = value.share(&inflated);
                vars.push(Variable { name, value });
            }
            other => {
                return Err(p.fmt(format!(
                    "top-level element at byte {pos} has type {other}; expected miMATRIX or miCOMPRESSED"
                )))
            }
        }
        pos += 8 + n;
        let skip = skip.min(len - pos);
        std::io::copy(&mut (&mut r).take(skip), &mut std::io::sink()).map_err(open_err)?;
        pos += skip;
    }
    Ok(vars)
}

fn inflate(data: &[u8], src: &Path) -> Result<Vec<u8>, IoError> {
    inflate_from(data, src)
}

fn inflate_from<R: Read>(data: R, src: &Path) -> Result<Vec<u8>, IoError> {
    let mut out = Vec::new();
    flate2::read::ZlibDecoder::new(data)
        .take(MAX_INFLATED)
        .read_to_end(&mut out)
        .map_err(|e| IoError::Format {
            path: src.to_path_buf(),
            format: FORMAT,
            detail: format!("compressed variable does not inflate: {e}"),
        })?;
    Ok(out)
}

/// Finds variable `name` among `vars`.
pub fn find<'v, 'a>(vars: &'v [Variable<'a>], name: &str) -> Option<&'v MatArray<'a>> {
    vars.iter().find(|v| v.name == name).map(|v| &v.value)
}
