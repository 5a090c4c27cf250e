//! `vf-firmware`: the firmware core as a Linux process.
//!
//! The same [`firmware::node::Node`] that runs on the MCU, with a Linux target around it: a
//! bus ([`shared_host::any`]: the userspace virtual CAN bus by default, SocketCAN with
//! `--can`), a loop, and a timing report.
//!
//! - `--mode realtime` (default): ticks at `--rate` Hz by absolute-deadline sleeping on
//!   CLOCK_MONOTONIC, asking for SCHED_FIFO, mlockall and CPU pinning (`--cpu`) and saying
//!   plainly what was refused; records wake-up latency, compute time and deadline misses.
//! - `--mode lockstep`: ticks when the simulator's SYNC for tick k and both arms' joint
//!   states for k have arrived, with the SYNC's time as its clock — deterministic runs.
//!
//! It exits on SIGINT/SIGTERM, after `--duration` seconds, or when no frame has arrived for
//! `--idle-timeout` seconds (a crashed peer); whatever ends the loop, the node then commands
//! its safe state ([`Node::shutdown`]: `SAFE_STOP` to both arms, a last `Status`) before the
//! timing report is written (`--timing-out`).
//!
//! Commands (SYNC, vision, uploads) are authenticated (`docs/security.md`): `--key FILE`
//! gives the shared AES key (a file only its owner can read); `--insecure-no-auth` runs with
//! the public all-zero key instead and says so loudly. One of the two is required.
//!
//! The bus's health ([`CanBus::health`]: error-passive, bus-off, an interface that is down)
//! goes to the node every period (realtime) or every millisecond of wall time (lockstep),
//! and every send the bus refuses to [`Node::note_tx_error`]: the node, not this loop,
//! decides on the safe state. An interface that goes down does not end the process: the
//! loop keeps ticking (the node holds its safe state) and carries on when it is back.

mod boot;
mod faults;
mod rt;
mod timing;
mod trace;

use std::fs::File;
use std::io::{self, BufWriter};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::{Context, bail};
use clap::{Parser, ValueEnum};
use firmware::lockstep::Lockstep;
use firmware::node::{Event, Node};
use firmware::{Config, Controller};
use shared::bus::{BusHealth, CanBus};
use shared::frame::Frame;
use shared::kinematics::ArmModel;
use shared::wire::messages::CostUnit;
use shared_host::BoxedBus;
use shared_host::any::BusSpec;
use shared_host::candump::LoggingBus;
use shared_host::timing::{NodeFigures, TimingReport};

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Mode {
    /// Fixed-rate loop on the machine's clock.
    Realtime,
    /// Tick on the simulator's SYNC frames (deterministic).
    Lockstep,
}

