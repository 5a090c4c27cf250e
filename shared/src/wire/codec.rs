//! Messages ⇄ CAN frames: single frames, fragmentation and reassembly.
//!
//! Each identifier has one of three framings ([`framing`]):
//!
//! * **fixed** — the cyclic messages, one CAN FD frame with the byte layout of
//!   [`super::layout`], ending with an end-to-end CRC-16 over the identifier and payload;
//! * **single** — one postcard-encoded frame: a classic frame when the encoding is at most
//!   8 bytes, otherwise a CAN FD frame zero-padded to the next valid FD length;
//! * **fragmented** — postcard bytes split over up to [`MAX_FRAGMENTS`] CAN FD frames, each
//!   starting with a one-byte header, the last one ending with a CRC-32C (the authenticator
//!   trailer for an authenticated kind, below).
//!
//! Fragment header (byte 0 of every fragment):
//!
//! | bits | field |
//! |---|---|
//! | 7..4 | message counter (mod 16), the same in all fragments of one message |
//! | 3..2 | fragment index, 0-based |
//! | 1..0 | fragment count − 1 |
//!
//! Every fragment but the last is a full 64-byte frame (header + 63 postcard bytes). The last
//! fragment is `[header][remaining postcard bytes][zero padding][CRC-32C LE]`, its length the
//! smallest valid FD length that holds them; the CRC is computed over the identifier as two
//! little-endian bytes followed by all postcard and padding bytes of the message (so a stream
//! delivered under the wrong identifier fails the check).
//!
//! **Authenticated kinds** ([`super::secoc`]: SYNC, vision, table uploads, freshness sync) end
//! with a 5-byte authenticator trailer (freshness byte ‖ 32-bit MAC), always the last bytes
//! of the (last) frame: a fixed layout is followed by it, a single frame is
//! `[postcard][zero padding][trailer]` of the smallest length that holds both, and in a
//! fragmented message the trailer takes the place of the CRC-32C (a 32-bit MAC detects a
//! corrupted stream as a 32-bit check would; both would not fit two frames). The MAC covers
//! the identifier and every byte before the trailer; it is checked before the bytes are parsed.
//!
//! [`Reassembler`] parses untrusted frames of all three framings and turns every malformed
//! input into a [`WireError`], counted in its [`WireCounters`]; its [`Verify`] decides whether
//! an authenticated frame is authentic ([`super::secoc::Verifier`] in the controller,
//! [`Unverified`] for monitors).

use heapless::Vec;
use postcard::experimental::max_size::MaxSize;
use serde::{Deserialize, Serialize};

use super::checksum::crc32c_digest;
use super::error::{WireCounters, WireError};
use super::ids::{MessageKind, message_table};
use super::layout;
use super::messages::{
    FreshnessSync, GuideTelemetry, LoopTiming, Message, TableAck, TableBegin, TableChunk,
    TableCommit, TableNack, Telemetry, VisionClear, VisionExpert, VisionFrameEnd, VisionRemove,
};
use super::secoc::{self, NoSign, Sign, TRAILER_LEN, Unverified, Verify};
use crate::frame::{Frame, MAX_CLASSIC_LEN, MAX_FD_LEN, fd_padded_len};

/// Bytes of fragment header.
pub const FRAGMENT_HEADER_LEN: usize = 1;
/// Message bytes carried by a full fragment.
pub const FRAGMENT_PAYLOAD: usize = MAX_FD_LEN - FRAGMENT_HEADER_LEN;
/// Most fragments one message may have (the header's 2-bit count).
pub const MAX_FRAGMENTS: usize = 4;
/// Bytes of the CRC-32C that ends a fragmented message.
pub const CRC_LEN: usize = 4;
/// Most bytes of one fragmented message: postcard bytes, padding and CRC.
pub const MAX_STREAM_LEN: usize = MAX_FRAGMENTS * FRAGMENT_PAYLOAD;
/// Default time after the last fragment before an incomplete message is dropped, µs.
pub const DEFAULT_TIMEOUT_US: u64 = 50_000;

/// How a message kind is put on the bus.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Framing {
    /// One CAN FD frame with a fixed byte layout of this length.
    Fixed(usize),
    /// One postcard frame (classic if ≤ 8 bytes, otherwise FD, padded).
    Single,
    /// Fragmented postcard, at most this many fragments.
    Fragmented(usize),
}

