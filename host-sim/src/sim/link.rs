//! The simulator's one bus endpoint: the harness's [`Peer`] on the chosen bus, with the bus
//! log stamped in simulated time. All simulator nodes (both arms' drives, the perception PC,
//! the host) share it, so their frames keep one deterministic order; the firmware sees the
//! same identifiers it would see from separate controllers.
//!
//! The link also keeps what those separate controllers would each know of themselves: the
//! frames each simulated node sent and received ([`RoleFrames`], for their heartbeats) and
//! the boot value they announce, one per run (they all power up when the run starts).

use std::io::Write;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use anyhow::Context;
use shared::wire::NodeRole;
use shared::wire::messages::Message;
use shared_host::any::{AnyBus, BusSpec};
use shared_host::harness::{LogTo, Peer};

/// Frames one simulated node sent and received.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub(crate) struct RoleFrames {
    pub(crate) rx: u64,
    pub(crate) tx: u64,
}

/// The simulated node that sends `msg`: the drives their joint states, the perception PC the
/// camera frames, every node its own `Status`; the host everything else (SYNC, uploads).
pub(crate) fn sender(msg: &Message) -> NodeRole {
    match msg {
        Message::JointState(s) => NodeRole::drives_of(s.arm),
        Message::VisionExpert(_)
        | Message::VisionFrameEnd(_)
        | Message::VisionRemove(_)
        | Message::VisionClear(_) => NodeRole::Perception,
        Message::Status(s) => s.node,
        _ => NodeRole::Host,
    }
}

/// The simulator's endpoint.
pub(crate) struct Link {
    peer: Peer<AnyBus>,
    clock_us: Arc<AtomicU64>,
    boot: u32,
    /// Frames sent per [`NodeRole`] index through [`Link::send`], except the host's.
    role_tx: [u64; NodeRole::ALL.len()],
    /// Torque-command frames received per arm (remote, input): a `TorqueCommand` is one
    /// frame, addressed to one arm's drives.
    commands_rx: [u64; 2],
}

impl Link {
    /// Joins `spec`. The simulated nodes' boot value is the run's start time (Unix seconds,
    /// low 32 bits): like a real boot counter it differs from one power-up (run) to the next.
    /// Commands are signed with `key`.
    pub fn open(spec: &BusSpec, key: &shared::wire::secoc::Key) -> anyhow::Result<Self> {
        let boot = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs() as u32);
        Ok(Self {
            peer: Peer::with_key(spec.open()?, key),
            clock_us: Arc::new(AtomicU64::new(0)),
            boot,
            role_tx: [0; NodeRole::ALL.len()],
            commands_rx: [0; 2],
        })
    }

    /// The boot value the simulated nodes announce in their heartbeats.
    pub(crate) fn boot(&self) -> u32 {
        self.boot
    }

    /// Frames `role` sent and received so far. The drives receive their arm's torque
    /// commands; the host receives everything else the firmware sends (status, telemetry,
    /// acks); the perception PC receives nothing.
    pub(crate) fn role_frames(&self, role: NodeRole) -> RoleFrames {
        let rx = match role {
            NodeRole::RemoteDrives => self.commands_rx[0],
            NodeRole::InputDrives => self.commands_rx[1],
            NodeRole::Host => self
                .peer
                .rx()
                .saturating_sub(self.commands_rx[0] + self.commands_rx[1]),
            NodeRole::Controller | NodeRole::Perception => 0,
        };
        // The host sends what no other node does, uploads included (they go through the
        // harness's peer, not through `send`).
        let tx = match role {
            NodeRole::Host => self
                .peer
                .tx()
                .saturating_sub(self.role_tx.iter().sum::<u64>()),
            _ => self.role_tx[usize::from(role.index())],
        };
        RoleFrames { rx, tx }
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
        let n = self
            .peer
            .send(msg)
            .with_context(|| format!("sending {:?}", msg.kind()))?;
        let role = sender(msg);
        if role != NodeRole::Host {
            self.role_tx[usize::from(role.index())] += n as u64;
        }
        Ok(())
    }

    /// The next complete message, waiting up to `wait`.
    pub(crate) fn recv(&mut self, wait: Duration) -> anyhow::Result<Option<Message>> {
        let m = self.peer.recv(wait).context("bus receive")?;
        if let Some(Message::TorqueCommand(c)) = &m {
            self.commands_rx[usize::from(c.arm.index())] += 1;
        }
        Ok(m)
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