/// The virtual-fixture controller firmware, as a Linux process on a CAN bus.
#[derive(Debug, Parser)]
#[command(name = "vf-firmware", version, about)]
struct Args {
    /// Userspace virtual CAN bus to join (default "vf" when --can is not given).
    #[arg(long)]
    bus: Option<String>,
    /// SocketCAN interface (CAN FD raw socket), e.g. vcan0.
    #[arg(long)]
    can: Option<String>,
    /// Loop mode.
    #[arg(long, value_enum, default_value_t = Mode::Realtime)]
    mode: Mode,
    /// Control rate in Hz (realtime mode).
    #[arg(long, default_value_t = 1000.0)]
    rate: f64,
    /// Stop after this many seconds (realtime mode).
    #[arg(long)]
    duration: Option<f64>,
    /// Exit when no frame arrived for this many seconds (0: never). Time with the bus down
    /// does not count: that is not a peer gone, and the node must be there when it is back.
    #[arg(long, default_value_t = 5.0)]
    idle_timeout: f64,
    /// Write the timing report (JSON) here on exit.
    #[arg(long)]
    timing_out: Option<PathBuf>,
    /// Log all traffic this node sees, candump -L format.
    #[arg(long)]
    log: Option<PathBuf>,
    /// Status and telemetry every N ticks.
    #[arg(long, default_value_t = 10)]
    status_divider: u32,
    /// Write the controller's intermediate results (CSV: x_ee, both experts, their wrenches,
    /// the PoE share, the gates) every `--trace-every` ticks. The wire telemetry carries only
    /// the fused wrench; this is what explains it.
    #[arg(long)]
    trace: Option<PathBuf>,
    /// Ticks between two trace rows.
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u64).range(1..))]
    trace_every: u64,
    /// Pin the loop to this CPU.
    #[arg(long)]
    cpu: Option<usize>,
    /// SCHED_FIFO priority to ask for (realtime mode).
    #[arg(long, default_value_t = 80)]
    priority: i32,
    /// Test faults: probability of dropping a received frame.
    #[arg(long, default_value_t = 0.0)]
    fault_drop: f64,
    /// Test faults: probability of corrupting a received frame.
    #[arg(long, default_value_t = 0.0)]
    fault_corrupt: f64,
    /// Test faults: probability of delivering a received frame twice.
    #[arg(long, default_value_t = 0.0)]
    fault_duplicate: f64,
    /// Test faults: probability of swapping a received frame with the next one.
    #[arg(long, default_value_t = 0.0)]
    fault_reorder: f64,
    /// Test faults: probability of delaying a received frame.
    #[arg(long, default_value_t = 0.0)]
    fault_delay: f64,
    /// Test faults: longest delay, in ticks of the node's clock (lockstep: the simulator's).
    #[arg(long, default_value_t = 5)]
    fault_delay_ticks: u32,
    /// Test faults: seed.
    #[arg(long, default_value_t = 1)]
    fault_seed: u64,
    /// The boot counter's file: read, incremented and written back (fsync) before the node
    /// joins the bus, so every start announces a new boot counter in its Status. Without it
    /// the counter is the wall clock in milliseconds (new on every start, not persistent).
    #[arg(long)]
    boot_file: Option<PathBuf>,
    /// The AES-128 key that authenticates commands: a file of 32 hex digits, mode 600
    /// (`host-sim run` generates one per run for the firmware it starts).
    #[arg(long, required_unless_present = "insecure_no_auth")]
    key: Option<PathBuf>,
    /// Accept commands signed with the public all-zero key: anyone on the bus can command the
    /// robot. For bench tests of the transport only.
    #[arg(long, conflicts_with = "key")]
    insecure_no_auth: bool,
}

/// The key the node verifies with, from `--key` or `--insecure-no-auth`.
fn load_key(a: &Args) -> anyhow::Result<shared::wire::secoc::Key> {
    match &a.key {
        Some(p) => Ok(shared_host::keyfile::load(p)?),
        None => {
            eprintln!(
                "vf-firmware: !!! INSECURE: --insecure-no-auth — commands are not authenticated; anyone on this bus can command the robot !!!"
            );
            Ok(shared::wire::secoc::Key::INSECURE_PUBLIC)
        }
    }
}

/// Maps any bus error to `io::Error` so the stacked wrappers share one object type.
struct IoBus<B>(B);

impl<B: CanBus> CanBus for IoBus<B> {
    type Error = io::Error;
    fn send(&mut self, frame: &Frame) -> io::Result<()> {
        self.0
            .send(frame)
            .map_err(|e| io::Error::other(format!("{e:?}")))
    }
    fn recv(&mut self) -> io::Result<Option<Frame>> {
        self.0
            .recv()
            .map_err(|e| io::Error::other(format!("{e:?}")))
    }
    fn health(&mut self) -> BusHealth {
        self.0.health()
    }
}

type DynBus = BoxedBus<io::Error>;

/// Health changes logged before the log falls silent (a real bus can flap between
/// error-active and warning many times a second).
const HEALTH_LOG_LINES: u32 = 32;

