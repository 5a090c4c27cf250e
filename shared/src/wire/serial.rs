//! CAN (FD) frames over a byte stream: the processor-in-the-loop link (`docs/deploy.md, Processor in the loop`).
//!
//! An emulated MCU has no CAN controller QEMU can connect to the host's bus, but it has a UART.
//! Each frame crosses it as one **packet**, COBS-encoded (Consistent Overhead Byte Stuffing,
//! the `cobs` crate) and ended by a `0x00` delimiter, so a receiver that starts mid-stream or
//! loses a byte resynchronises on the next `0x00`:
//!
//! | offset | bytes | field |
//! |---|---|---|
//! | 0 | 1 | flags: bit 0 extended id, bit 1 FD, bit 2 bit-rate switch (FD only), bit 7 control packet; bits 3–6 zero |
//! | 1 | 4 | identifier, u32 LE (a control packet: its [`Control`] code) |
//! | 5 | 1 | payload length `n` (a valid CAN / CAN FD length; 0 for a control packet) |
//! | 6 | n | payload |
//! | 6 + n | 4 | CRC-32C ([`super::crc32c`]) of bytes 0 .. 6 + n, u32 LE |
//!
//! At most [`MAX_PACKET`] = 74 bytes before stuffing, [`MAX_ENCODED`] = 75 after it, plus the
//! delimiter. A packet that does not decode is a typed [`SerialError`] — never a panic —
//! and the decoder goes on with the next one.
//!
//! **Control packets** are not CAN frames: the host's bridge uses them for the link itself
//! ([`Control::End`]: the trial is over, report and stop).

use crate::frame::{FD_LENGTHS, Frame, FrameError, MAX_CLASSIC_LEN};

/// Flag: 29-bit identifier.
pub const FLAG_EXTENDED: u8 = 1 << 0;
/// Flag: CAN FD frame.
pub const FLAG_FD: u8 = 1 << 1;
/// Flag: FD bit-rate switch.
pub const FLAG_BRS: u8 = 1 << 2;
/// Flag: a control packet of the link, not a frame.
pub const FLAG_CONTROL: u8 = 1 << 7;
const KNOWN_FLAGS: u8 = FLAG_EXTENDED | FLAG_FD | FLAG_BRS | FLAG_CONTROL;

/// Header bytes before the payload: flags, identifier, length.
pub const HEADER_LEN: usize = 6;
/// CRC bytes after the payload.
pub const CRC_LEN: usize = 4;
/// Longest packet before COBS: header, 64 payload bytes, CRC.
pub const MAX_PACKET: usize = HEADER_LEN + crate::frame::MAX_FD_LEN + CRC_LEN;
/// Longest COBS encoding of a packet (one overhead byte per 254 bytes: one here), without the
/// delimiter.
pub const MAX_ENCODED: usize = MAX_PACKET + 1;
/// Longest packet on the wire: the encoding and its `0x00` delimiter.
pub const MAX_WIRE: usize = MAX_ENCODED + 1;

/// What a control packet says.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Control {
    /// The host ends the trial: the target commands its safe state, reports and stops.
    End,
}

impl Control {
    /// The code carried in the identifier field.
    pub const fn code(self) -> u32 {
        match self {
            Control::End => 1,
        }
    }

    fn from_code(c: u32) -> Option<Self> {
        match c {
            1 => Some(Control::End),
            _ => None,
        }
    }
}

/// One packet of the link.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Packet {
    /// A CAN frame.
    Frame(Frame),
    /// A message of the link itself.
    Control(Control),
}

/// Why a packet was rejected.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum SerialError {
    /// Not a valid COBS encoding (a `0x00` where the encoding has none, a run past the end).
    BadCobs,
    /// The CRC-32C does not match the bytes.
    BadCrc,
    /// Too short for a header and CRC, a length field that disagrees with the packet, a length
    /// no CAN frame has, or more than [`MAX_ENCODED`] bytes before the delimiter.
    BadLength,
    /// Unknown flag bits, `BRS` without `FD`, or a control packet with an unknown code or a
    /// payload.
    BadFlags,
    /// The identifier does not fit 11 (standard) or 29 (extended) bits.
    BadId,
}

