//! The lockstep trial engine every scenario runs on: the firmware process, joining and
//! draining the bus, the uploads, the tick loop (SYNC and joint states out, torque commands
//! in, in lockstep; or the firmware's clock in real time), stopping the firmware and reading
//! its timing report. A scenario ([`Scenario`]) adds only its world: what it sends before a
//! tick's SYNC (camera frames), what it does with the firmware's other messages, and its
//! physics between two ticks.
//!
//! ## One tick `k`
//! 1. A Ctrl-C or a firmware that exited ends the trial (`aborted`); the bus log's clock
//!    moves to `k · period`. If the firmware restarted (below), the trial's uploads go
//!    again first.
//! 2. [`Scenario::before_sync`] (e.g. the camera frame: `VisionExpert × n`, `VisionFrameEnd`).
//! 3. Lockstep: `Sync{k}` and every arm's `JointState{k}`, the heartbeats when due, then wait
//!    until every arm has its `TorqueCommand` of tick `k`. Real time: wait for the last arm's
//!    command (the firmware's cycle marker), take in what is already queued (the newest
//!    command wins; skipped cycles count as late), and answer with the joint states after the
//!    physics.
//! 4. [`Scenario::step`]: the drives apply the commands while the physics integrates one
//!    period.
//!
//! ## A firmware that goes away and comes back
//! The node is safe until configured, so a restarted firmware holds its safe state until the
//! uploads arrive again. [`FirmwareWatch`] sees the restart in the controller's `Status` (a
//! new `boot`, `NOT_CONFIGURED`, or `config_version` 0 after the uploads were acknowledged);
//! the engine counts it and, before the next tick, re-runs the trial's uploads — the same
//! list and versions: a restarted node has installed nothing, so it accepts any version, and
//! a node that did not restart acknowledges the same version and bytes again without a swap.
//!
//! In lockstep a firmware that does not answer a tick within [`RunOptions::resend_after`] may
//! be a new process that joined after the tick's frames went out (a bus delivers to the nodes
//! present at the send): the engine sends that tick's `Sync` and joint states again, every
//! `resend_after`, until the commands come or [`RunOptions::peer_timeout`] has passed since
//! the tick began. The world does not advance meanwhile: no physics, no simulated time. A
//! firmware that is only slow gets the tick twice; its second `Sync` makes it run one extra
//! tick at the next `Sync`, whose commands carry the next tick's number. Commands are taken
//! only for the tick they answer, so that costs one tick of one-tick-old commands, not a
//! permanent offset (`commands_other_tick` counts the ones passed over).
//!
//! ## Heartbeats
//! The simulator plays several CAN nodes (both arms' drives, the host, and the perception PC
//! when the scenario has a camera) and each announces itself with a `Status` at 10 Hz, as the
//! controller's heartbeat consumer expects: every `rate/10` ticks in lockstep (simulated time
//! is the firmware's clock there), every 100 ms of wall time in real time. They go through
//! the one [`Link`], after the tick's `Sync` and joint states: a firmware that has just
//! started hears a `Sync` first, so its clock is set before it stamps a heartbeat.

use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use indicatif::{ProgressBar, ProgressStyle};
use nalgebra::Vector3;
use shared::wire::NodeRole;
use shared::wire::messages::{Message, NodeState, Status, Sync, TableKind, tick16, unwrap_tick16};
use shared_host::harness::process::Stopped;
use shared_host::harness::{FirmwareArgs, FirmwareProcess, Output, QemuArgs, QemuFirmware, upload};
use shared_host::timing::{TimingError, TimingReport};

use super::arm_node::ArmNode;
use super::link::{Link, RoleFrames};
use super::options::{FirmwareLaunch, Mode, RunOptions};
use super::report::LinkFigures;
use super::watch::FirmwareWatch;

/// The time of one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Tick {
    /// Tick number, from 1.
    pub(crate) k: u64,
    /// Simulated time (s).
    pub(crate) t: f64,
    /// Simulated time (µs), as sent in `Sync`.
    pub(crate) t_us: u64,
    /// Control period (s).
    pub(crate) period: f64,
}

/// What the firmware's telemetry said so far in a trial (its status: [`FirmwareWatch`]).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(crate) struct Feedback {
    /// `|f_VF|` of the latest telemetry (N).
    pub(crate) f_vf: f64,
    /// The force of the latest telemetry's fused fixture wrench, remote base frame (N).
    pub(crate) force_vf: Vector3<f64>,
    /// Largest `|f_VF|` so far (N).
    pub(crate) max_vf: f64,
}

