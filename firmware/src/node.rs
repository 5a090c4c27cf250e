//! The controller as a CAN node: wire messages in, controller ticks, wire messages out.
//!
//! [`Node`] sits between the [`crate::Controller`] and the bus, and is as pure as the
//! controller: frames and time come in as arguments, frames go out through a callback, no
//! clock is read and nothing is allocated. The thin targets (Linux host binary, Cortex-M
//! image) own the bus and the loop; they call [`Node::receive`] for every frame and
//! [`Node::tick`] once per control period.
//!
//! What it does with each message:
//!
//! | message | effect |
//! |---|---|
//! | `JointState` | held as the arm's input for the next tick (a newer one replaces it) if it is fresh: its tick newer than the last one of that arm (a duplicate, reordered or replayed state is dropped and counted) and within [`STATE_MAX_AGE_TICKS`] of the node's tick; a state with `FAULT` or without `VALID` is dropped and holds the safe state for [`DRIVE_FAULT_HOLD_TICKS`] |
//! | `VisionExpert` | staged; applied as one batch when the matching `VisionFrameEnd` arrives complete (an incomplete camera frame is discarded and counted — the previous experts keep ageing and fade) and fresh on the controller clock (stamp newer than the last frame applied, not older than `expert_max_age`, at most [`CLOCK_TOLERANCE_US`] ahead) |
//! | `VisionRemove` / `VisionClear` | queued for the next tick unless older than the last camera frame applied |
//! | `Status` of another node | its heartbeat: a node heard once is watched, and its bit in `heartbeat_lost` is set when it stays silent for [`HEARTBEAT_TIMEOUT_US`] |
//! | `TableBegin/Chunk/Commit` | upload into the receiver's buffer; on a valid commit the decoded table or configuration replaces the active one between two ticks (double buffering: a partial or corrupt upload never touches what is in use); `TableAck` / `TableNack` answer. One upload at a time: a `TableBegin` of another table or version while one is in progress is nacked `Busy`; an upload idle for [`UPLOAD_TIMEOUT_US`] is abandoned. Versions must increase per table (`StaleVersion`); the same version and bytes again is acknowledged without a second swap (a resend after a lost ack). A configuration outside the compiled envelope is nacked `OutsideEnvelope` |
//! | `TableKind::Guide(i)` upload | `i < MAX_GUIDES`: a valid guide table ([`GuideTable::from_samples`]: ≥ 2 samples, finite, phases non-decreasing in [0, 1], SPD covariances) replaces guide `i` (its phase restarts at the end effector's projection); a **zero-sample table removes guide `i`** (its force fades out); anything else is nacked `DecodeFailed` and the old guide stays |
//! | `Sync` | remembered; the lockstep loop ticks on it |
//! | `FreshnessSync` | (verified like every authenticated kind) a new freshness epoch: all counters restart, a `Status` announces it at once |
//! | anything malformed | counted in [`Node::wire_counters`], otherwise ignored |
//!
//! **Authenticated commands.** SYNC, the vision frames, the table uploads and `FreshnessSync`
//! are acted on only when their AES-128-CMAC verifies with the node's key at a fresh freshness
//! value ([`shared::wire::secoc`], `docs/security.md`); anything else of those kinds is
//! dropped before it is parsed and counted by reason ([`Node::auth_counters`]). The freshness
//! value starts with the node's boot counter and epoch, announced in every `Status` (and by
//! [`Node::idle`] while no tick runs), so frames captured before a restart or a resync never
//! verify again. A node without a key rejects all of them and stays unconfigured. The
//! node starts a new epoch itself when its bus recovers from a fault (more frames than the
//! 8-bit freshness window may have been lost).
//!
//! **Safe until configured.** After boot the node holds its safe state (joint damping only,
//! `SAFE_STOP`, Status `NOT_CONFIGURED`) until a configuration (and, where it enables the
//! trajectory fixture, a trajectory table) has been installed: nothing runs on defaults.
//! The other reasons to hold it ([`messages::safe_reasons`]) are a drive fault, a stall (a tick
//! later than `stall_bound` after the previous one), a bus fault from the target
//! ([`Node::set_bus_health`], [`Node::note_tx_error`]) and shutdown ([`Node::shutdown`]);
//! the controller adds its own (joint-state timeout, implausible state). Status carries the
//! reasons and the boot counter.
//!
//! Each tick sends the two torque commands; every `status_divider` ticks a `Status` and a
//! `Telemetry` frame, and a `GuideTelemetry` frame (per-guide weight and phase) while any
//! guide slot is occupied; every [`messages::LOOP_TIMING_EVERY`] ticks a `LoopTiming` frame
//! (worst tick and histogram of the costs the target measured, [`Node::record_tick_cost`]).

use heapless::Vec;
use shared::frame::Frame;
use shared::wire::codec::{Encoder, Reassembler};
use shared::wire::messages::{
    self, Message, NackReason, NodeState, TableKind, TableNack, fixture_flags, status_flags,
};
use shared::wire::secoc::{AuthCounters, Freshness, Key, Verifier};
use shared::wire::table::{self, TableReceiver};
use shared::wire::{Arm, NodeRole, WireCounters};

use crate::controller::{
    Controller, INIT_EXPERT_ID, Inputs, JointState, Mode, Outputs, VisionInput, flags,
};
use crate::guides::{GuideTable, MAX_GUIDES};
use crate::trajectory::TrajectoryTable;
use crate::vision::MAX_EXPERTS;
use shared::bus::BusHealth;
use shared::kinematics::ArmModel;
use shared::wire::cov::unpack6;
use shared::wire::messages::{safe_reasons, tick16, tick16_delta};

/// Largest upload the node accepts (the largest table payload of any kind).
pub const UPLOAD_CAPACITY: usize = table::RECEIVER_CAPACITY;

