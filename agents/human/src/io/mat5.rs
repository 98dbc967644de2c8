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

/// One parsed data element tag.
struct Tag {
    ty: u32,
    start: usize,
    len: usize,
    /// Offset of the next element.
    next: usize,
}

struct Parser<'p> {
    src: &'p Path,
    big_endian: bool,
}

impl<'p> Parser<'p> {
    fn fmt(&self, detail: impl Into<String>) -> IoError {
        IoError::Format {
            path: self.src.to_path_buf(),
            format: FORMAT,
            detail: detail.into(),
        }
    }

    fn trunc(&self, detail: impl Into<String>) -> IoError {
        IoError::Truncated {
            path: self.src.to_path_buf(),
            detail: detail.into(),
        }
    }

    /// Reads the tag at `at` of `data` (small or normal element format).
    fn tag(&self, data: &[u8], at: usize, what: &str) -> Result<Tag, IoError> {
        let b = Bytes {
            data,
            big_endian: self.big_endian,
        };
        let w0 = b
            .u32(at)
            .ok_or_else(|| self.trunc(format!("{what}: element tag at byte {at} is cut off")))?;
        if w0 >> 16 != 0 {
            let len = (w0 >> 16) as usize;
            if len > 4 {
                return Err(self.fmt(format!(
                    "{what}: small data element at byte {at} claims {len} bytes (at most 4)"
                )));
            }
            let next = at.checked_add(8).filter(|&n| n <= data.len());
            let Some(next) = next else {
                return Err(self.trunc(format!("{what}: small element at byte {at} is cut off")));
            };
            return Ok(Tag {
                ty: w0 & 0xffff,
                start: at + 4,
                len,
                next,
            });
        }
        let len = at
            .checked_add(4)
            .and_then(|a| b.u32(a))
            .ok_or_else(|| self.trunc(format!("{what}: element tag at byte {at} is cut off")))?
            as usize;
        // `at + 8` is inside `data` (the tag's two words were read); the declared length
        // comes from the file.
        let start = at + 8;
        let end = start.checked_add(len).filter(|&e| e <= data.len());
        let Some(end) = end else {
            return Err(self.trunc(format!(
                "{what}: element at byte {at} declares {len} bytes, only {} remain",
                data.len().saturating_sub(start)
            )));
        };
        let next = if w0 == MI_COMPRESSED {
            end
        } else {
            // Padded to 8 bytes; the padding may run past the end (clamped below).
            end.div_ceil(8).saturating_mul(8)
        };
        Ok(Tag {
            ty: w0,
            start,
            len,
            next: next.min(data.len()),
        })
    }

