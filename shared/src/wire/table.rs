//! Tables uploaded to the controller: their sample types, their byte encoding, and the
//! upload state machine on both ends.
//!
//! Three kinds of table ([`TableKind`]) share one upload mechanism:
//!
//! | kind | payload | largest payload | chunks |
//! |---|---|---|---|
//! | [`TableKind::Trajectory`] | samples, [`encode_table`] of [`TrajectorySample`]s | [`TRAJECTORY_TABLE_MAX_LEN`] = 7425 B | 143 |
//! | [`TableKind::Guide`] | samples, [`encode_table`] of [`GuideSample`]s | [`GUIDE_TABLE_MAX_LEN`] = 3329 B | 65 |
//! | [`TableKind::Config`] | postcard bytes of one [`Config`], [`encode_config`] | [`CONFIG_MAX_LEN`] = 368 B | 8 |
//!
//! A sample table is encoded exactly as postcard encodes a `heapless::Vec` of samples — a
//! varint sample count followed by the samples (every `f32` as 4 little-endian bytes) — so a
//! host can produce it with `postcard::to_stdvec(&vec)`. [`encode_table`] / [`decode_table`]
//! do the same sample by sample, without a table-sized temporary on the stack. A
//! configuration is `postcard::to_slice(&config)`: its fields in declaration order, so the
//! field order of [`Config`] is part of the wire format.
//!
//! Upload: the host sends [`TableBegin`] (kind, version, length, CRC-32C of the bytes), the
//! bytes in [`TableChunk`]s of [`TABLE_CHUNK_LEN`] (seq 0, 1, …), then [`TableCommit`]; the
//! controller answers [`TableAck`] or [`TableNack`]. [`upload`] produces the host's messages,
//! [`TableReceiver`] is the controller's side; [`ControllerTableReceiver`] is sized for the
//! largest payload of every kind ([`RECEIVER_CAPACITY`]).
//!
//! The receiver applies a table atomically: the bytes collect in the receiver's own buffer,
//! and only after the commit's length and CRC check *and* a successful decode (for a
//! configuration: [`decode_config`], which includes [`Config::validate`]) does the controller
//! swap the new table in. Any failure answers a [`TableNack`] and leaves the table in use
//! untouched.

use heapless::Vec;
use postcard::experimental::max_size::MaxSize;
use serde::{Deserialize, Serialize, de::DeserializeOwned};

use super::checksum::crc32c;
use super::error::WireError;
use super::messages::{
    COV_UPPER_LEN, COV3_UPPER_LEN, Message, NackReason, TABLE_CHUNK_LEN, TableAck, TableBegin,
    TableChunk, TableCommit, TableKind, TableNack,
};
use crate::config::Config;

/// Samples of the trajectory table.
pub const TRAJECTORY_CAPACITY: usize = 64;
/// Samples of one guide table.
pub const GUIDE_CAPACITY: usize = 64;

/// One sample of the trajectory fixture (seed 000 §V-A, GMR output eq. 13–14): time and a
/// Gaussian on R³×S³.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, MaxSize)]
pub struct TrajectorySample {
    /// Phase / time of the sample, s; non-decreasing along the table.
    pub t: f32,
    /// Mean pose `[x, y, z, qw, qx, qy, qz]`.
    pub mean: [f32; 7],
    /// Row-major upper triangle of the 6×6 tangent covariance.
    pub cov_upper: [f32; COV_UPPER_LEN],
}

/// One sample of a guide of seed 001 (virtual mechanism from GMR, eq. 1–15): path parameter,
/// position mean, its derivative along `s`, and the 3×3 position covariance.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, MaxSize)]
pub struct GuideSample {
    /// Path parameter `s`, non-decreasing along the table.
    pub s: f32,
    /// Mean position, m.
    pub mean: [f32; 3],
    /// Derivative of the mean with respect to `s`, m per unit `s`.
    pub dmean: [f32; 3],
    /// Row-major upper triangle of the 3×3 covariance, m².
    pub cov_upper: [f32; COV3_UPPER_LEN],
}

