//! CAN FD raw-socket backend (Linux SocketCAN) for a real controller or a `vcan` interface.
//!
//! Why it exists next to the userspace bus: the firmware and simulator must also run against
//! the kernel's CAN stack, so their traffic can be watched and injected with can-utils
//! (`candump`, `cansend`, `cangen`) and so a real USB-CAN adapter can replace the virtual
//! wire. One `CAN_RAW` socket with `CAN_RAW_FD_FRAMES` on, non-blocking: it sends and
//! receives classic and FD frames, with BRS mapped both ways (ESI is not in [`Frame`] and is
//! dropped on receive). Remote and error frames are skipped and counted
//! ([`SocketCanBus::skipped`]). Socket options are the kernel's defaults, so — like the
//! userspace bus — a node does not receive its own frames, while other sockets on the same
//! interface (other processes, `candump`) do.
//!
//! # Health
//! The node must enter its safe state when its bus fails, so the socket also tells
//! [`CanBus::health`] what it sees:
//! * **error frames** — the socket asks for the bus-off, controller-problem and restarted
//!   classes ([`ERROR_MASK`]); the driver's report becomes the health
//!   ([`error_frame_health`]) and is never passed up as data. A `vcan` has no controller and
//!   sends none; a real adapter does.
//! * **the interface going away** — `ENETDOWN` (link set down), `ENODEV` (interface
//!   removed) or `ENXIO` (the socket lost its interface) on a send or receive is
//!   [`BusHealth::Down`]. A receive then returns `Ok(None)`, not the error: the loop must
//!   go on commanding its safe state while the link is down. The next send that succeeds
//!   sets [`BusHealth::Active`] again. A received frame does not: the kernel reports the
//!   link's going down *before* the frames still queued from when it was up, so a frame
//!   read after the error proves nothing (every user of this bus sends — the node its
//!   torque commands each tick — so recovery is a period away). A removed interface never
//!   comes back to this socket: it stays `Down`.
//!
//! Where the kernel has no SocketCAN (`AF_CAN` → `EAFNOSUPPORT`, as on the development
//! machines) [`SocketCanBus::open`] fails with a message that says so and what to use
//! instead ([`AF_CAN_UNAVAILABLE`]).

use std::io::{self, ErrorKind};
use std::time::{Duration, Instant};

use ::socketcan::errors::{CAN_ERR_BUSOFF, CAN_ERR_CRTL, CAN_ERR_RESTARTED, ControllerProblems};
use ::socketcan::id::FdFlags;
use ::socketcan::{
    CanAddr, CanAnyFrame, CanDataFrame, CanErrorFrame, CanFdFrame, CanFdSocket, EmbeddedFrame,
    ExtendedId, Frame as _, Id, Socket, SocketOptions, StandardId,
};

use shared::bus::{BusHealth, CanBus};
use shared::frame::Frame;

/// The error text when the kernel has no `AF_CAN`.
pub const AF_CAN_UNAVAILABLE: &str = "SocketCAN not available on this kernel (AF_CAN \
                                      unsupported): use the userspace bus or run inside vcan-vm";

fn af_can_missing(e: &io::Error) -> bool {
    e.raw_os_error() == Some(libc::EAFNOSUPPORT)
}

fn unavailable() -> io::Error {
    io::Error::new(ErrorKind::Unsupported, AF_CAN_UNAVAILABLE)
}

/// The error-frame classes the socket asks the kernel for (`CAN_RAW_ERR_FILTER`): the ones
/// that change the controller's state. Protocol errors, lost arbitration and the like say
/// nothing the node acts on and would only cost a wake-up each.
pub const ERROR_MASK: u32 = CAN_ERR_BUSOFF | CAN_ERR_CRTL | CAN_ERR_RESTARTED;