/// The worst-case postcard size of one table line's payload; 0 for a fixed layout.
macro_rules! postcard_max {
    (fixed $name:ident) => {
        0
    };
    (postcard $name:ident) => {
        $name::POSTCARD_MAX_SIZE
    };
}

macro_rules! max_postcard_len {
    ($( $name:ident $(($param:ident $field:ident))? = $base:ident => $sender:expr, $encoding:ident; )*) => {
        /// The worst-case postcard size of a kind (its [`MaxSize`]); 0 for fixed layouts.
        pub const fn max_postcard_len(kind: MessageKind) -> usize {
            match kind {
                $( MessageKind::$name { .. } => postcard_max!($encoding $name), )*
            }
        }
    };
}
message_table!(max_postcard_len);

/// True when frames of `kind` end with an authenticator trailer ([`super::secoc`]).
pub const fn is_authenticated(kind: MessageKind) -> bool {
    secoc::is_authenticated(kind.id())
}

/// Bytes that end a fragmented message of `kind`: the authenticator trailer for an
/// authenticated kind, otherwise the CRC-32C.
pub const fn stream_tail_len(kind: MessageKind) -> usize {
    if is_authenticated(kind) {
        TRAILER_LEN
    } else {
        CRC_LEN
    }
}

/// Fragments needed for `postcard_len` bytes of a message of `kind` (plus its tail).
pub const fn fragments_for(kind: MessageKind, postcard_len: usize) -> usize {
    (postcard_len + stream_tail_len(kind)).div_ceil(FRAGMENT_PAYLOAD)
}

/// Length of a single frame carrying `n` bytes (postcard bytes, plus the trailer of an
/// authenticated kind): classic up to 8 bytes, otherwise the next valid FD length.
const fn single_len(n: usize) -> Option<usize> {
    if n <= MAX_CLASSIC_LEN {
        Some(n)
    } else {
        fd_padded_len(n)
    }
}

/// Bytes of authenticator trailer in a single or fixed frame of `kind`.
const fn trailer_len(kind: MessageKind) -> usize {
    if is_authenticated(kind) {
        TRAILER_LEN
    } else {
        0
    }
}

/// The framing of `kind`.
pub const fn framing(kind: MessageKind) -> Framing {
    if let Some(len) = layout::fixed_len(kind) {
        return Framing::Fixed(len);
    }
    let max = max_postcard_len(kind);
    if max + trailer_len(kind) <= MAX_FD_LEN {
        Framing::Single
    } else {
        Framing::Fragmented(fragments_for(kind, max))
    }
}

/// Header byte of fragment `index` of `count` of message `counter`.
const fn header(counter: u8, index: usize, count: usize) -> u8 {
    ((counter & 0x0F) << 4) | (((index & 3) as u8) << 2) | ((count.wrapping_sub(1) & 3) as u8)
}

/// `(counter, index, count)` of a header byte.
const fn parse_header(h: u8) -> (u8, u8, u8) {
    (h >> 4, (h >> 2) & 3, (h & 3) + 1)
}

fn postcard_err(e: postcard::Error) -> WireError {
    match e {
        postcard::Error::DeserializeUnexpectedEnd => WireError::BadLength,
        _ => WireError::Decode,
    }
}

/// `put(m, buf)` for a postcard table line, `Err(Encode)` for a fixed layout.
macro_rules! put_postcard {
    (fixed $put:ident $m:ident $buf:ident) => {{
        let _ = ($m, $buf);
        Err(WireError::Encode)
    }};
    (postcard $put:ident $m:ident $buf:ident) => {
        $put($m, $buf)
    };
}

/// `take(bytes, Message::Name)` for a postcard table line, `Err(UnknownId)` for a fixed
/// layout.
macro_rules! take_postcard {
    (fixed $take:ident $bytes:ident $name:ident) => {{
        let _ = $bytes;
        Err(WireError::UnknownId)
    }};
    (postcard $take:ident $bytes:ident $name:ident) => {
        $take($bytes, Message::$name)
    };
}

