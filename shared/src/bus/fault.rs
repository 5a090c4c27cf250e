//! A fault-injecting wrapper around any [`CanBus`]: drops, delays, corrupts and reorders
//! frames in both directions, deterministically from a seed.
//!
//! Why: the firmware's protocol and safety code must survive a bad bus (lost heartbeats,
//! late commands, CRC-escaping bit flips, reordering across a gateway). A seeded wrapper
//! makes every such run reproducible — the same seed, configuration and call sequence give
//! the same faults on every machine — so a failing scenario can be replayed. It is `no_std`
//! and allocation-free (fixed `heapless` hold queues), so it can also sit in front of the
//! MCU's FDCAN driver in a hardware-in-the-loop test.
//!
//! ## Semantics
//! Each frame crossing the wrapper (outgoing in [`CanBus::send`], incoming from the inner
//! bus in [`CanBus::recv`]) gets, in this order, independent draws against its direction's
//! [`DirectionFaults`]:
//! 1. **drop** — the frame is discarded (`send` still returns `Ok`, as a lost frame on a
//!    wire would);
//! 2. **corrupt** — 1 ..= `max_flipped_bits` distinct payload bits are flipped (length,
//!    identifier and flags are left alone; an empty payload cannot be corrupted);
//! 3. **delay** — the frame is held back and released later: by a number of *polls*
//!    (calls to [`CanBus::recv`] on the wrapper) or until the caller's clock, passed in with
//!    [`FaultInjector::set_time`], reaches a deadline ([`Delay`]);
//! 4. **reorder** — the frame is held until the next frame of the same direction has gone
//!    through, then released right after it (a swap); if no frame follows within
//!    `reorder_max_polls` polls it is released alone;
//! 5. **duplicate** — a frame that passes (is neither dropped nor held) is delivered twice in
//!    a row, as a transmitter that missed its ACK slot sends it again on a real bus.
//!
//! Held outgoing frames are handed to the inner bus at the start of the next `send` or
//! `recv` once due. If a hold queue (`HOLD` frames per direction) is full, the frame passes
//! undelayed and [`DirectionStats::hold_overflow`] counts it. Everything is counted in
//! [`FaultStats`].

use core::fmt;

use heapless::{Deque, Vec};

use super::{BusHealth, CanBus};
use crate::frame::Frame;

/// A small deterministic PRNG (SplitMix64): the same seed gives the same sequence on every
/// target, with no dependency and no global state.
#[derive(Debug, Clone)]
pub struct SplitMix64 {
    state: u64,
}

impl SplitMix64 {
    /// A generator seeded with `seed` (every seed, including 0, is fine).
    pub const fn new(seed: u64) -> Self {
        Self { state: seed }
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `0..n` (`n > 0`), by Lemire's multiply-shift (bias < 2⁻³² for our `n`).
    pub fn below(&mut self, n: u64) -> u64 {
        debug_assert!(n > 0);
        ((u128::from(self.next_u64()) * u128::from(n)) >> 64) as u64
    }

    /// Uniform in `lo..=hi` (`lo <= hi`).
    pub fn in_range(&mut self, lo: u64, hi: u64) -> u64 {
        if hi <= lo {
            lo
        } else {
            lo + self.below(hi - lo + 1)
        }
    }

    /// True with probability `p`.
    pub fn chance(&mut self, p: Probability) -> bool {
        p.0 > 0 && self.below(Probability::SCALE) < u64::from(p.0)
    }
}

/// A probability in parts per million: exact integer arithmetic, so the draws do not
/// depend on float rounding on the target.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Default)]
pub struct Probability(u32);

impl Probability {
    const SCALE: u64 = 1_000_000;
    /// Never.
    pub const NEVER: Self = Self(0);
    /// Always.
    pub const ALWAYS: Self = Self(1_000_000);

    /// From parts per million (`0 ..= 1_000_000`).
    ///
    /// # Errors
    /// [`FaultConfigError::ProbabilityOutOfRange`] above one million.
    pub const fn from_ppm(ppm: u32) -> Result<Self, FaultConfigError> {
        if ppm as u64 > Self::SCALE {
            Err(FaultConfigError::ProbabilityOutOfRange)
        } else {
            Ok(Self(ppm))
        }
    }

