//! The project's [`Frame`] and the FDCAN's view of a frame, as plain parts.
//!
//! The HAL's frame type (embassy-stm32 `FdFrame`: header with an `embedded_can::Id`, length,
//! FD and BRS flags, 64 data bytes) exists only on the target. The conversion is split so
//! that everything except the last field copy is a pure function tested here:
//! [`Parts::of`] takes a [`Frame`] apart, [`Parts::frame`] builds one back (with the
//! [`Frame`] constructor's checks: a received frame the project cannot represent — an
//! identifier out of range, a length that is not a CAN (FD) length — is dropped and counted
//! by the caller), and [`tx_class`] says which transmit queue a frame goes to.

use shared::frame::{Frame, MAX_FD_LEN};
use shared::wire::ids;

/// A frame as the FDCAN's header and data hold it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Parts {
    /// 11- or 29-bit identifier.
    pub id: u32,
    /// 29-bit identifier (XTD).
    pub extended: bool,
    /// CAN FD format (FDF).
    pub fd: bool,
    /// Bit-rate switch (BRS).
    pub brs: bool,
    /// Payload length in bytes.
    pub len: u8,
    /// Payload (the first `len` bytes count).
    pub data: [u8; MAX_FD_LEN],
}

impl Parts {
    /// The parts of `f`.
    pub fn of(f: &Frame) -> Self {
        let mut data = [0u8; MAX_FD_LEN];
        let d = f.data();
        if let Some(dst) = data.get_mut(..d.len()) {
            dst.copy_from_slice(d);
        }
        Self {
            id: f.id(),
            extended: f.is_extended(),
            fd: f.is_fd(),
            brs: f.brs(),
            len: d.len() as u8,
            data,
        }
    }

    /// The payload.
    pub fn payload(&self) -> &[u8] {
        self.data.get(..usize::from(self.len)).unwrap_or(&self.data)
    }

    /// The project's frame, or `None` when the parts are not a valid frame.
    pub fn frame(&self) -> Option<Frame> {
        let data = self.data.get(..usize::from(self.len))?;
        Frame::new(self.id, self.extended, self.fd, self.brs, data).ok()
    }
}

/// Which of the firmware's two transmit queues a frame goes to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TxClass {
    /// A torque command: sent before anything else waiting (its own queue, served first,
    /// and the lowest identifiers the controller sends, so the FDCAN's priority queue and
    /// the bus arbitration also put it first).
    Torque,
    /// Everything else (status, telemetry, acks).
    Bulk,
}

/// The queue for `f`: torque commands (`0x020 + arm`, standard identifier) are [`TxClass::Torque`].
pub fn tx_class(f: &Frame) -> TxClass {
    let base = u32::from(ids::TORQUE_BASE);
    if !f.is_extended() && (base..base + 0x10).contains(&f.id()) {
        TxClass::Torque
    } else {
        TxClass::Bulk
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::frame::FD_LENGTHS;

    #[test]
    fn round_trip_every_kind_and_length() {
        for &len in &FD_LENGTHS {
            let data: [u8; 64] = core::array::from_fn(|i| (i * 7 + len) as u8);
            let data = &data[..len];
            for (id, ext) in [
                (0x000, false),
                (0x7FF, false),
                (0x1FFF_FFFF, true),
                (0x123, true),
            ] {
                for brs in [false, true] {
                    let f = Frame::new(id, ext, true, brs, data).unwrap();
                    let p = Parts::of(&f);
                    assert_eq!((p.id, p.extended, p.fd, p.brs), (id, ext, true, brs));
                    assert_eq!(p.payload(), data);
                    assert_eq!(p.frame(), Some(f));
                }
                if len <= 8 {
                    let f = Frame::new(id, ext, false, false, data).unwrap();
                    assert_eq!(Parts::of(&f).frame(), Some(f));
                }
            }
        }
    }

    #[test]
    fn invalid_parts_are_rejected() {
        let mut p = Parts::of(&Frame::fd(0x100, &[1; 12]).unwrap());
        p.len = 13; // not an FD length
        assert_eq!(p.frame(), None);
        p.len = 65;
        assert_eq!(p.frame(), None);
        let mut p = Parts::of(&Frame::classic(0x100, &[1; 8]).unwrap());
        p.len = 12; // classic frames hold at most 8
        assert_eq!(p.frame(), None);
        let mut p = Parts::of(&Frame::classic(0x100, &[]).unwrap());
        p.id = 0x800; // 12 bits, standard
        assert_eq!(p.frame(), None);
        p.extended = true;
        assert!(p.frame().is_some());
        p.id = 0x2000_0000;
        assert_eq!(p.frame(), None);
    }

    #[test]
    fn torque_commands_go_first() {
        for arm in 0..2 {
            let f = Frame::fd(u32::from(ids::TORQUE_BASE) + arm, &[0; 32]).unwrap();
            assert_eq!(tx_class(&f), TxClass::Torque);
        }
        let ext = Frame::new(0x020, true, true, true, &[0; 8]).unwrap();
        assert_eq!(tx_class(&ext), TxClass::Bulk);
        for id in [0x010, 0x030, 0x100, 0x7FF] {
            assert_eq!(tx_class(&Frame::fd(id, &[0; 8]).unwrap()), TxClass::Bulk);
        }
    }
}