impl Feedback {
    fn take(&mut self, m: &Message) {
        if let Message::Telemetry(t) = m {
            self.force_vf = Vector3::new(
                f64::from(t.wrench[0]),
                f64::from(t.wrench[1]),
                f64::from(t.wrench[2]),
            );
            self.f_vf = self.force_vf.norm();
            self.max_vf = self.max_vf.max(self.f_vf);
        }
    }
}

/// Whether a trial goes on after a tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Flow {
    /// Next tick.
    Continue,
    /// The task ended (inserted, all discs placed).
    Done,
}

/// A scenario's world, driven by [`run_trial`].
pub(crate) trait Scenario {
    /// Traffic of tick `tick` that precedes its `Sync` (camera frames).
    ///
    /// # Errors
    /// A source that cannot produce its data, or the bus.
    fn before_sync(
        &mut self,
        _tick: &Tick,
        _arms: &[ArmNode],
        _link: &mut Link,
    ) -> anyhow::Result<()> {
        Ok(())
    }

    /// A message from the firmware (torque commands have already gone to the arms, telemetry
    /// and status into [`Feedback`]).
    fn on_message(&mut self, _m: &Message) {}

    /// One period of the world after the commands arrived.
    ///
    /// # Errors
    /// The world cannot go on (e.g. an operator model that fails).
    fn step(&mut self, tick: &Tick, arms: &mut [ArmNode], fb: &Feedback) -> anyhow::Result<Flow>;

    /// A short status for the progress bar.
    fn progress(&self, _arms: &[ArmNode]) -> String {
        String::new()
    }

    /// The simulated nodes this scenario plays besides the arms' drives and the host, whose
    /// heartbeats the engine sends too (the perception PC while a camera pipeline runs).
    fn simulated_nodes(&self) -> Vec<NodeRole> {
        Vec::new()
    }
}

/// The control period of `rate_hz` and a stall bound consistent with it: a tick more than
/// three periods (at least 5 ms: scheduling jitter of a loaded host) after the previous one
/// is a stall, capped at the envelope's 20 ms ceiling. It must exceed the period, which holds
/// for every rate the CLI accepts (≥ 100 Hz, period ≤ 10 ms).
pub(crate) fn stall_bound(rate_hz: f64) -> f32 {
    let period = 1.0 / rate_hz;
    (3.0 * period).clamp(5e-3, 20e-3) as f32
}

/// The `Status` heartbeat of the simulated node `role` (not the drives: [`ArmNode::heartbeat`]).
/// Running (`Ok`), its frames (`frames`, kept by the link), `errors` of its decoder (the
/// host's is the link's), nothing uploaded to it, the run's `boot`; it consumes no heartbeats.
fn node_status(role: NodeRole, tick: u32, boot: u32, frames: RoleFrames, errors: u32) -> Message {
    Message::Status(Status {
        node: role,
        tick,
        state: NodeState::Ok,
        flags: 0,
        frames_rx: frames.rx as u32,
        frames_tx: frames.tx as u32,
        errors,
        config_version: 0,
        boot,
        safe_reasons: 0,
        heartbeat_lost: 0,
        epoch: 0,
        key_check: 0,
    })
}

/// When the simulated nodes' heartbeats are due: every `rate/10` ticks in lockstep, every
/// 100 ms of wall time in real time.
struct HeartbeatClock {
    every_ticks: u64,
    next: Option<Instant>,
}

/// The heartbeat period of the simulated nodes (10 Hz, as the firmware's consumer expects).
const HEARTBEAT_PERIOD: Duration = Duration::from_millis(100);

impl HeartbeatClock {
    fn new(mode: Mode, rate_hz: f64) -> Self {
        Self {
            every_ticks: (rate_hz * HEARTBEAT_PERIOD.as_secs_f64()).round().max(1.0) as u64,
            next: (mode == Mode::Realtime).then(Instant::now),
        }
    }

    fn due(&mut self, k: u64) -> bool {
        match self.next.as_mut() {
            None => (k - 1).is_multiple_of(self.every_ticks),
            Some(next) => {
                let now = Instant::now();
                if now < *next {
                    return false;
                }
                *next = (*next + HEARTBEAT_PERIOD).max(now);
                true
            }
        }
    }
}