macro_rules! postcard_codec {
    ($( $name:ident $(($param:ident $field:ident))? = $base:ident => $sender:expr, $encoding:ident; )*) => {
        /// Serialises the postcard-encoded payload of `msg` into `buf`; returns its length.
        fn to_postcard(msg: &Message, buf: &mut [u8]) -> Result<usize, WireError> {
            fn put<T: Serialize>(v: &T, buf: &mut [u8]) -> Result<usize, WireError> {
                postcard::to_slice(v, buf)
                    .map(|s| s.len())
                    .map_err(|_| WireError::Encode)
            }
            match msg {
                $( Message::$name(m) => put_postcard!($encoding put m buf), )*
            }
        }

        /// Parses the postcard payload of `kind` from the front of `bytes`; returns the message
        /// and the bytes it used.
        fn from_postcard(kind: MessageKind, bytes: &[u8]) -> Result<(Message, usize), WireError> {
            fn take<'a, T: Deserialize<'a>>(
                bytes: &'a [u8],
                wrap: fn(T) -> Message,
            ) -> Result<(Message, usize), WireError> {
                let (v, rest) = postcard::take_from_bytes::<T>(bytes).map_err(postcard_err)?;
                Ok((wrap(v), bytes.len().saturating_sub(rest.len())))
            }
            match kind {
                $( MessageKind::$name { .. } => take_postcard!($encoding take bytes $name), )*
            }
        }
    };
}
message_table!(postcard_codec);

/// Checks the semantic validity every decoded message must have.
fn validate(msg: Message) -> Result<Message, WireError> {
    if !msg.is_finite() {
        Err(WireError::NonFinite)
    } else if !msg.is_valid() {
        Err(WireError::InvalidField)
    } else {
        Ok(msg)
    }
}

fn frame(id: u16, data: &[u8], fd: bool) -> Result<Frame, WireError> {
    let f = if fd {
        Frame::fd(u32::from(id), data)
    } else {
        Frame::classic(u32::from(id), data)
    };
    f.map_err(|_| WireError::Encode)
}

/// Writes the trailer for the `len` bytes before it at `buf[len..len + TRAILER_LEN]`.
fn seal(id: u16, buf: &mut [u8], len: usize, signer: &mut impl Sign) -> Result<usize, WireError> {
    let t = signer.sign(id, slice(buf, len)?)?;
    let end = len + TRAILER_LEN;
    buf.get_mut(len..end)
        .ok_or(WireError::Encode)?
        .copy_from_slice(&t);
    Ok(end)
}

fn slice(buf: &[u8], len: usize) -> Result<&[u8], WireError> {
    buf.get(..len).ok_or(WireError::Encode)
}

/// Encodes `msg` into its CAN frames and hands each one to `emit`, in order; returns the
/// number of frames. `counter` is the message counter of a fragmented message (only its low
/// four bits are sent); single frames ignore it. Nothing is emitted when an error is returned.
/// Authenticated kinds cannot be encoded without a signer ([`encode_signed`]).
///
/// # Errors
/// [`WireError::NonFinite`] for a NaN/∞ float, [`WireError::InvalidField`] for an undefined
/// guide index, [`WireError::Encode`] if serialisation fails (a bug) or the kind is
/// authenticated.
pub fn encode<F: FnMut(Frame)>(
    msg: &Message,
    counter: u8,
    emit: &mut F,
) -> Result<usize, WireError> {
    encode_signed(msg, counter, &mut NoSign, emit)
}

/// [`encode`] with `signer` sealing the frames of an authenticated kind.
///
/// # Errors
/// As [`encode`], and the signer's ([`WireError::NoFreshness`]).
pub fn encode_signed<F: FnMut(Frame)>(
    msg: &Message,
    counter: u8,
    signer: &mut impl Sign,
    emit: &mut F,
) -> Result<usize, WireError> {
    let frames = encode_frames_signed(msg, counter, signer)?;
    let n = frames.len();
    for f in frames {
        emit(f);
    }
    Ok(n)
}

/// As [`encode`], returning the frames in a fixed-capacity vector.
///
/// # Errors
/// As [`encode`].
pub fn encode_frames(msg: &Message, counter: u8) -> Result<Vec<Frame, MAX_FRAGMENTS>, WireError> {
    encode_frames_signed(msg, counter, &mut NoSign)
}