/// True for the errors that mean the interface is down or gone (`ENETDOWN`: link set
/// down; `ENODEV`: interface removed; `ENXIO`: the socket no longer has an interface), as
/// opposed to a full queue or a bad frame.
pub fn link_gone(e: &io::Error) -> bool {
    matches!(
        e.raw_os_error(),
        Some(libc::ENETDOWN | libc::ENODEV | libc::ENXIO)
    )
}

/// The controller state an error frame reports (`linux/can/error.h`), or `None` when it
/// reports none (an overflow, an unspecified controller problem, a class outside
/// [`ERROR_MASK`]).
///
/// `CAN_ERR_BUSOFF` is [`BusHealth::BusOff`]; `CAN_ERR_RESTARTED` (the controller was
/// restarted after bus-off) is [`BusHealth::Active`]; `CAN_ERR_CRTL` carries the new state in
/// `data[1]`: RX/TX passive is [`BusHealth::Passive`], RX/TX warning
/// [`BusHealth::Warning`], `CAN_ERR_CRTL_ACTIVE` (back to error-active)
/// [`BusHealth::Active`]. The kernel reports the worse of the TX and RX states (both when
/// equal), and the worst state a frame names wins: a frame that reports a state reports the
/// current one, so it replaces the previous health rather than adding to it.
pub fn error_frame_health(frame: &CanErrorFrame) -> Option<BusHealth> {
    let bits = frame.error_bits();
    if bits & CAN_ERR_BUSOFF != 0 {
        return Some(BusHealth::BusOff);
    }
    if bits & CAN_ERR_CRTL != 0 {
        let p = ControllerProblems::from_bits_truncate(frame.data()[1]);
        if p.intersects(ControllerProblems::RX_PASSIVE | ControllerProblems::TX_PASSIVE) {
            return Some(BusHealth::Passive);
        }
        if p.intersects(ControllerProblems::RX_WARNING | ControllerProblems::TX_WARNING) {
            return Some(BusHealth::Warning);
        }
        if p.contains(ControllerProblems::ACTIVE) {
            return Some(BusHealth::Active);
        }
    }
    if bits & CAN_ERR_RESTARTED != 0 {
        return Some(BusHealth::Active);
    }
    None
}

/// Converts a [`Frame`] to the `socketcan` crate's frame (classic → `Normal`, FD → `Fd`).
///
/// # Errors
/// `InvalidInput` if the crate refuses the frame (cannot happen for a valid [`Frame`]).
pub fn to_socketcan(frame: &Frame) -> io::Result<CanAnyFrame> {
    let bad = || {
        io::Error::new(
            ErrorKind::InvalidInput,
            format!("frame {frame:?} not representable"),
        )
    };
    let id: Id = if frame.is_extended() {
        ExtendedId::new(frame.id()).ok_or_else(bad)?.into()
    } else {
        StandardId::new(frame.id() as u16).ok_or_else(bad)?.into()
    };
    if frame.is_fd() {
        let flags = if frame.brs() {
            FdFlags::BRS
        } else {
            FdFlags::empty()
        };
        Ok(CanFdFrame::with_flags(id, frame.data(), flags)
            .ok_or_else(bad)?
            .into())
    } else {
        Ok(CanDataFrame::new(id, frame.data()).ok_or_else(bad)?.into())
    }
}

/// Converts a received frame; `None` for remote and error frames, which [`Frame`] does not
/// model.
///
/// # Errors
/// `InvalidData` for a data frame with an invalid length (a misbehaving driver).
pub fn from_socketcan(frame: &CanAnyFrame) -> io::Result<Option<Frame>> {
    let bad = |e| io::Error::new(ErrorKind::InvalidData, format!("received frame: {e}"));
    match frame {
        CanAnyFrame::Normal(f) => Frame::new(f.raw_id(), f.is_extended(), false, false, f.data())
            .map(Some)
            .map_err(bad),
        CanAnyFrame::Fd(f) => Frame::new(f.raw_id(), f.is_extended(), true, f.is_brs(), f.data())
            .map(Some)
            .map_err(bad),
        CanAnyFrame::Remote(_) | CanAnyFrame::Error(_) => Ok(None),
    }
}

