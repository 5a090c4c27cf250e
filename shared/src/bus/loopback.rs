//! An in-process CAN hub for unit tests: every frame a port sends lands in the receive
//! queue of every *other* attached port.
//!
//! `no_std` and allocation-free (fixed `heapless` queues behind a `RefCell`), so firmware
//! unit tests and host tests use the same hub. It has the same delivery rule as the
//! [userspace bus](crate::bus) and a `vcan` socket with default options: the sender does
//! not see its own frames unless the port asked for them ([`Port::set_recv_own`], the
//! analogue of `CAN_RAW_RECV_OWN_MSGS`). A full receive queue drops the frame for that
//! port only and counts it; the sender is never refused. Single-threaded by design (the
//! hub is not `Sync`): tests that need several threads or processes use the userspace bus.
//!
//! ```
//! use shared::bus::{CanBus, loopback::Hub};
//! use shared::frame::Frame;
//!
//! let hub: Hub<3, 8> = Hub::new();
//! let mut a = hub.attach().unwrap();
//! let mut b = hub.attach().unwrap();
//! a.send(&Frame::fd(0x123, &[1, 2, 3]).unwrap()).unwrap();
//! assert_eq!(b.recv().unwrap().unwrap().data(), &[1, 2, 3]);
//! assert!(a.recv().unwrap().is_none()); // not back to the sender
//! ```

use core::cell::RefCell;
use core::convert::Infallible;
use core::fmt;

use heapless::Deque;

use super::CanBus;
use crate::frame::Frame;

/// Why a port could not be attached.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum LoopbackError {
    /// All `NODES` ports of the hub are in use.
    HubFull,
}

impl fmt::Display for LoopbackError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LoopbackError::HubFull => f.write_str("every port of the loopback hub is attached"),
        }
    }
}

impl core::error::Error for LoopbackError {}

struct Slot<const QUEUE: usize> {
    attached: bool,
    recv_own: bool,
    queue: Deque<Frame, QUEUE>,
    dropped: u64,
    received: u64,
}

impl<const QUEUE: usize> Slot<QUEUE> {
    const EMPTY: Self = Self {
        attached: false,
        recv_own: false,
        queue: Deque::new(),
        dropped: 0,
        received: 0,
    };
}

/// A broadcast hub with `NODES` ports, each with a receive queue of `QUEUE` frames.
pub struct Hub<const NODES: usize, const QUEUE: usize> {
    slots: RefCell<[Slot<QUEUE>; NODES]>,
}

impl<const NODES: usize, const QUEUE: usize> Default for Hub<NODES, QUEUE> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const NODES: usize, const QUEUE: usize> Hub<NODES, QUEUE> {
    /// An empty hub (usable in a `static` through `const`).
    pub const fn new() -> Self {
        Self {
            slots: RefCell::new([Slot::EMPTY; NODES]),
        }
    }

    /// Attaches a new port; frames sent before it attached are not delivered to it.
    ///
    /// # Errors
    /// [`LoopbackError::HubFull`] when `NODES` ports are attached.
    pub fn attach(&self) -> Result<Port<'_, NODES, QUEUE>, LoopbackError> {
        let mut slots = self.slots.borrow_mut();
        let index = slots
            .iter()
            .position(|s| !s.attached)
            .ok_or(LoopbackError::HubFull)?;
        slots[index] = Slot::EMPTY;
        slots[index].attached = true;
        Ok(Port { hub: self, index })
    }

    /// Number of attached ports.
    pub fn attached(&self) -> usize {
        self.slots.borrow().iter().filter(|s| s.attached).count()
    }
}

/// One node's connection to a [`Hub`]; detaches (and discards its queue) when dropped.
pub struct Port<'h, const NODES: usize, const QUEUE: usize> {
    hub: &'h Hub<NODES, QUEUE>,
    index: usize,
}