    /// From a fraction in `0.0 ..= 1.0`, rounded to the nearest ppm.
    ///
    /// # Errors
    /// [`FaultConfigError::ProbabilityOutOfRange`] outside `[0, 1]` or NaN.
    pub fn new(p: f64) -> Result<Self, FaultConfigError> {
        if !(0.0..=1.0).contains(&p) {
            return Err(FaultConfigError::ProbabilityOutOfRange);
        }
        Ok(Self((p * Self::SCALE as f64 + 0.5) as u32))
    }

    /// The value in parts per million.
    pub const fn ppm(self) -> u32 {
        self.0
    }
}

/// How long a delayed frame is held.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Delay {
    /// Released during the `n`-th following poll (`recv` call), `n` uniform in `min ..= max`.
    Polls {
        /// Fewest polls.
        min: u32,
        /// Most polls.
        max: u32,
    },
    /// Released once the time given to [`FaultInjector::set_time`] reaches the time at which
    /// the frame was held plus `d`, `d` uniform in `min ..= max` (in the caller's unit).
    Time {
        /// Shortest delay.
        min: u64,
        /// Longest delay.
        max: u64,
    },
}

/// The faults applied to one direction of traffic.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DirectionFaults {
    /// Probability a frame is discarded.
    pub drop: Probability,
    /// Probability a frame's payload gets bit flips.
    pub corrupt: Probability,
    /// Most bits flipped in one corrupted frame (1 ..= 16); the count is uniform in `1 ..= max`.
    pub max_flipped_bits: u8,
    /// Probability a frame is held back by [`DirectionFaults::delay_by`].
    pub delay: Probability,
    /// How long a delayed frame is held.
    pub delay_by: Delay,
    /// Probability a frame swaps places with the next one.
    pub reorder: Probability,
    /// Polls after which a frame held for reordering is released even if none followed.
    pub reorder_max_polls: u32,
    /// Probability a passing frame is delivered twice.
    pub duplicate: Probability,
}

impl DirectionFaults {
    /// No faults: the direction passes everything unchanged.
    pub const NONE: Self = Self {
        drop: Probability::NEVER,
        corrupt: Probability::NEVER,
        max_flipped_bits: 1,
        delay: Probability::NEVER,
        delay_by: Delay::Polls { min: 1, max: 1 },
        reorder: Probability::NEVER,
        reorder_max_polls: 8,
        duplicate: Probability::NEVER,
    };

    fn validate(&self) -> Result<(), FaultConfigError> {
        if !(1..=MAX_FLIPS as u8).contains(&self.max_flipped_bits) {
            return Err(FaultConfigError::BadFlipCount);
        }
        let ok = match self.delay_by {
            Delay::Polls { min, max } => min <= max,
            Delay::Time { min, max } => min <= max,
        };
        if !ok {
            return Err(FaultConfigError::BadDelayRange);
        }
        Ok(())
    }
}

impl Default for DirectionFaults {
    fn default() -> Self {
        Self::NONE
    }
}

/// The whole configuration: seed and both directions.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FaultConfig {
    /// PRNG seed: same seed + same calls = same faults.
    pub seed: u64,
    /// Faults on frames this node sends.
    pub tx: DirectionFaults,
    /// Faults on frames this node receives.
    pub rx: DirectionFaults,
}

impl FaultConfig {
    /// No faults in either direction, with `seed`.
    pub const fn none(seed: u64) -> Self {
        Self {
            seed,
            tx: DirectionFaults::NONE,
            rx: DirectionFaults::NONE,
        }
    }
}

/// An invalid [`FaultConfig`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum FaultConfigError {
    /// A probability outside `[0, 1]`.
    ProbabilityOutOfRange,
    /// A delay range with `min > max`.
    BadDelayRange,
    /// `max_flipped_bits` not in `1 ..= 16`.
    BadFlipCount,
}

impl fmt::Display for FaultConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            FaultConfigError::ProbabilityOutOfRange => "probability outside [0, 1]",
            FaultConfigError::BadDelayRange => "delay range has min > max",
            FaultConfigError::BadFlipCount => "max_flipped_bits must be in 1..=16",
        })
    }
}

impl core::error::Error for FaultConfigError {}

/// A runtime error of the wrapped bus, tagged with the direction it happened in.
///
/// `Send` can also come out of [`CanBus::recv`]: a delayed outgoing frame is handed to the
/// inner bus during a later poll, and the inner bus may refuse it then.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum FaultError<E> {
    /// The inner bus refused a frame (directly or when a delayed frame came due).
    Send(E),
    /// The inner bus failed to receive.
    Recv(E),
}

