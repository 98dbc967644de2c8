//! The block header as bytes, for the transports that carry one byte buffer (the socket, Zenoh):
//! the same 80 bytes iceoryx2 carries as its user header.

use copilot_protocol::eeg::EegBlockHeader;

pub const HEADER: usize = std::mem::size_of::<EegBlockHeader>();

// Every field is an integer or a float and the struct has no padding (80 bytes of fields), so
// its bytes are all initialised and any 80 bytes are a valid value.
const _: () = assert!(HEADER == 80);

/// Channels of the simulated cap: the header announces `values / CHANNELS` samples.
pub const CHANNELS: u16 = 64;

/// The header of block `seq` of `values` f32 (`sent_ns` still 0).
pub fn header(run_id: u64, seq: u64, values: usize) -> EegBlockHeader {
    let samples = (values / usize::from(CHANNELS)).max(1) as u32;
    EegBlockHeader::new(
        run_id,
        seq,
        seq * u64::from(samples),
        160.0,
        CHANNELS,
        samples,
        0,
        None,
        None,
    )
}

/// Write `h` into the first [`HEADER`] bytes of `dst`.
pub fn put_header(dst: &mut [u8], h: &EegBlockHeader) {
    // SAFETY: `EegBlockHeader` is `repr(C)`, `Copy` and without padding (asserted above), so
    // all of its 80 bytes are initialised.
    let bytes =
        unsafe { std::slice::from_raw_parts((h as *const EegBlockHeader).cast::<u8>(), HEADER) };
    dst[..HEADER].copy_from_slice(bytes);
}

/// The header in the first [`HEADER`] bytes of `src`, if there are that many.
pub fn get_header(src: &[u8]) -> Option<EegBlockHeader> {
    let src = src.get(..HEADER)?;
    // SAFETY: `src` holds 80 bytes and every bit pattern is a valid `EegBlockHeader` (integers
    // and floats only); `read_unaligned` needs no alignment.
    Some(unsafe { std::ptr::read_unaligned(src.as_ptr().cast::<EegBlockHeader>()) })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_header_survives_its_bytes() {
        let mut h = header(42, 7, 64 * 640);
        h.header.sent_ns = 123_456_789;
        let mut b = vec![0u8; HEADER + 3];
        put_header(&mut b, &h);
        assert_eq!(get_header(&b), Some(h));
        assert_eq!(get_header(&b[..HEADER - 1]), None);
        assert_eq!(h.samples, 640);
        assert_eq!(header(1, 0, 1).samples, 1);
    }
}
