//! The EEG block: what the EEG source publishes and the online human agent decodes.
//!
//! A block is an iceoryx2 slice sample: [`EegBlockHeader`] as the user header, and
//! `channels x samples` f32 in microvolts as the payload, **sample-major** (all channels of
//! sample 0, then sample 1, ...: the interleaved layout of an amplifier's or Lab Streaming
//! Layer's chunk). The source writes header and samples straight into the loaned shared memory
//! and the receiver reads them there: nothing is serialised or copied in between.
//!
//! Every block of a stream has the same channel count and sampling rate; the sample count may
//! vary up to the service's maximum (the source fixes it when it creates its publisher).

use crate::frames::{FrameError, FrameHeader, FrameKind, Role, HOLD};
use crate::geometry::Move;
use iceoryx2::prelude::ZeroCopySend;

/// `trial` of a block that replays no calibration trial (a live stream).
pub const NO_TRIAL: u32 = u32::MAX;

/// Most channels a stream may carry (the BioSemi 256 and EGI 256 caps fit).
pub const MAX_CHANNELS: u16 = 256;

/// Most samples per channel in one block: 4 s at 2048 Hz, or one 10 s window at 512 Hz.
pub const MAX_BLOCK_SAMPLES: u32 = 8192;

/// The user header of an EEG block (80 bytes).
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("CopilotEegBlockHeaderV1")]
#[repr(C)]
pub struct EegBlockHeader {
    /// Role `eeg`, kind `EegBlock`; `step` is the step this block's window is for,
    /// `answers_ns`/`received_ns` the state it was made for (0 for a live stream).
    pub header: FrameHeader,
    /// Index of the block's first sample in the stream (sample 0 is the first one streamed).
    pub first_sample: u64,
    /// Sampling rate in Hz.
    pub fs: f64,
    pub channels: u16,
    /// Bit 0: the block ends a window (the decoder should decode now). Bit 1: the human gives
    /// input this step (the simulated human has a target to steer to).
    pub flags: u8,
    /// Simulation only: the move the simulated human intends (what its imagery means), or
    /// `HOLD` (255) when unknown, as for a live stream. Never read by the decoder; reported
    /// for the metrics, as the replayed human does.
    pub intent: u8,
    /// Simulation only: the calibration trial this window replays, or [`NO_TRIAL`]. The
    /// decoder uses it to pick the fold model that held that trial out (as the
    /// cross-validation did), never to read its label.
    pub trial: u32,
    /// Samples per channel in this block; 0 in a paced stream's step that no sample fell in
    /// (the window is unchanged).
    pub samples: u32,
    pub pad0: u32,
}

pub mod flags {
    /// The block completes the window of its step.
    pub const WINDOW_END: u8 = 1 << 0;
    /// The human gives input this step.
    pub const GIVES_INPUT: u8 = 1 << 1;
    pub const ALL: u8 = WINDOW_END | GIVES_INPUT;
}

/// A checked block header.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BlockInfo {
    pub step: u64,
    pub first_sample: u64,
    pub fs: f64,
    pub channels: usize,
    pub samples: usize,
    pub window_end: bool,
    pub gives_input: bool,
    pub intent: Option<Move>,
    pub trial: Option<u32>,
}

