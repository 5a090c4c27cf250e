//! The CAN FD wire protocol between the controller firmware and everything else on the bus.
//!
//! Modelled on smoltcp's `wire` module: a *Repr* side of typed values ([`messages`]) and a
//! checked *packet* side that turns untrusted bytes into those values or into a typed
//! [`WireError`] — never a panic, never an allocation.
//!
//! | module | what |
//! |---|---|
//! | [`ids`] | the 11-bit identifier plan (= bus priorities), arms and node roles |
//! | [`messages`] | the typed messages and their flag bits |
//! | [`layout`] | fixed little-endian byte layouts of the cyclic (DBC-described) messages |
//! | [`codec`] | message ⇄ frames: single frames, fragmentation, the [`codec::Reassembler`] |
//! | [`cov`] | covariances as row-major upper triangles (6×6 and 3×3) |
//! | [`table`] | trajectory and guide tables: sample types and their byte encoding |
//! | [`budget`] | CAN FD frame bit times and the per-bus load of the deployment (bus A, bus B) and of the lockstep simulation |
//!
//! The full specification, with byte offsets, rates and the bus budget, is
//! `docs/protocol.md` at the workspace root; `docs/vf.dbc` describes the cyclic frames.
//!
//! Checksums: fragmented messages and uploaded tables carry a **CRC-32C** (Castagnoli,
//! `CRC-32/ISCSI` in the CRC catalogue: poly `0x1EDC6F41` reflected, init and xorout
//! `0xFFFFFFFF`; check value of `"123456789"` is `0xE3069283`), see [`crc32c`]. Every
//! fixed-layout (cyclic) frame ends with an end-to-end **CRC-16/IBM-3740** (a.k.a.
//! CRC-16/CCITT-FALSE, the CRC of AUTOSAR E2E profiles 5 and 6: poly `0x1021`, init
//! `0xFFFF`, not reflected, xorout `0`; check value `0x29B1`) over the identifier and the
//! payload, see [`e2e_crc16`]: a corrupted cyclic frame is detected on any transport, not
//! only where the CAN controller's own CRC is checked.
#![cfg_attr(
    not(test),
    deny(
        clippy::indexing_slicing,
        clippy::unwrap_used,
        clippy::expect_used,
        clippy::panic,
        clippy::unreachable,
        clippy::todo
    )
)]

pub mod budget;
pub mod codec;
pub mod cov;
pub mod ids;
pub mod layout;
pub mod messages;
pub mod table;

use core::fmt;

pub use codec::{Encoder, Reassembler, encode};
pub use ids::{Arm, MessageKind, NodeRole};
pub use messages::Message;

/// The CRC-32C engine (table in flash, 1 KiB).
const CRC32C: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISCSI);

/// CRC-32C of `bytes` (see the module docs for the parameters).
pub fn crc32c(bytes: &[u8]) -> u32 {
    CRC32C.checksum(bytes)
}

/// An incremental CRC-32C, for data that arrives in pieces (table chunks).
pub fn crc32c_digest() -> crc::Digest<'static, u32> {
    CRC32C.digest()
}

/// The CRC-16/IBM-3740 engine of the fixed layouts (table in flash, 512 B).
///
/// Why this polynomial: `0x1021` = (x + 1) · p(x) with p primitive of degree 15, so every
/// odd number of bit errors and every error of 2 or 3 bits is detected (Hamming distance 4)
/// for data words up to 32 751 bits, far beyond the ≤ 64 + 2 bytes it covers here, and every
/// burst of up to 16 bits. It is the CRC of AUTOSAR E2E profiles 5/6 and is in the `crc`
/// catalogue already used for CRC-32C.
const CRC16: crc::Crc<u16> = crc::Crc::<u16>::new(&crc::CRC_16_IBM_3740);

/// CRC-16/IBM-3740 of `bytes` (check value of `"123456789"`: `0x29B1`).
pub fn crc16(bytes: &[u8]) -> u16 {
    CRC16.checksum(bytes)
}

/// The end-to-end CRC of a fixed-layout frame: CRC-16/IBM-3740 over the 11-bit identifier
/// as two little-endian bytes followed by `covered`, the payload bytes before the CRC field.
/// Covering the identifier means a payload delivered under another identifier fails too.
pub fn e2e_crc16(id: u16, covered: &[u8]) -> u16 {
    let mut d = CRC16.digest();
    d.update(&id.to_le_bytes());
    d.update(covered);
    d.finalize()
}

/// Why a frame, a fragment or a message was rejected.
///
/// One enum for the whole protocol; every malformed input maps to exactly one variant and is
/// counted in [`WireCounters`]. `#[non_exhaustive]`: match with a wildcard arm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum WireError {
    /// The identifier is not in the plan of [`ids`], or it is a 29-bit identifier.
    UnknownId,
    /// The payload length is not what the message's layout or framing requires: truncated,
    /// oversized, a non-last fragment shorter than 64 bytes, or padding that is not minimal.
    BadLength,
    /// The CRC-32C of a reassembled message, or the end-to-end CRC-16 of a fixed-layout
    /// (cyclic) frame, does not match.
    BadCrc,
    /// postcard rejected the bytes (truncated varint, bad enum tag, wrong length prefix …).
    Decode,
    /// Bytes after a message that are not zero padding (after a postcard message, or in the
    /// padding after a fixed layout's CRC).
    TrailingBytes,
    /// A field holds a value the protocol does not define (arm, node, state, guide index), or
    /// disagrees with the identifier (e.g. `arm` 1 under the remote arm's identifier).
    InvalidField,
    /// A float is NaN or infinite.
    NonFinite,
    /// A fragment does not continue its message: an index lower than expected (other than a
    /// repeat of the last one), or a fragment count different from the first fragment's.
    OutOfOrder,
    /// A fragment was skipped, or a continuation fragment arrived for a message whose first
    /// fragment was never seen.
    MissingFragment,
    /// The fragment (or single-fragment message) just received repeats one already accepted.
    Duplicate,
    /// An incomplete message was dropped because its fragments stopped arriving.
    Timeout,
    /// A fragment header announces more fragments than the message kind can need, or an
    /// index beyond its own count.
    TooManyFragments,
    /// No reassembly slot is free for a new fragmented message.
    BufferFull,
    /// The message could not be serialised (sender side; a bug if it ever happens).
    Encode,
}

