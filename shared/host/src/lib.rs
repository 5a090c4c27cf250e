//! The host-side backends of [`shared::bus::CanBus`]: everything that needs `std` and Linux.
//!
//! `shared` itself is `no_std` without allocation — the firmware links it — so the backends a
//! Linux process needs live here, beside it, and are used by the firmware's Linux target, the
//! simulator and the integration tests. The no_std backends (the in-process
//! [`shared::bus::loopback`] hub and the [`shared::bus::fault`] injector) stay in `shared`.
//!
//! | module | what |
//! |---|---|
//! | [`candump`] | candump `-L` log writer + parser, [`candump::LoggingBus`] |
//! | [`userspace`] | the default bus: vcan-like broadcast between processes over Unix datagram sockets |
//! | [`socketcan`] | CAN FD raw socket on a real or `vcan` interface |
//! | [`any`] | [`any::BusSpec`] / [`any::AnyBus`]: one of the above chosen at run time |
//! | [`harness`] | a protocol [`harness::Peer`], the firmware as a child process, uploads |
//! | [`keyfile`] | the AES key file of the authenticated frames: read (refusing loose permissions), write, generate |
//! | [`timing`] | the typed timing report `vf-firmware` writes |
//! | [`BoxedBus`] | a type-erased bus, so wrappers can be stacked behind one object type |

#![cfg(target_os = "linux")]

use shared::bus::{BusHealth, CanBus};
use shared::frame::Frame;

pub mod any;
pub mod candump;
pub mod harness;
pub mod keyfile;
pub mod serial_bridge;
pub mod socketcan;
pub mod timing;
pub mod userspace;

/// A boxed, type-erased bus. `shared` cannot implement [`CanBus`] for `Box` (it has no
/// allocator), and the orphan rule keeps that impl out of this crate, so host programs that
/// choose their stack of wrappers at run time box it in this newtype.
pub struct BoxedBus<E>(pub Box<dyn CanBus<Error = E>>);

impl<E: core::fmt::Debug> BoxedBus<E> {
    /// Boxes `bus`.
    pub fn new(bus: impl CanBus<Error = E> + 'static) -> Self {
        Self(Box::new(bus))
    }
}

impl<E: core::fmt::Debug> CanBus for BoxedBus<E> {
    type Error = E;
    fn send(&mut self, frame: &Frame) -> Result<(), E> {
        self.0.send(frame)
    }
    fn recv(&mut self) -> Result<Option<Frame>, E> {
        self.0.recv()
    }
    /// The boxed bus's own: boxing must not hide a bus fault from the node.
    fn health(&mut self) -> BusHealth {
        self.0.health()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::candump::LoggingBus;
    use crate::harness::Polling;

    /// A bus that carries nothing and reports whatever health the test sets.
    struct Ailing(BusHealth);

    impl CanBus for Ailing {
        type Error = ();
        fn send(&mut self, _: &Frame) -> Result<(), ()> {
            Ok(())
        }
        fn recv(&mut self) -> Result<Option<Frame>, ()> {
            Ok(None)
        }
        fn health(&mut self) -> BusHealth {
            self.0
        }
    }

    #[test]
    fn wrappers_forward_health() {
        for h in [
            BusHealth::Warning,
            BusHealth::Passive,
            BusHealth::BusOff,
            BusHealth::Down,
        ] {
            assert_eq!(Polling(Ailing(h)).health(), h);
            assert_eq!(LoggingBus::new(Ailing(h), Vec::new(), "x").health(), h);
            // The stack vf-firmware builds: boxed, logged, boxed again.
            let inner = BoxedBus::new(Ailing(h));
            assert_eq!(
                BoxedBus::new(LoggingBus::new(inner, Vec::new(), "x")).health(),
                h
            );
        }
    }
}
