//! Test faults on what `vf-firmware` receives: the project's seeded fault injector between
//! the bus and the node, on the node's own clock, so a delay of "up to N ticks" means ticks
//! in lockstep as well as in real time.

use std::io;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use anyhow::anyhow;
use shared::bus::fault::{Delay, FaultConfig, FaultInjector, FaultStats, Probability};
use shared::bus::{BusHealth, CanBus};
use shared::frame::Frame;

/// The fault options of the command line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Faults {
    /// Probability a received frame is dropped.
    pub drop: f64,
    /// Probability a received frame is corrupted.
    pub corrupt: f64,
    /// Probability a received frame is delivered twice.
    pub duplicate: f64,
    /// Probability a received frame swaps with the next.
    pub reorder: f64,
    /// Probability a received frame is delayed.
    pub delay: f64,
    /// Longest delay, µs of the node's clock.
    pub delay_max_us: u64,
    /// Seed.
    pub seed: u64,
}

impl Faults {
    /// True when any fault is asked for.
    pub fn any(&self) -> bool {
        [
            self.drop,
            self.corrupt,
            self.duplicate,
            self.reorder,
            self.delay,
        ]
        .iter()
        .any(|&p| p > 0.0)
    }

    fn config(&self) -> anyhow::Result<FaultConfig> {
        let prob = |name: &str, p: f64| {
            Probability::new(p).map_err(|e| anyhow!("--fault-{name}: {e} (got {p})"))
        };
        let mut cfg = FaultConfig::none(self.seed);
        cfg.rx.drop = prob("drop", self.drop)?;
        cfg.rx.corrupt = prob("corrupt", self.corrupt)?;
        cfg.rx.duplicate = prob("duplicate", self.duplicate)?;
        cfg.rx.reorder = prob("reorder", self.reorder)?;
        cfg.rx.delay = prob("delay", self.delay)?;
        cfg.rx.delay_by = Delay::Time {
            min: 1,
            max: self.delay_max_us.max(1),
        };
        Ok(cfg)
    }
}

/// The node's clock (µs) as the loop last set it, shared with the injector.
#[derive(Debug, Clone, Default)]
pub struct Clock(Arc<AtomicU64>);

impl Clock {
    /// Sets the time (the loop's `now_us`).
    pub fn set(&self, us: u64) {
        self.0.store(us, Ordering::Relaxed);
    }

    fn get(&self) -> u64 {
        self.0.load(Ordering::Relaxed)
    }
}

/// The fault injector over `inner`, its deadlines on `clock`. Counts what it did in
/// `stats` (read at exit for the report).
pub struct Faulty<B: CanBus> {
    inj: FaultInjector<B, 256>,
    clock: Clock,
    stats: Arc<std::sync::Mutex<FaultStats>>,
}

impl<B: CanBus> Faulty<B> {
    /// Wraps `inner`.
    ///
    /// # Errors
    /// An invalid probability.
    pub fn new(
        inner: B,
        faults: &Faults,
        clock: Clock,
    ) -> anyhow::Result<(Self, Arc<std::sync::Mutex<FaultStats>>)> {
        let inj = FaultInjector::new(inner, faults.config()?)
            .map_err(|e| anyhow!("fault configuration: {e}"))?;
        let stats = Arc::new(std::sync::Mutex::new(FaultStats::default()));
        Ok((
            Self {
                inj,
                clock,
                stats: stats.clone(),
            },
            stats,
        ))
    }

    fn publish(&self) {
        if let Ok(mut s) = self.stats.lock() {
            *s = self.inj.stats();
        }
    }
}

impl<B: CanBus> CanBus for Faulty<B> {
    type Error = io::Error;

    fn send(&mut self, frame: &Frame) -> io::Result<()> {
        self.inj.set_time(self.clock.get());
        let r = self
            .inj
            .send(frame)
            .map_err(|e| io::Error::other(format!("{e:?}")));
        self.publish();
        r
    }

    fn recv(&mut self) -> io::Result<Option<Frame>> {
        self.inj.set_time(self.clock.get());
        let r = self
            .inj
            .recv()
            .map_err(|e| io::Error::other(format!("{e:?}")));
        self.publish();
        r
    }

    fn health(&mut self) -> BusHealth {
        self.inj.inner_mut().health()
    }
}
