//! One type for "the bus this process was told to use": the userspace bus by default, or a
//! SocketCAN interface when one is named (`--can vcan0`). The firmware host binary and the
//! simulator both open their bus through [`BusSpec::open`], so they agree on names and
//! defaults and print the same description in their reports.

use std::fmt;
use std::io;
use std::time::Duration;

use crate::socketcan::SocketCanBus;
use crate::userspace::UserspaceBus;
use shared::bus::{BusHealth, CanBus};
use shared::frame::Frame;

/// Name of the userspace bus when none is given.
pub const DEFAULT_BUS: &str = "vf";

/// Which bus to open.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum BusSpec {
    /// The project's userspace virtual CAN bus with this name.
    Userspace(String),
    /// A SocketCAN interface (e.g. `vcan0`), CAN FD raw socket.
    SocketCan(String),
}

impl BusSpec {
    /// From the usual pair of command-line options: `--can IFACE` wins, else `--bus NAME`,
    /// else the default userspace bus.
    pub fn from_args(can: Option<&str>, bus: Option<&str>) -> Self {
        match (can, bus) {
            (Some(i), _) => BusSpec::SocketCan(i.to_owned()),
            (None, Some(b)) => BusSpec::Userspace(b.to_owned()),
            (None, None) => BusSpec::Userspace(DEFAULT_BUS.to_owned()),
        }
    }

    /// Opens (joins) the bus.
    ///
    /// # Errors
    /// The backend's I/O error, with the bus named in the message.
    pub fn open(&self) -> io::Result<AnyBus> {
        match self {
            BusSpec::Userspace(n) => UserspaceBus::join(n)
                .map(AnyBus::Userspace)
                .map_err(|e| io::Error::new(e.kind(), format!("userspace bus {n:?}: {e}"))),
            BusSpec::SocketCan(i) => SocketCanBus::open(i)
                .map(AnyBus::SocketCan)
                .map_err(|e| io::Error::new(e.kind(), format!("SocketCAN {i:?}: {e}"))),
        }
    }
}

impl fmt::Display for BusSpec {
    /// `userspace:NAME` or `socketcan:IFACE` (the form used in reports).
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            BusSpec::Userspace(n) => write!(f, "userspace:{n}"),
            BusSpec::SocketCan(i) => write!(f, "socketcan:{i}"),
        }
    }
}

/// An open bus of either kind. (The userspace bus carries its per-peer queues inline; one
/// `AnyBus` exists per process, so the size difference between the variants does not matter.)
#[allow(clippy::large_enum_variant)]
pub enum AnyBus {
    /// The userspace virtual bus.
    Userspace(UserspaceBus),
    /// A SocketCAN interface.
    SocketCan(SocketCanBus),
}

impl AnyBus {
    /// Waits up to `timeout` for a frame.
    ///
    /// # Errors
    /// The backend's I/O error.
    pub fn recv_timeout(&mut self, timeout: Duration) -> io::Result<Option<Frame>> {
        match self {
            AnyBus::Userspace(b) => b.recv_timeout(timeout),
            AnyBus::SocketCan(b) => b.recv_timeout(timeout),
        }
    }

    /// Waits until another node shows up on a userspace bus; `true` at once on SocketCAN,
    /// which cannot see its peers (an upload's answer tells there).
    ///
    /// # Errors
    /// The backend's I/O error.
    pub fn wait_for_peer(&mut self, timeout: Duration) -> io::Result<bool> {
        match self {
            AnyBus::Userspace(b) => b.wait_for_peers(1, timeout),
            AnyBus::SocketCan(_) => Ok(true),
        }
    }

    /// Frames the backend dropped for a full receiver queue (userspace bus; 0 on SocketCAN,
    /// where the kernel's drops are not visible per socket).
    pub fn dropped(&self) -> u64 {
        match self {
            AnyBus::Userspace(b) => b.stats().dropped,
            AnyBus::SocketCan(_) => 0,
        }
    }

    /// Pushes out frames the backend still holds (the userspace bus queues per receiver).
    pub fn flush(&mut self) {
        if let AnyBus::Userspace(b) = self {
            b.flush();
        }
    }
}

impl CanBus for AnyBus {
    type Error = io::Error;

    fn send(&mut self, frame: &Frame) -> Result<(), io::Error> {
        match self {
            AnyBus::Userspace(b) => b.send(frame),
            AnyBus::SocketCan(b) => b.send(frame),
        }
    }

    fn recv(&mut self) -> Result<Option<Frame>, io::Error> {
        match self {
            AnyBus::Userspace(b) => b.recv(),
            AnyBus::SocketCan(b) => b.recv(),
        }
    }

    fn health(&mut self) -> BusHealth {
        match self {
            AnyBus::Userspace(b) => b.health(),
            AnyBus::SocketCan(b) => b.health(),
        }
    }
}