/// As [`encode_signed`], returning the frames in a fixed-capacity vector.
///
/// # Errors
/// As [`encode_signed`].
pub fn encode_frames_signed(
    msg: &Message,
    counter: u8,
    signer: &mut impl Sign,
) -> Result<Vec<Frame, MAX_FRAGMENTS>, WireError> {
    let msg = validate(msg.clone())?;
    let kind = msg.kind();
    let id = kind.id();
    let auth = is_authenticated(kind);
    let mut out = Vec::new();
    let mut buf = [0u8; MAX_STREAM_LEN];
    match framing(kind) {
        Framing::Fixed(_) => {
            let mut len = layout::emit(&msg, &mut buf)?.ok_or(WireError::Encode)?;
            if auth {
                len = seal(id, &mut buf, len, signer)?;
            }
            out.push(frame(id, slice(&buf, len)?, true)?)
                .map_err(|_| WireError::Encode)?;
        }
        Framing::Single => {
            let n = to_postcard(&msg, &mut buf)?;
            let t = trailer_len(kind);
            let mut len = single_len(n + t).ok_or(WireError::Encode)?;
            if auth {
                // Zero padding between the postcard bytes and the trailer (`buf` is zeroed).
                len = seal(id, &mut buf, len - t, signer)?;
            }
            out.push(frame(id, slice(&buf, len)?, len > MAX_CLASSIC_LEN)?)
                .map_err(|_| WireError::Encode)?;
        }
        Framing::Fragmented(_) => {
            let n = to_postcard(&msg, &mut buf)?;
            let tail = stream_tail_len(kind);
            let count = fragments_for(kind, n);
            if count > MAX_FRAGMENTS {
                return Err(WireError::TooManyFragments);
            }
            let last = count.saturating_sub(1);
            let last_start = last.saturating_mul(FRAGMENT_PAYLOAD);
            let in_last = n.saturating_sub(last_start);
            let last_len =
                fd_padded_len(FRAGMENT_HEADER_LEN + in_last + tail).ok_or(WireError::Encode)?;
            // Postcard bytes plus the zero padding of the last fragment (`buf` is zeroed
            // beyond `n`); the CRC or MAC covers the identifier and all of them.
            let stream_len = last_start + last_len - FRAGMENT_HEADER_LEN - tail;
            let mut sum = [0u8; TRAILER_LEN];
            let sum = if auth {
                sum = signer.sign(id, slice(&buf, stream_len)?)?;
                slice(&sum, TRAILER_LEN)?
            } else {
                let mut crc = crc32c_digest();
                crc.update(&id.to_le_bytes());
                crc.update(slice(&buf, stream_len)?);
                sum.get_mut(..CRC_LEN)
                    .ok_or(WireError::Encode)?
                    .copy_from_slice(&crc.finalize().to_le_bytes());
                slice(&sum, CRC_LEN)?
            };
            for index in 0..count {
                let start = index.saturating_mul(FRAGMENT_PAYLOAD);
                let mut f = [0u8; MAX_FD_LEN];
                let (h, body) = f.split_first_mut().ok_or(WireError::Encode)?;
                *h = header(counter, index, count);
                let len = if index < last {
                    let chunk = buf
                        .get(start..start + FRAGMENT_PAYLOAD)
                        .ok_or(WireError::Encode)?;
                    body.copy_from_slice(chunk);
                    MAX_FD_LEN
                } else {
                    let rest = buf.get(start..stream_len).ok_or(WireError::Encode)?;
                    body.get_mut(..rest.len())
                        .ok_or(WireError::Encode)?
                        .copy_from_slice(rest);
                    let dst = body
                        .get_mut(rest.len()..rest.len() + tail)
                        .ok_or(WireError::Encode)?;
                    // `sum` holds `tail` bytes; a zip needs no length check that could panic.
                    for (d, s) in dst.iter_mut().zip(sum) {
                        *d = *s;
                    }
                    last_len
                };
                out.push(frame(id, slice(&f, len)?, true)?)
                    .map_err(|_| WireError::Encode)?;
            }
        }
    }
    Ok(out)
}

/// A sender: encodes messages with a message counter that advances per fragmented message,
/// sealing authenticated kinds with its signer `S` ([`NoSign`]: it sends none).
#[derive(Debug, Clone, Default)]
pub struct Encoder<S: Sign = NoSign> {
    counter: u8,
    signer: S,
}