impl<E: fmt::Display> fmt::Display for FaultError<E> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            FaultError::Send(e) => write!(f, "inner bus send failed: {e}"),
            FaultError::Recv(e) => write!(f, "inner bus recv failed: {e}"),
        }
    }
}

impl<E: fmt::Debug + fmt::Display> core::error::Error for FaultError<E> {}

/// What the injector did in one direction.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DirectionStats {
    /// Frames that entered the wrapper in this direction.
    pub seen: u64,
    /// Frames that left it (to the inner bus, or to the caller).
    pub passed: u64,
    /// Frames discarded.
    pub dropped: u64,
    /// Frames whose payload was bit-flipped.
    pub corrupted: u64,
    /// Total bits flipped.
    pub bits_flipped: u64,
    /// Frames held back by a delay.
    pub delayed: u64,
    /// Frames held back to swap with the next one.
    pub reordered: u64,
    /// Frames that should have been delayed but the hold queue was full (they passed).
    pub hold_overflow: u64,
    /// Frames delivered a second time (each copy also counts in `passed`).
    pub duplicated: u64,
}

/// Counters for both directions.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FaultStats {
    /// Outgoing frames.
    pub tx: DirectionStats,
    /// Incoming frames.
    pub rx: DirectionStats,
}

const MAX_FLIPS: usize = 16;

#[derive(Debug, Clone, Copy)]
enum Due {
    Poll(u64),
    Time(u64),
}

#[derive(Debug, Clone, Copy)]
struct Held {
    frame: Frame,
    due: Due,
}

#[derive(Debug, Clone, Copy)]
struct Reordered {
    frame: Frame,
    held_at_poll: u64,
}

/// What to do with a frame after the draws.
enum Verdict {
    Dropped,
    Held,
    /// Passes; `true`: delivered twice.
    Pass(Frame, bool),
}

/// The fault-injecting wrapper; `HOLD` is the capacity of each direction's hold queue.
pub struct FaultInjector<B: CanBus, const HOLD: usize = 16> {
    inner: B,
    cfg: FaultConfig,
    rng: SplitMix64,
    polls: u64,
    now: u64,
    tx_hold: Vec<Held, HOLD>,
    rx_hold: Vec<Held, HOLD>,
    tx_reorder: Option<Reordered>,
    rx_reorder: Option<Reordered>,
    rx_ready: Deque<Frame, HOLD>,
    stats: FaultStats,
}

impl<B: CanBus, const HOLD: usize> FaultInjector<B, HOLD> {
    /// Wraps `inner` with `cfg`.
    ///
    /// # Errors
    /// [`FaultConfigError`] for an invalid configuration.
    pub fn new(inner: B, cfg: FaultConfig) -> Result<Self, FaultConfigError> {
        // A duplicate and the frame it overtook must both fit the receive side's ready queue.
        const { assert!(HOLD >= 2, "a FaultInjector needs HOLD >= 2") };
        cfg.tx.validate()?;
        cfg.rx.validate()?;
        Ok(Self {
            inner,
            rng: SplitMix64::new(cfg.seed),
            cfg,
            polls: 0,
            now: 0,
            tx_hold: Vec::new(),
            rx_hold: Vec::new(),
            tx_reorder: None,
            rx_reorder: None,
            rx_ready: Deque::new(),
            stats: FaultStats::default(),
        })
    }

    /// Sets the clock that [`Delay::Time`] deadlines are measured against (the caller's
    /// unit, e.g. microseconds of simulated time). Frames are released on the next call.
    pub fn set_time(&mut self, now: u64) {
        self.now = now;
    }

    /// Polls so far (calls to `recv`).
    pub fn polls(&self) -> u64 {
        self.polls
    }

    /// What the injector has done so far.
    pub fn stats(&self) -> FaultStats {
        self.stats
    }

    /// Frames currently held back (both directions, including reorder slots and frames
    /// released but not yet returned by `recv`).
    pub fn held(&self) -> usize {
        self.tx_hold.len()
            + self.rx_hold.len()
            + self.rx_ready.len()
            + usize::from(self.tx_reorder.is_some())
            + usize::from(self.rx_reorder.is_some())
    }

    /// The configuration in force.
    pub fn config(&self) -> &FaultConfig {
        &self.cfg
    }

