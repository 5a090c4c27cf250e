//! The simulator's one bus endpoint: the harness's [`Peer`] on the chosen bus, with the bus
//! log stamped in simulated time. All simulator nodes (both arms' drives, the perception PC,
//! the host) share it, so their frames keep one deterministic order; the firmware sees the
//! same identifiers it would see from separate controllers.

use std::io::Write;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use anyhow::Context;
use shared::wire::messages::Message;
use shared_host::any::{AnyBus, BusSpec};
use shared_host::harness::{LogTo, Peer};

/// The simulator's endpoint.
pub(crate) struct Link {
    peer: Peer<AnyBus>,
    clock_us: Arc<AtomicU64>,
}

impl Link {
    /// Joins `spec`.
    pub fn open(spec: &BusSpec) -> anyhow::Result<Self> {
        Ok(Self {
            peer: Peer::new(spec.open()?),
            clock_us: Arc::new(AtomicU64::new(0)),
        })
    }

    /// Logs the traffic to `sink` (candump format, simulated time), or stops logging.
    pub(crate) fn set_log(&mut self, sink: Option<Box<dyn Write + Send>>) -> anyhow::Result<()> {
        let log = sink.map(|out| {
            let clock = self.clock_us.clone();
            LogTo {
                out,
                interface: "vcan0".into(),
                clock: Box::new(move || Duration::from_micros(clock.load(Ordering::Relaxed))),
            }
        });
        self.peer.set_log(log).context("flushing bus.log")
    }

    /// Moves the log's clock to `us` (the current tick's time).
    pub(crate) fn set_clock(&self, us: u64) {
        self.clock_us.store(us, Ordering::Relaxed);
    }

    /// Sends one message.
    pub(crate) fn send(&mut self, msg: &Message) -> anyhow::Result<()> {
        self.peer
            .send(msg)
            .with_context(|| format!("sending {:?}", msg.kind()))?;
        Ok(())
    }

    /// The next complete message, waiting up to `wait`.
    pub(crate) fn recv(&mut self, wait: Duration) -> anyhow::Result<Option<Message>> {
        self.peer.recv(wait).context("bus receive")
    }

    /// Discards whatever is queued (frames of a previous trial's firmware).
    pub(crate) fn drain(&mut self) -> anyhow::Result<()> {
        self.peer.drain().context("bus receive")
    }

    /// Waits until the firmware shows up (userspace bus; `true` at once on SocketCAN).
    pub(crate) fn wait_for_peer(&mut self, timeout: Duration) -> anyhow::Result<bool> {
        Ok(self.peer.bus_mut().wait_for_peer(timeout)?)
    }

    /// The counters the reports take their figures from.
    pub fn counters(&self) -> LinkCounters {
        LinkCounters {
            tx: self.peer.tx(),
            rx: self.peer.rx(),
            errors: self.peer.wire_counters().errors(),
            dropped: self.peer.bus().dropped(),
        }
    }

    /// The harness peer (uploads).
    pub(crate) fn peer(&mut self) -> &mut Peer<AnyBus> {
        &mut self.peer
    }

    /// Flushes the bus log.
    pub(crate) fn flush_log(&mut self) {
        let _ = self.peer.flush_log();
    }
}

/// A snapshot of the link's counters: the link lives across trials, so a trial reports the
/// difference between two snapshots.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub(crate) struct LinkCounters {
    pub(crate) tx: u64,
    pub(crate) rx: u64,
    pub(crate) errors: u32,
    pub(crate) dropped: u64,
}

impl LinkCounters {
    /// `self − before`.
    pub(crate) fn since(&self, before: &LinkCounters) -> LinkCounters {
        LinkCounters {
            tx: self.tx - before.tx,
            rx: self.rx - before.rx,
            errors: self.errors.wrapping_sub(before.errors),
            dropped: self.dropped.saturating_sub(before.dropped),
        }
    }
}