impl Encoder {
    /// A sender of unauthenticated kinds whose first fragmented message has counter 0.
    pub const fn new() -> Self {
        Self {
            counter: 0,
            signer: NoSign,
        }
    }
}

impl<S: Sign> Encoder<S> {
    /// A sender that seals authenticated kinds with `signer`.
    pub const fn with_signer(signer: S) -> Self {
        Self { counter: 0, signer }
    }

    /// The signer.
    pub fn signer(&self) -> &S {
        &self.signer
    }

    /// The signer, to update its freshness.
    pub fn signer_mut(&mut self) -> &mut S {
        &mut self.signer
    }

    /// Encodes `msg` (see [`encode_signed`]) and advances the counter if it was fragmented.
    ///
    /// # Errors
    /// As [`encode_signed`].
    pub fn encode<F: FnMut(Frame)>(
        &mut self,
        msg: &Message,
        emit: &mut F,
    ) -> Result<usize, WireError> {
        let n = encode_signed(msg, self.counter, &mut self.signer, emit)?;
        if matches!(framing(msg.kind()), Framing::Fragmented(_)) {
            self.counter = self.counter.wrapping_add(1) & 0x0F;
        }
        Ok(n)
    }
}

/// The kind of a received frame.
fn kind_of(frame: &Frame) -> Result<MessageKind, WireError> {
    if frame.is_extended() {
        return Err(WireError::UnknownId);
    }
    let id = u16::try_from(frame.id()).map_err(|_| WireError::UnknownId)?;
    MessageKind::from_id(id).ok_or(WireError::UnknownId)
}

/// Splits an authenticated frame's bytes into the authentic part and its trailer, and has
/// `verifier` check them; returns the authentic part.
fn open<'a>(id: u16, data: &'a [u8], verifier: &mut impl Verify) -> Result<&'a [u8], WireError> {
    let split = data
        .len()
        .checked_sub(TRAILER_LEN)
        .ok_or(WireError::BadLength)?;
    let (body, trailer) = data.split_at_checked(split).ok_or(WireError::BadLength)?;
    let trailer: &[u8; TRAILER_LEN] = trailer.try_into().map_err(|_| WireError::BadLength)?;
    verifier.verify(id, body, trailer)?;
    Ok(body)
}

/// Decodes a frame of a fixed or single framing, **without authenticating it** (the
/// trailer of an authenticated kind is stripped unchecked: for monitors and logs). `Ok(None)`
/// for a frame of a fragmented kind (give it to a [`Reassembler`]).
///
/// # Errors
/// Any [`WireError`] but the fragment ones.
pub fn decode_single(frame: &Frame) -> Result<Option<Message>, WireError> {
    decode_single_verified(frame, &mut Unverified)
}

/// [`decode_single`] with `verifier` checking the trailer of an authenticated kind before
/// anything else is parsed (after the length).
///
/// # Errors
/// As [`decode_single`], and [`WireError::Unauthentic`].
pub fn decode_single_verified(
    frame: &Frame,
    verifier: &mut impl Verify,
) -> Result<Option<Message>, WireError> {
    let kind = kind_of(frame)?;
    let mut data = frame.data();
    let auth = is_authenticated(kind);
    match framing(kind) {
        Framing::Fixed(len) => {
            if auth {
                if data.len() != len + TRAILER_LEN {
                    return Err(WireError::BadLength);
                }
                data = open(kind.id(), data, verifier)?;
            }
            layout::parse(kind, data).map(Some)
        }
        Framing::Single => {
            let len = data.len();
            if auth {
                data = open(kind.id(), data, verifier)?;
            }
            let (msg, used) = from_postcard(kind, data)?;
            check_padding(
                data.get(used..).unwrap_or(&[]),
                used + trailer_len(kind),
                len,
            )?;
            validate(msg).map(Some)
        }
        Framing::Fragmented(_) => Ok(None),
    }
}

