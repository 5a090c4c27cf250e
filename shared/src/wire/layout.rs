//! Fixed little-endian layouts of the cyclic messages (the smoltcp "Packet" side).
//!
//! [`Sync`], [`JointState`], [`TorqueCommand`] and [`Status`] are not postcard-encoded: their
//! integers are fixed-width little-endian and every field sits at a constant byte offset, so
//! `docs/vf.dbc` can describe them and any CAN tool can decode them. The offsets are the
//! `*_AT` constants below and the tables on each message type.
//!
//! **End-to-end protection.** Every layout ends with a CRC-16 ([`super::e2e_crc16`]:
//! CRC-16/IBM-3740 over the identifier, 2 bytes LE, then every payload byte before the CRC
//! field), stored little-endian at [`crc_at`]. The CAN controller's own CRC protects a frame
//! only on the wire segment it checks; this one goes from the sending application to the
//! receiving one, through gateways, userspace buses, logs and replays. A mismatch is
//! [`WireError::BadCrc`]. Padding after the CRC (only [`Sync`] has some) must be zero
//! ([`WireError::TrailingBytes`]), so a flip in it is caught too.
//!
//! Parsing is checked: [`emit`] writes into a caller's buffer and [`parse`] reads from an
//! untrusted payload; both go through [`Reader`] / [`Writer`], whose every access is
//! bounds-checked and answers [`WireError::BadLength`] instead of panicking.

use super::checksum::e2e_crc16;
use super::error::WireError;
use super::ids::{Arm, JOINTS, MessageKind, NodeRole, message_table};
use super::messages::{JointState, Message, NodeState, Status, Sync, TorqueCommand};

/// Bytes of the end-to-end CRC-16 that ends every fixed layout.
pub const E2E_CRC_LEN: usize = 2;

/// Layout length of [`Sync`]: 12 bytes of fields, the CRC, 1 byte of zero padding; the
/// authenticator trailer ([`super::secoc`]) follows, and 15 + 5 = 20 is a valid CAN FD length.
pub const SYNC_LEN: usize = 15;
/// Offset of the CRC in [`Sync`].
pub const SYNC_CRC_AT: usize = 12;
/// Frame length of [`JointState`] (62 bytes of fields, the CRC).
pub const JOINT_STATE_LEN: usize = 64;
/// Offset of the CRC in [`JointState`].
pub const JOINT_STATE_CRC_AT: usize = 62;
/// Frame length of [`TorqueCommand`] (18 bytes of fields, the CRC).
pub const TORQUE_LEN: usize = 20;
/// Offset of the CRC in [`TorqueCommand`].
pub const TORQUE_CRC_AT: usize = 18;
/// Frame length of [`Status`] (35 bytes of fields, the CRC, 11 bytes of padding up to the FD
/// length 48).
pub const STATUS_LEN: usize = 48;
/// Offset of the CRC in [`Status`].
pub const STATUS_CRC_AT: usize = 35;

/// Offset of `tick` in every cyclic layout (u32, except u16 in [`TorqueCommand`]).
pub const TICK_AT: usize = 0;
/// Offset of `time_us` in [`Sync`].
pub const SYNC_TIME_AT: usize = 4;
/// Offset of `arm` (joint state) or `node` (status).
pub const ARM_AT: usize = 4;
/// Offset of `flags` (joint state) or `state` (status).
pub const FLAGS_AT: usize = 5;
/// Offset of `q[0]` in [`JointState`].
pub const Q_AT: usize = 6;
/// Offset of `arm` in [`TorqueCommand`] (after its u16 tick).
pub const TORQUE_ARM_AT: usize = 2;
/// Offset of `flags` in [`TorqueCommand`].
pub const TORQUE_FLAGS_AT: usize = 3;
/// Offset of `tau[0]` in [`TorqueCommand`] (7 × i16).
pub const TAU_AT: usize = 4;
/// Offset of `dq[0]` in [`JointState`].
pub const DQ_AT: usize = Q_AT + 4 * JOINTS;
/// Offset of `flags` (u16) in [`Status`].
pub const STATUS_FLAGS_AT: usize = 6;
/// Offset of `frames_rx` in [`Status`]; `frames_tx` and `errors` follow at +4, +8.
pub const STATUS_RX_AT: usize = 8;
/// Offset of `config_version` in [`Status`].
pub const STATUS_CONFIG_AT: usize = 20;
/// Offset of `boot` (u32) in [`Status`]; `safe_reasons` (u16) and `heartbeat_lost` (u8)
/// follow at +4 and +6.
pub const STATUS_BOOT_AT: usize = 22;
/// Offset of `epoch` (u32) in [`Status`]; `key_check` (u16) follows at +4.
pub const STATUS_EPOCH_AT: usize = 29;