/// Sends the heartbeats of every simulated node: the arms' drives, the scenario's other
/// nodes, the host. Returns how many.
fn send_heartbeats<S: Scenario>(
    link: &mut Link,
    k: u64,
    arms: &[ArmNode],
    scenario: &S,
) -> anyhow::Result<u64> {
    let (tick, boot) = (k as u32, link.boot());
    let mut n = 0;
    for a in arms {
        let hb = a.heartbeat(tick, boot, link.role_frames(NodeRole::drives_of(a.arm())));
        link.send(&hb)?;
        n += 1;
    }
    for role in scenario.simulated_nodes() {
        link.send(&node_status(role, tick, boot, link.role_frames(role), 0))?;
        n += 1;
    }
    let errors = link.counters().errors;
    let host = node_status(
        NodeRole::Host,
        tick,
        boot,
        link.role_frames(NodeRole::Host),
        errors,
    );
    link.send(&host)?;
    Ok(n + 1)
}

/// Which trial of a run.
#[derive(Debug, Clone, Copy)]
pub(crate) struct TrialId {
    /// Index in the run, from 0 (the first trial keeps the artifacts).
    pub(crate) index: u32,
    /// Its seed.
    pub(crate) seed: u64,
}

impl TrialId {
    /// The upload version of this trial (1…0xFFFE, never 0: 0 is "nothing uploaded").
    pub(crate) fn version(&self) -> u16 {
        (self.index % 0xFFFE) as u16 + 1
    }
}

/// What the engine measured of a trial.
#[derive(Debug, Clone)]
pub(crate) struct Ran {
    /// Loop, bus and firmware figures.
    pub(crate) link: LinkFigures,
    /// Why the trial was cut short (Ctrl-C, firmware gone or silent).
    pub(crate) aborted: Option<String>,
    /// Telemetry figures.
    pub(crate) feedback: Feedback,
}

/// The firmware a trial started: `vf-firmware`, or the PIL image under QEMU.
enum Started {
    Process(FirmwareProcess),
    Qemu(Box<QemuFirmware>),
}

/// How long QEMU may take, after the end marker, to command the safe state, sort and print
/// its timing summary and exit.
const QEMU_STOP_GRACE: Duration = Duration::from_secs(60);

impl Started {
    fn exited(&mut self) -> Option<std::process::ExitStatus> {
        match self {
            Started::Process(p) => p.exited(),
            Started::Qemu(q) => q.exited(),
        }
    }

    fn stop(&mut self) -> Stopped {
        match self {
            Started::Process(p) => p.stop(shared_host::harness::process::STOP_GRACE),
            Started::Qemu(q) => q.stop(QEMU_STOP_GRACE),
        }
    }

    /// `vf-firmware`'s timing report (the PIL image writes its own, `pil-timing.json`).
    fn timing(&self) -> Option<Result<TimingReport, TimingError>> {
        match self {
            Started::Process(p) => p.timing(),
            Started::Qemu(_) => None,
        }
    }
}

fn spawn_firmware(opts: &RunOptions, id: TrialId) -> anyhow::Result<Option<Started>> {
    let out = &opts.out;
    let tag = if id.index == 0 {
        String::new()
    } else {
        format!("-{}", id.seed)
    };
    let key = opts
        .auth
        .as_ref()
        .map(|a| a.arg.clone())
        .context("the run's key is not resolved")?;
    let path = match &opts.firmware {
        FirmwareLaunch::Connect => return Ok(None),
        FirmwareLaunch::Spawn(p) => p,
        FirmwareLaunch::Qemu { board, elf, lanes } => {
            let mut a = QemuArgs::new(
                board,
                elf.clone(),
                opts.bus.clone(),
                key,
                out.join(format!("firmware{tag}.out")),
            );
            a.timing_out = Some(out.join(format!("pil-timing{tag}.json")));
            a.lanes = *lanes;
            return Ok(Some(Started::Qemu(Box::new(QemuFirmware::spawn(&a)?))));
        }
    };
    let mut args = FirmwareArgs::new(opts.bus.clone(), opts.mode, key);
    args.rate_hz = opts.rate_hz;
    args.timing_out = Some(out.join(format!("timing{tag}.json")));
    args.idle_timeout_s = Some(opts.firmware_idle_timeout_s);
    // The firmware's own candump log and its controller trace: for the trial that keeps
    // artifacts only (both grow by ~1 MB per simulated second).
    if id.index == 0 && opts.artifacts {
        args.log = Some(out.join("firmware.log"));
        args.trace = Some(out.join("trace.csv"));
    }
    let output = Output::File(out.join(format!("firmware{tag}.out")));
    Ok(Some(Started::Process(FirmwareProcess::spawn(
        path, &args, &output,
    )?)))
}