/// Checks that `rest` (after the message bytes, `needed` bytes with the trailer, in a
/// `len`-byte payload) is minimal zero padding: none up to 8 bytes, otherwise up to the next
/// valid FD length.
fn check_padding(rest: &[u8], needed: usize, len: usize) -> Result<(), WireError> {
    if rest.iter().any(|&b| b != 0) {
        return Err(WireError::TrailingBytes);
    }
    if single_len(needed) == Some(len) {
        Ok(())
    } else {
        Err(WireError::BadLength)
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum SlotState {
    Free,
    Assembling,
    /// Completed; remembered to recognise repeated fragments until the timeout.
    Done,
}

#[derive(Debug, Clone)]
struct Slot {
    state: SlotState,
    id: u16,
    counter: u8,
    count: u8,
    next: u8,
    len: usize,
    last_us: u64,
    buf: [u8; MAX_STREAM_LEN],
}

impl Slot {
    const EMPTY: Slot = Slot {
        state: SlotState::Free,
        id: 0,
        counter: 0,
        count: 0,
        next: 0,
        len: 0,
        last_us: 0,
        buf: [0; MAX_STREAM_LEN],
    };

    fn is(&self, state: SlotState, id: u16, counter: u8) -> bool {
        self.state == state && self.id == id && self.counter == counter
    }

    fn append(&mut self, bytes: &[u8]) -> Result<(), WireError> {
        let end = self
            .len
            .checked_add(bytes.len())
            .ok_or(WireError::BadLength)?;
        self.buf
            .get_mut(self.len..end)
            .ok_or(WireError::BadLength)?
            .copy_from_slice(bytes);
        self.len = end;
        Ok(())
    }
}

/// The receiving side: decodes frames of every framing and reassembles fragmented messages
/// in up to `SLOTS` buffers (several messages may be in flight per identifier, told apart by
/// their message counter). `V` checks the trailer of authenticated kinds: the default,
/// [`Unverified`], does not authenticate (monitors, logs); a node that acts on frames uses
/// [`super::secoc::Verifier`] through [`Reassembler::with_verifier`].
///
/// Memory is fixed: `SLOTS × (MAX_STREAM_LEN + 24)` bytes. Fragments of one message must
/// arrive in order (CAN keeps the order of one sender's frames on one identifier); repeats
/// are reported as [`WireError::Duplicate`] and otherwise ignored. A completed message is
/// remembered (to recognise repeats of its fragments) until the next message on its
/// identifier starts, its slot is needed, or the timeout passes.
#[derive(Debug, Clone)]
pub struct Reassembler<const SLOTS: usize = 4, V: Verify = Unverified> {
    slots: [Slot; SLOTS],
    timeout_us: u64,
    counters: WireCounters,
    verifier: V,
}

impl<const SLOTS: usize> Default for Reassembler<SLOTS> {
    fn default() -> Self {
        Self::new(DEFAULT_TIMEOUT_US)
    }
}

impl<const SLOTS: usize> Reassembler<SLOTS> {
    /// A reassembler that drops an incomplete message `timeout_us` after its last fragment
    /// and does not authenticate.
    pub const fn new(timeout_us: u64) -> Self {
        Self::with_verifier(timeout_us, Unverified)
    }
}

impl<const SLOTS: usize, V: Verify> Reassembler<SLOTS, V> {
    const SLOTS_OK: () = assert!(SLOTS >= 1, "at least one reassembly slot");

    /// A reassembler whose `verifier` checks authenticated kinds.
    #[inline(always)]
    pub const fn with_verifier(timeout_us: u64, verifier: V) -> Self {
        let () = Self::SLOTS_OK;
        Self {
            verifier,
            slots: [Slot::EMPTY; SLOTS],
            timeout_us,
            counters: WireCounters {
                frames_ok: 0,
                messages_ok: 0,
                unknown_id: 0,
                bad_length: 0,
                bad_crc: 0,
                decode: 0,
                trailing_bytes: 0,
                invalid_field: 0,
                non_finite: 0,
                out_of_order: 0,
                missing_fragment: 0,
                duplicate: 0,
                timeout: 0,
                too_many_fragments: 0,
                buffer_full: 0,
                encode: 0,
                unauthentic: 0,
                no_freshness: 0,
            },
        }
    }

    /// The counters of accepted frames and of every error kind.
    pub fn counters(&self) -> &WireCounters {
        &self.counters
    }

    /// The verifier.
    pub fn verifier(&self) -> &V {
        &self.verifier
    }

    /// The verifier, to change its state (a new freshness epoch).
    pub fn verifier_mut(&mut self) -> &mut V {
        &mut self.verifier
    }

    /// Messages currently being reassembled.
    pub fn in_flight(&self) -> usize {
        self.slots
            .iter()
            .filter(|s| s.state == SlotState::Assembling)
            .count()
    }

    /// Drops incomplete messages whose last fragment is older than the timeout (each counted
    /// as [`WireError::Timeout`]) and forgets completed ones; returns how many were dropped.
    /// [`Reassembler::push`] calls it first, so calling it yourself is only needed to notice
    /// a timeout while no frames arrive.
    pub fn expire(&mut self, now_us: u64) -> usize {
        let mut dropped = 0;
        for s in self.slots.iter_mut() {
            if s.state != SlotState::Free && now_us.saturating_sub(s.last_us) > self.timeout_us {
                if s.state == SlotState::Assembling {
                    dropped += 1;
                    self.counters.record(WireError::Timeout);
                }
                s.state = SlotState::Free;
            }
        }
        dropped
    }

    /// Takes one received frame at time `now_us` (any monotonic µs clock). Returns a complete
    /// message, `Ok(None)` for an accepted fragment of an incomplete one, or the reason the
    /// frame was rejected (also counted in [`Reassembler::counters`]).
    ///
    /// # Errors
    /// Any [`WireError`] but [`WireError::Encode`] and [`WireError::Timeout`] (timeouts are
    /// only counted).
    pub fn push(&mut self, frame: &Frame, now_us: u64) -> Result<Option<Message>, WireError> {
        self.expire(now_us);
        let r = self.push_inner(frame, now_us);
        match &r {
            Ok(Some(_)) => {
                self.counters.frames_ok = self.counters.frames_ok.wrapping_add(1);
                self.counters.messages_ok = self.counters.messages_ok.wrapping_add(1);
            }
            Ok(None) => self.counters.frames_ok = self.counters.frames_ok.wrapping_add(1),
            Err(e) => self.counters.record(*e),
        }
        r
    }

    fn push_inner(&mut self, frame: &Frame, now_us: u64) -> Result<Option<Message>, WireError> {
        let kind = kind_of(frame)?;
        match framing(kind) {
            Framing::Fixed(_) | Framing::Single => {
                decode_single_verified(frame, &mut self.verifier)
            }
            Framing::Fragmented(max) => self.fragment(kind, frame.data(), max, now_us),
        }
    }

    fn fragment(
        &mut self,
        kind: MessageKind,
        data: &[u8],
        max: usize,
        now_us: u64,
    ) -> Result<Option<Message>, WireError> {
        let (&h, body) = data.split_first().ok_or(WireError::BadLength)?;
        let (counter, index, count) = parse_header(h);
        if usize::from(count) > max || index >= count {
            return Err(WireError::TooManyFragments);
        }
        let last = index + 1 == count;
        if !last && data.len() != MAX_FD_LEN {
            return Err(WireError::BadLength);
        }
        if last && data.len() < FRAGMENT_HEADER_LEN + stream_tail_len(kind) {
            return Err(WireError::BadLength);
        }
        let id = kind.id();

        let si = if let Some(si) = self
            .slots
            .iter()
            .position(|s| s.is(SlotState::Assembling, id, counter))
        {
            let s = self.slots.get_mut(si).ok_or(WireError::BufferFull)?;
            if count != s.count {
                s.state = SlotState::Free;
                return Err(WireError::OutOfOrder);
            }
            if index.wrapping_add(1) == s.next {
                return Err(WireError::Duplicate);
            }
            if index < s.next {
                s.state = SlotState::Free;
                return Err(WireError::OutOfOrder);
            }
            if index > s.next {
                s.state = SlotState::Free;
                return Err(WireError::MissingFragment);
            }
            si
        } else if self
            .slots
            .iter()
            .any(|s| s.is(SlotState::Done, id, counter) && s.count == count)
        {
            return Err(WireError::Duplicate);
        } else if index != 0 {
            return Err(WireError::MissingFragment);
        } else {
            // A new message on this identifier: forget the completed ones before it (their
            // repeats can no longer be told from a new message once the 4-bit counter wraps).
            for s in self.slots.iter_mut() {
                if s.state == SlotState::Done && s.id == id {
                    s.state = SlotState::Free;
                }
            }
            // A free slot, else the oldest completed one.
            let si = self
                .slots
                .iter()
                .position(|s| s.state == SlotState::Free)
                .or_else(|| {
                    self.slots
                        .iter()
                        .enumerate()
                        .filter(|(_, s)| s.state == SlotState::Done)
                        .min_by_key(|(_, s)| s.last_us)
                        .map(|(i, _)| i)
                })
                .ok_or(WireError::BufferFull)?;
            let s = self.slots.get_mut(si).ok_or(WireError::BufferFull)?;
            s.state = SlotState::Assembling;
            s.id = id;
            s.counter = counter;
            s.count = count;
            s.next = 0;
            s.len = 0;
            si
        };

        let s = self.slots.get_mut(si).ok_or(WireError::BufferFull)?;
        s.last_us = now_us;
        s.next = s.next.wrapping_add(1);
        if !last {
            if let Err(e) = s.append(body) {
                s.state = SlotState::Free;
                return Err(e);
            }
            return Ok(None);
        }
        let r = finish(s, id, kind, body, data.len(), &mut self.verifier);
        s.state = if r.is_ok() {
            SlotState::Done
        } else {
            SlotState::Free
        };
        r.map(Some)
    }
}

/// Completes a message with its last fragment's `body` (after the header).
fn finish(
    s: &mut Slot,
    id: u16,
    kind: MessageKind,
    body: &[u8],
    frame_len: usize,
    verifier: &mut impl Verify,
) -> Result<Message, WireError> {
    let tail_len = stream_tail_len(kind);
    let split = body
        .len()
        .checked_sub(tail_len)
        .ok_or(WireError::BadLength)?;
    let (tail, check) = body.split_at_checked(split).ok_or(WireError::BadLength)?;
    s.append(tail)?;
    let stream = s.buf.get(..s.len).ok_or(WireError::BadLength)?;
    if is_authenticated(kind) {
        let trailer: &[u8; TRAILER_LEN] = check.try_into().map_err(|_| WireError::BadLength)?;
        verifier.verify(id, stream, trailer)?;
    } else {
        let mut d = crc32c_digest();
        d.update(&id.to_le_bytes());
        d.update(stream);
        let want = u32::from_le_bytes(check.try_into().map_err(|_| WireError::BadLength)?);
        if d.finalize() != want {
            return Err(WireError::BadCrc);
        }
    }
    let (msg, used) = from_postcard(kind, stream)?;
    let padding = stream.get(used..).ok_or(WireError::BadLength)?;
    if padding.iter().any(|&b| b != 0) {
        return Err(WireError::TrailingBytes);
    }
    // Minimal framing: as many fragments as the postcard bytes need, and the last one no
    // longer than the smallest FD length that holds it.
    if fragments_for(kind, used) != usize::from(s.count) {
        return Err(WireError::BadLength);
    }
    let in_last = used.saturating_sub(FRAGMENT_PAYLOAD * usize::from(s.count).saturating_sub(1));
    if fd_padded_len(FRAGMENT_HEADER_LEN + in_last + tail_len) != Some(frame_len) {
        return Err(WireError::BadLength);
    }
    validate(msg)
}

const _: () = assert!(
    fragments_for(MessageKind::VisionExpert, VisionExpert::POSTCARD_MAX_SIZE) <= MAX_FRAGMENTS
);
// Every authenticated single-frame kind still fits one frame with its trailer.
const _: () = assert!(matches!(framing(MessageKind::TableChunk), Framing::Single));
const _: () = assert!(matches!(framing(MessageKind::TableBegin), Framing::Single));
const _: () = assert!(matches!(
    framing(MessageKind::VisionRemove),
    Framing::Single
));
const _: () = assert!(matches!(
    framing(MessageKind::FreshnessSync),
    Framing::Single
));
// An authenticated fixed layout plus its trailer is itself a valid FD length.
const _: () = assert!(matches!(
    fd_padded_len(layout::SYNC_LEN + TRAILER_LEN),
    Some(n) if n == layout::SYNC_LEN + TRAILER_LEN
));
const _: () = assert!(matches!(
    framing(MessageKind::VisionExpert),
    Framing::Fragmented(_)
));
