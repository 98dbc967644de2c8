//! Bit I/O and the column codes of format 7 (docs/PROTOCOL.md, "The run file"): a column is a run
//! of unsigned values coded together, all zero (nothing but the column's header), Rice-coded with
//! the parameter that makes it shortest, or in a fixed width. Bits go LSB first: value bit 0 is
//! the lowest unused bit of the current byte.
//!
//! ```text
//! column   = 2 bits mode: 0 every value is 0 (nothing follows)
//!                         1 Rice: 6 bits k, then per value rice_k(v)
//!                         2 fixed: 7 bits w (1..=64), then per value its low w bits
//!            (an empty column is not written at all: the reader knows its count)
//! rice_k(v)  = q = v >> k; q < 24: q one bits, a zero bit, the k low bits of v
//!              else: 24 one bits, 7 bits L = bit length of v, the L low bits of v
//! wide(v)    = 7 bits L = bit length of v, then its L low bits (a column's base)
//! xor column = column of L = bit length of each value, then per value with L > 0 its L - 1
//!              low bits (the top one is implied)
//! ```

/// Unary quotients from this length on are escaped: a 64-bit outlier costs 95 bits, not 2^40.
const ESC: u32 = 24;

fn low(v: u64, bits: u32) -> u64 {
    if bits >= 64 {
        v
    } else {
        v & ((1u64 << bits) - 1)
    }
}

fn bit_len(v: u64) -> u32 {
    64 - v.leading_zeros()
}

pub(super) fn zigzag(v: i64) -> u64 {
    ((v << 1) ^ (v >> 63)) as u64
}

pub(super) fn unzigzag(v: u64) -> i64 {
    ((v >> 1) as i64) ^ -((v & 1) as i64)
}

#[derive(Default)]
pub(super) struct BitWriter {
    pub(super) out: Vec<u8>,
    acc: u128,
    n: u32,
}

impl BitWriter {
    /// Writes bits after the bytes already in `out`.
    pub(super) fn after(out: Vec<u8>) -> BitWriter {
        BitWriter { out, acc: 0, n: 0 }
    }

    /// Appends the low `bits` (0..=64) bits of `v`.
    #[inline]
    pub(super) fn put(&mut self, v: u64, bits: u32) {
        if bits == 0 {
            return;
        }
        self.acc |= u128::from(low(v, bits)) << self.n;
        self.n += bits;
        if self.n >= 64 {
            self.out.extend_from_slice(&(self.acc as u64).to_le_bytes());
            self.acc >>= 64;
            self.n -= 64;
        }
    }

    /// Pads the last byte with zeros; the bytes written.
    pub(super) fn finish(&mut self) {
        let bytes = self.n.div_ceil(8) as usize;
        self.out
            .extend_from_slice(&(self.acc as u64).to_le_bytes()[..bytes]);
        self.acc = 0;
        self.n = 0;
    }

    #[inline]
    fn rice(&mut self, v: u64, k: u32) {
        let q = v >> k;
        if q < u64::from(ESC) {
            // q ones then a zero: (1 << q) - 1 in q + 1 bits, then the k low bits.
            let q = q as u32;
            if q + 1 + k <= 64 {
                self.put(((1u64 << q) - 1) | low(v, k) << (q + 1), q + 1 + k);
            } else {
                self.put((1u64 << q) - 1, q + 1);
                self.put(v, k);
            }
        } else {
            self.put((1u64 << ESC) - 1, ESC);
            self.wide(v);
        }
    }

    pub(super) fn wide(&mut self, v: u64) {
        let l = bit_len(v);
        self.put(u64::from(l), 7);
        self.put(v, l);
    }