/// A trajectory table in memory.
pub type TrajectoryTable = Vec<TrajectorySample, TRAJECTORY_CAPACITY>;
/// A guide table in memory.
pub type GuideTable = Vec<GuideSample, GUIDE_CAPACITY>;

/// Largest encoded trajectory table, bytes.
pub const TRAJECTORY_TABLE_MAX_LEN: usize = TrajectoryTable::POSTCARD_MAX_SIZE;
/// Largest encoded guide table, bytes.
pub const GUIDE_TABLE_MAX_LEN: usize = GuideTable::POSTCARD_MAX_SIZE;
/// Largest encoded configuration ([`Config`] as postcard), bytes: 89 `f32` (356 B), 6 `bool`
/// (6 B), the one-byte tag of `guide_weighting` and the varint `joint_timeout_ticks`
/// (≤ 5 B). The default configuration takes 364 B.
pub const CONFIG_MAX_LEN: usize = Config::POSTCARD_MAX_SIZE;

const fn max(a: usize, b: usize) -> usize {
    if a > b { a } else { b }
}

/// Bytes a receiver must hold to accept the largest table of every kind: the largest of
/// [`TRAJECTORY_TABLE_MAX_LEN`] (7425), [`GUIDE_TABLE_MAX_LEN`] (3329) and
/// [`CONFIG_MAX_LEN`] (368), i.e. 7425 bytes.
pub const RECEIVER_CAPACITY: usize = max(
    TRAJECTORY_TABLE_MAX_LEN,
    max(GUIDE_TABLE_MAX_LEN, CONFIG_MAX_LEN),
);

/// The controller's upload receiver: one buffer of [`RECEIVER_CAPACITY`] bytes serves every
/// table kind (one upload at a time).
pub type ControllerTableReceiver = TableReceiver<RECEIVER_CAPACITY>;

/// The largest valid payload of a table of `kind`, bytes.
pub const fn max_len(kind: TableKind) -> usize {
    match kind {
        TableKind::Trajectory => TRAJECTORY_TABLE_MAX_LEN,
        TableKind::Guide(_) => GUIDE_TABLE_MAX_LEN,
        TableKind::Config => CONFIG_MAX_LEN,
    }
}

/// A table sample type.
pub trait TableSample: Serialize + DeserializeOwned + MaxSize {
    /// The sample's ordering key (`t` or `s`).
    fn key(&self) -> f32;
    /// True when every float is finite.
    fn is_finite(&self) -> bool;
}

fn finite(xs: &[f32]) -> bool {
    xs.iter().all(|x| x.is_finite())
}

impl TableSample for TrajectorySample {
    fn key(&self) -> f32 {
        self.t
    }
    fn is_finite(&self) -> bool {
        self.t.is_finite() && finite(&self.mean) && finite(&self.cov_upper)
    }
}

impl TableSample for GuideSample {
    fn key(&self) -> f32 {
        self.s
    }
    fn is_finite(&self) -> bool {
        self.s.is_finite() && finite(&self.mean) && finite(&self.dmean) && finite(&self.cov_upper)
    }
}

fn check_samples<S: TableSample>(samples: &[S]) -> Result<(), WireError> {
    if !samples.iter().all(S::is_finite) {
        return Err(WireError::NonFinite);
    }
    if samples.windows(2).any(|w| match w {
        [a, b] => b.key() < a.key(),
        _ => false,
    }) {
        return Err(WireError::InvalidField);
    }
    Ok(())
}

/// Encodes `samples` into `out`; returns the bytes written.
///
/// # Errors
/// [`WireError::NonFinite`], [`WireError::InvalidField`] (keys decreasing),
/// [`WireError::Encode`] when `out` is too small.
pub fn encode_table<S: TableSample>(samples: &[S], out: &mut [u8]) -> Result<usize, WireError> {
    check_samples(samples)?;
    let count = u32::try_from(samples.len()).map_err(|_| WireError::Encode)?;
    let mut pos = postcard::to_slice(&count, &mut *out)
        .map_err(|_| WireError::Encode)?
        .len();
    for s in samples {
        let rest = out.get_mut(pos..).ok_or(WireError::Encode)?;
        let n = postcard::to_slice(s, rest)
            .map_err(|_| WireError::Encode)?
            .len();
        pos = pos.checked_add(n).ok_or(WireError::Encode)?;
    }
    Ok(pos)
}