impl<const NODES: usize, const QUEUE: usize> Port<'_, NODES, QUEUE> {
    /// This port's index in the hub (stable while attached).
    pub fn index(&self) -> usize {
        self.index
    }

    /// Also deliver this port's own frames back to it (like `CAN_RAW_RECV_OWN_MSGS`).
    pub fn set_recv_own(&mut self, on: bool) {
        self.hub.slots.borrow_mut()[self.index].recv_own = on;
    }

    /// Frames that arrived while this port's queue was full and were discarded.
    pub fn dropped(&self) -> u64 {
        self.hub.slots.borrow()[self.index].dropped
    }

    /// Frames put into this port's queue so far.
    pub fn received(&self) -> u64 {
        self.hub.slots.borrow()[self.index].received
    }

    /// Frames waiting in this port's queue.
    pub fn pending(&self) -> usize {
        self.hub.slots.borrow()[self.index].queue.len()
    }
}

/// [`CanBus::health`] stays the default, `Active`: the in-process hub has no error states and
/// cannot go down under an attached port.
impl<const NODES: usize, const QUEUE: usize> CanBus for Port<'_, NODES, QUEUE> {
    /// The hub never fails: a full queue is a counted drop at the receiver, as on a bus.
    type Error = Infallible;

    fn send(&mut self, frame: &Frame) -> Result<(), Infallible> {
        let mut slots = self.hub.slots.borrow_mut();
        for (i, slot) in slots.iter_mut().enumerate() {
            if !slot.attached || (i == self.index && !slot.recv_own) {
                continue;
            }
            match slot.queue.push_back(*frame) {
                Ok(()) => slot.received += 1,
                Err(_) => slot.dropped += 1,
            }
        }
        Ok(())
    }

    fn recv(&mut self) -> Result<Option<Frame>, Infallible> {
        Ok(self.hub.slots.borrow_mut()[self.index].queue.pop_front())
    }
}

impl<const NODES: usize, const QUEUE: usize> Drop for Port<'_, NODES, QUEUE> {
    fn drop(&mut self) {
        let mut slots = self.hub.slots.borrow_mut();
        slots[self.index] = Slot::EMPTY;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn f(id: u32, b: u8) -> Frame {
        Frame::fd(id, &[b; 12]).unwrap()
    }

    #[test]
    fn broadcast_to_others_not_self() {
        let hub: Hub<3, 4> = Hub::new();
        let mut a = hub.attach().unwrap();
        let mut b = hub.attach().unwrap();
        let mut c = hub.attach().unwrap();
        a.send(&f(1, 1)).unwrap();
        b.send(&Frame::classic(2, &[2]).unwrap()).unwrap();
        assert_eq!(a.recv().unwrap().unwrap().id(), 2);
        assert!(a.recv().unwrap().is_none());
        assert_eq!(b.recv().unwrap().unwrap().id(), 1);
        assert!(b.recv().unwrap().is_none());
        assert_eq!(c.recv().unwrap().unwrap().id(), 1);
        assert_eq!(c.recv().unwrap().unwrap().id(), 2);
        assert!(c.recv().unwrap().is_none());
        assert!(matches!(hub.attach(), Err(LoopbackError::HubFull)));
    }

    #[test]
    fn full_queue_drops_for_that_receiver_only() {
        let hub: Hub<3, 2> = Hub::new();
        let mut a = hub.attach().unwrap();
        let mut slow = hub.attach().unwrap();
        let mut fast = hub.attach().unwrap();
        for i in 0..5 {
            a.send(&f(i, i as u8)).unwrap();
            // `fast` keeps up, `slow` never reads.
            assert_eq!(fast.recv().unwrap().unwrap().id(), i);
        }
        assert_eq!(slow.dropped(), 3);
        assert_eq!(fast.dropped(), 0);
        // The oldest frames are kept, in order.
        assert_eq!(slow.recv().unwrap().unwrap().id(), 0);
        assert_eq!(slow.recv().unwrap().unwrap().id(), 1);
        assert!(slow.recv().unwrap().is_none());
    }

    #[test]
    fn recv_own_and_detach() {
        let hub: Hub<2, 4> = Hub::new();
        let mut a = hub.attach().unwrap();
        a.set_recv_own(true);
        {
            let _b = hub.attach().unwrap();
            a.send(&f(7, 0)).unwrap();
            assert_eq!(hub.attached(), 2);
        }
        assert_eq!(hub.attached(), 1);
        assert_eq!(a.recv().unwrap().unwrap().id(), 7);
        // A port attached later starts empty.
        let mut c = hub.attach().unwrap();
        assert!(c.recv().unwrap().is_none());
        assert_eq!(c.index(), 1);
    }
}