    /// Writes `vals` as one column (nothing for an empty one).
    pub(super) fn column(&mut self, vals: &[u64]) {
        if vals.is_empty() {
            return;
        }
        // Values by bit length: enough to find the Rice parameter nearly, which is then
        // refined on the values themselves (a mean would be dragged up by a few outliers, which
        // escape cheaply, and make every other value pay).
        let mut hist = [0u32; 65];
        let mut max = 0u64;
        for &v in vals {
            hist[bit_len(v) as usize] += 1;
            max |= v;
        }
        if max == 0 {
            self.put(0, 2);
            return;
        }
        let fixed = u64::from(bit_len(max)) * vals.len() as u64;
        let top = bit_len(max);
        let approx = |k: u32| -> u64 {
            (0..=top)
                .map(|b| {
                    let n = u64::from(hist[b as usize]);
                    let bits = if b <= k {
                        u64::from(k) + 1
                    } else if b - k > 5 || (1u64 << (b - k - 1)) >= u64::from(ESC) {
                        u64::from(ESC + 7 + b)
                    } else {
                        // A value of b bits has a quotient in [2^(b-k-1), 2^(b-k)).
                        u64::from(k) + 1 + (3u64 << (b - k - 1)) / 2
                    };
                    n * bits
                })
                .sum()
        };
        // The approximation is within a few per cent of the exact cost: no exact passes.
        let k = (0..top).min_by_key(|&k| approx(k)).unwrap_or(0);
        let best = (approx(k), k);
        if best.0 < fixed {
            let k = best.1;
            self.put(1, 2);
            self.put(u64::from(k), 6);
            for &v in vals {
                self.rice(v, k);
            }
        } else {
            let w = bit_len(max);
            self.put(2, 2);
            self.put(u64::from(w), 7);
            for &v in vals {
                self.put(v, w);
            }
        }
    }

    /// Writes `vals` (XORs of float bits with a prediction) as a column of bit lengths and the
    /// bits below each top bit.
    pub(super) fn xor_column(&mut self, vals: &[u64], lens: &mut Vec<u64>) {
        lens.clear();
        lens.extend(vals.iter().map(|&v| u64::from(bit_len(v))));
        self.column(lens);
        for &v in vals {
            let l = bit_len(v);
            if l > 1 {
                self.put(v, l - 1);
            }
        }
    }
}

/// Reads what [`BitWriter`] wrote; every read past the end is an error, not a panic.
pub(super) struct BitReader<'a> {
    b: &'a [u8],
    /// The next byte to load into `buf`.
    next: usize,
    /// Unread bits, LSB first: `avail` of them valid; above them either zeros or the stream's
    /// next bits at their own places (a refill ORs the same bytes in again).
    buf: u64,
    avail: u32,
    /// Bits read, and the stream's length in bits.
    pos: u64,
    end: u64,
}

pub(super) type Short = &'static str;
pub(super) const SHORT: Short = "the step columns end early or hold a bad code";