/// Decodes a table from `bytes` into `out` (cleared first). On error `out` is left cleared.
///
/// # Errors
/// [`WireError::BadLength`] (truncated, or more samples than `N`), [`WireError::Decode`],
/// [`WireError::TrailingBytes`], [`WireError::NonFinite`], [`WireError::InvalidField`].
pub fn decode_table<S: TableSample, const N: usize>(
    bytes: &[u8],
    out: &mut Vec<S, N>,
) -> Result<(), WireError> {
    out.clear();
    let r = decode_into(bytes, out);
    if r.is_err() {
        out.clear();
    }
    r
}

fn decode_into<S: TableSample, const N: usize>(
    bytes: &[u8],
    out: &mut Vec<S, N>,
) -> Result<(), WireError> {
    let err = |e| match e {
        postcard::Error::DeserializeUnexpectedEnd => WireError::BadLength,
        _ => WireError::Decode,
    };
    let (count, mut rest) = postcard::take_from_bytes::<u32>(bytes).map_err(err)?;
    let count = usize::try_from(count).map_err(|_| WireError::BadLength)?;
    if count > N {
        return Err(WireError::BadLength);
    }
    for _ in 0..count {
        let (s, r) = postcard::take_from_bytes::<S>(rest).map_err(err)?;
        out.push(s).map_err(|_| WireError::BadLength)?;
        rest = r;
    }
    if !rest.is_empty() {
        return Err(WireError::TrailingBytes);
    }
    check_samples(out)
}

/// Encodes `config` (postcard) into `out`; returns the bytes written (at most
/// [`CONFIG_MAX_LEN`]). The encoder refuses what [`decode_config`] would reject.
///
/// # Errors
/// [`WireError::InvalidField`] when [`Config::validate`] fails, [`WireError::Encode`] when
/// `out` is too small.
pub fn encode_config(config: &Config, out: &mut [u8]) -> Result<usize, WireError> {
    config.validate().map_err(|_| WireError::InvalidField)?;
    postcard::to_slice(config, out)
        .map(|s| s.len())
        .map_err(|_| WireError::Encode)
}

/// Decodes the payload of a [`TableKind::Config`] upload and validates it.
///
/// # Errors
/// [`WireError::BadLength`] when the bytes end inside the configuration (truncated; the
/// protocol's convention for a postcard message cut short), [`WireError::Decode`] for any
/// other postcard failure (e.g. a `bool` byte other than 0/1, an overlong varint),
/// [`WireError::TrailingBytes`] for bytes after it, [`WireError::InvalidField`] when
/// [`Config::validate`] rejects a value (negative length scale, NaN limit, non-unit pose …).
pub fn decode_config(bytes: &[u8]) -> Result<Config, WireError> {
    let (config, rest) = postcard::take_from_bytes::<Config>(bytes).map_err(|e| match e {
        postcard::Error::DeserializeUnexpectedEnd => WireError::BadLength,
        _ => WireError::Decode,
    })?;
    if !rest.is_empty() {
        return Err(WireError::TrailingBytes);
    }
    config.validate().map_err(|_| WireError::InvalidField)?;
    Ok(config)
}

