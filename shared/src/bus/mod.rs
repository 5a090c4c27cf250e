//! The hardware seam for CAN: one trait every bus backend implements, and the backends.
//!
//! Modelled on smoltcp's `phy::Device`: the protocol and controller code see only
//! [`CanBus`], never a socket or a peripheral, so the same firmware core runs on SocketCAN,
//! on the project's userspace virtual bus, behind a fault injector, or on an MCU's FDCAN
//! peripheral. Both calls are non-blocking: a fixed-rate loop polls, it never waits inside
//! the bus.
//!
//! | module | what | needs |
//! |---|---|---|
//! | [`loopback`] | in-process hub for unit tests (heapless queues) | `no_std` |
//! | [`fault`] | [`fault::FaultInjector`]: seeded drop / delay / corrupt / reorder wrapper | `no_std` |
//!
//! The host backends — candump logging, the userspace virtual bus (the default bus between
//! processes), SocketCAN — need `std` and live in the sibling crate `shared-host`, so this
//! crate stays `no_std` without allocation for the firmware.

use crate::frame::Frame;

pub mod fault;
pub mod loopback;

/// The error state of a CAN interface, as its backend knows it (ISO 11898-1 fault
/// confinement, plus an interface that is down). The node treats anything worse than
/// [`BusHealth::Warning`] as a bus fault and enters its safe state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, PartialOrd, Ord)]
pub enum BusHealth {
    /// Error-active: normal operation.
    #[default]
    Active,
    /// An error counter passed the warning level (96); still communicating.
    Warning,
    /// Error-passive (an error counter ≥ 128): the node may not signal errors, frames may be
    /// lost.
    Passive,
    /// Bus-off (transmit error counter > 255): the controller takes no part in the bus.
    BusOff,
    /// The interface is down or gone (e.g. `ip link set … down`, a removed adapter).
    Down,
}

impl BusHealth {
    /// True for the states the node must treat as a bus fault.
    pub const fn is_fault(self) -> bool {
        matches!(
            self,
            BusHealth::Passive | BusHealth::BusOff | BusHealth::Down
        )
    }
}

/// A CAN (FD) interface: send a frame, poll for a received one.
pub trait CanBus {
    /// The backend's error (I/O, bus-off, full queue, …).
    type Error: core::fmt::Debug;

    /// Queues `frame` for transmission without blocking.
    ///
    /// # Errors
    /// The backend's error when the frame could not be queued (e.g. a full transmit queue);
    /// the frame is then dropped and the caller counts it.
    fn send(&mut self, frame: &Frame) -> Result<(), Self::Error>;

    /// Returns the next received frame, or `Ok(None)` when none is waiting.
    ///
    /// # Errors
    /// The backend's error (e.g. the interface went down).
    fn recv(&mut self) -> Result<Option<Frame>, Self::Error>;

    /// The interface's error state as last observed (error frames, interface state). A
    /// backend that cannot tell reports [`BusHealth::Active`]; wrappers forward it.
    fn health(&mut self) -> BusHealth {
        BusHealth::Active
    }
}

/// A mutable borrow of a bus is a bus, so wrappers ([`fault::FaultInjector`], the logger)
/// can be stacked over a backend the caller keeps owning.
impl<B: CanBus + ?Sized> CanBus for &mut B {
    type Error = B::Error;

    #[inline]
    fn send(&mut self, frame: &Frame) -> Result<(), Self::Error> {
        (**self).send(frame)
    }

    #[inline]
    fn recv(&mut self) -> Result<Option<Frame>, Self::Error> {
        (**self).recv()
    }

    #[inline]
    fn health(&mut self) -> BusHealth {
        (**self).health()
    }
}