impl<'a> BitReader<'a> {
    pub(super) fn new(b: &'a [u8]) -> BitReader<'a> {
        BitReader {
            b,
            next: 0,
            buf: 0,
            avail: 0,
            pos: 0,
            end: b.len() as u64 * 8,
        }
    }

    /// Loads bytes until at least 56 bits are available (or the stream ends).
    #[inline]
    fn refill(&mut self) {
        if let Some(w) = self.b.get(self.next..self.next + 8) {
            let mut word = [0u8; 8];
            word.copy_from_slice(w);
            self.buf |= u64::from_le_bytes(word) << self.avail;
            let bytes = (63 - self.avail) / 8;
            self.next += bytes as usize;
            self.avail += bytes * 8;
        } else {
            while self.avail <= 56 && self.next < self.b.len() {
                self.buf |= u64::from(self.b[self.next]) << self.avail;
                self.next += 1;
                self.avail += 8;
            }
        }
    }

    #[inline]
    fn skip(&mut self, bits: u32) {
        self.buf = if bits >= 64 { 0 } else { self.buf >> bits };
        self.avail -= bits;
        self.pos += u64::from(bits);
    }

    #[inline]
    pub(super) fn get(&mut self, bits: u32) -> Result<u64, Short> {
        if bits == 0 {
            return Ok(0);
        }
        if self.pos + u64::from(bits) > self.end {
            return Err(SHORT);
        }
        if bits > 56 {
            let lo = self.get(32)?;
            return Ok(lo | self.get(bits - 32)? << 32);
        }
        if self.avail < bits {
            self.refill();
        }
        let v = low(self.buf, bits);
        self.skip(bits);
        Ok(v)
    }

    /// Bytes holding the bits read so far.
    pub(super) fn used_bytes(&self) -> usize {
        self.pos.div_ceil(8) as usize
    }

    /// The bits after the read ones in their last byte are zero (as the writer pads).
    pub(super) fn padding_is_zero(&self) -> bool {
        let off = (self.pos & 7) as u32;
        off == 0
            || self
                .b
                .get((self.pos >> 3) as usize)
                .is_none_or(|b| b >> off == 0)
    }

    pub(super) fn wide(&mut self) -> Result<u64, Short> {
        let l = self.get(7)? as u32;
        if l > 64 {
            return Err(SHORT);
        }
        let v = self.get(l)?;
        // The length is the value's bit length: a shorter value is a bad code.
        if bit_len(v) != l {
            return Err(SHORT);
        }
        Ok(v)
    }

    #[inline]
    fn rice(&mut self, k: u32) -> Result<u64, Short> {
        if self.avail <= ESC {
            self.refill();
        }
        // At least ESC + 1 bits are loaded, or the stream's end (zeros) follows them.
        let q = (!self.buf).trailing_zeros().min(ESC);
        if q < ESC {
            if self.pos + u64::from(q) + 1 > self.end {
                return Err(SHORT);
            }
            self.skip(q + 1);
            let r = self.get(k)?;
            let q = u64::from(q);
            if k > 0 && q > (u64::MAX >> k) {
                return Err(SHORT);
            }
            Ok((q << k) | r)
        } else {
            self.get(ESC)?;
            self.wide()
        }
    }

    /// Reads a column of `n` values into `out` (cleared first).
    pub(super) fn column(&mut self, n: usize, out: &mut Vec<u64>) -> Result<(), Short> {
        out.clear();
        if n == 0 {
            return Ok(());
        }
        // Every value takes at least one bit unless the column is all zero: a count beyond the
        // bits left is corruption, refused before it is allocated.
        match self.get(2)? {
            0 => out.resize(n, 0),
            1 => {
                let k = self.get(6)? as u32;
                if (n as u64) > self.end - self.pos {
                    return Err(SHORT);
                }
                out.reserve(n);
                for _ in 0..n {
                    out.push(self.rice(k)?);
                }
            }
            2 => {
                let w = self.get(7)? as u32;
                if w == 0 || w > 64 || (n as u64).saturating_mul(u64::from(w)) > self.end - self.pos
                {
                    return Err(SHORT);
                }
                out.reserve(n);
                for _ in 0..n {
                    out.push(self.get(w)?);
                }
            }
            _ => return Err(SHORT),
        }
        Ok(())
    }

    pub(super) fn xor_column(&mut self, n: usize, out: &mut Vec<u64>) -> Result<(), Short> {
        self.column(n, out)?;
        for v in out.iter_mut() {
            let l = *v;
            if l > 64 {
                return Err(SHORT);
            }
            *v = match l {
                0 => 0,
                l => (1u64 << (l - 1)) | self.get(l as u32 - 1)?,
            };
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn value() -> impl Strategy<Value = u64> {
        prop_oneof![
            Just(0u64),
            0u64..4,
            0u64..100_000,
            any::<u64>(),
            Just(u64::MAX)
        ]
    }

    proptest! {
        #[test]
        fn columns_round_trip_exactly(cols in proptest::collection::vec(proptest::collection::vec(value(), 0..60), 0..6)) {
            let mut w = BitWriter::default();
            let mut lens = Vec::new();
            for (i, c) in cols.iter().enumerate() {
                if i % 2 == 0 { w.column(c) } else { w.xor_column(c, &mut lens) }
                w.wide(c.len() as u64);
            }
            w.finish();
            let mut r = BitReader::new(&w.out);
            let mut back = Vec::new();
            for (i, c) in cols.iter().enumerate() {
                if i % 2 == 0 { r.column(c.len(), &mut back).unwrap() } else { r.xor_column(c.len(), &mut back).unwrap() }
                prop_assert_eq!(&back, c);
                prop_assert_eq!(r.wide().unwrap(), c.len() as u64);
            }
            prop_assert!(r.end - r.pos < 8);
        }

        #[test]
        fn garbage_is_an_error_not_a_panic(bytes in proptest::collection::vec(any::<u8>(), 0..64), n in 0usize..100) {
            let mut r = BitReader::new(&bytes);
            let mut out = Vec::new();
            let _ = r.column(n, &mut out);
            let _ = r.xor_column(n, &mut out);
            let _ = r.wide();
        }
    }

    #[test]
    fn a_steady_column_costs_a_bit_a_value_and_a_zero_column_nothing() {
        let mut w = BitWriter::default();
        w.column(&[0; 1000]);
        assert_eq!(w.n, 2);
        let mut w = BitWriter::default();
        w.column(&(0..1000).map(|i| i % 2).collect::<Vec<_>>());
        w.finish();
        // 1000 bits (Rice k = 0 on 0/1 would be 1.5 bits: fixed width 1 is chosen).
        assert!(w.out.len() <= 127, "{}", w.out.len());
    }
}
