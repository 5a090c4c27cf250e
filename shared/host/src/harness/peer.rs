//! A bus endpoint that speaks the protocol: messages in and out instead of frames, with the
//! counters a report needs and an optional candump log of everything it sent and received.

use std::fmt;
use std::io::{self, Write};
use std::time::{Duration, Instant};

use shared::bus::{BusHealth, CanBus};
use shared::frame::Frame;
use shared::wire::NodeRole;
use shared::wire::codec::{Encoder, Reassembler};
use shared::wire::messages::{FreshnessSync, Message};
use shared::wire::secoc::{Freshness, Key, Signer};
use shared::wire::{WireCounters, WireError};

use crate::any::AnyBus;
use crate::candump::Writer;
use crate::socketcan::SocketCanBus;
use crate::userspace::UserspaceBus;

/// A bus whose receive can wait (the host backends). `shared`'s [`CanBus`] seam is
/// non-blocking on purpose (the firmware polls); a host peer waiting for an answer should
/// sleep in the kernel, not spin.
pub trait RecvTimeout: CanBus {
    /// The next frame, waiting up to `timeout` (`Duration::ZERO`: do not wait).
    ///
    /// # Errors
    /// The backend's error.
    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<Frame>, Self::Error>;
}

impl RecvTimeout for AnyBus {
    fn recv_timeout(&mut self, timeout: Duration) -> io::Result<Option<Frame>> {
        if timeout.is_zero() {
            return self.recv();
        }
        AnyBus::recv_timeout(self, timeout)
    }
}

impl RecvTimeout for UserspaceBus {
    fn recv_timeout(&mut self, timeout: Duration) -> io::Result<Option<Frame>> {
        if timeout.is_zero() {
            return self.recv();
        }
        UserspaceBus::recv_timeout(self, timeout)
    }
}

impl RecvTimeout for SocketCanBus {
    fn recv_timeout(&mut self, timeout: Duration) -> io::Result<Option<Frame>> {
        if timeout.is_zero() {
            return self.recv();
        }
        SocketCanBus::recv_timeout(self, timeout)
    }
}

/// Any non-blocking bus (a fault injector over a real one, say) made waitable by polling
/// every 20 µs.
pub struct Polling<B>(pub B);

impl<B: CanBus> CanBus for Polling<B> {
    type Error = B::Error;
    fn send(&mut self, frame: &Frame) -> Result<(), B::Error> {
        self.0.send(frame)
    }
    fn recv(&mut self) -> Result<Option<Frame>, B::Error> {
        self.0.recv()
    }
    fn health(&mut self) -> BusHealth {
        self.0.health()
    }
}

impl<B: CanBus> RecvTimeout for Polling<B> {
    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<Frame>, B::Error> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(f) = self.0.recv()? {
                return Ok(Some(f));
            }
            if Instant::now() >= deadline {
                return Ok(None);
            }
            std::thread::sleep(Duration::from_micros(20));
        }
    }
}

/// What can go wrong between a [`Peer`] and its bus.
#[derive(Debug)]
pub enum PeerError<E> {
    /// The message could not be encoded (a value the wire cannot carry).
    Encode(WireError),
    /// The bus refused a send or failed a receive.
    Bus(E),
}

impl<E: fmt::Display> fmt::Display for PeerError<E> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PeerError::Encode(e) => write!(f, "encoding a message: {e}"),
            PeerError::Bus(e) => write!(f, "bus: {e}"),
        }
    }
}

impl<E: std::error::Error + 'static> std::error::Error for PeerError<E> {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            PeerError::Encode(e) => Some(e),
            PeerError::Bus(e) => Some(e),
        }
    }
}

/// The controller announces another key than the peer's (key check values).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct KeyMismatch {
    /// This peer's key check value.
    pub ours: u16,
    /// The controller's.
    pub theirs: u16,
}

/// Why a [`Peer`] could not start signing for the controller.
#[derive(Debug)]
pub enum AuthSetupError<E> {
    /// No controller `Status` within the timeout.
    NotHeard(Duration),
    /// The controller runs with another key.
    KeyMismatch(KeyMismatch),
    /// The controller did not announce a new epoch after the request.
    NotResynchronised(Duration),
    /// Sending or receiving failed.
    Peer(PeerError<E>),
}

impl<E: fmt::Display> fmt::Display for AuthSetupError<E> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            AuthSetupError::NotHeard(t) => write!(
                f,
                "no Status from the controller within {:.1} s: is the firmware running on this bus?",
                t.as_secs_f64()
            ),
            AuthSetupError::KeyMismatch(k) => write!(
                f,
                "the controller runs with another key (its key check {:#06x}, ours {:#06x}): give both the same --key file",
                k.theirs, k.ours
            ),
            AuthSetupError::NotResynchronised(t) => write!(
                f,
                "the controller did not start a new freshness epoch within {:.1} s after the request (lost, or another key)",
                t.as_secs_f64()
            ),
            AuthSetupError::Peer(e) => write!(f, "{e}"),
        }
    }
}