/// Torque resolution on the wire: one LSB of a [`TorqueCommand`] torque is 0.01 N·m.
pub const TAU_LSB_NM: f32 = 0.01;
/// LSBs per N·m (the inverse of [`TAU_LSB_NM`], exact in `f32`).
pub const TAU_PER_NM: f32 = 100.0;
/// Largest torque magnitude on the wire, in LSBs: ±32767 = ±327.67 N·m. Larger commands
/// saturate there.
pub const TAU_MAX_RAW: i16 = i16::MAX;
/// The raw value `-32768` is not a torque (the range is symmetric); a receiver answers
/// [`WireError::InvalidField`].
pub const TAU_INVALID_RAW: i16 = i16::MIN;

/// A torque in N·m as sent: rounded to the nearest 0.01 N·m (ties away from zero), saturated
/// at ±327.67 N·m.
///
/// # Errors
/// [`WireError::NonFinite`] for NaN or ±∞.
pub fn quantise_torque(tau: f32) -> Result<i16, WireError> {
    if !tau.is_finite() {
        return Err(WireError::NonFinite);
    }
    let max = f32::from(TAU_MAX_RAW);
    let raw = libm::roundf(tau * TAU_PER_NM).clamp(-max, max);
    // In range and integral after the clamp, so the conversion is exact.
    Ok(raw as i16)
}

/// The torque in N·m that a raw wire value stands for.
///
/// # Errors
/// [`WireError::InvalidField`] for [`TAU_INVALID_RAW`].
pub fn dequantise_torque(raw: i16) -> Result<f32, WireError> {
    if raw == TAU_INVALID_RAW {
        return Err(WireError::InvalidField);
    }
    Ok(f32::from(raw) / TAU_PER_NM)
}

/// What a torque becomes after a trip over the wire (quantised, saturated, de-quantised).
///
/// # Errors
/// [`WireError::NonFinite`] for NaN or ±∞.
pub fn wire_torque(tau: f32) -> Result<f32, WireError> {
    dequantise_torque(quantise_torque(tau)?)
}

/// Bounds-checked little-endian reader over an untrusted payload.
#[derive(Debug)]
pub struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    /// A reader at offset 0.
    pub fn new(buf: &'a [u8]) -> Self {
        Self { buf, pos: 0 }
    }

    /// The next `N` bytes.
    ///
    /// # Errors
    /// [`WireError::BadLength`] past the end.
    pub fn bytes<const N: usize>(&mut self) -> Result<[u8; N], WireError> {
        let end = self.pos.checked_add(N).ok_or(WireError::BadLength)?;
        let s = self.buf.get(self.pos..end).ok_or(WireError::BadLength)?;
        let mut out = [0u8; N];
        out.copy_from_slice(s);
        self.pos = end;
        Ok(out)
    }

    /// Next `u8`.
    ///
    /// # Errors
    /// [`WireError::BadLength`] past the end.
    pub fn u8(&mut self) -> Result<u8, WireError> {
        Ok(u8::from_le_bytes(self.bytes::<1>()?))
    }
    /// Next `u16` LE.
    ///
    /// # Errors
    /// [`WireError::BadLength`] past the end.
    pub fn u16(&mut self) -> Result<u16, WireError> {
        Ok(u16::from_le_bytes(self.bytes()?))
    }
    /// Next `i16` LE.
    ///
    /// # Errors
    /// [`WireError::BadLength`] past the end.
    pub fn i16(&mut self) -> Result<i16, WireError> {
        Ok(i16::from_le_bytes(self.bytes()?))
    }
    /// Next `u32` LE.
    ///
    /// # Errors
    /// [`WireError::BadLength`] past the end.
    pub fn u32(&mut self) -> Result<u32, WireError> {
        Ok(u32::from_le_bytes(self.bytes()?))
    }
    /// Next `u64` LE.
    ///
    /// # Errors
    /// [`WireError::BadLength`] past the end.
    pub fn u64(&mut self) -> Result<u64, WireError> {
        Ok(u64::from_le_bytes(self.bytes()?))
    }
    /// Next `N` `f32` LE; rejects NaN and ±∞.
    ///
    /// # Errors
    /// [`WireError::BadLength`] past the end, [`WireError::NonFinite`].
    pub fn f32s<const N: usize>(&mut self) -> Result<[f32; N], WireError> {
        let mut out = [0f32; N];
        for x in out.iter_mut() {
            let v = f32::from_le_bytes(self.bytes()?);
            if !v.is_finite() {
                return Err(WireError::NonFinite);
            }
            *x = v;
        }
        Ok(out)
    }
}