/// What the send callback saw during one call into the node.
#[derive(Default)]
struct Sent {
    /// Sends the bus refused.
    failed: u32,
}

struct Loop {
    node: Node,
    /// The node's clock for the fault injector's delays.
    clock: faults::Clock,
    bus: DynBus,
    trace: Option<trace::Trace>,
    trace_every: u64,
    compute: timing::Histogram,
    latency: timing::Histogram,
    misses: u64,
    ticks: u64,
    tx_errors: u64,
    /// The health last given to the node.
    health: BusHealth,
    health_logged: u32,
    /// A receive error with the interface down was logged (once per outage).
    down_logged: bool,
    /// The node's time of its last input (µs), for the shutdown.
    now_us: u64,
    /// Wall time of the last tick, ns.
    last_tick_ns: u64,
    /// Wall time of the last announcement while idle, ns.
    last_announce_ns: u64,
    /// One control period, ns: the budget the node's `LoopTiming` reports measure against.
    budget_ns: u32,
}

impl Loop {
    /// The node's output callback: sends each frame and counts what the bus refused.
    fn send_all<'a>(bus: &'a mut DynBus, sent: &'a mut Sent) -> impl FnMut(&Frame) + 'a {
        move |f: &Frame| {
            if bus.send(f).is_err() {
                sent.failed += 1;
            }
        }
    }

    /// Books one call's sends: each refused one is a transmit error for the node (told after
    /// the call: the node is busy while it sends).
    fn book(&mut self, sent: Sent) {
        for _ in 0..sent.failed {
            self.node.note_tx_error();
        }
        self.tx_errors += u64::from(sent.failed);
    }

    fn receive(&mut self, f: &Frame, now_us: u64) -> Event {
        self.now_us = now_us;
        self.clock.set(now_us);
        let mut sent = Sent::default();
        let mut send = Self::send_all(&mut self.bus, &mut sent);
        let ev = self.node.receive(f, now_us, &mut send);
        drop(send);
        self.book(sent);
        ev
    }

    /// Gives the node the bus's health (logging each change, up to a limit).
    fn update_health(&mut self) {
        let h = self.bus.health();
        if h != self.health {
            if self.health_logged < HEALTH_LOG_LINES {
                eprintln!("vf-firmware: bus health {:?} -> {h:?}", self.health);
                self.health_logged += 1;
                if self.health_logged == HEALTH_LOG_LINES {
                    eprintln!("vf-firmware: further bus health changes are not logged");
                }
            }
            if h != BusHealth::Down {
                self.down_logged = false;
            }
            self.health = h;
        }
        self.node.set_bus_health(h);
    }

    /// A receive failed: with the interface down that is the outage the node already holds
    /// its safe state for (logged once, the loop goes on); otherwise the end of the loop.
    fn receive_failed(&mut self, e: &io::Error) -> anyhow::Result<()> {
        if self.bus.health() != BusHealth::Down {
            bail!("bus receive failed: {e}");
        }
        if !self.down_logged {
            eprintln!(
                "vf-firmware: bus receive failed with the interface down ({e}); ticking on in \
                 the safe state until it is back"
            );
            self.down_logged = true;
        }
        Ok(())
    }

    /// Commands the safe state before the process ends.
    fn shutdown(&mut self) {
        let mut sent = Sent::default();
        let mut send = Self::send_all(&mut self.bus, &mut sent);
        self.node.shutdown(self.now_us, &mut send);
        drop(send);
        self.book(sent);
    }

    /// Between frames: a pending announcement (a new freshness epoch), or — `force` — a
    /// `Status` now (lockstep, while no tick runs).
    fn idle(&mut self, force: bool) {
        let mut sent = Sent::default();
        let mut send = Self::send_all(&mut self.bus, &mut sent);
        if force {
            self.node.announce(&mut send);
        } else {
            self.node.idle(&mut send);
        }
        drop(send);
        self.book(sent);
    }