impl core::fmt::Display for SerialError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            SerialError::BadCobs => "serial packet: invalid COBS encoding",
            SerialError::BadCrc => "serial packet: CRC-32C mismatch",
            SerialError::BadLength => "serial packet: bad length",
            SerialError::BadFlags => "serial packet: bad flags or control code",
            SerialError::BadId => "serial packet: identifier out of range",
        })
    }
}

impl core::error::Error for SerialError {}

/// Packets the decoder took and rejected, by reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SerialCounters {
    /// Packets decoded.
    pub ok: u64,
    /// [`SerialError::BadCobs`].
    pub bad_cobs: u64,
    /// [`SerialError::BadCrc`].
    pub bad_crc: u64,
    /// [`SerialError::BadLength`].
    pub bad_length: u64,
    /// [`SerialError::BadFlags`].
    pub bad_flags: u64,
    /// [`SerialError::BadId`].
    pub bad_id: u64,
}

impl SerialCounters {
    /// All rejected packets.
    pub fn errors(&self) -> u64 {
        self.bad_cobs + self.bad_crc + self.bad_length + self.bad_flags + self.bad_id
    }

    fn count(&mut self, r: &Result<Packet, SerialError>) {
        let c = match r {
            Ok(_) => &mut self.ok,
            Err(SerialError::BadCobs) => &mut self.bad_cobs,
            Err(SerialError::BadCrc) => &mut self.bad_crc,
            Err(SerialError::BadLength) => &mut self.bad_length,
            Err(SerialError::BadFlags) => &mut self.bad_flags,
            Err(SerialError::BadId) => &mut self.bad_id,
        };
        *c = c.saturating_add(1);
    }
}

/// Writes the raw (unstuffed) packet of `p` into `out`; returns its length.
fn raw(p: &Packet, out: &mut [u8; MAX_PACKET]) -> usize {
    let (flags, id, data): (u8, u32, &[u8]) = match p {
        Packet::Frame(f) => {
            let mut fl = 0;
            if f.is_extended() {
                fl |= FLAG_EXTENDED;
            }
            if f.is_fd() {
                fl |= FLAG_FD;
            }
            if f.brs() {
                fl |= FLAG_BRS;
            }
            (fl, f.id(), f.data())
        }
        Packet::Control(c) => (FLAG_CONTROL, c.code(), &[]),
    };
    let n = data.len().min(crate::frame::MAX_FD_LEN);
    let end = HEADER_LEN + n;
    let mut w = 0usize;
    let mut put = |b: u8| {
        if let Some(s) = out.get_mut(w) {
            *s = b;
        }
        w += 1;
    };
    put(flags);
    for b in id.to_le_bytes() {
        put(b);
    }
    put(n as u8);
    for &b in data.iter().take(n) {
        put(b);
    }
    let crc = super::crc32c(out.get(..end).unwrap_or(&[]));
    for (i, b) in crc.to_le_bytes().into_iter().enumerate() {
        if let Some(s) = out.get_mut(end + i) {
            *s = b;
        }
    }
    end + CRC_LEN
}

/// Encodes `p` for the wire into `out`: COBS and the `0x00` delimiter. Returns the bytes
/// written (at most [`MAX_WIRE`]).
pub fn encode(p: &Packet, out: &mut [u8; MAX_WIRE]) -> usize {
    let mut buf = [0u8; MAX_PACKET];
    let n = raw(p, &mut buf);
    let src = buf.get(..n).unwrap_or(&[]);
    // MAX_ENCODED bytes always suffice for MAX_PACKET input (one run of ≤ 254 bytes).
    let k = match out.get_mut(..MAX_ENCODED) {
        Some(dst) => cobs::try_encode(src, dst).unwrap_or(0),
        None => 0,
    };
    if let Some(d) = out.get_mut(k) {
        *d = 0;
    }
    k + 1
}

/// [`encode`] of a frame.
pub fn encode_frame(f: &Frame, out: &mut [u8; MAX_WIRE]) -> usize {
    encode(&Packet::Frame(*f), out)
}