/// Bounds-checked little-endian writer into a caller's buffer.
#[derive(Debug)]
pub struct Writer<'a> {
    buf: &'a mut [u8],
    pos: usize,
}

impl<'a> Writer<'a> {
    /// A writer at offset 0.
    pub fn new(buf: &'a mut [u8]) -> Self {
        Self { buf, pos: 0 }
    }

    /// Bytes written so far.
    pub fn len(&self) -> usize {
        self.pos
    }

    /// True when nothing was written.
    pub fn is_empty(&self) -> bool {
        self.pos == 0
    }

    /// The bytes written so far.
    pub fn written(&self) -> &[u8] {
        self.buf.get(..self.pos).unwrap_or(&[])
    }

    /// Appends `bytes`.
    ///
    /// # Errors
    /// [`WireError::Encode`] when the buffer is full.
    pub fn put(&mut self, bytes: &[u8]) -> Result<(), WireError> {
        let end = self.pos.checked_add(bytes.len()).ok_or(WireError::Encode)?;
        let d = self.buf.get_mut(self.pos..end).ok_or(WireError::Encode)?;
        d.copy_from_slice(bytes);
        self.pos = end;
        Ok(())
    }

    /// Appends `f32`s; refuses NaN and ±∞.
    ///
    /// # Errors
    /// [`WireError::NonFinite`], [`WireError::Encode`].
    pub fn f32s(&mut self, xs: &[f32]) -> Result<(), WireError> {
        for x in xs {
            if !x.is_finite() {
                return Err(WireError::NonFinite);
            }
            self.put(&x.to_le_bytes())?;
        }
        Ok(())
    }

    /// Appends zeros up to `len` bytes in total.
    ///
    /// # Errors
    /// [`WireError::Encode`] when `len` exceeds the buffer.
    pub fn pad_to(&mut self, len: usize) -> Result<(), WireError> {
        while self.pos < len {
            self.put(&[0])?;
        }
        Ok(())
    }
}

/// Whether a table line's encoding is a fixed layout.
macro_rules! encoding_is_fixed {
    (fixed) => {
        true
    };
    (postcard) => {
        false
    };
}

macro_rules! is_fixed {
    ($( $name:ident $(($param:ident $field:ident))? = $base:ident => $sender:expr, $encoding:ident; )*) => {
        /// True for the kinds that use a fixed layout.
        pub const fn is_fixed(kind: MessageKind) -> bool {
            match kind {
                $( MessageKind::$name { .. } => encoding_is_fixed!($encoding), )*
            }
        }
    };
}
message_table!(is_fixed);

/// The frame length of a fixed-layout kind (`None` for the others).
pub const fn fixed_len(kind: MessageKind) -> Option<usize> {
    match kind {
        MessageKind::Sync => Some(SYNC_LEN),
        MessageKind::JointState(_) => Some(JOINT_STATE_LEN),
        MessageKind::TorqueCommand(_) => Some(TORQUE_LEN),
        MessageKind::Status(_) => Some(STATUS_LEN),
        _ => None,
    }
}