/// Uploads every table of `uploads` as `version`, in order, each acknowledged before the next.
fn upload_all(
    link: &mut Link,
    uploads: &[(TableKind, Vec<u8>)],
    version: u16,
    opts: &RunOptions,
) -> anyhow::Result<()> {
    for (kind, bytes) in uploads {
        upload(
            link.peer(),
            *kind,
            version,
            bytes,
            &opts.upload_policy,
            &opts.stop,
        )?;
    }
    Ok(())
}

/// Which torque commands the arms take.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Accept {
    /// Only those of this tick (lockstep, low 16 bits).
    Tick(u16),
    /// Any (real time: the newest wins).
    Any,
}

/// Everything a received message feeds: the arms (torque commands), the feedback and the
/// watch (telemetry, status), the scenario (all).
struct Inbox<'a, S> {
    arms: &'a mut [ArmNode],
    fb: &'a mut Feedback,
    watch: &'a mut FirmwareWatch,
    scenario: &'a mut S,
    /// Torque commands passed over: for one of the scenario's arms but not for the tick being
    /// waited for.
    other_tick: u64,
    /// Every torque command the arms took, in order.
    torque: TorqueHash,
}

/// FNV-1a (64 bit) over every `TorqueCommand` the arms took, in the order they took them:
/// its fixed layout's bytes (`shared::wire::layout`, without the CRC, which they determine)
/// — the same value for two runs whose arms received the same commands, whatever the
/// firmware target (`vf-firmware`, the PIL image).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct TorqueHash {
    hash: u64,
    count: u64,
}

impl Default for TorqueHash {
    fn default() -> Self {
        Self {
            hash: 0xcbf2_9ce4_8422_2325,
            count: 0,
        }
    }
}

impl TorqueHash {
    fn bytes(&mut self, b: &[u8]) {
        for &x in b {
            self.hash ^= u64::from(x);
            self.hash = self.hash.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }

    pub(crate) fn add(&mut self, c: &shared::wire::messages::TorqueCommand) {
        self.bytes(&c.tick.to_le_bytes());
        self.bytes(&[c.arm.index(), c.flags]);
        for t in c.tau {
            self.bytes(&t.to_bits().to_le_bytes());
        }
        self.count += 1;
    }

    /// `0x…` (16 hex digits).
    pub(crate) fn hex(&self) -> String {
        format!("{:#018x}", self.hash)
    }
}

impl<S: Scenario> Inbox<'_, S> {
    fn take(&mut self, m: &Message, accept: Accept) {
        if let Message::TorqueCommand(c) = m {
            if !self.arms.iter().any(|a| a.arm() == c.arm) {
                // An arm the scenario does not have (pick-and-place plays one): the node
                // commands both, and this one is neither a late command nor the arms' input.
            } else if matches!(accept, Accept::Tick(t) if t != c.tick) {
                self.other_tick += 1;
            } else {
                self.torque.add(c);
                for a in self.arms.iter_mut() {
                    a.receive(m);
                }
            }
        }
        self.fb.take(m);
        self.watch.take(m);
        self.scenario.on_message(m);
    }
}

/// How long the bus must stay quiet before a re-upload: the status and telemetry of the last
/// tick are taken in first, so the unconfigured-fixture check sees them (the upload would pass
/// over them).
const SETTLE_QUIET: Duration = Duration::from_millis(20);
/// The longest wait for that quiet.
const SETTLE_MAX: Duration = Duration::from_millis(200);