    /// Replaces the configuration; the PRNG keeps its state and held frames stay held.
    ///
    /// # Errors
    /// [`FaultConfigError`] for an invalid configuration (the old one is kept).
    pub fn set_config(&mut self, cfg: FaultConfig) -> Result<(), FaultConfigError> {
        cfg.tx.validate()?;
        cfg.rx.validate()?;
        self.cfg = cfg;
        Ok(())
    }

    /// The wrapped bus.
    pub fn inner(&self) -> &B {
        &self.inner
    }

    /// The wrapped bus, mutably (e.g. to call backend-specific methods).
    pub fn inner_mut(&mut self) -> &mut B {
        &mut self.inner
    }

    /// Unwraps, discarding held frames.
    pub fn into_inner(self) -> B {
        self.inner
    }

    fn dir_stats(&mut self, tx: bool) -> &mut DirectionStats {
        if tx {
            &mut self.stats.tx
        } else {
            &mut self.stats.rx
        }
    }

    fn is_due(&self, due: Due) -> bool {
        match due {
            Due::Poll(p) => self.polls >= p,
            Due::Time(t) => self.now >= t,
        }
    }

    fn due_after(&mut self, delay: Delay) -> Due {
        match delay {
            Delay::Polls { min, max } => {
                Due::Poll(self.polls + self.rng.in_range(u64::from(min), u64::from(max)))
            }
            Delay::Time { min, max } => {
                Due::Time(self.now.saturating_add(self.rng.in_range(min, max)))
            }
        }
    }

    /// Flips 1 ..= max distinct payload bits; returns how many.
    fn corrupt(&mut self, frame: &mut Frame, max: u8) -> u32 {
        let bits = frame.data().len() * 8;
        if bits == 0 {
            return 0;
        }
        let want = (self.rng.in_range(1, u64::from(max)) as usize).min(bits);
        let mut chosen = [usize::MAX; MAX_FLIPS];
        let mut n = 0;
        while n < want {
            let bit = self.rng.below(bits as u64) as usize;
            if chosen[..n].contains(&bit) {
                continue;
            }
            chosen[n] = bit;
            n += 1;
            frame.data_mut()[bit / 8] ^= 1 << (bit % 8);
        }
        n as u32
    }

    /// The draws of one direction (`tx` selects the config, stats and hold queue).
    fn judge(&mut self, mut frame: Frame, tx: bool) -> Verdict {
        let faults = if tx { self.cfg.tx } else { self.cfg.rx };
        self.dir_stats(tx).seen += 1;
        if self.rng.chance(faults.drop) {
            self.dir_stats(tx).dropped += 1;
            return Verdict::Dropped;
        }
        if self.rng.chance(faults.corrupt) {
            let n = self.corrupt(&mut frame, faults.max_flipped_bits);
            if n > 0 {
                self.dir_stats(tx).corrupted += 1;
                self.dir_stats(tx).bits_flipped += u64::from(n);
            }
        }
        if self.rng.chance(faults.delay) {
            let due = self.due_after(faults.delay_by);
            let hold = if tx {
                &mut self.tx_hold
            } else {
                &mut self.rx_hold
            };
            if hold.push(Held { frame, due }).is_ok() {
                self.dir_stats(tx).delayed += 1;
                return Verdict::Held;
            }
            self.dir_stats(tx).hold_overflow += 1;
        }
        if self.rng.chance(faults.reorder) {
            let slot = if tx {
                &mut self.tx_reorder
            } else {
                &mut self.rx_reorder
            };
            if slot.is_none() {
                *slot = Some(Reordered {
                    frame,
                    held_at_poll: self.polls,
                });
                self.dir_stats(tx).reordered += 1;
                return Verdict::Held;
            }
        }
        let twice = self.rng.chance(faults.duplicate);
        if twice {
            self.dir_stats(tx).duplicated += 1;
        }
        Verdict::Pass(frame, twice)
    }

    /// Takes up to `limit` due frames out of a hold queue, in the order they were held;
    /// due frames beyond `limit` stay held and come out on a later call.
    fn take_due(&mut self, tx: bool, limit: usize, out: &mut Vec<Frame, HOLD>) {
        let hold = if tx { &self.tx_hold } else { &self.rx_hold };
        let mut keep: Vec<Held, HOLD> = Vec::new();
        for h in hold.iter() {
            if out.len() < limit && self.is_due(h.due) {
                // `out` has the capacity of `hold`, so neither push can fail.
                let _ = out.push(h.frame);
            } else {
                let _ = keep.push(*h);
            }
        }
        if tx {
            self.tx_hold = keep;
        } else {
            self.rx_hold = keep;
        }
    }