/// A non-blocking CAN FD raw socket bound to one interface.
#[derive(Debug)]
pub struct SocketCanBus {
    sock: CanFdSocket,
    iface: String,
    skipped: u64,
    health: BusHealth,
}

impl SocketCanBus {
    /// True when this kernel supports `AF_CAN` (whether or not any interface exists).
    pub fn available() -> bool {
        match CanFdSocket::open_addr(&CanAddr::new(0)) {
            Ok(_) => true,
            Err(e) => !af_can_missing(&e),
        }
    }

    /// Opens `iface` (e.g. `"vcan0"`) for classic and FD frames, non-blocking.
    ///
    /// # Errors
    /// `Unsupported` with [`AF_CAN_UNAVAILABLE`] when the kernel has no SocketCAN;
    /// `NotFound` when the interface does not exist (the message says how to create a
    /// vcan); otherwise the socket error with the interface name.
    pub fn open(iface: &str) -> io::Result<Self> {
        let addr = match CanAddr::from_iface(iface) {
            Ok(a) => a,
            Err(e) => {
                if !Self::available() {
                    return Err(unavailable());
                }
                return Err(io::Error::new(
                    ErrorKind::NotFound,
                    format!(
                        "CAN interface {iface} not found ({e}): create it with `ip link add dev \
                         {iface} type vcan && ip link set {iface} mtu 72 up`, or use the \
                         userspace bus"
                    ),
                ));
            }
        };
        let sock = CanFdSocket::open_addr(&addr).map_err(|e| {
            if af_can_missing(&e) {
                unavailable()
            } else {
                io::Error::new(e.kind(), format!("opening CAN FD socket on {iface}: {e}"))
            }
        })?;
        sock.set_nonblocking(true)
            .map_err(|e| io::Error::new(e.kind(), format!("{iface}: set non-blocking: {e}")))?;
        sock.set_error_filter(ERROR_MASK).map_err(|e| {
            io::Error::new(e.kind(), format!("{iface}: enabling error frames: {e}"))
        })?;
        Ok(Self {
            sock,
            iface: iface.to_owned(),
            skipped: 0,
            health: BusHealth::Active,
        })
    }

    /// The interface name.
    pub fn interface(&self) -> &str {
        &self.iface
    }

    /// Remote and error frames received and skipped.
    pub fn skipped(&self) -> u64 {
        self.skipped
    }

    /// Waits up to `timeout` for a data frame (`poll(2)`, no busy loop): for lockstep
    /// tests. `Ok(None)` on timeout. An interface that is down is waited out like silence
    /// (see [health](self#health)).
    ///
    /// # Errors
    /// The socket failed.
    pub fn recv_timeout(&mut self, timeout: Duration) -> io::Result<Option<Frame>> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(f) = self.recv()? {
                return Ok(Some(f));
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            match self.sock.read_frame_timeout(left) {
                Ok(any) => {
                    if let Some(f) = self.take(&any)? {
                        return Ok(Some(f));
                    }
                }
                Err(e) if matches!(e.kind(), ErrorKind::TimedOut | ErrorKind::WouldBlock) => {}
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) if link_gone(&e) => self.health = BusHealth::Down,
                Err(e) => return Err(self.ctx(e, "receiving")),
            }
        }
    }

    /// One frame read from the socket: a data frame to pass up, or an error frame (its
    /// state becomes the health) or remote frame, skipped. While the health is `Down` an
    /// error frame changes nothing: it was queued before the link went down.
    fn take(&mut self, any: &CanAnyFrame) -> io::Result<Option<Frame>> {
        if let CanAnyFrame::Error(e) = any
            && self.health != BusHealth::Down
            && let Some(h) = error_frame_health(e)
        {
            self.health = h;
        }
        let f = from_socketcan(any)?;
        if f.is_none() {
            self.skipped += 1;
        }
        Ok(f)
    }

    fn ctx(&self, e: io::Error, what: &str) -> io::Error {
        io::Error::new(e.kind(), format!("{what} on {}: {e}", self.iface))
    }
}