/// The offset of the end-to-end CRC-16 of a fixed-layout kind (`None` for the others): it
/// covers the identifier and the bytes `0..crc_at`; the bytes after it up to
/// [`fixed_len`] are zero padding.
pub const fn crc_at(kind: MessageKind) -> Option<usize> {
    match kind {
        MessageKind::Sync => Some(SYNC_CRC_AT),
        MessageKind::JointState(_) => Some(JOINT_STATE_CRC_AT),
        MessageKind::TorqueCommand(_) => Some(TORQUE_CRC_AT),
        MessageKind::Status(_) => Some(STATUS_CRC_AT),
        _ => None,
    }
}

/// Writes a fixed-layout message into `buf` — its fields, the end-to-end CRC-16, zero
/// padding up to its frame length — and returns the frame length. `Ok(None)` for messages
/// that are not fixed-layout. Torques are quantised ([`quantise_torque`]).
///
/// # Errors
/// [`WireError::NonFinite`] for a NaN/∞ float, [`WireError::Encode`] when `buf` is too small.
pub fn emit(msg: &Message, buf: &mut [u8]) -> Result<Option<usize>, WireError> {
    let kind = msg.kind();
    let (Some(len), Some(at)) = (fixed_len(kind), crc_at(kind)) else {
        return Ok(None);
    };
    let mut w = Writer::new(buf);
    match msg {
        Message::Sync(m) => {
            w.put(&m.tick.to_le_bytes())?;
            w.put(&m.time_us.to_le_bytes())?;
        }
        Message::JointState(m) => {
            w.put(&m.tick.to_le_bytes())?;
            w.put(&[m.arm.index(), m.flags])?;
            w.f32s(&m.q)?;
            w.f32s(&m.dq)?;
        }
        Message::TorqueCommand(m) => {
            w.put(&m.tick.to_le_bytes())?;
            w.put(&[m.arm.index(), m.flags])?;
            for &t in &m.tau {
                w.put(&quantise_torque(t)?.to_le_bytes())?;
            }
        }
        Message::Status(m) => {
            w.put(&m.tick.to_le_bytes())?;
            w.put(&[m.node.index(), m.state as u8])?;
            w.put(&m.flags.to_le_bytes())?;
            w.put(&m.frames_rx.to_le_bytes())?;
            w.put(&m.frames_tx.to_le_bytes())?;
            w.put(&m.errors.to_le_bytes())?;
            w.put(&m.config_version.to_le_bytes())?;
            w.put(&m.boot.to_le_bytes())?;
            w.put(&m.safe_reasons.to_le_bytes())?;
            w.put(&[m.heartbeat_lost])?;
            w.put(&m.epoch.to_le_bytes())?;
            w.put(&m.key_check.to_le_bytes())?;
        }
        _ => return Ok(None),
    }
    if w.len() != at {
        return Err(WireError::Encode);
    }
    let crc = e2e_crc16(kind.id(), w.written());
    w.put(&crc.to_le_bytes())?;
    w.pad_to(len)?;
    Ok(Some(len))
}

/// Checks the end-to-end CRC-16 and the padding of a fixed-layout payload of `kind` whose
/// length is already checked; returns the covered bytes (the fields).
fn check_e2e(kind: MessageKind, payload: &[u8]) -> Result<&[u8], WireError> {
    let at = crc_at(kind).ok_or(WireError::UnknownId)?;
    let (fields, rest) = payload.split_at_checked(at).ok_or(WireError::BadLength)?;
    let (crc, padding) = rest
        .split_first_chunk::<E2E_CRC_LEN>()
        .ok_or(WireError::BadLength)?;
    if u16::from_le_bytes(*crc) != e2e_crc16(kind.id(), fields) {
        return Err(WireError::BadCrc);
    }
    if padding.iter().any(|&b| b != 0) {
        return Err(WireError::TrailingBytes);
    }
    Ok(fields)
}