    fn reorder_expired(&self, slot: &Option<Reordered>, max: u32) -> bool {
        slot.is_some_and(|r| self.polls >= r.held_at_poll + u64::from(max))
    }

    /// Hands due outgoing frames (and an expired reorder hold) to the inner bus.
    fn release_tx(&mut self) -> Result<(), FaultError<B::Error>> {
        let mut due: Vec<Frame, HOLD> = Vec::new();
        self.take_due(true, HOLD, &mut due);
        for f in &due {
            self.stats.tx.passed += 1;
            self.inner.send(f).map_err(FaultError::Send)?;
        }
        if self.reorder_expired(&self.tx_reorder, self.cfg.tx.reorder_max_polls)
            && let Some(r) = self.tx_reorder.take()
        {
            self.stats.tx.passed += 1;
            self.inner.send(&r.frame).map_err(FaultError::Send)?;
        }
        Ok(())
    }

    /// Moves due incoming frames (and an expired reorder hold) to the ready queue, as many
    /// as fit: nothing is ever lost here, a frame that does not fit stays held.
    fn release_rx(&mut self) {
        let mut due: Vec<Frame, HOLD> = Vec::new();
        let room = HOLD - self.rx_ready.len();
        self.take_due(false, room, &mut due);
        for f in due {
            let _ = self.rx_ready.push_back(f);
        }
        if self.reorder_expired(&self.rx_reorder, self.cfg.rx.reorder_max_polls)
            && !self.rx_ready.is_full()
            && let Some(r) = self.rx_reorder.take()
        {
            let _ = self.rx_ready.push_back(r.frame);
        }
    }
}

impl<B: CanBus, const HOLD: usize> CanBus for FaultInjector<B, HOLD> {
    type Error = FaultError<B::Error>;

    fn send(&mut self, frame: &Frame) -> Result<(), Self::Error> {
        self.release_tx()?;
        match self.judge(*frame, true) {
            Verdict::Dropped | Verdict::Held => Ok(()),
            Verdict::Pass(f, twice) => {
                for _ in 0..1 + usize::from(twice) {
                    self.stats.tx.passed += 1;
                    self.inner.send(&f).map_err(FaultError::Send)?;
                }
                // A frame held for reordering goes right after the one that overtook it.
                if let Some(r) = self.tx_reorder.take() {
                    self.stats.tx.passed += 1;
                    self.inner.send(&r.frame).map_err(FaultError::Send)?;
                }
                Ok(())
            }
        }
    }

    fn recv(&mut self) -> Result<Option<Frame>, Self::Error> {
        self.polls += 1;
        self.release_tx()?;
        self.release_rx();
        loop {
            if let Some(f) = self.rx_ready.pop_front() {
                self.stats.rx.passed += 1;
                return Ok(Some(f));
            }
            let Some(f) = self.inner.recv().map_err(FaultError::Recv)? else {
                return Ok(None);
            };
            if let Verdict::Pass(f, twice) = self.judge(f, false) {
                // The ready queue is empty here (it is drained first), so these fit (HOLD ≥ 2,
                // checked at construction): the copy comes next, then a frame it overtook.
                if let Some(r) = self.rx_reorder.take() {
                    let _ = self.rx_ready.push_back(r.frame);
                }
                if twice {
                    let _ = self.rx_ready.push_front(f);
                }
                self.stats.rx.passed += 1;
                return Ok(Some(f));
            }
        }
    }

    /// The wrapped bus's health: the injector fakes frame faults, not interface states, so
    /// a node behind it still sees a real bus-off or a link that went down.
    fn health(&mut self) -> BusHealth {
        self.inner.health()
    }
}

#[cfg(test)]
mod tests {
    extern crate std;

    use super::*;
    use crate::bus::loopback::Hub;

    fn frame(i: u32) -> Frame {
        Frame::fd(i, &[i as u8; 8]).unwrap()
    }

    fn drain<B: CanBus>(b: &mut B) -> std::vec::Vec<Frame> {
        let mut v = std::vec::Vec::new();
        while let Some(f) = b.recv().unwrap() {
            v.push(f);
        }
        v
    }