/// Parses one unstuffed packet.
///
/// # Errors
/// [`SerialError`] for every way the bytes are not a packet.
pub fn parse(bytes: &[u8]) -> Result<Packet, SerialError> {
    if bytes.len() < HEADER_LEN + CRC_LEN || bytes.len() > MAX_PACKET {
        return Err(SerialError::BadLength);
    }
    let body_len = bytes.len() - CRC_LEN;
    let (body, crc) = bytes.split_at(body_len);
    let mut c = [0u8; CRC_LEN];
    c.copy_from_slice(crc);
    if super::crc32c(body) != u32::from_le_bytes(c) {
        return Err(SerialError::BadCrc);
    }
    let (head, data) = body.split_at(HEADER_LEN);
    let [flags, i0, i1, i2, i3, n] =
        <[u8; HEADER_LEN]>::try_from(head).map_err(|_| SerialError::BadLength)?;
    let id = u32::from_le_bytes([i0, i1, i2, i3]);
    if usize::from(n) != data.len() {
        return Err(SerialError::BadLength);
    }
    if flags & !KNOWN_FLAGS != 0 {
        return Err(SerialError::BadFlags);
    }
    if flags & FLAG_CONTROL != 0 {
        if flags != FLAG_CONTROL || n != 0 {
            return Err(SerialError::BadFlags);
        }
        return Control::from_code(id)
            .map(Packet::Control)
            .ok_or(SerialError::BadFlags);
    }
    let fd = flags & FLAG_FD != 0;
    let brs = flags & FLAG_BRS != 0;
    if brs && !fd {
        return Err(SerialError::BadFlags);
    }
    let len_ok = if fd {
        FD_LENGTHS.contains(&data.len())
    } else {
        data.len() <= MAX_CLASSIC_LEN
    };
    if !len_ok {
        return Err(SerialError::BadLength);
    }
    Frame::new(id, flags & FLAG_EXTENDED != 0, fd, brs, data)
        .map(Packet::Frame)
        .map_err(|e| match e {
            FrameError::IdOutOfRange => SerialError::BadId,
            _ => SerialError::BadLength,
        })
}

/// Decodes one COBS-encoded packet (without its delimiter).
///
/// # Errors
/// [`SerialError::BadCobs`], or what [`parse`] finds.
pub fn decode(encoded: &[u8]) -> Result<Packet, SerialError> {
    if encoded.is_empty() || encoded.len() > MAX_ENCODED || encoded.contains(&0) {
        return Err(if encoded.len() > MAX_ENCODED {
            SerialError::BadLength
        } else {
            SerialError::BadCobs
        });
    }
    let mut buf = [0u8; MAX_ENCODED];
    let n = cobs::decode(encoded, &mut buf).map_err(|e| match e {
        cobs::DecodeError::TargetBufTooSmall => SerialError::BadLength,
        _ => SerialError::BadCobs,
    })?;
    parse(buf.get(..n).ok_or(SerialError::BadLength)?)
}

/// The incremental decoder of a byte stream (a UART): fed byte by byte, it returns a packet
/// or an error at each `0x00` and resynchronises there. Empty packets (`0x00 0x00`: a sender
/// flushing the line) are skipped; more than [`MAX_ENCODED`] bytes without a delimiter are
/// dropped up to the next one and reported once as [`SerialError::BadLength`].
#[derive(Debug, Clone)]
pub struct Decoder {
    buf: [u8; MAX_ENCODED],
    len: usize,
    overflow: bool,
    counters: SerialCounters,
}

impl Default for Decoder {
    fn default() -> Self {
        Self::new()
    }
}

impl Decoder {
    /// An empty decoder, waiting for the first delimiter-ended packet.
    pub const fn new() -> Self {
        Self {
            buf: [0; MAX_ENCODED],
            len: 0,
            overflow: false,
            counters: SerialCounters {
                ok: 0,
                bad_cobs: 0,
                bad_crc: 0,
                bad_length: 0,
                bad_flags: 0,
                bad_id: 0,
            },
        }
    }