impl<E: std::error::Error + 'static> std::error::Error for AuthSetupError<E> {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            AuthSetupError::Peer(e) => Some(e),
            _ => None,
        }
    }
}

/// Where a [`Peer`] logs its traffic: a candump `-L` stream with its own clock (wall or
/// simulated time).
pub struct LogTo {
    /// The stream.
    pub out: Box<dyn Write + Send>,
    /// Interface name written on every line.
    pub interface: String,
    /// Timestamps.
    pub clock: Box<dyn FnMut() -> Duration + Send>,
}

struct Log {
    out: Writer<Box<dyn Write + Send>>,
    interface: String,
    clock: Box<dyn FnMut() -> Duration + Send>,
    errors: u64,
}

/// A protocol endpoint on a bus: encodes messages into frames, reassembles received frames
/// into messages, counts both directions and (optionally) logs every frame.
///
/// A peer built [`Peer::with_key`] signs the authenticated kinds (SYNC, vision, uploads) for
/// the freshness the controller announces in its `Status` (followed on every receive), and
/// notes when the controller announces another key's check value ([`Peer::key_mismatch`]).
/// A peer without a key cannot send those kinds ([`WireError::Encode`]). It never verifies
/// what it receives (it is not the node that acts on commands).
pub struct Peer<B> {
    bus: B,
    enc: Encoder<Option<Signer>>,
    key_mismatch: Option<KeyMismatch>,
    reasm: Reassembler<4>,
    log: Option<Log>,
    t0: Instant,
    tx: u64,
    rx: u64,
}

impl<B: RecvTimeout> Peer<B> {
    /// A peer on `bus` without a key.
    pub fn new(bus: B) -> Self {
        Self::build(bus, None)
    }

    /// A peer on `bus` signing with `key`.
    pub fn with_key(bus: B, key: &Key) -> Self {
        Self::build(bus, Some(Signer::new(key)))
    }

    fn build(bus: B, signer: Option<Signer>) -> Self {
        Self {
            bus,
            enc: Encoder::with_signer(signer),
            key_mismatch: None,
            reasm: Reassembler::default(),
            log: None,
            t0: Instant::now(),
            tx: 0,
            rx: 0,
        }
    }

    /// Logs every frame from now on as `log` says, or stops logging (`None`). Returns the previous
    /// log's flush result, so a full disk is not silent.
    ///
    /// # Errors
    /// Flushing the previous log failed.
    pub fn set_log(&mut self, log: Option<LogTo>) -> io::Result<()> {
        let old = self.log.take();
        self.log = log.map(|l| Log {
            out: Writer::new(l.out),
            interface: l.interface,
            clock: l.clock,
            errors: 0,
        });
        match old {
            Some(mut l) => l.out.flush(),
            None => Ok(()),
        }
    }

    /// Flushes the log, if any.
    ///
    /// # Errors
    /// The writer's error.
    pub fn flush_log(&mut self) -> io::Result<()> {
        self.log.as_mut().map_or(Ok(()), |l| l.out.flush())
    }

    /// Log lines that could not be written (the traffic itself is never held up by a log).
    pub fn log_errors(&self) -> u64 {
        self.log.as_ref().map_or(0, |l| l.errors)
    }

    fn log_frame(&mut self, f: &Frame) {
        if let Some(l) = self.log.as_mut() {
            let t = (l.clock)();
            if l.out.write_frame(t, &l.interface, f).is_err() {
                l.errors += 1;
            }
        }
    }

    /// Sends `msg` (all its frames); returns how many frames that was.
    ///
    /// # Errors
    /// Encoding or the bus failed (frames before the failing one were sent).
    pub fn send(&mut self, msg: &Message) -> Result<usize, PeerError<B::Error>> {
        let mut frames: Vec<Frame> = Vec::new();
        self.enc
            .encode(msg, &mut |f| frames.push(f))
            .map_err(PeerError::Encode)?;
        for f in &frames {
            self.send_frame(f)?;
        }
        Ok(frames.len())
    }

    /// Sends one raw frame (a malformed one in a test, say), counted and logged like the rest.
    ///
    /// # Errors
    /// The bus refused it.
    pub fn send_frame(&mut self, f: &Frame) -> Result<(), PeerError<B::Error>> {
        self.bus.send(f).map_err(PeerError::Bus)?;
        self.tx += 1;
        self.log_frame(f);
        Ok(())
    }