/// Parses the payload of a fixed-layout `kind`: length, then the end-to-end CRC-16 (over the
/// identifier of `kind` and the fields), then the padding, then the fields.
///
/// # Errors
/// [`WireError::BadLength`] unless the payload has exactly the kind's frame length,
/// [`WireError::BadCrc`] for a CRC mismatch, [`WireError::TrailingBytes`] for non-zero
/// padding, [`WireError::InvalidField`] for an arm/node that disagrees with the identifier,
/// an undefined state or the reserved torque value, [`WireError::NonFinite`],
/// [`WireError::UnknownId`] for a kind that is not fixed-layout.
pub fn parse(kind: MessageKind, payload: &[u8]) -> Result<Message, WireError> {
    let want = fixed_len(kind).ok_or(WireError::UnknownId)?;
    if payload.len() != want {
        return Err(WireError::BadLength);
    }
    let mut r = Reader::new(check_e2e(kind, payload)?);
    Ok(match kind {
        MessageKind::Sync => {
            let tick = r.u32()?;
            Message::Sync(Sync {
                tick,
                time_us: r.u64()?,
            })
        }
        MessageKind::JointState(arm) => {
            let tick = r.u32()?;
            check_arm(arm, r.u8()?)?;
            let flags = r.u8()?;
            let q = r.f32s::<JOINTS>()?;
            let dq = r.f32s::<JOINTS>()?;
            Message::JointState(JointState {
                arm,
                tick,
                q,
                dq,
                flags,
            })
        }
        MessageKind::TorqueCommand(arm) => {
            let tick = r.u16()?;
            check_arm(arm, r.u8()?)?;
            let flags = r.u8()?;
            let mut tau = [0f32; JOINTS];
            for t in tau.iter_mut() {
                *t = dequantise_torque(r.i16()?)?;
            }
            Message::TorqueCommand(TorqueCommand {
                arm,
                tick,
                tau,
                flags,
            })
        }
        MessageKind::Status(node) => {
            let tick = r.u32()?;
            if NodeRole::from_index(r.u8()?) != Some(node) {
                return Err(WireError::InvalidField);
            }
            let state = NodeState::from_u8(r.u8()?).ok_or(WireError::InvalidField)?;
            Message::Status(Status {
                node,
                tick,
                state,
                flags: r.u16()?,
                frames_rx: r.u32()?,
                frames_tx: r.u32()?,
                errors: r.u32()?,
                config_version: r.u16()?,
                boot: r.u32()?,
                safe_reasons: r.u16()?,
                heartbeat_lost: r.u8()?,
                epoch: r.u32()?,
                key_check: r.u16()?,
            })
        }
        _ => return Err(WireError::UnknownId),
    })
}

fn check_arm(arm: Arm, wire: u8) -> Result<(), WireError> {
    if Arm::from_index(wire) == Some(arm) {
        Ok(())
    } else {
        Err(WireError::InvalidField)
    }
}

const _: () = assert!(SYNC_TIME_AT + 8 == SYNC_CRC_AT);
const _: () = assert!(SYNC_CRC_AT + E2E_CRC_LEN <= SYNC_LEN);
const _: () = assert!(DQ_AT + 4 * JOINTS == JOINT_STATE_CRC_AT);
const _: () = assert!(JOINT_STATE_CRC_AT + E2E_CRC_LEN == JOINT_STATE_LEN);
const _: () = assert!(TAU_AT + 2 * JOINTS == TORQUE_CRC_AT);
const _: () = assert!(TORQUE_CRC_AT + E2E_CRC_LEN == TORQUE_LEN);
const _: () = assert!(STATUS_CONFIG_AT + 2 == STATUS_BOOT_AT);
const _: () = assert!(STATUS_BOOT_AT + 4 + 2 + 1 == STATUS_EPOCH_AT);
const _: () = assert!(STATUS_EPOCH_AT + 4 + 2 == STATUS_CRC_AT);
const _: () = assert!(STATUS_CRC_AT + E2E_CRC_LEN + 11 == STATUS_LEN);

#[cfg(test)]
mod tests {
    use super::*;

    fn crc_of(id: u16, frame: &[u8], at: usize) -> [u8; 2] {
        e2e_crc16(id, &frame[..at]).to_le_bytes()
    }