/// The messages of one upload, in sending order: begin, chunks, commit.
///
/// # Errors
/// [`WireError::BadLength`] for more than `u16::MAX` chunks, [`WireError::InvalidField`]
/// for an invalid guide index.
pub fn upload<'a>(
    kind: TableKind,
    version: u16,
    bytes: &'a [u8],
) -> Result<impl Iterator<Item = Message> + 'a, WireError> {
    if !kind.is_valid() {
        return Err(WireError::InvalidField);
    }
    let total_len = u32::try_from(bytes.len()).map_err(|_| WireError::BadLength)?;
    if bytes.chunks(TABLE_CHUNK_LEN).len() > usize::from(u16::MAX) {
        return Err(WireError::BadLength);
    }
    let begin = Message::TableBegin(TableBegin {
        kind,
        version,
        total_len,
        crc32: crc32c(bytes),
    });
    let chunks = bytes
        .chunks(TABLE_CHUNK_LEN)
        .zip(0u16..)
        .map(move |(c, seq)| {
            let mut v = Vec::new();
            // A chunk of `chunks(TABLE_CHUNK_LEN)` always fits.
            let _ = v.extend_from_slice(c);
            Message::TableChunk(TableChunk {
                version,
                seq,
                bytes: v,
            })
        });
    let commit = Message::TableCommit(TableCommit { version });
    Ok(core::iter::once(begin)
        .chain(chunks)
        .chain(core::iter::once(commit)))
}

/// The controller's side of an upload into a `CAP`-byte buffer.
///
/// Feed it the upload messages in order; a rejection returns the [`TableNack`] to send and
/// abandons the upload (the table in use is untouched: the caller swaps only on commit).
#[derive(Debug, Clone)]
pub struct TableReceiver<const CAP: usize> {
    begin: Option<TableBegin>,
    next_seq: u16,
    /// Where the last chunk taken starts in `buf` (`None` before the first chunk of an
    /// upload): a retransmission must repeat exactly that chunk, not any tail of the bytes.
    last_start: Option<usize>,
    /// The bytes taken so far. A `heapless::Vec`, not a zeroed array: an idle receiver is
    /// then built in place without writing `CAP` bytes (a target's node is a static).
    buf: heapless::Vec<u8, CAP>,
}

impl<const CAP: usize> Default for TableReceiver<CAP> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const CAP: usize> TableReceiver<CAP> {
    /// An idle receiver.
    #[inline(always)]
    pub const fn new() -> Self {
        Self {
            begin: None,
            next_seq: 0,
            last_start: None,
            buf: heapless::Vec::new(),
        }
    }

    /// The kind of the upload in progress (`None` when idle).
    pub fn pending(&self) -> Option<TableKind> {
        self.begin.map(|b| b.kind)
    }

    /// The `TableBegin` of the upload in progress (`None` when idle).
    pub fn pending_begin(&self) -> Option<&TableBegin> {
        self.begin.as_ref()
    }

    /// Abandons the upload in progress (e.g. after a timeout); the receiver is idle after.
    pub fn abort(&mut self) {
        self.begin = None;
        self.next_seq = 0;
        self.buf.clear();
        self.last_start = None;
    }

    fn nack(&mut self, version: u16, reason: NackReason) -> TableNack {
        self.begin = None;
        TableNack { version, reason }
    }

    /// Starts (or restarts) an upload.
    ///
    /// # Errors
    /// The nack to send: [`NackReason::InvalidKind`], [`NackReason::TooLong`] (longer than the
    /// buffer or than the kind's largest valid payload, [`max_len`]).
    pub fn begin(&mut self, b: &TableBegin) -> Result<(), TableNack> {
        if !b.kind.is_valid() {
            return Err(self.nack(b.version, NackReason::InvalidKind));
        }
        let limit = max_len(b.kind).min(CAP);
        if usize::try_from(b.total_len).map_or(true, |l| l > limit) {
            return Err(self.nack(b.version, NackReason::TooLong));
        }
        self.begin = Some(*b);
        self.next_seq = 0;
        self.buf.clear();
        self.last_start = None;
        Ok(())
    }