impl fmt::Display for WireError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            WireError::UnknownId => "unknown CAN identifier",
            WireError::BadLength => "bad payload length",
            WireError::BadCrc => "CRC mismatch",
            WireError::Decode => "postcard decode failure",
            WireError::TrailingBytes => "non-zero bytes after the message",
            WireError::InvalidField => "invalid field value",
            WireError::NonFinite => "non-finite float",
            WireError::OutOfOrder => "fragment out of order",
            WireError::MissingFragment => "missing fragment",
            WireError::Duplicate => "duplicate fragment",
            WireError::Timeout => "reassembly timeout",
            WireError::TooManyFragments => "too many fragments",
            WireError::BufferFull => "reassembly buffer full",
            WireError::Encode => "encode failure",
        })
    }
}

impl core::error::Error for WireError {}

/// Counts of accepted frames and of every [`WireError`] kind, kept by the decoder
/// ([`Reassembler`]). Counters wrap (u32), so a long-running node never overflows.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[allow(missing_docs)]
pub struct WireCounters {
    /// Frames accepted (single frames and fragments).
    pub frames_ok: u32,
    /// Complete messages returned.
    pub messages_ok: u32,
    pub unknown_id: u32,
    pub bad_length: u32,
    pub bad_crc: u32,
    pub decode: u32,
    pub trailing_bytes: u32,
    pub invalid_field: u32,
    pub non_finite: u32,
    pub out_of_order: u32,
    pub missing_fragment: u32,
    pub duplicate: u32,
    pub timeout: u32,
    pub too_many_fragments: u32,
    pub buffer_full: u32,
    pub encode: u32,
}

impl WireCounters {
    fn slot(&mut self, e: WireError) -> &mut u32 {
        match e {
            WireError::UnknownId => &mut self.unknown_id,
            WireError::BadLength => &mut self.bad_length,
            WireError::BadCrc => &mut self.bad_crc,
            WireError::Decode => &mut self.decode,
            WireError::TrailingBytes => &mut self.trailing_bytes,
            WireError::InvalidField => &mut self.invalid_field,
            WireError::NonFinite => &mut self.non_finite,
            WireError::OutOfOrder => &mut self.out_of_order,
            WireError::MissingFragment => &mut self.missing_fragment,
            WireError::Duplicate => &mut self.duplicate,
            WireError::Timeout => &mut self.timeout,
            WireError::TooManyFragments => &mut self.too_many_fragments,
            WireError::BufferFull => &mut self.buffer_full,
            WireError::Encode => &mut self.encode,
        }
    }

    /// Counts one occurrence of `e`.
    pub fn record(&mut self, e: WireError) {
        let c = self.slot(e);
        *c = c.wrapping_add(1);
    }

    /// The count of error kind `e`.
    pub fn count(&self, e: WireError) -> u32 {
        let mut copy = *self;
        *copy.slot(e)
    }

    /// Sum of all error counts (wrapping), e.g. for [`messages::Status::errors`].
    pub fn errors(&self) -> u32 {
        [
            self.unknown_id,
            self.bad_length,
            self.bad_crc,
            self.decode,
            self.trailing_bytes,
            self.invalid_field,
            self.non_finite,
            self.out_of_order,
            self.missing_fragment,
            self.duplicate,
            self.timeout,
            self.too_many_fragments,
            self.buffer_full,
            self.encode,
        ]
        .iter()
        .fold(0u32, |a, &b| a.wrapping_add(b))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc32c_check_value() {
        assert_eq!(crc32c(b"123456789"), 0xE306_9283);
        let mut d = crc32c_digest();
        d.update(b"1234");
        d.update(b"56789");
        assert_eq!(d.finalize(), 0xE306_9283);
    }

    #[test]
    fn crc16_check_value_and_e2e_order() {
        assert_eq!(crc16(b"123456789"), 0x29B1);
        // Identifier first (LE), then the payload.
        assert_eq!(e2e_crc16(0x3231, b"3456789"), 0x29B1);
        assert_ne!(e2e_crc16(0x030, &[1, 2, 3]), e2e_crc16(0x031, &[1, 2, 3]));
    }

    #[test]
    fn counters_count_each_kind() {
        let all = [
            WireError::UnknownId,
            WireError::BadLength,
            WireError::BadCrc,
            WireError::Decode,
            WireError::TrailingBytes,
            WireError::InvalidField,
            WireError::NonFinite,
            WireError::OutOfOrder,
            WireError::MissingFragment,
            WireError::Duplicate,
            WireError::Timeout,
            WireError::TooManyFragments,
            WireError::BufferFull,
            WireError::Encode,
        ];
        let mut c = WireCounters::default();
        for (i, e) in all.iter().enumerate() {
            for _ in 0..=i {
                c.record(*e);
            }
        }
        for (i, e) in all.iter().enumerate() {
            assert_eq!(c.count(*e), i as u32 + 1, "{e}");
        }
        assert_eq!(c.errors(), (1..=14).sum::<u32>());
    }
}
