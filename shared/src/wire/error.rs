//! The one error type of the protocol and the counters of its kinds.

use core::fmt;

/// Why a frame, a fragment or a message was rejected.
///
/// One enum for the whole protocol; every malformed input maps to exactly one variant and is
/// counted in [`WireCounters`]. `#[non_exhaustive]`: match with a wildcard arm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum WireError {
    /// The identifier is not in the plan of [`crate::wire::ids`], or it is a 29-bit identifier.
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
    /// An authenticated frame ([`crate::wire::secoc`]) whose MAC does not verify at the
    /// reconstructed freshness value: forged, replayed, from before a restart, corrupted,
    /// or no key provisioned.
    Unauthentic,
    /// Sender side: the receiver's freshness (boot, epoch) is not known yet, so the frame
    /// cannot be signed.
    NoFreshness,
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
            WireError::Unauthentic => {
                "authentication failed (MAC mismatch: forged, replayed or stale)"
            }
            WireError::NoFreshness => "no freshness value for the receiver yet (no Status heard)",
        })
    }
}

impl core::error::Error for WireError {}

/// Counts of accepted frames and of every [`WireError`] kind, kept by the decoder
/// ([`crate::wire::Reassembler`]). Counters wrap (u32), so a long-running node never overflows.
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
    #[serde(default)]
    pub unauthentic: u32,
    #[serde(default)]
    pub no_freshness: u32,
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
            WireError::Unauthentic => &mut self.unauthentic,
            WireError::NoFreshness => &mut self.no_freshness,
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

    /// Sum of all error counts (wrapping), e.g. for [`crate::wire::messages::Status::errors`].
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
            self.unauthentic,
            self.no_freshness,
        ]
        .iter()
        .fold(0u32, |a, &b| a.wrapping_add(b))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
            WireError::Unauthentic,
            WireError::NoFreshness,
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
        assert_eq!(c.errors(), (1..=16).sum::<u32>());
    }
}