impl CanBus for SocketCanBus {
    type Error = io::Error;

    /// Queues `frame` in the interface's transmit queue.
    ///
    /// # Errors
    /// `ENOBUFS`/`EAGAIN` when the transmit queue is full (the frame is dropped, the caller
    /// counts it); `EINVAL` for an FD frame on an interface whose MTU is not 72;
    /// `ENETDOWN`/`ENODEV`/`ENXIO` when the interface is down or gone (the health is then
    /// [`BusHealth::Down`] until a send succeeds).
    fn send(&mut self, frame: &Frame) -> io::Result<()> {
        let any = to_socketcan(frame)?;
        match self.sock.write_frame(&any) {
            Ok(()) => {
                if self.health == BusHealth::Down {
                    self.health = BusHealth::Active;
                }
                Ok(())
            }
            Err(e) => {
                let hint = if link_gone(&e) {
                    self.health = BusHealth::Down;
                    "sending (interface down or gone)"
                } else if e.raw_os_error() == Some(libc::ENOBUFS)
                    || e.kind() == ErrorKind::WouldBlock
                {
                    "sending (transmit queue full)"
                } else if e.raw_os_error() == Some(libc::EINVAL) && frame.is_fd() {
                    "sending an FD frame (is the interface's MTU 72?)"
                } else {
                    "sending"
                };
                Err(self.ctx(e, hint))
            }
        }
    }