/// Vision updates queued for one tick (a full camera frame plus removals).
const VISION_QUEUE: usize = MAX_EXPERTS * 2;

/// Oldest joint state used, in ticks behind the node's tick: the state of tick `k` answers
/// the command of tick `k` and is used by tick `k + 1`; a few ticks of transport delay are
/// tolerated, anything older is stale.
pub const STATE_MAX_AGE_TICKS: i16 = 3;
/// A SYNC this many ticks or more behind the node's tick starts a new run (a simulator's next
/// trial, which counts from 1 again); one less far behind is a stale SYNC and dropped.
pub const NEW_RUN_TICKS: i16 = 1000;
/// Ticks a drive fault (`FAULT`, or no `VALID`) holds the safe state after the last faulty
/// state: 100 ms at 1 kHz.
pub const DRIVE_FAULT_HOLD_TICKS: u32 = 100;
/// Ticks a stall or a bus fault holds the safe state after it cleared.
pub const FAULT_HOLD_TICKS: u32 = 100;
/// How far (µs) a camera stamp may lie ahead of the controller clock (clock offset between
/// the perception PC and the controller, and the frame sent just before the tick's SYNC).
pub const CLOCK_TOLERANCE_US: u64 = 20_000;
/// Heartbeat consumer timeout (µs): three periods of the 10 Hz producers (CANopen: the
/// consumer time must exceed the producer time).
pub const HEARTBEAT_TIMEOUT_US: u64 = 300_000;
/// An upload that receives nothing for this long (µs) is abandoned.
pub const UPLOAD_TIMEOUT_US: u64 = 1_000_000;
/// Transmit error score at which the node treats its transmit path as failed (like a CAN
/// controller's TEC: +8 per failed frame, −1 per sent one; 128 is error-passive).
const TX_ERROR_PASSIVE: u32 = 128;

/// Nodes whose heartbeat can be consumed (`NodeRole` indices 0..5).
const NODES: usize = 5;
/// While no tick runs (lockstep before the first SYNC, a stalled loop), the loop should call
/// [`Node::announce`] this often (µs, its own clock), so senders learn the freshness to sign
/// for.
pub const ANNOUNCE_PERIOD_US: u64 = 100_000;

/// Version and CRC of the table in use, per table: versions must increase.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
struct Installed {
    version: u16,
    crc: u32,
}

/// Events of [`Node::receive`] that a loop may act on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Event {
    /// Nothing for the loop.
    None,
    /// A SYNC arrived (lockstep: tick now).
    Sync {
        /// The simulator's tick.
        tick: u32,
        /// The simulator's time, µs.
        time_us: u64,
    },
    /// Joint states of both arms for `tick` have arrived.
    StatesComplete {
        /// The tick the states answer.
        tick: u32,
    },
}

pub use shared::counters::NodeCounters;

/// The controller node.
pub struct Node {
    controller: Controller,
    reasm: Reassembler<4, Verifier>,
    announce: bool,
    encoder: Encoder,
    upload: TableReceiver<UPLOAD_CAPACITY>,
    upload_kind: Option<TableKind>,
    samples: table::TrajectoryTable,
    guide_samples: table::GuideTable,
    pending: [Option<(u32, JointState)>; 2],
    staged: Vec<messages::VisionExpert, MAX_EXPERTS>,
    staged_stamp: Option<u64>,
    queue: Vec<VisionInput, VISION_QUEUE>,
    tick: u32,
    config_version: u16,
    config_rejected: bool,
    status_divider: u32,
    counters: NodeCounters,
    last: Outputs,
    boot: u32,
    configured: bool,
    sync_tick: Option<u32>,
    last_state_tick: [Option<u16>; 2],
    drive_fault_hold: [u32; 2],
    stall_hold: u32,
    bus_fault_hold: u32,
    bus_faulty: bool,
    tx_error_score: u32,
    shutting_down: bool,
    last_tick_us: Option<u64>,
    last_frame_stamp: Option<u64>,
    last_frame_at: Option<u64>,
    heartbeat_seen: [Option<u64>; NODES],
    heartbeat_lost: u8,
    upload_activity: u64,
    installed: [Option<Installed>; 2 + MAX_GUIDES],
    timing: Option<TickTiming>,
}

/// What [`Node::record_tick_cost`] accumulates for [`messages::LoopTiming`].
#[derive(Debug, Clone, Copy)]
struct TickTiming {
    unit: messages::CostUnit,
    budget: u32,
    last: u32,
    max: u32,
    max_tick: u32,
    window_max: u32,
    hist: [u8; messages::LOOP_TIMING_BUCKETS],
}

impl TickTiming {
    /// The bucket of `cost`: its share of the budget in eighths, the last bucket open.
    fn bucket(&self, cost: u32) -> usize {
        let eighths = u64::from(cost) * 8 / u64::from(self.budget.max(1));
        usize::try_from(eighths)
            .unwrap_or(usize::MAX)
            .min(messages::LOOP_TIMING_BUCKETS - 1)
    }
}

impl Node {
    /// A node around `controller`, sending status and telemetry every `status_divider` ticks,
    /// boot counter 0 ([`Node::with_boot`]), verifying commands with `key` (`None`: no key
    /// provisioned — every authenticated frame is rejected). It holds its safe state until
    /// configured.
    pub fn new(controller: Controller, status_divider: u32, key: Option<&Key>) -> Self {
        Self::with_boot(controller, status_divider, 0, key)
    }

    /// [`Node::new`] with the target's boot counter `boot` (announced in every `Status` and
    /// part of every freshness value: it must differ from one power-up to the next).
    pub fn with_boot(
        controller: Controller,
        status_divider: u32,
        boot: u32,
        key: Option<&Key>,
    ) -> Self {
        Self::around(controller, status_divider, boot, key)
    }