impl EegBlockHeader {
    /// The header of a block of `channels x samples` for `step`.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        run_id: u64,
        step: u64,
        first_sample: u64,
        fs: f64,
        channels: u16,
        samples: u32,
        flags: u8,
        intent: Option<Move>,
        trial: Option<u32>,
    ) -> EegBlockHeader {
        EegBlockHeader {
            header: FrameHeader::new(Role::Eeg, FrameKind::EegBlock, run_id, step),
            first_sample,
            fs,
            channels,
            flags,
            intent: intent.map_or(HOLD, |m| m as u8),
            trial: trial.unwrap_or(NO_TRIAL),
            samples,
            pad0: 0,
        }
    }

    /// Payload length (f32 values) the header announces, if within the limits.
    pub fn payload_len(&self) -> Option<usize> {
        if self.channels == 0 || self.channels > MAX_CHANNELS {
            return None;
        }
        if self.samples > MAX_BLOCK_SAMPLES {
            return None;
        }
        usize::from(self.channels).checked_mul(usize::try_from(self.samples).ok()?)
    }

    /// Check the header against the run and the payload's length.
    pub fn check(&self, run_id: u64, payload_len: usize) -> Result<BlockInfo, FrameError> {
        self.header.check(run_id, Role::Eeg, FrameKind::EegBlock)?;
        if self.payload_len() != Some(payload_len)
            || !(self.fs.is_finite() && self.fs > 0.0 && self.fs <= 1e6)
            || self.flags & !flags::ALL != 0
        {
            return Err(FrameError::BadBlock);
        }
        let intent = match self.intent {
            HOLD => None,
            c => Some(Move::from_index(usize::from(c)).ok_or(FrameError::MoveOutOfRange)?),
        };
        Ok(BlockInfo {
            step: self.header.step,
            first_sample: self.first_sample,
            fs: self.fs,
            channels: usize::from(self.channels),
            samples: self.samples as usize,
            window_end: self.flags & flags::WINDOW_END != 0,
            gives_input: self.flags & flags::GIVES_INPUT != 0,
            intent,
            trial: (self.trial != NO_TRIAL).then_some(self.trial),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn layout_is_80_bytes_without_padding() {
        assert_eq!(std::mem::size_of::<EegBlockHeader>(), 80);
        assert_eq!(std::mem::align_of::<EegBlockHeader>(), 8);
    }

    #[test]
    fn round_trip_and_every_bad_field_is_refused() {
        let h = EegBlockHeader::new(
            7,
            3,
            640,
            160.0,
            64,
            640,
            flags::WINDOW_END,
            Some(Move::Up),
            Some(12),
        );
        let i = h.check(7, 64 * 640).unwrap();
        assert_eq!((i.step, i.channels, i.samples), (3, 64, 640));
        assert_eq!((i.intent, i.trial), (Some(Move::Up), Some(12)));
        assert!(i.window_end && !i.gives_input);
        assert_eq!(h.check(8, 64 * 640), Err(FrameError::WrongRun));
        assert_eq!(h.check(7, 64 * 639), Err(FrameError::BadBlock));
        for bad in [
            EegBlockHeader { fs: f64::NAN, ..h },
            EegBlockHeader { fs: 0.0, ..h },
            EegBlockHeader { channels: 0, ..h },
            EegBlockHeader { flags: 0x80, ..h },
        ] {
            assert_eq!(bad.check(7, 64 * 640), Err(FrameError::BadBlock), "{bad:?}");
        }
        let bad = EegBlockHeader { intent: 9, ..h };
        assert_eq!(bad.check(7, 64 * 640), Err(FrameError::MoveOutOfRange));
        let live = EegBlockHeader::new(7, 0, 0, 160.0, 2, 1, 0, None, None);
        let i = live.check(7, 2).unwrap();
        assert_eq!((i.intent, i.trial), (None, None));
        // A step with no new sample: an empty block.
        let tick = EegBlockHeader::new(7, 9, 5, 160.0, 2, 0, flags::WINDOW_END, None, None);
        assert_eq!(tick.check(7, 0).unwrap().samples, 0);
        assert_eq!(tick.check(7, 2), Err(FrameError::BadBlock));
    }

    proptest! {
        #[test]
        fn no_header_bytes_panic_the_check(bytes in proptest::collection::vec(any::<u8>(), 80), len in 0usize..1 << 22) {
            let mut h = EegBlockHeader::new(1, 0, 0, 1.0, 1, 1, 0, None, None);
            // SAFETY: the header is plain old data (repr(C), no padding, every bit pattern of
            // its integer and float fields is valid).
            unsafe {
                std::ptr::copy_nonoverlapping(bytes.as_ptr(), (&mut h as *mut EegBlockHeader).cast::<u8>(), 80);
            }
            let _ = h.check(1, len);
            let _ = h.payload_len();
        }
    }
}