    fn tick(&mut self, now_us: u64) {
        self.last_tick_ns = rt::now_ns();
        self.now_us = now_us;
        self.clock.set(now_us);
        let t0 = rt::now_ns();
        let mut sent = Sent::default();
        let mut send = Self::send_all(&mut self.bus, &mut sent);
        self.node.tick(now_us, &mut send);
        let t1 = rt::now_ns();
        drop(send);
        self.book(sent);
        self.compute.record((t1 - t0) as f64 * 1e-3);
        let cost = u32::try_from(t1 - t0).unwrap_or(u32::MAX);
        self.node
            .record_tick_cost(cost, self.budget_ns, CostUnit::Nanoseconds);
        self.ticks += 1;
        if let Some(t) = self.trace.as_mut()
            && self.ticks.is_multiple_of(self.trace_every)
            && let Err(e) = t.row(self.ticks, now_us, self.node.last_outputs())
        {
            eprintln!("vf-firmware: trace stopped: {e}");
            self.trace = None;
        }
    }
}

/// What the fault injector did, when one is in place.
type FaultFigures = std::sync::Arc<std::sync::Mutex<shared::bus::fault::FaultStats>>;

fn open_bus(
    a: &Args,
    spec: &BusSpec,
    clock: &faults::Clock,
) -> anyhow::Result<(DynBus, Option<FaultFigures>)> {
    let base = spec.open()?;
    let f = faults::Faults {
        drop: a.fault_drop,
        corrupt: a.fault_corrupt,
        duplicate: a.fault_duplicate,
        reorder: a.fault_reorder,
        delay: a.fault_delay,
        delay_max_us: (f64::from(a.fault_delay_ticks) * 1e6 / a.rate) as u64,
        seed: a.fault_seed,
    };
    let (mut bus, figures): (DynBus, _) = if f.any() {
        let (inj, stats) = faults::Faulty::new(base, &f, clock.clone())?;
        (BoxedBus::new(inj), Some(stats))
    } else {
        (BoxedBus::new(base), None)
    };
    if let Some(p) = &a.log {
        let w =
            BufWriter::new(File::create(p).with_context(|| format!("creating {}", p.display()))?);
        let iface = match spec {
            BusSpec::SocketCan(i) => i.clone(),
            BusSpec::Userspace(n) => format!("vfbus-{n}"),
        };
        bus = BoxedBus::new(IoBus(LoggingBus::new(bus, w, iface)));
    }
    Ok((bus, figures))
}