    #[test]
    fn sync_offsets_are_the_documented_ones() {
        let m = Message::Sync(Sync {
            tick: 0x0403_0201,
            time_us: 0x0C0B_0A09_0807_0605,
        });
        let mut buf = [0xEEu8; 64];
        assert_eq!(emit(&m, &mut buf), Ok(Some(15)));
        assert_eq!(&buf[..12], &[1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12]);
        assert_eq!(buf[12..14], crc_of(0x010, &buf, 12));
        assert_eq!(
            &buf[14..16],
            &[0, 0xEE],
            "zero padding, nothing past 15 bytes (the codec adds the trailer)"
        );
        assert_eq!(parse(MessageKind::Sync, &buf[..15]), Ok(m));
        // Non-zero padding after the CRC.
        buf[14] = 1;
        assert_eq!(
            parse(MessageKind::Sync, &buf[..15]),
            Err(WireError::TrailingBytes)
        );
    }

    #[test]
    fn joint_state_offsets_are_the_documented_ones() {
        let m = Message::JointState(JointState {
            arm: Arm::Input,
            tick: 0x0403_0201,
            q: [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0],
            dq: [-1.0; 7],
            flags: 0xA5,
        });
        let mut buf = [0xEEu8; 64];
        assert_eq!(emit(&m, &mut buf), Ok(Some(64)));
        assert_eq!(&buf[..6], &[1, 2, 3, 4, 1, 0xA5]);
        assert_eq!(&buf[Q_AT..Q_AT + 4], &1.0f32.to_le_bytes());
        assert_eq!(&buf[DQ_AT..DQ_AT + 4], &(-1.0f32).to_le_bytes());
        assert_eq!(buf[62..], crc_of(0x031, &buf, 62));
        assert_eq!(parse(MessageKind::JointState(Arm::Input), &buf), Ok(m));
        // The same payload under the other arm's identifier fails the CRC first.
        assert_eq!(
            parse(MessageKind::JointState(Arm::Remote), &buf),
            Err(WireError::BadCrc)
        );
    }

    #[test]
    fn torque_offsets_are_the_documented_ones() {
        let m = Message::TorqueCommand(TorqueCommand {
            arm: Arm::Input,
            tick: 0xBEEF,
            tau: [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, -7.0],
            flags: 0x05,
        });
        let mut buf = [0xEEu8; 64];
        assert_eq!(emit(&m, &mut buf), Ok(Some(20)));
        assert_eq!(&buf[..TAU_AT], &[0xEF, 0xBE, 1, 0x05]);
        assert_eq!(buf[TORQUE_ARM_AT], 1);
        assert_eq!(buf[TORQUE_FLAGS_AT], 0x05);
        assert_eq!(&buf[TAU_AT..TAU_AT + 2], &100i16.to_le_bytes());
        assert_eq!(&buf[16..18], &(-700i16).to_le_bytes());
        assert_eq!(buf[18..20], crc_of(0x021, &buf, 18));
        assert_eq!(buf[20], 0xEE, "nothing written past the 20-byte frame");
        let frame = &buf[..20];
        assert_eq!(parse(MessageKind::TorqueCommand(Arm::Input), frame), Ok(m));
        assert_eq!(
            parse(MessageKind::TorqueCommand(Arm::Remote), frame),
            Err(WireError::BadCrc)
        );
        for old in [32, 48] {
            assert_eq!(
                parse(MessageKind::TorqueCommand(Arm::Input), &buf[..old]),
                Err(WireError::BadLength),
                "the old {old}-byte frame is rejected"
            );
        }
        // An arm byte that disagrees with the identifier, behind a valid CRC.
        let mut bad = [0u8; 20];
        bad.copy_from_slice(frame);
        bad[TORQUE_ARM_AT] = 0;
        let crc = crc_of(0x021, &bad, 18);
        bad[18..20].copy_from_slice(&crc);
        assert_eq!(
            parse(MessageKind::TorqueCommand(Arm::Input), &bad),
            Err(WireError::InvalidField)
        );
        // The reserved raw torque -32768, behind a valid CRC.
        bad[TORQUE_ARM_AT] = 1;
        bad[TAU_AT..TAU_AT + 2].copy_from_slice(&i16::MIN.to_le_bytes());
        let crc = crc_of(0x021, &bad, 18);
        bad[18..20].copy_from_slice(&crc);
        assert_eq!(
            parse(MessageKind::TorqueCommand(Arm::Input), &bad),
            Err(WireError::InvalidField)
        );
    }