    /// Takes one chunk.
    ///
    /// # Errors
    /// The nack to send: [`NackReason::UnknownVersion`], [`NackReason::OutOfOrder`] (a chunk
    /// skipped, or repeated with other bytes; the last chunk repeated as it was is ignored),
    /// [`NackReason::TooLong`].
    pub fn chunk(&mut self, c: &TableChunk) -> Result<(), TableNack> {
        let Some(b) = self.begin.filter(|b| b.version == c.version) else {
            return Err(TableNack {
                version: c.version,
                reason: NackReason::UnknownVersion,
            });
        };
        if c.seq != self.next_seq {
            // The chunk just taken, delivered again (a retransmission after a missed ACK):
            // the same bytes at the same place, nothing to do. Only that whole chunk: an
            // empty chunk or a tail of it is "repeated with other bytes" (found by the
            // `table_receiver` fuzz target).
            let again = c.seq.wrapping_add(1) == self.next_seq
                && self
                    .last_start
                    .and_then(|start| self.buf.get(start..))
                    .is_some_and(|last| last == c.bytes.as_slice());
            if again {
                return Ok(());
            }
            return Err(self.nack(c.version, NackReason::OutOfOrder));
        }
        let start = self.buf.len();
        let end = start.saturating_add(c.bytes.len());
        let total = usize::try_from(b.total_len).unwrap_or(usize::MAX);
        if end > total || self.buf.extend_from_slice(&c.bytes).is_err() {
            return Err(self.nack(c.version, NackReason::TooLong));
        }
        self.last_start = Some(start);
        self.next_seq = self.next_seq.wrapping_add(1);
        Ok(())
    }

    /// Ends the upload; returns the ack to send (with the table kind) and the table's bytes.
    /// Decode them ([`decode_table`] for samples, [`decode_config`] for a configuration) into a
    /// new value and swap it in only on success; on a decode error send
    /// [`NackReason::DecodeFailed`] instead of the ack.
    ///
    /// # Errors
    /// The nack to send: [`NackReason::UnknownVersion`], [`NackReason::LengthMismatch`],
    /// [`NackReason::CrcMismatch`].
    pub fn commit(&mut self, c: &TableCommit) -> Result<(TableAck, &[u8]), TableNack> {
        let Some(b) = self.begin.filter(|b| b.version == c.version) else {
            return Err(TableNack {
                version: c.version,
                reason: NackReason::UnknownVersion,
            });
        };
        if usize::try_from(b.total_len).ok() != Some(self.buf.len()) {
            return Err(self.nack(c.version, NackReason::LengthMismatch));
        }
        if crc32c(&self.buf) != b.crc32 {
            return Err(self.nack(c.version, NackReason::CrcMismatch));
        }
        self.begin = None;
        let ack = TableAck {
            kind: b.kind,
            version: b.version,
        };
        Ok((ack, self.buf.as_slice()))
    }

    /// [`TableReceiver::commit`] of a [`TableKind::Config`] upload, decoded and validated
    /// ([`decode_config`]): the ack to send and the new configuration, to be swapped in whole.
    ///
    /// # Errors
    /// The nack to send: those of [`TableReceiver::commit`], [`NackReason::InvalidKind`] when
    /// the committed upload is not a configuration, [`NackReason::DecodeFailed`] when the bytes
    /// are not a valid [`Config`].
    pub fn commit_config(&mut self, c: &TableCommit) -> Result<(TableAck, Config), TableNack> {
        let (ack, bytes) = self.commit(c)?;
        let nack = |reason| TableNack {
            version: ack.version,
            reason,
        };
        if ack.kind != TableKind::Config {
            return Err(nack(NackReason::InvalidKind));
        }
        let config = decode_config(bytes).map_err(|_| nack(NackReason::DecodeFailed))?;
        Ok((ack, config))
    }
}

const _: () = assert!(TRAJECTORY_TABLE_MAX_LEN == 1 + TRAJECTORY_CAPACITY * 116);
const _: () = assert!(GUIDE_TABLE_MAX_LEN == 1 + GUIDE_CAPACITY * 52);
const _: () = assert!(CONFIG_MAX_LEN == 89 * 4 + 6 + 1 + 5);
const _: () = assert!(RECEIVER_CAPACITY >= TRAJECTORY_TABLE_MAX_LEN);
const _: () = assert!(RECEIVER_CAPACITY >= GUIDE_TABLE_MAX_LEN);
const _: () = assert!(RECEIVER_CAPACITY >= CONFIG_MAX_LEN);
const _: () = assert!(RECEIVER_CAPACITY == TRAJECTORY_TABLE_MAX_LEN);
