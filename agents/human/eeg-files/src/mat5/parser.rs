//! The data-element parser: tags (small and normal format) and matrices (numeric, char, cell,
//! struct), either byte order, nesting bounded by `MAX_DEPTH`.

use super::*;

/// One parsed data element tag.
pub(super) struct Tag {
    pub(super) ty: u32,
    pub(super) start: usize,
    pub(super) len: usize,
    /// Offset of the next element.
    pub(super) next: usize,
}

pub(super) struct Parser<'p> {
    pub(super) src: &'p Path,
    pub(super) big_endian: bool,
}

impl<'p> Parser<'p> {
    pub(super) fn fmt(&self, detail: impl Into<String>) -> IoError {
        IoError::Format {
            path: self.src.to_path_buf(),
            format: FORMAT,
            detail: detail.into(),
        }
    }

    pub(super) fn trunc(&self, detail: impl Into<String>) -> IoError {
        IoError::Truncated {
            path: self.src.to_path_buf(),
            detail: detail.into(),
        }
    }

    /// Reads the tag at `at` of `data` (small or normal element format).
    pub(super) fn tag(&self, data: &[u8], at: usize, what: &str) -> Result<Tag, IoError> {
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
    pub(super) fn matrix<'a>(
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