    #[test]
    fn status_offsets_are_the_documented_ones() {
        let m = Message::Status(Status {
            node: NodeRole::Host,
            tick: 7,
            state: NodeState::Degraded,
            flags: 0x0102,
            frames_rx: 1,
            frames_tx: 2,
            errors: 3,
            config_version: 0x0A0B,
            boot: 0x0403_0201,
            safe_reasons: 0x0605,
            heartbeat_lost: 0x07,
            epoch: 0x0B0A_0908,
            key_check: 0x0D0C,
        });
        let mut buf = [0xEEu8; 48];
        assert_eq!(emit(&m, &mut buf), Ok(Some(48)));
        assert_eq!(&buf[..8], &[7, 0, 0, 0, 4, 2, 2, 1]);
        assert_eq!(
            &buf[STATUS_CONFIG_AT..STATUS_CRC_AT],
            &[
                0x0B, 0x0A, 1, 2, 3, 4, 5, 6, 7, 8, 9, 0x0A, 0x0B, 0x0C, 0x0D
            ]
        );
        assert_eq!(buf[35..37], crc_of(0x204, &buf, 35));
        assert!(buf[37..].iter().all(|&b| b == 0));
        assert_eq!(parse(MessageKind::Status(NodeRole::Host), &buf), Ok(m));
    }

    #[test]
    fn torque_quantisation() {
        assert_eq!(TAU_LSB_NM * TAU_PER_NM, 1.0);
        assert_eq!(quantise_torque(0.0), Ok(0));
        assert_eq!(quantise_torque(1.234), Ok(123));
        assert_eq!(quantise_torque(-1.236), Ok(-124));
        // Half an LSB rounds away from zero (0.125 N·m is exact in f32).
        assert_eq!(quantise_torque(0.125), Ok(13));
        assert_eq!(quantise_torque(-0.125), Ok(-13));
        // Saturation at ±327.67 N·m, symmetric.
        assert_eq!(quantise_torque(327.67), Ok(32767));
        assert_eq!(quantise_torque(1.0e6), Ok(32767));
        assert_eq!(quantise_torque(-1.0e30), Ok(-32767));
        assert_eq!(quantise_torque(f32::MAX), Ok(32767));
        assert_eq!(quantise_torque(f32::NAN), Err(WireError::NonFinite));
        assert_eq!(
            quantise_torque(f32::NEG_INFINITY),
            Err(WireError::NonFinite)
        );
        assert_eq!(dequantise_torque(-32767), Ok(-327.67));
        assert_eq!(dequantise_torque(i16::MIN), Err(WireError::InvalidField));
        // Every raw value survives de-quantisation and re-quantisation unchanged, so a
        // decoded command re-encodes to the same bytes.
        for raw in -32767..=32767i16 {
            let t = dequantise_torque(raw).unwrap();
            assert_eq!(quantise_torque(t), Ok(raw), "{raw}");
        }
        // The error of a trip over the wire is at most half an LSB inside the range.
        for i in -40_000..=40_000 {
            let t = i as f32 * 0.00813;
            let back = wire_torque(t).unwrap();
            if t.abs() <= 327.67 {
                assert!((back - t).abs() <= 0.005 + 1e-4, "{t} -> {back}");
            } else {
                assert_eq!(back.abs(), 327.67);
            }
        }
    }

    #[test]
    fn reader_never_reads_past_the_end() {
        let mut r = Reader::new(&[1, 2, 3]);
        assert_eq!(r.u16(), Ok(0x0201));
        assert_eq!(r.u16(), Err(WireError::BadLength));
        assert_eq!(r.u8(), Ok(3));
        assert_eq!(r.u8(), Err(WireError::BadLength));
    }

    #[test]
    fn writer_refuses_overflow_and_nan() {
        let mut buf = [0u8; 4];
        let mut w = Writer::new(&mut buf);
        assert_eq!(w.put(&[1, 2, 3, 4, 5]), Err(WireError::Encode));
        assert_eq!(w.f32s(&[f32::NAN]), Err(WireError::NonFinite));
        assert_eq!(w.f32s(&[1.0]), Ok(()));
        assert_eq!(w.written(), &1.0f32.to_le_bytes());
        assert_eq!(w.pad_to(5), Err(WireError::Encode));
    }
}