    /// The next data frame, `Ok(None)` when none is waiting — and when the interface is
    /// down or gone (the health says so; the loop goes on).
    ///
    /// # Errors
    /// Any other socket error.
    fn recv(&mut self) -> io::Result<Option<Frame>> {
        loop {
            match self.sock.read_frame() {
                Ok(any) => {
                    if let Some(f) = self.take(&any)? {
                        return Ok(Some(f));
                    }
                }
                Err(e) if e.kind() == ErrorKind::WouldBlock => return Ok(None),
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) if link_gone(&e) => {
                    self.health = BusHealth::Down;
                    return Ok(None);
                }
                Err(e) => return Err(self.ctx(e, "receiving")),
            }
        }
    }

    /// As last seen by a send, a receive or an error frame (see [health](self#health)).
    fn health(&mut self) -> BusHealth {
        self.health
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_map_both_ways() {
        let frames = [
            Frame::classic(0x123, &[1, 2, 3]).unwrap(),
            Frame::new(0x1ABC_DEF0, true, false, false, &[0; 8]).unwrap(),
            Frame::fd(0x7FF, &[0xAA; 64]).unwrap(),
            Frame::new(0x1234_5678, true, true, false, &[5; 12]).unwrap(),
            Frame::new(0x10, false, true, false, &[]).unwrap(),
        ];
        for f in frames {
            let any = to_socketcan(&f).unwrap();
            assert_eq!(matches!(any, CanAnyFrame::Fd(_)), f.is_fd());
            if let CanAnyFrame::Fd(fd) = &any {
                assert_eq!(fd.is_brs(), f.brs());
            }
            assert_eq!(from_socketcan(&any).unwrap(), Some(f));
        }
    }

    /// An error frame as a driver sends it: class bits in the identifier, details in data.
    fn err(bits: u32, data: &[u8]) -> CanErrorFrame {
        CanErrorFrame::new_error(bits, data).unwrap()
    }

    fn crtl(byte1: u8) -> CanErrorFrame {
        // The kernel's state-change frames also carry the error counters (CAN_ERR_CNT).
        err(
            CAN_ERR_CRTL | libc::CAN_ERR_CNT,
            &[0, byte1, 0, 0, 0, 0, 97, 3],
        )
    }

    #[test]
    fn error_frames_map_to_health() {
        use libc::{
            CAN_ERR_CRTL_ACTIVE, CAN_ERR_CRTL_RX_OVERFLOW, CAN_ERR_CRTL_RX_PASSIVE,
            CAN_ERR_CRTL_RX_WARNING, CAN_ERR_CRTL_TX_PASSIVE, CAN_ERR_CRTL_TX_WARNING,
        };
        let b = |c: libc::c_int| c as u8;
        let cases = [
            (err(CAN_ERR_BUSOFF, &[]), Some(BusHealth::BusOff)),
            (err(CAN_ERR_RESTARTED, &[]), Some(BusHealth::Active)),
            // Both directions at the warning level: the kernel ORs them when equal.
            (
                crtl(b(CAN_ERR_CRTL_RX_WARNING | CAN_ERR_CRTL_TX_WARNING)),
                Some(BusHealth::Warning),
            ),
            (crtl(b(CAN_ERR_CRTL_TX_WARNING)), Some(BusHealth::Warning)),
            (crtl(b(CAN_ERR_CRTL_RX_PASSIVE)), Some(BusHealth::Passive)),
            (crtl(b(CAN_ERR_CRTL_TX_PASSIVE)), Some(BusHealth::Passive)),
            // The worst state named wins.
            (
                crtl(b(CAN_ERR_CRTL_TX_PASSIVE | CAN_ERR_CRTL_RX_WARNING)),
                Some(BusHealth::Passive),
            ),
            (crtl(b(CAN_ERR_CRTL_ACTIVE)), Some(BusHealth::Active)),
            // An overflow, or an unspecified problem, is no state.
            (crtl(b(CAN_ERR_CRTL_RX_OVERFLOW)), None),
            (crtl(0), None),
            // Bus-off reported together with a controller state: bus-off.
            (
                err(
                    CAN_ERR_BUSOFF | CAN_ERR_CRTL,
                    &[0, b(CAN_ERR_CRTL_TX_PASSIVE)],
                ),
                Some(BusHealth::BusOff),
            ),
            // Classes the socket does not ask for, and counters alone, change nothing.
            (
                err(libc::CAN_ERR_PROT | libc::CAN_ERR_ACK, &[0, 0, 0x04, 0x08]),
                None,
            ),
            (err(libc::CAN_ERR_CNT, &[0, 0, 0, 0, 0, 0, 130, 0]), None),
        ];
        for (i, (f, want)) in cases.iter().enumerate() {
            assert_eq!(error_frame_health(f), *want, "case {i}: {f:?}");
        }
    }

    #[test]
    fn error_frames_are_never_data() {
        let any = CanAnyFrame::Error(err(CAN_ERR_BUSOFF, &[]));
        assert_eq!(from_socketcan(&any).unwrap(), None);
    }

    #[test]
    fn link_errors_are_told_apart() {
        for e in [libc::ENETDOWN, libc::ENODEV, libc::ENXIO] {
            assert!(link_gone(&io::Error::from_raw_os_error(e)), "errno {e}");
        }
        for e in [
            libc::ENOBUFS,
            libc::EAGAIN,
            libc::EINVAL,
            libc::EAFNOSUPPORT,
        ] {
            assert!(!link_gone(&io::Error::from_raw_os_error(e)), "errno {e}");
        }
        // A message-only error (no errno) is not a link error, whatever it says.
        assert!(!link_gone(&io::Error::other("ENETDOWN")));
    }

    #[test]
    fn open_fails_clearly_without_socketcan() {
        match SocketCanBus::open("vcan0") {
            Ok(_) => println!("vcan0 exists here: nothing to check"),
            Err(e) if !SocketCanBus::available() => {
                assert_eq!(e.kind(), ErrorKind::Unsupported);
                assert_eq!(e.to_string(), AF_CAN_UNAVAILABLE);
            }
            Err(e) => assert_eq!(e.kind(), ErrorKind::NotFound, "{e}"),
        }
        let e = SocketCanBus::open("nosuchcan9").unwrap_err();
        assert!(
            e.to_string().contains("AF_CAN") || e.to_string().contains("nosuchcan9"),
            "{e}"
        );
    }
}