    /// Takes one byte; `Some` when it ended a packet.
    pub fn feed(&mut self, b: u8) -> Option<Result<Packet, SerialError>> {
        if b != 0 {
            match self.buf.get_mut(self.len) {
                Some(s) if !self.overflow => {
                    *s = b;
                    self.len += 1;
                }
                _ => self.overflow = true,
            }
            return None;
        }
        let r = if self.overflow {
            Err(SerialError::BadLength)
        } else if self.len == 0 {
            return None;
        } else {
            decode(self.buf.get(..self.len).unwrap_or(&[]))
        };
        self.len = 0;
        self.overflow = false;
        self.counters.count(&r);
        Some(r)
    }

    /// Bytes of an unfinished packet held.
    pub fn pending(&self) -> usize {
        self.len
    }

    /// What it decoded and rejected so far.
    pub fn counters(&self) -> &SerialCounters {
        &self.counters
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use proptest::prelude::*;
    use std::vec::Vec;

    fn wire(p: &Packet) -> Vec<u8> {
        let mut out = [0u8; MAX_WIRE];
        let n = encode(p, &mut out);
        out[..n].to_vec()
    }

    fn feed_all(d: &mut Decoder, bytes: &[u8]) -> Vec<Result<Packet, SerialError>> {
        bytes.iter().filter_map(|&b| d.feed(b)).collect()
    }

    fn fd(id: u32, data: &[u8]) -> Packet {
        Packet::Frame(Frame::fd(id, data).expect("valid"))
    }

    #[test]
    fn a_frame_round_trips_and_the_delimiter_is_the_only_zero() {
        let p = fd(0x123, &[0; 64]);
        let w = wire(&p);
        assert_eq!(w.len(), MAX_WIRE, "a 64-byte frame is the longest packet");
        assert_eq!(w.iter().filter(|&&b| b == 0).count(), 1);
        assert_eq!(*w.last().expect("delimiter"), 0);
        let mut d = Decoder::new();
        assert_eq!(feed_all(&mut d, &w), [Ok(p)]);
        assert_eq!(d.counters().ok, 1);
    }

    #[test]
    fn control_packets_round_trip() {
        let p = Packet::Control(Control::End);
        assert_eq!(feed_all(&mut Decoder::new(), &wire(&p)), [Ok(p)]);
    }

    #[test]
    fn a_corrupted_byte_is_a_crc_error_and_the_next_packet_decodes() {
        let a = fd(0x10, &[1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12]);
        let b = Packet::Frame(Frame::classic(0x7FF, &[0xAA; 8]).expect("valid"));
        let mut w = wire(&a);
        w[8] ^= 0x01;
        w.extend(wire(&b));
        let mut d = Decoder::new();
        assert_eq!(feed_all(&mut d, &w), [Err(SerialError::BadCrc), Ok(b)]);
        assert_eq!((d.counters().bad_crc, d.counters().ok), (1, 1));
    }

    #[test]
    fn a_decoder_started_mid_packet_resynchronises_on_the_next_delimiter() {
        let a = fd(0x55, &[7; 20]);
        let w = wire(&a);
        let mut stream = w[10..].to_vec();
        stream.extend(&w);
        let got = feed_all(&mut Decoder::new(), &stream);
        assert_eq!(got.len(), 2);
        assert!(got[0].is_err());
        assert_eq!(got[1], Ok(a));
    }

    #[test]
    fn empty_packets_are_skipped_and_overlong_ones_reported_once() {
        let mut d = Decoder::new();
        assert!(feed_all(&mut d, &[0, 0, 0]).is_empty());
        let mut long = std::vec![1u8; 200];
        long.push(0);
        assert_eq!(feed_all(&mut d, &long), [Err(SerialError::BadLength)]);
        let p = fd(1, &[]);
        assert_eq!(feed_all(&mut d, &wire(&p)), [Ok(p)]);
    }

    /// A raw packet with a valid CRC.
    fn sealed(flags: u8, id: u32, n: u8, data: &[u8]) -> Vec<u8> {
        let mut v = std::vec![flags];
        v.extend(id.to_le_bytes());
        v.push(n);
        v.extend(data);
        let crc = crate::wire::crc32c(&v);
        v.extend(crc.to_le_bytes());
        v
    }

    #[test]
    fn every_bad_packet_has_its_error() {
        assert_eq!(parse(&[1, 2, 3]), Err(SerialError::BadLength));
        assert_eq!(
            parse(&sealed(FLAG_FD, 1, 3, &[1, 2])),
            Err(SerialError::BadLength)
        );
        assert_eq!(
            parse(&sealed(FLAG_FD, 1, 9, &[0; 9])),
            Err(SerialError::BadLength),
            "9 is no FD length"
        );
        assert_eq!(
            parse(&sealed(0, 1, 9, &[0; 9])),
            Err(SerialError::BadLength)
        );
        assert_eq!(
            parse(&sealed(1 << 4, 1, 0, &[])),
            Err(SerialError::BadFlags)
        );
        assert_eq!(
            parse(&sealed(FLAG_BRS, 1, 0, &[])),
            Err(SerialError::BadFlags)
        );
        assert_eq!(
            parse(&sealed(FLAG_CONTROL, 99, 0, &[])),
            Err(SerialError::BadFlags)
        );
        assert_eq!(
            parse(&sealed(FLAG_CONTROL | FLAG_FD, 1, 0, &[])),
            Err(SerialError::BadFlags)
        );
        assert_eq!(
            parse(&sealed(FLAG_FD, 0x800, 0, &[])),
            Err(SerialError::BadId)
        );
        assert_eq!(
            parse(&sealed(FLAG_EXTENDED, 0x2000_0000, 0, &[])),
            Err(SerialError::BadId)
        );
        let mut bad = sealed(FLAG_FD, 1, 0, &[]);
        bad[0] ^= 0x02;
        assert_eq!(parse(&bad), Err(SerialError::BadCrc));
        assert_eq!(decode(&[0x05, 0x01]), Err(SerialError::BadCobs));
        assert_eq!(decode(&[]), Err(SerialError::BadCobs));
        distinct();
    }

    fn distinct() {
        use std::string::ToString;
        let all = [
            SerialError::BadCobs,
            SerialError::BadCrc,
            SerialError::BadLength,
            SerialError::BadFlags,
            SerialError::BadId,
        ];
        let m: Vec<_> = all.iter().map(ToString::to_string).collect();
        for (i, a) in m.iter().enumerate() {
            assert!(m[..i].iter().all(|b| b != a), "{a}");
        }
    }

    fn frames() -> impl Strategy<Value = Frame> {
        (
            any::<bool>(),
            any::<bool>(),
            any::<bool>(),
            any::<u32>(),
            0usize..16,
            proptest::collection::vec(any::<u8>(), 64),
        )
            .prop_map(|(ext, is_fd, brs, id, li, data)| {
                let id = if ext { id & 0x1FFF_FFFF } else { id & 0x7FF };
                let n = if is_fd { FD_LENGTHS[li] } else { li.min(8) };
                Frame::new(id, ext, is_fd, brs, &data[..n]).expect("valid")
            })
    }

    proptest! {
        #[test]
        fn any_frame_sequence_round_trips(fs in proptest::collection::vec(frames(), 1..20)) {
            let mut stream = Vec::new();
            for f in &fs {
                stream.extend(wire(&Packet::Frame(*f)));
            }
            let got = feed_all(&mut Decoder::new(), &stream);
            let want: Vec<_> = fs.iter().map(|f| Ok(Packet::Frame(*f))).collect();
            prop_assert_eq!(got, want);
        }

        #[test]
        fn arbitrary_bytes_never_panic_and_a_good_packet_after_them_decodes(
            junk in proptest::collection::vec(any::<u8>(), 0..400),
            f in frames(),
        ) {
            let mut d = Decoder::new();
            let _ = feed_all(&mut d, &junk);
            // The junk's unfinished packet ends at the first delimiter of the good one.
            let mut tail = std::vec![0u8];
            tail.extend(wire(&Packet::Frame(f)));
            let got = feed_all(&mut d, &tail);
            prop_assert_eq!(got.last().copied(), Some(Ok(Packet::Frame(f))));
        }
    }
}