fn main() -> std::process::ExitCode {
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("vf-firmware: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run() -> anyhow::Result<()> {
    let a = Args::parse();
    if !(a.rate.is_finite() && a.rate > 0.0 && a.rate <= 20_000.0) {
        bail!("--rate must be in (0, 20000] Hz, got {}", a.rate);
    }
    if !(a.idle_timeout.is_finite() && a.idle_timeout >= 0.0) {
        bail!("--idle-timeout must be a non-negative number of seconds");
    }
    if a.duration.is_some_and(|d| !(d.is_finite() && d > 0.0)) {
        bail!("--duration must be a positive number of seconds");
    }
    let spec = BusSpec::from_args(a.can.as_deref(), a.bus.as_deref());
    let cfg = Config {
        period: (1.0 / a.rate) as f32,
        ..Config::default()
    };
    let controller = Controller::new(cfg, ArmModel::lwr4(), ArmModel::lwr4())
        .map_err(|e| anyhow::anyhow!("controller configuration: {e}"))?;
    let key = load_key(&a)?;
    let boot = boot::next(a.boot_file.as_deref())?;
    let clock = faults::Clock::default();
    let (bus, injected) = open_bus(&a, &spec, &clock)?;

    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, Arc::clone(&stop)).context("installing signal handler")?;
    }

    let rt_report = (a.mode == Mode::Realtime).then(|| rt::setup(a.priority, a.cpu));
    eprintln!(
        "vf-firmware: {} mode on {spec}, {} Hz",
        match a.mode {
            Mode::Realtime => "realtime",
            Mode::Lockstep => "lockstep",
        },
        a.rate
    );
    if let Some(r) = &rt_report {
        for n in &r.notes {
            eprintln!("vf-firmware: {n}");
        }
    }

    let trace = match &a.trace {
        Some(p) => Some(trace::Trace::create(p)?),
        None => None,
    };
    let mut lp = Loop {
        node: Node::with_boot(controller, a.status_divider, boot, Some(&key)),
        clock,
        bus,
        trace,
        trace_every: a.trace_every,
        compute: timing::Histogram::new(),
        latency: timing::Histogram::new(),
        misses: 0,
        ticks: 0,
        tx_errors: 0,
        health: BusHealth::Active,
        health_logged: 0,
        down_logged: false,
        now_us: 0,
        last_tick_ns: 0,
        last_announce_ns: 0,
        budget_ns: (1e9 / a.rate).clamp(1.0, f64::from(u32::MAX)) as u32,
    };
    let started = rt::now_ns();
    let ended = match a.mode {
        Mode::Lockstep => lockstep(&mut lp, &a, &stop),
        Mode::Realtime => realtime(&mut lp, &a, &stop),
    };
    // However the loop ended — a signal, the duration, idle, an error — the arms get
    // SAFE_STOP before the process goes.
    lp.shutdown();
    let reason = ended?;
    let elapsed = (rt::now_ns() - started) as f64 * 1e-9;

    let nc = *lp.node.counters();
    let cc = *lp.node.controller().counters();
    let wire = *lp.node.wire_counters();
    let report = TimingReport {
        mode: match a.mode {
            Mode::Realtime => "realtime",
            Mode::Lockstep => "lockstep",
        }
        .into(),
        bus: spec.to_string(),
        rate_hz: a.rate,
        ticks: lp.ticks,
        duration_s: elapsed,
        exit_reason: reason.clone(),
        realtime: rt_report,
        compute_us: lp.compute.summary(),
        wake_latency_us: (a.mode == Mode::Realtime).then(|| lp.latency.summary()),
        deadline_misses: lp.misses,
        frames_rx: nc.frames_rx,
        frames_tx: nc.frames_tx,
        tx_errors: lp.tx_errors,
        frame_errors: wire.errors(),
        wire,
        node: NodeFigures {
            counters: nc,
            config_version: lp.node.config_version(),
            boot: lp.node.boot(),
            safe_reasons: lp.node.safe_reasons(),
            auth: *lp.node.auth_counters(),
            epoch: lp.node.freshness().epoch,
        },
        controller: cc,
        injected: injected
            .as_ref()
            .and_then(|s| s.lock().ok().map(|s| s.rx.into())),
    };
    if let Some(t) = lp.trace.as_mut() {
        t.flush().context("writing the trace")?;
    }
    drop(lp);
    eprintln!(
        "vf-firmware: stopped ({reason}) after {} ticks; rx {} tx {} frame errors {}; compute p50 {:.1} µs p99 {:.1} µs max {:.1} µs",
        report.ticks,
        report.frames_rx,
        report.frames_tx,
        report.frame_errors,
        report.compute_us.p50,
        report.compute_us.p99,
        report.compute_us.max
    );
    if let Some(p) = &a.timing_out {
        report
            .write(p)
            .with_context(|| format!("writing the timing report {}", p.display()))?;
    }
    Ok(())
}