    /// [`Node::with_boot`] built where it lives, around a controller with the default
    /// configuration for the arm models `remote` and `input`: a target keeps its node
    /// (≈ 100 KB with the controller, the upload buffers and the staged experts) in a static,
    /// and the by-value constructors would pass it through the stack. The node holds its safe
    /// state until configured, as after [`Node::with_boot`].
    ///
    /// # Errors
    /// [`crate::config::ConfigError`] if the default configuration does not fit the arm
    /// models or the compiled envelope (never for the LWR4 models); `slot` must then not be
    /// used.
    pub fn place<'a>(
        slot: &'a mut core::mem::MaybeUninit<Self>,
        remote: ArmModel<f32>,
        input: ArmModel<f32>,
        status_divider: u32,
        boot: u32,
        key: Option<&Key>,
    ) -> Result<&'a mut Self, crate::config::ConfigError> {
        let cfg = crate::Config::default();
        let node = slot.write(Self::around(
            Controller::blank_compiled(cfg, remote, input),
            status_divider,
            boot,
            key,
        ));
        node.controller.set_config(cfg)?;
        Ok(node)
    }

    /// The fields around `controller`; inlined into [`Node::place`] so that the optimiser
    /// writes them into the slot instead of a temporary.
    #[inline(always)]
    fn around(controller: Controller, status_divider: u32, boot: u32, key: Option<&Key>) -> Self {
        Self {
            controller,
            reasm: Reassembler::with_verifier(
                shared::wire::codec::DEFAULT_TIMEOUT_US,
                Verifier::new(key, boot),
            ),
            announce: true,
            encoder: Encoder::new(),
            upload: TableReceiver::new(),
            upload_kind: None,
            samples: Vec::new(),
            guide_samples: Vec::new(),
            pending: [None, None],
            staged: Vec::new(),
            staged_stamp: None,
            queue: Vec::new(),
            tick: 0,
            config_version: 0,
            config_rejected: false,
            status_divider: status_divider.max(1),
            counters: NodeCounters::default(),
            last: Outputs::default(),
            boot,
            configured: false,
            sync_tick: None,
            last_state_tick: [None; 2],
            drive_fault_hold: [0; 2],
            stall_hold: 0,
            bus_fault_hold: 0,
            bus_faulty: false,
            tx_error_score: 0,
            shutting_down: false,
            last_tick_us: None,
            last_frame_stamp: None,
            last_frame_at: None,
            heartbeat_seen: [None; NODES],
            heartbeat_lost: 0,
            upload_activity: 0,
            installed: [None; 2 + MAX_GUIDES],
            timing: None,
        }
    }

    /// Installs a configuration compiled into the target, instead of one uploaded: the same
    /// validation and envelope check as an upload, after which the node counts as
    /// configured (`config_version` stays 0: nothing was uploaded).
    ///
    /// # Errors
    /// [`crate::config::ConfigError`] as [`Controller::set_config`]; the node stays
    /// unconfigured.
    pub fn configure(&mut self, cfg: crate::Config) -> Result<(), crate::config::ConfigError> {
        self.controller.set_config(cfg)?;
        self.configured = true;
        Ok(())
    }

    /// The boot counter announced in `Status`.
    pub fn boot(&self) -> u32 {
        self.boot
    }

    /// Why the node holds its safe state now ([`messages::safe_reasons`], 0 when running):
    /// the node's own reasons and the controller's of the last tick.
    pub fn safe_reasons(&self) -> u16 {
        self.hold_reasons() | self.last.status.safe_reasons
    }

    /// True once a configuration (and the trajectory table it needs) is installed.
    pub fn is_configured(&self) -> bool {
        self.configured && !self.needs_table()
    }

    fn needs_table(&self) -> bool {
        let cfg = self.controller.config();
        cfg.enable.trajectory && self.controller.table().is_none()
    }

    /// The node's own reasons to hold the safe state.
    fn hold_reasons(&self) -> u16 {
        let mut r = 0;
        if !self.is_configured() {
            r |= safe_reasons::NOT_CONFIGURED;
        }
        let watched = if self.controller.config().comanipulation {
            1
        } else {
            2
        };
        if self.drive_fault_hold.iter().take(watched).any(|&h| h > 0) {
            r |= safe_reasons::DRIVE_FAULT;
        }
        if self.stall_hold > 0 {
            r |= safe_reasons::STALL;
        }
        if self.bus_faulty || self.bus_fault_hold > 0 {
            r |= safe_reasons::BUS_FAULT;
        }
        if self.shutting_down {
            r |= safe_reasons::SHUTDOWN;
        }
        r
    }

    /// The controller.
    pub fn controller(&self) -> &Controller {
        &self.controller
    }

    /// The controller, mutable: the timing and golden workloads (feature `workloads`) drive
    /// the node's own controller, so a target needs one static of ≈ 100 KB, not two.
    #[cfg(feature = "workloads")]
    pub fn controller_mut(&mut self) -> &mut Controller {
        &mut self.controller
    }

    /// The wire decoder's counters (frames accepted and every error kind).
    pub fn wire_counters(&self) -> &WireCounters {
        self.reasm.counters()
    }

    /// The authentication counters: accepted frames and rejections by reason and data id.
    pub fn auth_counters(&self) -> &AuthCounters {
        self.reasm.verifier().counters()
    }

    /// The freshness (boot, epoch) senders must sign for.
    pub fn freshness(&self) -> Freshness {
        self.reasm.verifier().freshness()
    }

    /// Starts a new freshness epoch (announced by the next [`Node::idle`] or tick).
    fn new_epoch(&mut self) {
        self.reasm.verifier_mut().new_epoch();
        // Experts staged under the old epoch were authentic; a camera frame split across the
        // change is incomplete and dropped by its FrameEnd as usual.
        self.announce = true;
    }

    /// Between ticks: sends a `Status` if the freshness changed (boot, resync, a new epoch)
    /// since the last one. Call it from the loop whenever it waits for frames; a tick does the
    /// same.
    pub fn idle(&mut self, out: &mut impl FnMut(&Frame)) {
        if self.announce {
            self.announce(out);
        }
    }

    /// Sends a `Status` now: in lockstep no tick runs before the first authenticated SYNC,
    /// and a sender needs the freshness (boot, epoch) to sign one, so the loop announces the
    /// node every [`ANNOUNCE_PERIOD_US`] while no tick runs.
    pub fn announce(&mut self, out: &mut impl FnMut(&Frame)) {
        self.announce = false;
        let st = self.status(&self.last.clone());
        self.send(&Message::Status(st), out);
    }

    /// The node's own counters.
    pub fn counters(&self) -> &NodeCounters {
        &self.counters
    }

    /// The outputs of the last tick.
    pub fn last_outputs(&self) -> &Outputs {
        &self.last
    }

    /// The version of the configuration in force (0: compiled-in defaults).
    pub fn config_version(&self) -> u16 {
        self.config_version
    }

    /// The bus interface's error state, as the target's backend reports it
    /// ([`shared::bus::CanBus::health`]); called by the loop every period. Error-passive,
    /// bus-off and an interface that is down are bus faults: the safe state.
    pub fn set_bus_health(&mut self, health: BusHealth) {
        let faulty = health.is_fault();
        if faulty && !self.bus_faulty {
            self.counters.bus_faults = self.counters.bus_faults.saturating_add(1);
        }
        if self.bus_faulty && !faulty {
            self.bus_fault_hold = FAULT_HOLD_TICKS;
        }
        let was = self.bus_faulty;
        self.bus_faulty = faulty || self.tx_error_score >= TX_ERROR_PASSIVE;
        if was && !self.bus_faulty {
            self.new_epoch();
        }
    }

    /// Records a frame the target could not send (a full queue, an interface that is down).
    /// Like a CAN controller's transmit error counter, each failure adds 8 and each frame sent
    /// takes 1 off; at 128 (sixteen failures in a row) the transmit path counts as failed —
    /// a bus fault — until the score has come down again.
    pub fn note_tx_error(&mut self) {
        // +9: `send` already took one off for this frame.
        self.tx_error_score = self
            .tx_error_score
            .saturating_add(9)
            .min(2 * TX_ERROR_PASSIVE);
        if self.tx_error_score >= TX_ERROR_PASSIVE && !self.bus_faulty {
            self.bus_faulty = true;
            self.counters.bus_faults = self.counters.bus_faults.saturating_add(1);
        }
    }

    /// Commands the safe state before the node stops (SIGTERM, exit): sends `SAFE_STOP`
    /// torque commands (zero torque) for both arms and a `Status` with
    /// [`messages::safe_reasons::SHUTDOWN`] through `out`. Ticks after it stay safe.
    pub fn shutdown(&mut self, now_us: u64, out: &mut impl FnMut(&Frame)) {
        let _ = now_us;
        self.shutting_down = true;
        for arm in [Arm::Remote, Arm::Input] {
            let m = Message::TorqueCommand(messages::TorqueCommand {
                arm,
                tick: tick16(self.tick),
                tau: [0.0; 7],
                flags: messages::torque_flags::SAFE_STOP,
            });
            self.send(&m, out);
        }
        let mut st = self.status(&self.last.clone());
        st.state = NodeState::SafeState;
        st.flags |= status_flags::SAFE_STATE;
        st.safe_reasons |= safe_reasons::SHUTDOWN;
        self.send(&Message::Status(st), out);
    }

    /// The cost of the tick that just ran, measured by the target (DWT cycles on a board,
    /// instructions under QEMU, ns on Linux; `budget` is one control period in that unit).
    /// The node keeps the worst tick and a histogram over the budget and reports them every
    /// [`messages::LOOP_TIMING_EVERY`] ticks in a [`messages::LoopTiming`]; a target that
    /// never calls this sends none. Call it after [`Node::tick`].
    pub fn record_tick_cost(&mut self, cost: u32, budget: u32, unit: messages::CostUnit) {
        let tick = self.tick;
        let t = self.timing.get_or_insert(TickTiming {
            unit,
            budget,
            last: 0,
            max: 0,
            max_tick: 0,
            window_max: 0,
            hist: [0; messages::LOOP_TIMING_BUCKETS],
        });
        t.unit = unit;
        t.budget = budget;
        t.last = cost;
        if cost >= t.max {
            t.max = cost;
            t.max_tick = tick;
        }
        t.window_max = t.window_max.max(cost);
        let b = t.bucket(cost);
        if let Some(h) = t.hist.get_mut(b) {
            *h = h.saturating_add(1);
        }
    }

    /// The [`messages::LoopTiming`] due at this tick, if any (and starts the next window).
    fn loop_timing(&mut self) -> Option<messages::LoopTiming> {
        if !self.tick.is_multiple_of(messages::LOOP_TIMING_EVERY) {
            return None;
        }
        let tick = self.tick;
        let t = self.timing.as_mut()?;
        let m = messages::LoopTiming {
            tick,
            unit: t.unit,
            budget: t.budget,
            last: t.last,
            max: t.max,
            max_tick: t.max_tick,
            window_max: t.window_max,
            hist: t.hist,
        };
        t.window_max = 0;
        t.hist = [0; messages::LOOP_TIMING_BUCKETS];
        Some(m)
    }

    /// Records a missed deadline (reported in status and telemetry).
    pub fn note_overrun(&mut self) {
        self.counters.overruns = self.counters.overruns.saturating_add(1);
    }

    fn send(&mut self, msg: &Message, out: &mut impl FnMut(&Frame)) {
        let mut n = 0u32;
        // Encoding fails only for a non-finite value, which the controller never outputs;
        // such a message is dropped (and counted by the encoder's caller through frames_tx).
        let _ = self.encoder.encode(msg, &mut |f: Frame| {
            out(&f);
            n += 1;
        });
        self.counters.frames_tx = self.counters.frames_tx.saturating_add(n);
        self.tx_error_score = self.tx_error_score.saturating_sub(n);
        if self.tx_error_score < TX_ERROR_PASSIVE / 2 && self.bus_faulty {
            // The transmit path recovered (the backend's own health is re-read every period
            // through `set_bus_health`, which sets the fault again if it persists).
            self.bus_faulty = false;
            self.bus_fault_hold = FAULT_HOLD_TICKS;
            self.new_epoch();
        }
    }

    /// Whether a joint state of `arm` for tick `t` is fresh: newer than the last one of that
    /// arm and within [`STATE_MAX_AGE_TICKS`] of the node's tick (one tick ahead allowed: the
    /// SYNC of that tick may have been lost).
    fn state_is_fresh(&self, i: usize, t: u16) -> bool {
        let newer = match self.last_state_tick.get(i).copied().flatten() {
            Some(last) => tick16_delta(t, last) > 0,
            None => true,
        };
        let reference = tick16(self.sync_tick.unwrap_or(self.tick));
        let age = tick16_delta(reference, t);
        newer && (-1..=STATE_MAX_AGE_TICKS).contains(&age)
    }

    /// Whether a camera frame of `stamp` is fresh at `now_us`: newer than the last frame
    /// applied, not older than `expert_max_age`, not further ahead than the clock tolerance.
    fn frame_is_fresh(&self, stamp: u64, now_us: u64) -> bool {
        let max_age = self
            .controller
            .config()
            .expert_max_age
            .min(self.controller.envelope().max_expert_age);
        let max_age_us = (max_age * 1e6) as u64;
        let newer = self.last_frame_stamp.is_none_or(|last| stamp > last);
        newer
            && now_us.saturating_sub(stamp) <= max_age_us
            && stamp <= now_us.saturating_add(CLOCK_TOLERANCE_US)
    }

    /// Abandons an upload that has been idle for [`UPLOAD_TIMEOUT_US`].
    fn expire_upload(&mut self, now_us: u64) {
        if self.upload.pending().is_some()
            && now_us.saturating_sub(self.upload_activity) > UPLOAD_TIMEOUT_US
        {
            self.upload.abort();
            self.upload_kind = None;
            self.counters.uploads_timed_out = self.counters.uploads_timed_out.saturating_add(1);
        }
    }

    /// Takes one received frame at time `now_us`; `out` sends any immediate answer (table
    /// ack/nack).
    pub fn receive(&mut self, frame: &Frame, now_us: u64, out: &mut impl FnMut(&Frame)) -> Event {
        self.counters.frames_rx = self.counters.frames_rx.saturating_add(1);
        let msg = match self.reasm.push(frame, now_us) {
            Ok(Some(m)) => m,
            // A fragment, or a rejected frame (already counted by the reassembler).
            Ok(None) | Err(_) => return Event::None,
        };
        match msg {
            Message::JointState(s) => {
                let i = match s.arm {
                    Arm::Remote => 0,
                    Arm::Input => 1,
                };
                let t = tick16(s.tick);
                if !self.state_is_fresh(i, t) {
                    self.counters.states_stale = self.counters.states_stale.saturating_add(1);
                    return Event::None;
                }
                if let Some(last) = self.last_state_tick.get_mut(i) {
                    *last = Some(t);
                }
                let ok = s.flags & messages::joint_flags::VALID != 0
                    && s.flags & messages::joint_flags::FAULT == 0;
                if !ok {
                    self.counters.states_faulty = self.counters.states_faulty.saturating_add(1);
                    if let (Some(h), Some(p)) =
                        (self.drive_fault_hold.get_mut(i), self.pending.get_mut(i))
                    {
                        *h = DRIVE_FAULT_HOLD_TICKS;
                        *p = None;
                    }
                    return Event::None;
                }
                if let Some(p) = self.pending.get_mut(i) {
                    *p = Some((s.tick, JointState { q: s.q, dq: s.dq }));
                }
                // In co-manipulation (seed 001) there is no input device: the remote arm's
                // state alone completes a tick (`Config::comanipulation`).
                let comanipulation = self.controller.config().comanipulation;
                match self.pending {
                    [Some((a, _)), Some((b, _))] if a == b => Event::StatesComplete { tick: a },
                    [Some((a, _)), _] if comanipulation && i == 0 => {
                        Event::StatesComplete { tick: a }
                    }
                    _ => Event::None,
                }
            }
            Message::Sync(s) => {
                // Lockstep: the simulator's tick is the node's (a restarted node joins the
                // run at the simulator's tick, not at 0). A SYNC that goes back is a new run
                // (the next trial starts again at tick 1): the states of the old run say
                // nothing about freshness in the new one.
                // A SYNC a little behind (duplicated, reordered, delayed) is stale and
                // dropped: taking it would move the clock back and forget which states were
                // used.
                let reference = self.sync_tick.unwrap_or(self.tick);
                let d = tick16_delta(tick16(s.tick), tick16(reference));
                // A node that has not ticked yet takes any SYNC (a restarted firmware joins
                // the run wherever it is).
                let started = self.sync_tick.is_some() || self.tick != 0;
                if started && d <= 0 && d > -NEW_RUN_TICKS {
                    self.counters.syncs_stale = self.counters.syncs_stale.saturating_add(1);
                    return Event::None;
                }
                if d <= 0 {
                    self.last_state_tick = [None; 2];
                    self.pending = [None, None];
                }
                self.sync_tick = Some(s.tick);
                Event::Sync {
                    tick: s.tick,
                    time_us: s.time_us,
                }
            }
            Message::Status(st) => {
                if st.node == NodeRole::Controller {
                    // Another controller on this bus: not a heartbeat this node consumes.
                    self.counters.ignored = self.counters.ignored.saturating_add(1);
                } else if let Some(seen) = self.heartbeat_seen.get_mut(usize::from(st.node.index()))
                {
                    *seen = Some(now_us);
                }
                Event::None
            }
            Message::VisionExpert(e) => {
                if self.staged_stamp != Some(e.stamp_us) {
                    if !self.staged.is_empty() {
                        self.counters.vision_frames_dropped =
                            self.counters.vision_frames_dropped.saturating_add(1);
                    }
                    self.staged.clear();
                    self.staged_stamp = Some(e.stamp_us);
                }
                if self.staged.push(e).is_err() {
                    // More experts than capacity in one camera frame: the frame cannot be
                    // applied whole; FrameEnd will see the count mismatch and drop it.
                    self.staged_stamp = None;
                }
                Event::None
            }
            Message::VisionFrameEnd(end) => {
                let complete = self.staged_stamp == Some(end.stamp_us)
                    && self.staged.len() == usize::from(end.count)
                    && self
                        .staged
                        .iter()
                        .enumerate()
                        .all(|(i, e)| usize::from(e.seq) == i);
                let room = VISION_QUEUE - self.queue.len() >= self.staged.len();
                let fresh = self.frame_is_fresh(end.stamp_us, now_us);
                if complete && !fresh {
                    self.counters.vision_frames_stale =
                        self.counters.vision_frames_stale.saturating_add(1);
                } else if complete && room {
                    self.last_frame_stamp = Some(end.stamp_us);
                    self.last_frame_at = Some(now_us);
                    for e in &self.staged {
                        let _ = self.queue.push(VisionInput::Upsert {
                            id: e.id,
                            mean: e.mean,
                            cov_upper: e.cov_upper,
                        });
                    }
                    self.counters.vision_frames = self.counters.vision_frames.saturating_add(1);
                } else if end.count > 0 || !self.staged.is_empty() {
                    self.counters.vision_frames_dropped =
                        self.counters.vision_frames_dropped.saturating_add(1);
                }
                self.staged.clear();
                self.staged_stamp = None;
                Event::None
            }
            Message::VisionRemove(r) => {
                if self.last_frame_stamp.is_some_and(|last| r.stamp_us < last) {
                    self.counters.vision_frames_stale =
                        self.counters.vision_frames_stale.saturating_add(1);
                } else {
                    let _ = self.queue.push(VisionInput::Remove { id: r.id });
                }
                Event::None
            }
            Message::VisionClear(c) => {
                if self.last_frame_stamp.is_some_and(|last| c.stamp_us < last) {
                    self.counters.vision_frames_stale =
                        self.counters.vision_frames_stale.saturating_add(1);
                } else {
                    self.queue.clear();
                    let _ = self.queue.push(VisionInput::Clear);
                }
                Event::None
            }
            Message::TableBegin(b) => {
                self.expire_upload(now_us);
                let busy = self
                    .upload
                    .pending_begin()
                    .is_some_and(|p| (p.kind, p.version) != (b.kind, b.version));
                if busy {
                    self.counters.uploads_busy = self.counters.uploads_busy.saturating_add(1);
                    let n = TableNack {
                        version: b.version,
                        reason: NackReason::Busy,
                    };
                    self.counters.uploads_rejected =
                        self.counters.uploads_rejected.saturating_add(1);
                    self.send(&Message::TableNack(n), out);
                    return Event::None;
                }
                self.upload_activity = now_us;
                match self.upload.begin(&b) {
                    Ok(()) => self.upload_kind = Some(b.kind),
                    Err(n) => self.nack(n, out),
                }
                Event::None
            }
            Message::TableChunk(c) => {
                self.expire_upload(now_us);
                self.upload_activity = now_us;
                if let Err(n) = self.upload.chunk(&c) {
                    self.nack(n, out);
                }
                Event::None
            }
            Message::TableCommit(c) => {
                self.expire_upload(now_us);
                self.upload_activity = now_us;
                self.commit(&c, out);
                Event::None
            }
            Message::FreshnessSync(_) => {
                // The verifier accepted it only for this boot and epoch and has started the
                // next epoch; announce it at once so the senders can sign again.
                self.announce(out);
                Event::None
            }
            _ => {
                self.counters.ignored = self.counters.ignored.saturating_add(1);
                Event::None
            }
        }
    }

    fn nack(&mut self, n: TableNack, out: &mut impl FnMut(&Frame)) {
        self.counters.uploads_rejected = self.counters.uploads_rejected.saturating_add(1);
        self.send(&Message::TableNack(n), out);
    }

    fn slot(kind: TableKind) -> usize {
        match kind {
            TableKind::Config => 0,
            TableKind::Trajectory => 1,
            TableKind::Guide(i) => 2 + usize::from(i),
        }
    }

    fn commit(&mut self, c: &messages::TableCommit, out: &mut impl FnMut(&Frame)) {
        let crc = self.upload.pending_begin().map_or(0, |b| b.crc32);
        let (ack, bytes) = match self.upload.commit(c) {
            Ok(x) => x,
            Err(n) => return self.nack(n, out),
        };
        let version = ack.version;
        let slot = Self::slot(ack.kind);
        match self.installed.get(slot).copied().flatten() {
            // The same table again (its ack was lost): acknowledge, do not swap twice.
            Some(i) if i.version == version && i.crc == crc => {
                self.send(&Message::TableAck(ack), out);
                return;
            }
            Some(i) if version <= i.version => {
                return self.nack(
                    TableNack {
                        version,
                        reason: NackReason::StaleVersion,
                    },
                    out,
                );
            }
            _ => {}
        }
        let result = match ack.kind {
            TableKind::Trajectory => {
                self.samples.clear();
                let rows = |s: &table::TrajectorySample| (s.t, s.mean, unpack6(&s.cov_upper));
                // Validated first, then rebuilt where it lives: a rejected table leaves the
                // one in use untouched, and no second table passes through the stack.
                match table::decode_table(bytes, &mut self.samples) {
                    Ok(()) => TrajectoryTable::check(self.samples.iter().map(rows))
                        .and_then(|()| {
                            self.controller
                                .load_table(version, self.samples.iter().map(rows))
                        })
                        .map_err(|_| NackReason::DecodeFailed),
                    Err(_) => Err(NackReason::DecodeFailed),
                }
            }
            TableKind::Config => {
                let r = match table::decode_config(bytes) {
                    Ok(cfg) => match self.controller.set_config(cfg) {
                        Ok(()) => {
                            self.config_version = version;
                            self.configured = true;
                            Ok(())
                        }
                        Err(crate::config::ConfigError::OutsideEnvelope(_)) => {
                            Err(NackReason::OutsideEnvelope)
                        }
                        Err(_) => Err(NackReason::DecodeFailed),
                    },
                    Err(_) => Err(NackReason::DecodeFailed),
                };
                self.config_rejected = r.is_err();
                if r.is_err() {
                    self.counters.configs_rejected =
                        self.counters.configs_rejected.saturating_add(1);
                }
                r
            }
            TableKind::Guide(i) => commit_guide(
                &mut self.controller,
                &mut self.guide_samples,
                usize::from(i),
                version,
                bytes,
            ),
        };
        match result {
            Ok(()) => {
                if let Some(i) = self.installed.get_mut(slot) {
                    *i = Some(Installed { version, crc });
                }
                self.counters.uploads_ok = self.counters.uploads_ok.saturating_add(1);
                self.send(&Message::TableAck(ack), out);
            }
            Err(reason) => self.nack(TableNack { version, reason }, out),
        }
    }

    /// Runs one control tick at `now_us` with the joint states and vision updates received
    /// since the last one, and sends its frames through `out`.
    pub fn tick(&mut self, now_us: u64, out: &mut impl FnMut(&Frame)) -> &Outputs {
        self.tick = match self.sync_tick.take() {
            Some(t) => t,
            None => self.tick.wrapping_add(1),
        };
        // The loop's own period: a tick later than the stall bound after the previous one
        // means the loop (or its clock source) stalled.
        let bound = self
            .controller
            .config()
            .stall_bound
            .min(self.controller.envelope().max_stall_bound);
        if let Some(prev) = self.last_tick_us
            && now_us.saturating_sub(prev) > (bound * 1e6) as u64
        {
            self.counters.stalls = self.counters.stalls.saturating_add(1);
            self.stall_hold = FAULT_HOLD_TICKS;
        }
        self.last_tick_us = Some(now_us);
        self.expire_upload(now_us);
        self.watch_heartbeats(now_us);
        let hold = self.hold_reasons();
        let take = |p: &mut Option<(u32, JointState)>| p.take().map(|(_, s)| s);
        let remote = take(&mut self.pending[0]);
        let input = take(&mut self.pending[1]);
        let outputs = self.controller.step(
            now_us,
            &Inputs {
                remote,
                input,
                vision: &self.queue,
                hold,
            },
        );
        self.queue.clear();
        // The holds count this tick: a fault seen now holds the safe state for this tick
        // and the next HOLD − 1.
        self.stall_hold = self.stall_hold.saturating_sub(1);
        for h in self.drive_fault_hold.iter_mut() {
            *h = h.saturating_sub(1);
        }
        if !self.bus_faulty {
            self.bus_fault_hold = self.bus_fault_hold.saturating_sub(1);
        }
        let tflags =
            if outputs.status.mode == Mode::Safe {
                messages::torque_flags::SAFE_STOP
            } else {
                messages::torque_flags::ENABLE
            } | if outputs.status.flags & (flags::TORQUE_CLAMPED | flags::RATE_LIMITED) != 0 {
                messages::torque_flags::SATURATED
            } else {
                0
            };
        for (arm, tau) in [
            (Arm::Remote, outputs.tau_remote),
            (Arm::Input, outputs.tau_input),
        ] {
            let m = Message::TorqueCommand(messages::TorqueCommand {
                arm,
                tick: tick16(self.tick),
                tau,
                flags: tflags,
            });
            self.send(&m, out);
        }
        if self.tick.is_multiple_of(self.status_divider) || self.announce {
            self.announce = false;
            let status = self.status(&outputs);
            self.send(&Message::Status(status), out);
            let tel = self.telemetry(&outputs);
            self.send(&Message::Telemetry(tel), out);
            if let Some(g) = self.guide_telemetry(&outputs) {
                self.send(&Message::GuideTelemetry(g), out);
            }
        }
        if let Some(t) = self.loop_timing() {
            self.send(&Message::LoopTiming(t), out);
        }
        self.last = outputs;
        &self.last
    }

    /// Heartbeat consumer: a node heard once is watched; its bit is set while it has been
    /// silent for longer than [`HEARTBEAT_TIMEOUT_US`].
    fn watch_heartbeats(&mut self, now_us: u64) {
        let mut lost = 0u8;
        for (n, seen) in self.heartbeat_seen.iter().enumerate() {
            if let Some(t) = seen
                && now_us.saturating_sub(*t) > HEARTBEAT_TIMEOUT_US
            {
                lost |= 1 << n;
            }
        }
        let newly = lost & !self.heartbeat_lost;
        self.counters.heartbeats_lost = self
            .counters
            .heartbeats_lost
            .saturating_add(newly.count_ones());
        self.heartbeat_lost = lost;
    }

    /// True when the vision fixture is on and no fresh camera frame has been applied within
    /// `expert_max_age`.
    fn vision_stale(&self) -> bool {
        let cfg = self.controller.config();
        let max_age_us = (cfg
            .expert_max_age
            .min(self.controller.envelope().max_expert_age)
            * 1e6) as u64;
        cfg.enable.vision
            && self
                .last_frame_at
                .is_none_or(|t| self.last_tick_us.unwrap_or(t).saturating_sub(t) > max_age_us)
    }

    fn status(&self, o: &Outputs) -> messages::Status {
        let mut f = 0u16;
        let reasons = self.hold_reasons() | o.status.safe_reasons;
        if o.status.safe_reasons & safe_reasons::JOINT_TIMEOUT != 0 {
            f |= status_flags::JOINT_STATE_TIMEOUT;
        }
        if !self.is_configured() {
            f |= status_flags::NOT_CONFIGURED;
        }
        if o.status.mode == Mode::Safe {
            f |= status_flags::SAFE_STATE;
        }
        if o.status.flags & flags::TANK_LOW != 0 {
            f |= status_flags::TANK_LOW;
        }
        if self.vision_stale() {
            f |= status_flags::VISION_STALE;
        }
        if self.config_rejected {
            f |= status_flags::CONFIG_REJECTED;
        }
        if self.counters.overruns > 0 {
            f |= status_flags::OVERRUN;
        }
        if self.controller.table().is_some() {
            f |= status_flags::TRAJECTORY_LOADED;
        }
        if self.controller.guides().loaded_mask() != 0 {
            f |= status_flags::GUIDES_LOADED;
        }
        let errors = self.reasm.counters().errors();
        if errors > 0 {
            f |= status_flags::BUS_ERRORS;
        }
        let verifier = self.reasm.verifier();
        if !verifier.is_keyed() {
            f |= status_flags::NO_KEY;
        }
        messages::Status {
            node: NodeRole::Controller,
            tick: self.tick,
            state: match o.status.mode {
                Mode::Running => NodeState::Ok,
                Mode::Safe => NodeState::SafeState,
            },
            flags: f,
            frames_rx: self.counters.frames_rx,
            frames_tx: self.counters.frames_tx,
            errors,
            config_version: self.config_version,
            boot: self.boot,
            safe_reasons: if o.status.mode == Mode::Safe {
                reasons
            } else {
                0
            },
            heartbeat_lost: self.heartbeat_lost,
            epoch: verifier.freshness().epoch,
            key_check: verifier.key_check(),
        }
    }

    /// The guide telemetry of the tick, `None` when no guide slot is occupied.
    fn guide_telemetry(&self, o: &Outputs) -> Option<messages::GuideTelemetry> {
        let lib = self.controller.guides();
        let present = (0..MAX_GUIDES)
            .filter(|&i| lib.table(i).is_some())
            .fold(0u8, |m, i| m | (1 << i));
        if present == 0 {
            return None;
        }
        let mut g = messages::GuideTelemetry {
            tick: self.tick,
            present,
            weights: [0; MAX_GUIDES],
            phases: [0; MAX_GUIDES],
        };
        for i in (0..MAX_GUIDES).filter(|&i| present & (1 << i) != 0) {
            if let (Some(w), Some(s), Some(&tw), Some(&ts)) = (
                g.weights.get_mut(i),
                g.phases.get_mut(i),
                o.telemetry.guide_weights.get(i),
                o.telemetry.guide_phase.get(i),
            ) {
                *w = messages::unit_to_u16(tw);
                *s = messages::unit_to_u16(ts);
            }
        }
        Some(g)
    }

    fn telemetry(&self, o: &Outputs) -> messages::Telemetry {
        let t = &o.telemetry;
        let (mut top, mut top_w, mut init_w) = (u16::MAX, 0.0f32, 0.0f32);
        for &(id, h) in &t.gates {
            if id == INIT_EXPERT_ID {
                init_w = h;
            } else if h > top_w {
                top = id;
                top_w = h;
            }
        }
        let k = &self.controller.config().k_vs;
        let k_sum: f32 = k.iter().sum();
        let assistance = if k_sum > 0.0 {
            (t.k_vs_diag.iter().sum::<f32>() / k_sum).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let mut active = 0u8;
        if o.status.flags & flags::VISION_ACTIVE != 0 {
            active |= fixture_flags::VISION;
        }
        if o.status.flags & flags::TRAJECTORY_ACTIVE != 0 {
            active |= fixture_flags::TRAJECTORY;
        }
        if o.status.flags & flags::GUIDES_ACTIVE != 0 {
            active |= fixture_flags::GUIDES;
        }
        if init_w > 0.0 {
            active |= fixture_flags::INIT_EXPERT;
        }
        messages::Telemetry {
            tick: self.tick,
            wrench: t.w_vf,
            n_experts: self.controller.experts().len() as u8,
            top_expert: top,
            top_weight: top_w,
            init_weight: init_w,
            assistance,
            active,
            overruns: self.counters.overruns.min(u32::from(u16::MAX)) as u16,
            tank: o.status.tank,
        }
    }
}

/// Decodes and validates guide `index`'s table and swaps it in, or removes the guide for
/// a zero-sample table. The guide in use changes only on success.
fn commit_guide(
    controller: &mut Controller,
    samples: &mut table::GuideTable,
    index: usize,
    version: u16,
    bytes: &[u8],
) -> Result<(), NackReason> {
    // `TableReceiver::begin` already nacked indices ≥ MAX_GUIDES; re-checked by the library.
    table::decode_table(bytes, samples).map_err(|_| NackReason::DecodeFailed)?;
    if samples.is_empty() {
        return controller
            .remove_guide(index)
            .map(|_| ())
            .map_err(|_| NackReason::InvalidKind);
    }
    let t = GuideTable::from_samples(version, samples).map_err(|_| NackReason::DecodeFailed)?;
    controller
        .set_guide(index, t)
        .map_err(|_| NackReason::InvalidKind)
}
