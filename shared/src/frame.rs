//! The CAN frame: the one unit that crosses the bus between firmware and simulator.
//!
//! A [`Frame`] is either a classic CAN 2.0 frame (≤ 8 data bytes) or a CAN FD frame
//! (0–8, 12, 16, 20, 24, 32, 48 or 64 data bytes, optional bit-rate switch), with an 11-bit
//! standard or 29-bit extended identifier. It is a plain fixed-size value (no allocation), so
//! every bus backend, the fault injector, the logger and the protocol decoder exchange it by
//! copy. Constructors check identifier range and length, so a `Frame` that exists is one a
//! real controller could put on the wire.

use core::fmt;

/// Largest CAN FD payload.
pub const MAX_FD_LEN: usize = 64;
/// Largest classic CAN payload.
pub const MAX_CLASSIC_LEN: usize = 8;
/// Largest 11-bit identifier.
pub const MAX_STANDARD_ID: u32 = 0x7FF;
/// Largest 29-bit identifier.
pub const MAX_EXTENDED_ID: u32 = 0x1FFF_FFFF;

/// Why a frame could not be built.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum FrameError {
    /// The identifier does not fit 11 (standard) or 29 (extended) bits.
    IdOutOfRange,
    /// The payload length is not a valid length for the frame kind.
    BadLength,
}

impl fmt::Display for FrameError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            FrameError::IdOutOfRange => f.write_str("CAN identifier out of range"),
            FrameError::BadLength => f.write_str("invalid CAN payload length"),
        }
    }
}

impl core::error::Error for FrameError {}

/// The valid CAN FD payload lengths (DLC 0–15).
pub const FD_LENGTHS: [usize; 16] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64];

/// The smallest valid CAN FD length that holds `n` bytes (`None` above 64): a sender pads a
/// payload up to it.
pub const fn fd_padded_len(n: usize) -> Option<usize> {
    let mut i = 0;
    while i < FD_LENGTHS.len() {
        if FD_LENGTHS[i] >= n {
            return Some(FD_LENGTHS[i]);
        }
        i += 1;
    }
    None
}

/// A CAN or CAN FD frame.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct Frame {
    id: u32,
    extended: bool,
    fd: bool,
    brs: bool,
    len: u8,
    data: [u8; MAX_FD_LEN],
}

impl Frame {
    fn build(id: u32, extended: bool, fd: bool, data: &[u8]) -> Result<Self, FrameError> {
        let max_id = if extended {
            MAX_EXTENDED_ID
        } else {
            MAX_STANDARD_ID
        };
        if id > max_id {
            return Err(FrameError::IdOutOfRange);
        }
        let ok = if fd {
            FD_LENGTHS.contains(&data.len())
        } else {
            data.len() <= MAX_CLASSIC_LEN
        };
        if !ok {
            return Err(FrameError::BadLength);
        }
        let mut buf = [0u8; MAX_FD_LEN];
        buf[..data.len()].copy_from_slice(data);
        Ok(Self {
            id,
            extended,
            fd,
            brs: fd,
            len: data.len() as u8,
            data: buf,
        })
    }

    /// A classic CAN 2.0 frame with a standard (11-bit) identifier.
    ///
    /// # Errors
    /// [`FrameError::IdOutOfRange`], [`FrameError::BadLength`] (more than 8 bytes).
    pub fn classic(id: u32, data: &[u8]) -> Result<Self, FrameError> {
        Self::build(id, false, false, data)
    }

    /// A CAN FD frame with a standard identifier and the bit-rate switch set.
    ///
    /// # Errors
    /// [`FrameError::IdOutOfRange`], [`FrameError::BadLength`] (not a valid FD length; see
    /// [`fd_padded_len`]).
    pub fn fd(id: u32, data: &[u8]) -> Result<Self, FrameError> {
        Self::build(id, false, true, data)
    }

    /// A frame with every field given (for bus backends that receive frames from elsewhere).
    ///
    /// # Errors
    /// As [`Frame::classic`] / [`Frame::fd`]; `brs` is ignored on classic frames.
    pub fn new(
        id: u32,
        extended: bool,
        fd: bool,
        brs: bool,
        data: &[u8],
    ) -> Result<Self, FrameError> {
        let mut f = Self::build(id, extended, fd, data)?;
        f.brs = fd && brs;
        Ok(f)
    }

    /// The identifier (11 or 29 bits).
    #[inline]
    pub fn id(&self) -> u32 {
        self.id
    }
    /// True for a 29-bit identifier.
    #[inline]
    pub fn is_extended(&self) -> bool {
        self.extended
    }
    /// True for a CAN FD frame.
    #[inline]
    pub fn is_fd(&self) -> bool {
        self.fd
    }
    /// True when the FD bit-rate switch is set.
    #[inline]
    pub fn brs(&self) -> bool {
        self.brs
    }
    /// The payload.
    #[inline]
    pub fn data(&self) -> &[u8] {
        // `len` ≤ 64 by construction; the `min` tells the optimiser, so a frame that reached
        // the caller through memory (a queue between an interrupt and the loop) leaves no
        // bounds-check panic path (scripts/board-build.sh's no-panic list).
        &self.data[..usize::from(self.len).min(MAX_FD_LEN)]
    }
    /// Mutable payload (for fault injection: flip bits in place, length unchanged).
    #[inline]
    pub fn data_mut(&mut self) -> &mut [u8] {
        &mut self.data[..usize::from(self.len).min(MAX_FD_LEN)]
    }
}

impl fmt::Debug for Frame {
    /// candump-like: `123#DEADBEEF` (classic), `123##1DEADBEEF` (FD, flags nibble).
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.extended {
            write!(f, "{:08X}", self.id)?;
        } else {
            write!(f, "{:03X}", self.id)?;
        }
        if self.fd {
            write!(f, "##{:X}", u8::from(self.brs))?;
        } else {
            f.write_str("#")?;
        }
        for b in self.data() {
            write!(f, "{b:02X}")?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lengths_and_ids_are_checked() {
        assert!(Frame::classic(0x7FF, &[0; 8]).is_ok());
        assert_eq!(Frame::classic(0x800, &[]), Err(FrameError::IdOutOfRange));
        assert_eq!(Frame::classic(1, &[0; 9]), Err(FrameError::BadLength));
        assert!(Frame::fd(1, &[0; 64]).is_ok());
        assert_eq!(Frame::fd(1, &[0; 9]), Err(FrameError::BadLength));
        assert!(Frame::new(MAX_EXTENDED_ID, true, true, false, &[0; 12]).is_ok());
        assert_eq!(fd_padded_len(9), Some(12));
        assert_eq!(fd_padded_len(65), None);
    }
}
