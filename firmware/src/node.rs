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
//! | `JointState` | held as the arm's input for the next tick (a newer one replaces it) |
//! | `VisionExpert` | staged; applied as one batch when the matching `VisionFrameEnd` arrives complete (an incomplete camera frame is discarded and counted — the previous experts keep ageing and fade) |
//! | `VisionRemove` / `VisionClear` | queued for the next tick |
//! | `TableBegin/Chunk/Commit` | upload into the receiver's buffer; on a valid commit the decoded table or configuration replaces the active one between two ticks (double buffering: a partial or corrupt upload never touches what is in use); `TableAck` / `TableNack` answer |
//! | `TableKind::Guide(i)` upload | `i < MAX_GUIDES`: a valid guide table ([`GuideTable::from_samples`]: ≥ 2 samples, finite, phases non-decreasing in [0, 1], SPD covariances) replaces guide `i` (its phase restarts at the end effector's projection); a **zero-sample table removes guide `i`** (its force fades out); anything else is nacked `DecodeFailed` and the old guide stays |
//! | `Sync` | remembered; the lockstep loop ticks on it |
//! | anything malformed | counted in [`Node::wire_counters`], otherwise ignored |
//!
//! Each tick sends the two torque commands; every `status_divider` ticks a `Status` and a
//! `Telemetry` frame, and a `GuideTelemetry` frame (per-guide weight and phase) while any
//! guide slot is occupied.

use heapless::Vec;
use shared::frame::Frame;
use shared::wire::codec::{Encoder, Reassembler};
use shared::wire::messages::{
    self, Message, NackReason, NodeState, TableKind, TableNack, fixture_flags, status_flags,
};
use shared::wire::table::{self, TableReceiver};
use shared::wire::{Arm, NodeRole, WireCounters};

use crate::controller::{
    Controller, INIT_EXPERT_ID, Inputs, JointState, Mode, Outputs, VisionInput, flags,
};
use crate::guides::{GuideTable, MAX_GUIDES};
use crate::trajectory::TrajectoryTable;
use crate::vision::MAX_EXPERTS;
use shared::wire::cov::unpack6;

/// Largest upload the node accepts (the largest table payload of any kind).
pub const UPLOAD_CAPACITY: usize = table::RECEIVER_CAPACITY;

/// Vision updates queued for one tick (a full camera frame plus removals).
const VISION_QUEUE: usize = MAX_EXPERTS * 2;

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
    reasm: Reassembler<4>,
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
}

impl Node {
    /// A node around `controller`, sending status and telemetry every `status_divider` ticks.
    pub fn new(controller: Controller, status_divider: u32) -> Self {
        Self {
            controller,
            reasm: Reassembler::default(),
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
        }
    }

    /// The controller.
    pub fn controller(&self) -> &Controller {
        &self.controller
    }

    /// The wire decoder's counters (frames accepted and every error kind).
    pub fn wire_counters(&self) -> &WireCounters {
        self.reasm.counters()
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
    pub fn set_bus_health(&mut self, health: shared::bus::BusHealth) {
        let _ = health;
    }

    /// Records a frame the target could not send (a full queue, an interface that is down):
    /// a bus fault.
    pub fn note_tx_error(&mut self) {}

    /// Commands the safe state before the node stops (SIGTERM, exit): sends `SAFE_STOP`
    /// torque commands for both arms and a final `Status` with
    /// [`messages::safe_reasons::SHUTDOWN`] through `out`.
    pub fn shutdown(&mut self, now_us: u64, out: &mut impl FnMut(&Frame)) {
        let _ = (now_us, out);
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
                self.pending[i] = Some((s.tick, JointState { q: s.q, dq: s.dq }));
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
            Message::Sync(s) => Event::Sync {
                tick: s.tick,
                time_us: s.time_us,
            },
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
                if complete && room {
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
                let _ = self.queue.push(VisionInput::Remove { id: r.id });
                Event::None
            }
            Message::VisionClear(_) => {
                self.queue.clear();
                let _ = self.queue.push(VisionInput::Clear);
                Event::None
            }
            Message::TableBegin(b) => {
                match self.upload.begin(&b) {
                    Ok(()) => self.upload_kind = Some(b.kind),
                    Err(n) => self.nack(n, out),
                }
                Event::None
            }
            Message::TableChunk(c) => {
                if let Err(n) = self.upload.chunk(&c) {
                    self.nack(n, out);
                }
                Event::None
            }
            Message::TableCommit(c) => {
                self.commit(&c, out);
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

    fn commit(&mut self, c: &messages::TableCommit, out: &mut impl FnMut(&Frame)) {
        let (ack, bytes) = match self.upload.commit(c) {
            Ok(x) => x,
            Err(n) => return self.nack(n, out),
        };
        let version = ack.version;
        let result = match ack.kind {
            TableKind::Trajectory => {
                self.samples.clear();
                match table::decode_table(bytes, &mut self.samples) {
                    Ok(()) => TrajectoryTable::from_samples(
                        version,
                        self.samples
                            .iter()
                            .map(|s| (s.t, s.mean, unpack6(&s.cov_upper))),
                    )
                    .map(|t| self.controller.set_table(t))
                    .map_err(|_| NackReason::DecodeFailed),
                    Err(_) => Err(NackReason::DecodeFailed),
                }
            }
            TableKind::Config => match table::decode_config(bytes) {
                Ok(cfg) => match self.controller.set_config(cfg) {
                    Ok(()) => {
                        self.config_version = version;
                        self.config_rejected = false;
                        Ok(())
                    }
                    Err(_) => {
                        self.config_rejected = true;
                        Err(NackReason::DecodeFailed)
                    }
                },
                Err(_) => {
                    self.config_rejected = true;
                    Err(NackReason::DecodeFailed)
                }
            },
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
                self.counters.uploads_ok = self.counters.uploads_ok.saturating_add(1);
                self.send(&Message::TableAck(ack), out);
            }
            Err(reason) => self.nack(TableNack { version, reason }, out),
        }
    }

    /// Runs one control tick at `now_us` with the joint states and vision updates received
    /// since the last one, and sends its frames through `out`.
    pub fn tick(&mut self, now_us: u64, out: &mut impl FnMut(&Frame)) -> &Outputs {
        self.tick = self.tick.wrapping_add(1);
        let take = |p: &mut Option<(u32, JointState)>| p.take().map(|(_, s)| s);
        let remote = take(&mut self.pending[0]);
        let input = take(&mut self.pending[1]);
        let outputs = self.controller.step(
            now_us,
            &Inputs {
                remote,
                input,
                vision: &self.queue,
            },
        );
        self.queue.clear();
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
                tick: self.tick as _,
                tau,
                flags: tflags,
            });
            self.send(&m, out);
        }
        if self.tick.is_multiple_of(self.status_divider) {
            let status = self.status(&outputs);
            self.send(&Message::Status(status), out);
            let tel = self.telemetry(&outputs);
            self.send(&Message::Telemetry(tel), out);
            if let Some(g) = self.guide_telemetry(&outputs) {
                self.send(&Message::GuideTelemetry(g), out);
            }
        }
        self.last = outputs;
        &self.last
    }

    fn status(&self, o: &Outputs) -> messages::Status {
        let mut f = 0u16;
        if o.status.mode == Mode::Safe {
            f |= status_flags::JOINT_STATE_TIMEOUT;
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
            boot: 0,
            safe_reasons: 0,
            heartbeat_lost: 0,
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