/// Runs one trial of `scenario` with `arms` (joint states go out in this order; the last
/// arm's command marks a firmware cycle in real time) after uploading `uploads`.
///
/// # Errors
/// Setup failures (firmware binary, bus, rejected or unanswered uploads) and the scenario's.
pub(crate) fn run_trial<S: Scenario>(
    opts: &RunOptions,
    link: &mut Link,
    id: TrialId,
    uploads: &[(TableKind, Vec<u8>)],
    arms: &mut [ArmNode],
    scenario: &mut S,
) -> anyhow::Result<Ran> {
    let stop = opts.stop.clone();
    let c0 = link.counters();
    let mut fw = spawn_firmware(opts, id)?;
    if !link.wait_for_peer(opts.join_timeout)? {
        bail!(
            "the firmware did not join the bus within {:?}",
            opts.join_timeout
        );
    }
    link.drain()?;
    // Before anything is signed: the firmware's boot, freshness epoch and key check (a wrong
    // key fails here, with both key checks), then a fresh epoch for this run's counters.
    link.peer()
        .await_controller(opts.join_timeout)
        .context("authenticating with the firmware")?;
    link.peer()
        .resync(opts.peer_timeout)
        .context("starting a freshness epoch with the firmware")?;
    upload_all(link, uploads, id.version(), opts)?;
    let mut watch = FirmwareWatch::default();
    watch.uploaded();

    let period = 1.0 / opts.rate_hz;
    let max_ticks = (opts.max_time_s * opts.rate_hz).ceil() as u64;
    let bar = if opts.progress && opts.trials == 1 {
        let b = ProgressBar::new(max_ticks);
        b.set_style(
            ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} ticks {msg}")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        b.set_prefix(format!("seed {}", id.seed));
        b
    } else {
        ProgressBar::hidden()
    };
    let marker = arms.last().map(ArmNode::arm);
    let mut fb = Feedback::default();
    let mut aborted: Option<String> = None;
    let mut late = 0u64;
    let mut ticks = 0u64;
    let mut last_cmd_tick = 0u32;
    let mut resends = 0u64;
    let mut heartbeats = 0u64;
    let mut hb_clock = HeartbeatClock::new(opts.mode, opts.rate_hz);
    let mut inbox = Inbox {
        arms,
        fb: &mut fb,
        watch: &mut watch,
        scenario,
        other_tick: 0,
        torque: TorqueHash::default(),
    };

    for k in 1..=max_ticks {
        if stop.load(Ordering::Relaxed) {
            aborted = Some("interrupted (SIGINT/SIGTERM)".into());
            break;
        }
        if let Some(s) = fw.as_mut().and_then(Started::exited) {
            aborted = Some(format!("firmware exited during the trial: {s}"));
            break;
        }
        let accept = match opts.mode {
            Mode::Lockstep => Accept::Tick(tick16(k as u32)),
            Mode::Realtime => Accept::Any,
        };
        if inbox.watch.restart_pending() {
            if opts.mode == Mode::Lockstep {
                let until = Instant::now() + SETTLE_MAX;
                while Instant::now() < until
                    && let Some(m) = link.recv(SETTLE_QUIET)?
                {
                    inbox.take(&m, accept);
                }
            }
            match upload_all(link, uploads, id.version(), opts) {
                Ok(()) => inbox.watch.reuploaded(),
                Err(e) => {
                    aborted = Some(format!(
                        "the uploads after firmware restart {} failed: {e:#}",
                        inbox.watch.restarts
                    ));
                    break;
                }
            }
        }
        let t = k as f64 * period;
        let tick = Tick {
            k,
            t,
            t_us: (t * 1e6).round() as u64,
            period,
        };
        link.set_clock(tick.t_us);
        ticks = k;
        inbox.scenario.before_sync(&tick, inbox.arms, link)?;

        match opts.mode {
            Mode::Lockstep => {
                let send_tick = |link: &mut Link, arms: &[ArmNode]| -> anyhow::Result<()> {
                    link.send(&Message::Sync(Sync {
                        tick: k as u32,
                        time_us: tick.t_us,
                    }))?;
                    for a in arms {
                        link.send(&a.joint_state(k as u32))?;
                    }
                    Ok(())
                };
                send_tick(link, inbox.arms)?;
                if hb_clock.due(k) {
                    heartbeats += send_heartbeats(link, k, inbox.arms, inbox.scenario)?;
                }
                let all_fresh = |arms: &[ArmNode]| arms.iter().all(ArmNode::has_fresh_command);
                let begun = Instant::now();
                let deadline = begun + opts.peer_timeout;
                let mut resend_at = begun + opts.resend_after;
                let mut sent = 1u32;
                while !all_fresh(inbox.arms) {
                    let now = Instant::now();
                    if now >= deadline || stop.load(Ordering::Relaxed) {
                        break;
                    }
                    if now >= resend_at {
                        send_tick(link, inbox.arms)?;
                        resends += 1;
                        sent += 1;
                        resend_at = now + opts.resend_after;
                    }
                    let wait = resend_at
                        .min(deadline)
                        .saturating_duration_since(now)
                        .min(Duration::from_millis(100));
                    if let Some(m) = link.recv(wait)? {
                        inbox.take(&m, accept);
                    } else if let Some(s) = fw.as_mut().and_then(Started::exited) {
                        aborted = Some(format!("firmware exited: {s}"));
                        break;
                    }
                }
                if aborted.is_some() {
                    break;
                }
                if !all_fresh(inbox.arms) {
                    if stop.load(Ordering::Relaxed) {
                        continue;
                    }
                    aborted = Some(format!(
                        "the firmware stopped answering (no torque commands for tick {k} within {:?}, tick sent {sent} times)",
                        opts.peer_timeout
                    ));
                    break;
                }
            }
            Mode::Realtime => {
                let seen = |m: &Message, last: &mut u32| match m {
                    Message::TorqueCommand(c) => {
                        *last = unwrap_tick16(*last, c.tick);
                        Some(c.arm) == marker
                    }
                    _ => false,
                };
                let deadline = Instant::now() + opts.peer_timeout;
                let mut got = false;
                while Instant::now() < deadline && !stop.load(Ordering::Relaxed) {
                    if let Some(m) = link.recv(Duration::from_millis(50))? {
                        got = seen(&m, &mut last_cmd_tick);
                        inbox.take(&m, accept);
                        if got {
                            break;
                        }
                    }
                }
                // Catch up: take everything already queued, so the newest command is applied
                // (a simulator that falls behind the firmware's clock must not work through a
                // growing backlog of stale commands; the cycles it skips count as late).
                while got && let Some(m) = link.recv(Duration::ZERO)? {
                    if seen(&m, &mut last_cmd_tick) {
                        late += 1;
                    }
                    inbox.take(&m, accept);
                }
                if !got {
                    if stop.load(Ordering::Relaxed) {
                        continue;
                    }
                    aborted = Some(format!(
                        "no torque command from the firmware within {:?}",
                        opts.peer_timeout
                    ));
                    break;
                }
            }
        }
        let cycle_start = Instant::now();
        let flow = inbox.scenario.step(&tick, inbox.arms, inbox.fb)?;
        if k % 100 == 0 {
            bar.set_position(k);
            bar.set_message(inbox.scenario.progress(inbox.arms));
        }
        if opts.mode == Mode::Realtime {
            if cycle_start.elapsed().as_secs_f64() > period {
                late += 1;
            }
            for a in inbox.arms.iter() {
                link.send(&a.joint_state(last_cmd_tick))?;
            }
            if hb_clock.due(k) {
                heartbeats += send_heartbeats(link, k, inbox.arms, inbox.scenario)?;
            }
        }
        if flow == Flow::Done {
            break;
        }
    }
    bar.finish_and_clear();
    let other_tick = inbox.other_tick;
    let torque = inbox.torque;

    let firmware_exit = match fw.as_mut() {
        Some(f) => f.stop().to_string(),
        None => "not started by the simulator (--connect)".into(),
    };
    let timing = fw.as_ref().and_then(Started::timing);
    let (timing, timing_error) = match timing {
        Some(Ok(t)) => (Some(t), None),
        Some(Err(e)) => (None, Some(e.to_string())),
        None => (None, None),
    };
    link.flush_log();
    let c = link.counters().since(&c0);
    let fw_errors = watch.firmware_errors();
    Ok(Ran {
        link: LinkFigures {
            sim_time_s: ticks as f64 * period,
            ticks,
            deadline_misses: timing.as_ref().map_or(0, |t| t.deadline_misses) + late,
            frames_tx: c.tx,
            frames_rx: c.rx,
            frame_errors: u64::from(c.errors) + fw_errors.unwrap_or(0),
            firmware_frame_errors: fw_errors,
            bus_dropped: c.dropped,
            tick_compute_us: timing.as_ref().map(|t| t.compute_us.into()),
            restarts: watch.restarts,
            reuploads: watch.reuploads,
            tick_resends: resends,
            commands_other_tick: other_tick,
            torque_hash: torque.hex(),
            torque_commands: torque.count,
            firmware_statuses: watch.statuses,
            status_telemetry_pairs: watch.pairs,
            unconfigured_ticks: watch.unconfigured_ticks,
            unconfigured_fixture_ticks: watch.unconfigured_fixture_ticks,
            first_unconfigured_fixture_tick: watch.first_unconfigured_fixture_tick,
            heartbeats_sent: heartbeats,
            heartbeat_lost: watch.heartbeat_lost,
            heartbeats_lost: timing.as_ref().map(|t| t.node.counters.heartbeats_lost),
            firmware_node: timing.as_ref().map(|t| t.node),
            firmware_exit,
            timing_error,
        },
        aborted,
        feedback: fb,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn heartbeats_are_due_at_ten_hertz_of_simulated_time_in_lockstep() {
        for (rate, every) in [(1000.0, 100), (100.0, 10), (333.0, 33), (20_000.0, 2000)] {
            let mut c = HeartbeatClock::new(Mode::Lockstep, rate);
            let due: Vec<u64> = (1..=3 * every + 1).filter(|&k| c.due(k)).collect();
            assert_eq!(
                due,
                [1, every + 1, 2 * every + 1, 3 * every + 1],
                "{rate} Hz"
            );
        }
    }

    #[test]
    fn heartbeats_are_due_every_100_ms_of_wall_time_in_real_time() {
        let mut c = HeartbeatClock::new(Mode::Realtime, 1000.0);
        assert!(c.due(1), "the first at once");
        assert!(!c.due(2), "not again within the period");
        std::thread::sleep(HEARTBEAT_PERIOD);
        assert!(c.due(3));
        assert!(!c.due(4));
    }

    #[test]
    fn the_torque_hash_covers_every_field_and_the_order() {
        use shared::wire::Arm;
        use shared::wire::messages::TorqueCommand;
        let c = |tick, arm, t0: f32, flags| TorqueCommand {
            arm,
            tick,
            tau: [t0, 0.0, 0.0, 0.0, 0.0, 0.0, -0.0],
            flags,
        };
        let hash = |cs: &[TorqueCommand]| {
            let mut h = TorqueHash::default();
            for x in cs {
                h.add(x);
            }
            (h.hex(), h.count)
        };
        let a = c(1, Arm::Remote, 0.5, 1);
        let b = c(1, Arm::Input, 0.5, 1);
        assert_eq!(hash(&[a, b]), hash(&[a, b]));
        assert_eq!(hash(&[a, b]).1, 2);
        assert_ne!(hash(&[a, b]), hash(&[b, a]), "order");
        for other in [
            c(2, Arm::Remote, 0.5, 1),
            c(1, Arm::Remote, 0.25, 1),
            c(1, Arm::Remote, 0.5, 2),
        ] {
            assert_ne!(hash(&[a]), hash(&[other]), "{other:?}");
        }
        let mut z = a;
        z.tau[6] = 0.0;
        assert_ne!(
            hash(&[a]),
            hash(&[z]),
            "the bits, not the value: -0 is not 0"
        );
        assert_eq!(TorqueHash::default().hex().len(), 18);
    }

    #[test]
    fn the_stall_bound_fits_the_period_and_the_envelope() {
        assert_eq!(stall_bound(1000.0), 5e-3);
        assert_eq!(stall_bound(250.0), 12e-3);
        assert_eq!(stall_bound(100.0), 20e-3);
        for rate in [100.0, 150.0, 333.0, 1000.0, 4000.0, 20_000.0] {
            let b = stall_bound(rate);
            assert!(f64::from(b) > 1.0 / rate && b <= 0.02, "{rate} Hz: {b}");
        }
    }

    #[test]
    fn simulated_nodes_announce_themselves_honestly() {
        let frames = RoleFrames { rx: 7, tx: 9 };
        let Message::Status(s) = node_status(NodeRole::Perception, 42, 1234, frames, 0) else {
            panic!("a status");
        };
        assert_eq!(
            (s.node, s.tick, s.state, s.boot, s.config_version),
            (NodeRole::Perception, 42, NodeState::Ok, 1234, 0)
        );
        assert_eq!((s.frames_rx, s.frames_tx, s.safe_reasons), (7, 9, 0));
        // What the firmware decodes is what was sent.
        let mut enc = shared::wire::codec::Encoder::new();
        let mut frames = Vec::new();
        enc.encode(&Message::Status(s), &mut |f| frames.push(f))
            .expect("encodes");
        assert_eq!(frames.len(), 1, "one CAN FD frame");
    }
}