    /// The next complete message, waiting up to `wait` (frames that complete no message, or
    /// that the decoder rejects, are counted and passed over).
    ///
    /// # Errors
    /// The bus failed.
    pub fn recv(&mut self, wait: Duration) -> Result<Option<Message>, PeerError<B::Error>> {
        let deadline = Instant::now() + wait;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let Some(f) = self.bus.recv_timeout(left).map_err(PeerError::Bus)? else {
                return Ok(None);
            };
            self.rx += 1;
            self.log_frame(&f);
            let now = self.t0.elapsed().as_micros() as u64;
            if let Ok(Some(m)) = self.reasm.push(&f, now) {
                self.follow(&m);
                return Ok(Some(m));
            }
            if left.is_zero() {
                return Ok(None);
            }
        }
    }

    /// Receives until `pred` accepts a message or `timeout` passes; every message seen goes
    /// to `pred`. Returns whether one was accepted.
    ///
    /// # Errors
    /// The bus failed.
    pub fn recv_until(
        &mut self,
        timeout: Duration,
        mut pred: impl FnMut(&Message) -> bool,
    ) -> Result<bool, PeerError<B::Error>> {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.recv(left)? {
                Some(m) if pred(&m) => return Ok(true),
                Some(_) => {}
                None if left.is_zero() => return Ok(false),
                None => {}
            }
        }
    }

    /// Discards whatever is queued (frames of a previous firmware, say).
    ///
    /// # Errors
    /// The bus failed.
    pub fn drain(&mut self) -> Result<(), PeerError<B::Error>> {
        while self.recv(Duration::ZERO)?.is_some() {}
        Ok(())
    }

    /// Follows the controller's announced freshness and key check.
    fn follow(&mut self, m: &Message) {
        let (Message::Status(st), Some(signer)) = (m, self.enc.signer_mut().as_mut()) else {
            return;
        };
        if st.node != NodeRole::Controller {
            return;
        }
        if st.key_check != signer.key_check() {
            self.key_mismatch = Some(KeyMismatch {
                ours: signer.key_check(),
                theirs: st.key_check,
            });
            return;
        }
        self.key_mismatch = None;
        signer.observe(Freshness {
            boot: st.boot,
            epoch: st.epoch,
        });
    }

    /// The freshness this peer signs for (`None`: no controller `Status` heard yet, or no key).
    pub fn freshness(&self) -> Option<Freshness> {
        self.enc.signer().as_ref().and_then(Signer::freshness)
    }

    /// The signer (`None` for a peer without a key): its counters say how many frames of each
    /// authenticated kind this peer signed in the current freshness epoch.
    pub fn signer(&self) -> Option<&Signer> {
        self.enc.signer().as_ref()
    }

    /// Set while the controller's last `Status` announced another key than this peer's.
    pub fn key_mismatch(&self) -> Option<KeyMismatch> {
        self.key_mismatch
    }

    /// Waits up to `timeout` for the controller to announce itself and checks its key:
    /// what a sender must do before it can sign anything.
    ///
    /// # Errors
    /// [`AuthSetupError`]: nothing heard, another key, or the bus failed.
    pub fn await_controller(
        &mut self,
        timeout: Duration,
    ) -> Result<Freshness, AuthSetupError<B::Error>> {
        let heard = self
            .recv_until(
                timeout,
                |m| matches!(m, Message::Status(s) if s.node == NodeRole::Controller),
            )
            .map_err(AuthSetupError::Peer)?;
        if let Some(k) = self.key_mismatch {
            return Err(AuthSetupError::KeyMismatch(k));
        }
        match (heard, self.freshness()) {
            (true, Some(f)) => Ok(f),
            _ => Err(AuthSetupError::NotHeard(timeout)),
        }
    }

    /// Asks the controller for a new freshness epoch (`FreshnessSync`) and waits up to
    /// `timeout` for it to be announced: a sender that (re)starts against a running
    /// controller does this first, since its counters start again at 1.
    ///
    /// # Errors
    /// As [`Peer::await_controller`]; [`AuthSetupError::NotResynchronised`] when no new epoch
    /// was announced (the request was lost, or the controller has another key).
    pub fn resync(&mut self, timeout: Duration) -> Result<Freshness, AuthSetupError<B::Error>> {
        let f = match self.freshness() {
            Some(f) => f,
            None => self.await_controller(timeout)?,
        };
        self.send(&Message::FreshnessSync(FreshnessSync {
            boot: f.boot,
            epoch: f.epoch,
        }))
        .map_err(AuthSetupError::Peer)?;
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            let left = deadline.saturating_duration_since(Instant::now());
            self.recv(left.min(Duration::from_millis(20)))
                .map_err(AuthSetupError::Peer)?;
            if let Some(k) = self.key_mismatch {
                return Err(AuthSetupError::KeyMismatch(k));
            }
            if self.freshness().is_some_and(|now| now != f) {
                return Ok(self.freshness().unwrap_or(f));
            }
        }
        Err(AuthSetupError::NotResynchronised(timeout))
    }

    /// Frames sent.
    pub fn tx(&self) -> u64 {
        self.tx
    }

    /// Frames received.
    pub fn rx(&self) -> u64 {
        self.rx
    }

    /// The decoder's counters (accepted frames and every rejection kind).
    pub fn wire_counters(&self) -> &WireCounters {
        self.reasm.counters()
    }

    /// The bus.
    pub fn bus(&self) -> &B {
        &self.bus
    }

    /// The bus, mutably (to wait for peers, read its statistics).
    pub fn bus_mut(&mut self) -> &mut B {
        &mut self.bus
    }
}