    #[test]
    fn rng_is_deterministic_and_roughly_uniform() {
        let mut a = SplitMix64::new(42);
        let mut b = SplitMix64::new(42);
        for _ in 0..100 {
            assert_eq!(a.next_u64(), b.next_u64());
        }
        let mut hits = 0;
        let p = Probability::new(0.25).unwrap();
        for _ in 0..100_000 {
            hits += u32::from(a.chance(p));
        }
        assert!((24_000..26_000).contains(&hits), "{hits}");
        assert!(!a.chance(Probability::NEVER));
        assert!(a.chance(Probability::ALWAYS));
    }

    #[test]
    fn config_is_validated() {
        assert_eq!(
            Probability::new(1.5),
            Err(FaultConfigError::ProbabilityOutOfRange)
        );
        assert_eq!(
            Probability::new(f64::NAN),
            Err(FaultConfigError::ProbabilityOutOfRange)
        );
        assert!(Probability::from_ppm(1_000_001).is_err());
        let hub: Hub<2, 4> = Hub::new();
        let mut cfg = FaultConfig::none(1);
        cfg.rx.delay_by = Delay::Polls { min: 3, max: 2 };
        assert_eq!(
            FaultInjector::<_>::new(hub.attach().unwrap(), cfg).err(),
            Some(FaultConfigError::BadDelayRange)
        );
        cfg = FaultConfig::none(1);
        cfg.tx.max_flipped_bits = 0;
        assert_eq!(
            FaultInjector::<_>::new(hub.attach().unwrap(), cfg).err(),
            Some(FaultConfigError::BadFlipCount)
        );
    }

    #[test]
    fn no_faults_is_transparent() {
        let hub: Hub<2, 64> = Hub::new();
        let mut a = FaultInjector::<_>::new(hub.attach().unwrap(), FaultConfig::none(7)).unwrap();
        let mut b = hub.attach().unwrap();
        for i in 0..50 {
            a.send(&frame(i)).unwrap();
        }
        let got = drain(&mut b);
        assert_eq!(got, (0..50).map(frame).collect::<std::vec::Vec<_>>());
        assert_eq!(a.stats().tx.passed, 50);
        assert_eq!(a.stats().tx.seen, 50);
    }

    #[test]
    fn drops_are_counted_and_reproducible() {
        let run = |seed| {
            let hub: Hub<2, 256> = Hub::new();
            let mut cfg = FaultConfig::none(seed);
            cfg.tx.drop = Probability::new(0.3).unwrap();
            let mut a = FaultInjector::<_>::new(hub.attach().unwrap(), cfg).unwrap();
            let mut b = hub.attach().unwrap();
            for i in 0..200 {
                a.send(&frame(i)).unwrap();
            }
            let got: std::vec::Vec<u32> = drain(&mut b).iter().map(Frame::id).collect();
            (got, a.stats().tx)
        };
        let (g1, s1) = run(99);
        let (g2, s2) = run(99);
        let (g3, _) = run(100);
        assert_eq!(g1, g2);
        assert_eq!(s1, s2);
        assert_ne!(g1, g3);
        assert_eq!(s1.dropped + s1.passed, 200);
        assert_eq!(g1.len() as u64, s1.passed);
        assert!((30..90).contains(&s1.dropped), "{s1:?}");
        // Survivors keep their order.
        assert!(g1.windows(2).all(|w| w[0] < w[1]));
    }

    #[test]
    fn corruption_flips_payload_bits_only() {
        let hub: Hub<2, 8> = Hub::new();
        let mut b = hub.attach().unwrap();
        let mut cfg = FaultConfig::none(3);
        cfg.rx.corrupt = Probability::ALWAYS;
        cfg.rx.max_flipped_bits = 3;
        let mut rx = FaultInjector::<_>::new(hub.attach().unwrap(), cfg).unwrap();
        let sent = Frame::fd(0x55, &[0u8; 16]).unwrap();
        b.send(&sent).unwrap();
        b.send(&Frame::classic(0x56, &[]).unwrap()).unwrap();
        let got = rx.recv().unwrap().unwrap();
        assert_eq!((got.id(), got.is_fd(), got.data().len()), (0x55, true, 16));
        let flipped: u32 = got.data().iter().map(|b| b.count_ones()).sum();
        assert!((1..=3).contains(&flipped));
        // Empty payloads pass uncorrupted.
        assert_eq!(rx.recv().unwrap().unwrap().data(), &[] as &[u8]);
        let s = rx.stats().rx;
        assert_eq!((s.corrupted, s.bits_flipped), (1, u64::from(flipped)));
    }