/// Lockstep: tick k runs when SYNC k and both joint states of k are in (or when SYNC k+1
/// arrives first: the tick then runs with what it has, and the controller's watchdog sees
/// the missing arm) — the gate [`Lockstep`] of the firmware core decides, the same one the
/// PIL image `vf-pil` uses.
fn lockstep(lp: &mut Loop, a: &Args, stop: &AtomicBool) -> anyhow::Result<String> {
    let idle_ns = (a.idle_timeout * 1e9) as u64;
    let mut last_rx = rt::now_ns();
    let mut last_health = 0u64;
    let mut gate = Lockstep::new();
    loop {
        if stop.load(Ordering::Relaxed) {
            drain(lp, gate.now_us());
            return Ok("signal".into());
        }
        // The health once per millisecond of wall time: ticks come as fast as the simulator
        // sends SYNCs, and none come while the bus is down.
        let now = rt::now_ns();
        if now - last_health >= 1_000_000 {
            last_health = now;
            lp.update_health();
            if lp.health == BusHealth::Down {
                last_rx = now;
            }
        }
        match lp.bus.recv() {
            Ok(Some(f)) => {
                last_rx = rt::now_ns();
                let ev = lp.receive(&f, gate.now_us());
                for t in gate.on_event(ev) {
                    lp.tick(t.time_us);
                }
            }
            Ok(None) => {
                let now = rt::now_ns();
                if idle_ns > 0 && now - last_rx > idle_ns {
                    return Ok(format!(
                        "idle: no frame for {} s (peer gone)",
                        a.idle_timeout
                    ));
                }
                // No tick runs before the first authenticated SYNC: announce the node (its
                // boot and freshness epoch) so the simulator can sign one.
                let period = firmware::node::ANNOUNCE_PERIOD_US * 1000;
                let quiet = now - lp.last_tick_ns.max(lp.last_announce_ns) >= period;
                if quiet {
                    lp.last_announce_ns = now;
                }
                lp.idle(quiet);
                std::thread::sleep(Duration::from_micros(20));
            }
            Err(e) => {
                lp.receive_failed(&e)?;
                std::thread::sleep(Duration::from_micros(20));
            }
        }
    }
}

/// Takes in what is still queued (so the report counts every frame sent before the stop).
fn drain(lp: &mut Loop, now_us: u64) {
    while let Ok(Some(f)) = lp.bus.recv() {
        lp.receive(&f, now_us);
    }
}

/// Realtime: absolute deadlines at `rate`; each period drains the bus, then ticks.
fn realtime(lp: &mut Loop, a: &Args, stop: &AtomicBool) -> anyhow::Result<String> {
    let period = (1e9 / a.rate) as u64;
    let start = rt::now_ns();
    let end = a.duration.map(|d| start + (d * 1e9) as u64);
    let idle_ns = (a.idle_timeout * 1e9) as u64;
    let mut last_rx = start;
    let mut deadline = start + period;
    loop {
        if stop.load(Ordering::Relaxed) {
            drain(lp, (rt::now_ns() - start) / 1000);
            return Ok("signal".into());
        }
        if end.is_some_and(|e| deadline > e) {
            return Ok("duration".into());
        }
        rt::sleep_until(deadline);
        let wake = rt::now_ns();
        lp.latency
            .record(wake.saturating_sub(deadline) as f64 * 1e-3);
        let now_us = (wake - start) / 1000;
        lp.clock.set(now_us);
        loop {
            match lp.bus.recv() {
                Ok(Some(f)) => {
                    last_rx = wake;
                    lp.receive(&f, now_us);
                }
                Ok(None) => break,
                Err(e) => {
                    lp.receive_failed(&e)?;
                    break;
                }
            }
        }
        // After the receives (error frames among them), before the tick that acts on it.
        lp.update_health();
        if lp.health == BusHealth::Down {
            last_rx = wake;
        }
        lp.tick(now_us);
        let done = rt::now_ns();
        if done > deadline + period {
            lp.misses += 1;
            lp.node.note_overrun();
        }
        if idle_ns > 0 && wake - last_rx > idle_ns {
            return Ok(format!(
                "idle: no frame for {} s (peer gone)",
                a.idle_timeout
            ));
        }
        deadline += period;
        // Far behind (e.g. the process was stopped): skip the missed periods, count them.
        if done > deadline + period {
            let behind = (done - deadline) / period;
            lp.misses += behind;
            deadline += behind * period;
        }
    }
}