    /// Parses the miMATRIX element body `body` (its tag already read).
    fn matrix<'a>(
        &self,
        body: &'a [u8],
        depth: usize,
        what: &str,
    ) -> Result<(String, MatArray<'a>), IoError> {
        if depth > MAX_DEPTH {
            return Err(self.fmt(format!("{what}: arrays nested deeper than {MAX_DEPTH}")));
        }
        if body.is_empty() {
            return Ok((String::new(), MatArray::Empty));
        }
        let b = Bytes {
            data: body,
            big_endian: self.big_endian,
        };
        let flags = self.tag(body, 0, what)?;
        if flags.ty != MI_UINT32 || flags.len != 8 {
            return Err(self.fmt(format!(
                "{what}: array flags must be 8 bytes of miUINT32, found type {} with {} bytes",
                flags.ty, flags.len
            )));
        }
        let fw = b
            .u32(flags.start)
            .ok_or_else(|| self.trunc(format!("{what}: array flags cut off")))?;
        let class = (fw & 0xff) as u8;
        let complex = fw & 0x800 != 0;

        let dtag = self.tag(body, flags.next, what)?;
        if dtag.ty != MI_INT32 || dtag.len % 4 != 0 || dtag.len < 8 {
            return Err(self.fmt(format!(
                "{what}: dimensions must be at least two miINT32 values, found type {} with {} bytes",
                dtag.ty, dtag.len
            )));
        }
        let mut dims = Vec::with_capacity(dtag.len / 4);
        let mut count: usize = 1;
        for k in 0..dtag.len / 4 {
            let d = b
                .i32(dtag.start + 4 * k)
                .ok_or_else(|| self.trunc(format!("{what}: dimensions cut off")))?;
            if d < 0 {
                return Err(self.fmt(format!("{what}: negative dimension {d}")));
            }
            dims.push(d as usize);
            count = count
                .checked_mul(d as usize)
                .ok_or_else(|| self.fmt(format!("{what}: dimensions {dims:?} overflow")))?;
        }

        let ntag = self.tag(body, dtag.next, what)?;
        if ntag.ty != MI_INT8 && ntag.ty != MI_UINT8 {
            return Err(self.fmt(format!(
                "{what}: array name has type {}, expected miINT8",
                ntag.ty
            )));
        }
        let name = String::from_utf8_lossy(&body[ntag.start..ntag.start + ntag.len])
            .trim_end_matches('\0')
            .to_string();
        let inner = format!("{what}/{}", if name.is_empty() { "?" } else { &name });
        let mut at = ntag.next;

        let value = match class {
            MX_CELL => {
                if count > (body.len() - at.min(body.len())) / 8 {
                    return Err(self.trunc(format!(
                        "{inner}: cell of {count} items does not fit in its {} bytes",
                        body.len()
                    )));
                }
                let mut items = Vec::with_capacity(count);
                for k in 0..count {
                    let t = self.tag(body, at, &inner)?;
                    if t.ty != MI_MATRIX {
                        return Err(self.fmt(format!(
                            "{inner}: cell item {k} has element type {}, expected miMATRIX",
                            t.ty
                        )));
                    }
                    let (_, v) = self.matrix(&body[t.start..t.start + t.len], depth + 1, &inner)?;
                    items.push(v);
                    at = t.next;
                }
                MatArray::Cell { dims, items }
            }
            MX_STRUCT => {
                let lt = self.tag(body, at, &inner)?;
                let name_len = if lt.ty == MI_INT32 && lt.len == 4 {
                    b.i32(lt.start).unwrap_or(0)
                } else {
                    return Err(self.fmt(format!("{inner}: struct field-name length missing")));
                };
                if name_len <= 0 {
                    return Err(self.fmt(format!("{inner}: field-name length {name_len}")));
                }
                let name_len = name_len as usize;
                let nt = self.tag(body, lt.next, &inner)?;
                if nt.ty != MI_INT8 && nt.ty != MI_UINT8 {
                    return Err(
                        self.fmt(format!("{inner}: struct field names have type {}", nt.ty))
                    );
                }
                let names = &body[nt.start..nt.start + nt.len];
                let nfields = names.len() / name_len;
                let fields: Vec<String> = names
                    .chunks_exact(name_len)
                    .map(|c| {
                        let end = c.iter().position(|&x| x == 0).unwrap_or(c.len());
                        String::from_utf8_lossy(&c[..end]).into_owned()
                    })
                    .collect();
                at = nt.next;
                let total = count
                    .checked_mul(nfields)
                    .ok_or_else(|| self.fmt(format!("{inner}: struct size overflows")))?;
                if total > (body.len() - at.min(body.len())) / 8 {
                    return Err(self.trunc(format!(
                        "{inner}: struct of {count} x {nfields} fields does not fit in its bytes"
                    )));
                }
                let mut values = Vec::with_capacity(total);
                for k in 0..total {
                    let fname = fields
                        .get(k % nfields.max(1))
                        .map(String::as_str)
                        .unwrap_or("?");
                    let fwhat = format!("{inner}.{fname}");
                    let t = self.tag(body, at, &fwhat)?;
                    if t.ty != MI_MATRIX {
                        return Err(self.fmt(format!(
                            "{fwhat}: field has element type {}, expected miMATRIX",
                            t.ty
                        )));
                    }
                    let (_, v) = self.matrix(&body[t.start..t.start + t.len], depth + 1, &fwhat)?;
                    values.push(v);
                    at = t.next;
                }
                MatArray::Struct {
                    dims,
                    fields,
                    values,
                }
            }
            MX_CHAR => {
                let t = self.tag(body, at, &inner)?;
                let raw = &body[t.start..t.start + t.len];
                let chars: Vec<char> = match t.ty {
                    MI_UINT8 | MI_INT8 | MI_UTF8 => String::from_utf8_lossy(raw).chars().collect(),
                    MI_UINT16 | MI_UTF16 => {
                        let units: Vec<u16> = (0..raw.len() / 2)
                            .filter_map(|k| {
                                Bytes {
                                    data: raw,
                                    big_endian: self.big_endian,
                                }
                                .u16(2 * k)
                            })
                            .collect();
                        char::decode_utf16(units)
                            .map(|r| r.unwrap_or(char::REPLACEMENT_CHARACTER))
                            .collect()
                    }
                    MI_UTF32 | MI_UINT32 => (0..raw.len() / 4)
                        .filter_map(|k| {
                            Bytes {
                                data: raw,
                                big_endian: self.big_endian,
                            }
                            .u32(4 * k)
                        })
                        .map(|u| char::from_u32(u).unwrap_or(char::REPLACEMENT_CHARACTER))
                        .collect(),
                    other => {
                        return Err(self.fmt(format!("{inner}: char data of element type {other}")))
                    }
                };
                if chars.len() > count {
                    return Err(self.fmt(format!(
                        "{inner}: char array of dimensions {dims:?} holds {} characters",
                        chars.len()
                    )));
                }
                MatArray::Char { dims, chars }
            }
            c if (MX_DOUBLE..=MX_UINT64).contains(&c) => {
                let t = self.tag(body, at, &inner)?;
                let sz = elem_size(t.ty).ok_or_else(|| {
                    self.fmt(format!("{inner}: numeric data of element type {}", t.ty))
                })?;
                if t.ty == MI_UTF8 || t.ty == MI_UTF16 || t.ty == MI_UTF32 {
                    return Err(self.fmt(format!(
                        "{inner}: numeric data stored as text type {}",
                        t.ty
                    )));
                }
                let expect = count.checked_mul(sz);
                if expect != Some(t.len) {
                    return Err(self.fmt(format!(
                        "{inner}: dimensions {dims:?} need {count} elements of {sz} bytes, the data holds {} bytes",
                        t.len
                    )));
                }
                MatArray::Numeric(Numeric {
                    dims,
                    class: c,
                    complex,
                    ty: t.ty,
                    big_endian: self.big_endian,
                    data: NumData::Borrowed(&body[t.start..t.start + t.len]),
                })
            }
            other => MatArray::Unsupported { class: other },
        };
        Ok((name, value))
    }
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