    #[test]
    fn poll_delay_releases_after_n_polls() {
        let hub: Hub<2, 8> = Hub::new();
        let mut b = hub.attach().unwrap();
        let mut cfg = FaultConfig::none(5);
        cfg.rx.delay = Probability::ALWAYS;
        cfg.rx.delay_by = Delay::Polls { min: 3, max: 3 };
        let mut rx = FaultInjector::<_>::new(hub.attach().unwrap(), cfg).unwrap();
        b.send(&frame(1)).unwrap();
        assert_eq!(rx.recv().unwrap(), None); // poll 1: taken from the bus, held until poll 4
        assert_eq!(rx.held(), 1);
        assert_eq!(rx.recv().unwrap(), None); // poll 2
        assert_eq!(rx.recv().unwrap(), None); // poll 3
        assert_eq!(rx.recv().unwrap(), Some(frame(1))); // poll 4
        assert_eq!(rx.stats().rx.delayed, 1);
    }

    #[test]
    fn time_delay_on_tx_waits_for_the_clock() {
        let hub: Hub<2, 8> = Hub::new();
        let mut b = hub.attach().unwrap();
        let mut cfg = FaultConfig::none(5);
        cfg.tx.delay = Probability::ALWAYS;
        cfg.tx.delay_by = Delay::Time { min: 500, max: 500 };
        let mut tx = FaultInjector::<_>::new(hub.attach().unwrap(), cfg).unwrap();
        tx.set_time(1_000);
        tx.send(&frame(9)).unwrap();
        assert!(b.recv().unwrap().is_none());
        tx.set_time(1_499);
        tx.recv().unwrap();
        assert!(b.recv().unwrap().is_none());
        tx.set_time(1_500);
        tx.recv().unwrap();
        assert_eq!(b.recv().unwrap(), Some(frame(9)));
    }

    #[test]
    fn reorder_swaps_with_next_frame_both_directions() {
        let hub: Hub<2, 16> = Hub::new();
        let mut b = hub.attach().unwrap();
        let mut cfg = FaultConfig::none(11);
        cfg.tx.reorder = Probability::ALWAYS;
        let mut a = FaultInjector::<_>::new(hub.attach().unwrap(), cfg).unwrap();
        for i in 0..4 {
            a.send(&frame(i)).unwrap();
        }
        // 0 held, 1 passes then 0; 2 held, 3 passes then 2.
        let ids: std::vec::Vec<u32> = drain(&mut b).iter().map(Frame::id).collect();
        assert_eq!(ids, [1, 0, 3, 2]);
        assert_eq!(a.stats().tx.reordered, 2);

        // rx side, and a lone held frame is released after reorder_max_polls.
        let mut cfg = FaultConfig::none(11);
        cfg.rx.reorder = Probability::ALWAYS;
        cfg.rx.reorder_max_polls = 2;
        let mut rx = FaultInjector::<_>::new(a.into_inner(), cfg).unwrap();
        for i in 10..13 {
            b.send(&frame(i)).unwrap();
        }
        let mut ids = std::vec::Vec::new();
        for _ in 0..5 {
            if let Some(f) = rx.recv().unwrap() {
                ids.push(f.id());
            }
        }
        assert_eq!(ids, [11, 10, 12]);
        assert_eq!(rx.held(), 0);
    }

    #[test]
    fn mixed_faults_account_for_every_frame() {
        let hub: Hub<2, 1024> = Hub::new();
        let mut b = hub.attach().unwrap();
        let mut cfg = FaultConfig::none(2024);
        let faults = DirectionFaults {
            drop: Probability::new(0.1).unwrap(),
            corrupt: Probability::new(0.1).unwrap(),
            max_flipped_bits: 4,
            delay: Probability::new(0.1).unwrap(),
            delay_by: Delay::Polls { min: 1, max: 5 },
            reorder: Probability::new(0.1).unwrap(),
            reorder_max_polls: 3,
            duplicate: Probability::new(0.1).unwrap(),
        };
        cfg.tx = faults;
        cfg.rx = faults;
        let mut a = FaultInjector::<_, 8>::new(hub.attach().unwrap(), cfg).unwrap();
        let mut got = 0u64;
        for i in 0..500 {
            a.send(&frame(i % 0x7FF)).unwrap();
            b.send(&frame(i % 0x7FF)).unwrap();
            while a.recv().unwrap().is_some() {
                got += 1;
            }
        }
        for _ in 0..20 {
            while a.recv().unwrap().is_some() {
                got += 1;
            }
        }
        assert_eq!(a.held(), 0);
        let s = a.stats();
        assert_eq!(s.tx.seen, 500);
        // Every frame is dropped or passes, a duplicated one twice.
        assert_eq!(s.tx.passed + s.tx.dropped, 500 + s.tx.duplicated);
        assert_eq!(s.rx.seen, 500);
        assert_eq!(s.rx.passed + s.rx.dropped, 500 + s.rx.duplicated);
        assert_eq!(got, s.rx.passed);
        assert_eq!(drain(&mut b).len() as u64, s.tx.passed);
        assert!(s.tx.delayed > 0 && s.tx.reordered > 0 && s.tx.corrupted > 0);
        assert!(s.tx.duplicated > 0 && s.rx.duplicated > 0);
    }

    #[test]
    fn duplicates_arrive_twice_in_a_row_both_directions() {
        let hub: Hub<2, 64> = Hub::new();
        let mut b = hub.attach().unwrap();
        let mut cfg = FaultConfig::none(5);
        cfg.tx.duplicate = Probability::ALWAYS;
        let mut a = FaultInjector::<_>::new(hub.attach().unwrap(), cfg).unwrap();
        for i in 0..3 {
            a.send(&frame(i)).unwrap();
        }
        let ids: std::vec::Vec<u32> = drain(&mut b).iter().map(Frame::id).collect();
        assert_eq!(ids, [0, 0, 1, 1, 2, 2]);
        assert_eq!((a.stats().tx.duplicated, a.stats().tx.passed), (3, 6));

        // rx side, together with reordering: the copy comes right after its original, then
        // the frame it overtook.
        let mut cfg = FaultConfig::none(5);
        cfg.rx.duplicate = Probability::ALWAYS;
        let mut rx = FaultInjector::<_>::new(a.into_inner(), cfg).unwrap();
        for i in 10..12 {
            b.send(&frame(i)).unwrap();
        }
        let mut ids = std::vec::Vec::new();
        while let Some(f) = rx.recv().unwrap() {
            ids.push(f.id());
        }
        assert_eq!(ids, [10, 10, 11, 11]);
        let mut cfg = FaultConfig::none(6);
        cfg.rx.duplicate = Probability::ALWAYS;
        cfg.rx.reorder = Probability::new(0.5).unwrap();
        rx.set_config(cfg).unwrap();
        let before = rx.stats().rx;
        for i in 20..40 {
            b.send(&frame(i)).unwrap();
        }
        let mut ids = std::vec::Vec::new();
        for _ in 0..100 {
            if let Some(f) = rx.recv().unwrap() {
                ids.push(f.id());
            }
        }
        // Every frame that passed came twice, its copy right behind it; a frame held for
        // reordering is released once, after the frame that overtook it.
        let st = rx.stats().rx;
        let (dup, held) = (
            st.duplicated - before.duplicated,
            st.reordered - before.reordered,
        );
        assert!(held > 0);
        assert_eq!(dup + held, 20);
        assert_eq!(ids.len() as u64, 2 * dup + held);
        for id in 20..40 {
            let at: std::vec::Vec<usize> = (0..ids.len()).filter(|&i| ids[i] == id).collect();
            match at.as_slice() {
                [_] => {}
                [i, j] => assert_eq!(*j, i + 1, "{ids:?}"),
                _ => panic!("frame {id} delivered {} times: {ids:?}", at.len()),
            }
        }
    }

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
    fn health_is_the_wrapped_bus_health() {
        let mut inj =
            FaultInjector::<_>::new(Ailing(BusHealth::Active), FaultConfig::none(3)).unwrap();
        for h in [
            BusHealth::BusOff,
            BusHealth::Down,
            BusHealth::Warning,
            BusHealth::Active,
        ] {
            inj.inner_mut().0 = h;
            assert_eq!(inj.health(), h);
            // Through a borrow as well, as the targets stack it.
            fn through<B: CanBus>(mut b: B) -> BusHealth {
                b.health()
            }
            assert_eq!(through(&mut inj), h);
        }
    }
}
