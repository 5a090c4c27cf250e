//! The firmware's CAN node (`firmware::node::Node`) driven by an arbitrary sequence of
//! operations: lockstep cycles (SYNC, joint states, maybe a camera frame, the tick), bare
//! ticks, time passing, single messages of every kind the node takes (encoded by the
//! shared encoder, so their CRCs are valid and the node's logic is reached), raw frames,
//! whole table uploads (valid or mutated, with faults), bus health, transmit errors and
//! shutdown.
//!
//! The node starts unconfigured, configured with a compiled-in configuration
//! (`Node::configure`, with a trajectory table in the controller where the configuration
//! needs one), or configured over the bus (configuration, trajectory and guide uploads
//! acknowledged); four presets (vision, multimodal, guides in co-manipulation, no fixture).
//! How a node is built and how a message becomes frames lives in [`rig`] alone: the node has
//! a key, and the bus's other nodes sign the authenticated kinds with it for the freshness
//! the node announces (so the fuzzer's messages reach the node's logic); raw frames of the
//! fuzzer carry whatever trailer it makes up, which the MAC rejects.
//!
//! Oracles:
//! - every frame the node sends decodes with the shared decoder (`Reassembler`), and every
//!   tick sends both torque commands, a Status and a Telemetry frame (status divider 1);
//! - every tick's outputs (`last_outputs()` and the decoded torque commands) are finite and
//!   inside `Envelope::COMPILED`: each joint torque within the envelope's ceiling and the
//!   configuration's limit, the fixture wrench within the force and moment ceilings, each
//!   arm's commanded wrench within the end-effector ceilings; the decoded torques are the
//!   outputs to the wire's 0.01 N·m; the first tick commands zero torque and, while the
//!   configuration stays, torques move by at most the rate limit times the period;
//! - an unconfigured node is in its safe state: `SAFE_STOP`, no fixture wrench, Status
//!   `NOT_CONFIGURED`; after `shutdown` every tick is safe;
//! - no half-applied table: the configuration (value and `config_version`), the trajectory
//!   table, the guides and whether the node is configured change only in an operation in
//!   which the node sent a `TableAck` for that table, and every `TableAck` names the version
//!   now in force (a guide slot that finishes fading out after a removal is the one change a
//!   tick makes on its own).
#![no_main]

use firmware::controller::Mode;
use firmware::node::Node;
use firmware::{Config, Outputs};
use libfuzzer_sys::fuzz_target;
use shared::bus::BusHealth;
use shared::frame::{FD_LENGTHS, Frame};
use shared::wire::codec::{Encoder, Reassembler};
use shared::wire::messages::{
    self, Message, NodeState, Sync, TableAck, TableBegin, TableChunk, TableCommit, TableKind,
    VisionClear, VisionFrameEnd, VisionRemove, status_flags, torque_flags,
};
use shared::wire::secoc::{Key, Signer};
use shared::wire::{Arm, NodeRole, table};
use shared_fuzz::common::config_bytes;
use shared_fuzz::inputs::node::{Expert, Fault, Input, Msg, Op, Setup};

/// Building the node and turning messages into frames: the one place to change when the
/// node takes a key and some frames carry an authentication trailer.
mod rig {
    use super::*;
    use firmware::Controller;
    use firmware::trajectory::TrajectoryTable;
    use shared::kinematics::ArmModel;
    use shared_fuzz::inputs::node::{encode_samples, guide_samples, trajectory_samples};

    fn trajectory_table(version: u16) -> TrajectoryTable {
        TrajectoryTable::from_samples(
            version,
            trajectory_samples(0.0)
                .iter()
                .map(|s| (s.t, s.mean, shared::wire::cov::unpack6(&s.cov_upper))),
        )
        .expect("the test table is valid")
    }

    /// The key of the node and of the bus's other nodes.
    pub fn key() -> Key {
        Key::new([0x2A; 16]).expect("not all 0xFF")
    }

    /// The node of `setup`, at time 0, and the encoder the bus's other nodes use.
    pub fn build(setup: Setup) -> (Box<Node>, Encoder<Signer>) {
        let m = ArmModel::lwr4();
        let key = key();
        let mut enc = Encoder::with_signer(Signer::new(&key));
        let node = match setup {
            Setup::Unconfigured => Node::with_boot(
                Controller::new(Config::default(), m, m).expect("defaults"),
                1,
                7,
                Some(&key),
            ),
            Setup::Compiled(p) => {
                let cfg = p.config();
                let mut c = Controller::new(cfg, m, m).expect("presets validate");
                c.set_table(trajectory_table(0));
                let mut n = Node::with_boot(c, 1, 7, Some(&key));
                n.configure(cfg).expect("presets are inside the envelope");
                n
            }
            Setup::Uploaded(p) => {
                let c = Controller::new(Config::default(), m, m).expect("defaults");
                let mut n = Node::with_boot(c, 1, 7, Some(&key));
                let cfg = p.config();
                let mut uploads = vec![(TableKind::Config, config_bytes(&cfg))];
                if cfg.enable.trajectory {
                    uploads.push((
                        TableKind::Trajectory,
                        encode_samples(&trajectory_samples(0.0)),
                    ));
                }
                if cfg.enable.guides {
                    uploads.push((TableKind::Guide(0), encode_samples(&guide_samples(0.0))));
                }
                let mut rx = Reassembler::<4>::default();
                for (kind, bytes) in uploads {
                    let mut acked = false;
                    for msg in table::upload(kind, 1, &bytes).expect("a small table") {
                        for f in frames(&mut enc, &n, &msg) {
                            n.receive(&f, 0, &mut |o: &Frame| {
                                if let Ok(Some(Message::TableAck(_))) = rx.push(o, 0) {
                                    acked = true;
                                }
                            });
                        }
                    }
                    assert!(acked, "setup upload of {kind:?} not acknowledged");
                }
                assert!(n.is_configured());
                n
            }
        };
        (Box::new(node), enc)
    }

    /// The frames of `msg` as its sender puts them on the bus. A joint state with a
    /// non-finite value (which the encoder refuses) is written with a valid CRC by hand, as
    /// a faulty drive would send it.
    pub fn frames(enc: &mut Encoder<Signer>, node: &Node, msg: &Message) -> Vec<Frame> {
        let mut out = Vec::new();
        // The senders follow the freshness (boot, epoch) the node announces.
        enc.signer_mut().observe(node.freshness());
        if enc.encode(msg, &mut |f: Frame| out.push(f)).is_err()
            && let Message::JointState(s) = msg
        {
            let id = shared::wire::MessageKind::JointState(s.arm).id();
            let mut b = Vec::with_capacity(64);
            b.extend_from_slice(&s.tick.to_le_bytes());
            b.extend_from_slice(&[s.arm.index(), s.flags]);
            for x in s.q.iter().chain(s.dq.iter()) {
                b.extend_from_slice(&x.to_le_bytes());
            }
            let crc = shared::wire::e2e_crc16(id, &b);
            b.extend_from_slice(&crc.to_le_bytes());
            out.push(Frame::fd(u32::from(id), &b).expect("64 bytes"));
        }
        out
    }
}

/// What may change only with a `TableAck`.
#[derive(Debug, Clone, PartialEq)]
struct Snapshot {
    config_version: u16,
    config: Config,
    configured: bool,
    /// Version and every `t`, mean and covariance, bitwise.
    trajectory: Option<(u16, Vec<u32>)>,
    /// Version and "loaded" (not being removed) per slot.
    guides: [Option<(u16, bool)>; 8],
}

impl Snapshot {
    fn of(n: &Node) -> Self {
        let c = n.controller();
        Snapshot {
            config_version: n.config_version(),
            config: *c.config(),
            configured: n.is_configured(),
            trajectory: c.table().map(|t| {
                let bits = t
                    .samples()
                    .iter()
                    .flat_map(|s| {
                        let mut v = vec![s.t.to_bits()];
                        v.extend(s.gaussian.mean().to_array().map(f32::to_bits));
                        v.extend(s.gaussian.cov().iter().map(|c| c.to_bits()));
                        v
                    })
                    .collect();
                (t.version(), bits)
            }),
            guides: core::array::from_fn(|i| {
                c.guides()
                    .table(i)
                    .map(|t| (t.version(), c.guides().is_loaded(i)))
            }),
        }
    }
}

/// The harness: the node, the bus's other end, the clock and the oracles' memory.
struct Bench {
    node: Box<Node>,
    enc: Encoder<Signer>,
    rx: Reassembler<4>,
    now: u64,
    /// The simulator's tick (the next SYNC).
    k: u32,
    /// Messages the node sent during the current operation.
    got: Vec<Message>,
    /// Torques, time and configuration of the last tick.
    prev: Option<([f32; 7], [f32; 7], u64, Config)>,
    shut_down: bool,
}

const TOL: f32 = 1e-4;

fn norm3(v: &[f32]) -> f32 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

impl Bench {
    fn collect(rx: &mut Reassembler<4>, got: &mut Vec<Message>, f: &Frame) {
        match rx.push(f, 0) {
            Ok(Some(m)) => got.push(m),
            Ok(None) => {}
            Err(e) => panic!("the node sent a frame the decoder rejects ({e:?}): {f:?}"),
        }
    }

    fn deliver_frame(&mut self, f: &Frame) {
        let (rx, got) = (&mut self.rx, &mut self.got);
        self.node
            .receive(f, self.now, &mut |o: &Frame| Self::collect(rx, got, o));
    }

    fn deliver(&mut self, msg: &Message) {
        for f in rig::frames(&mut self.enc, &self.node, msg) {
            self.deliver_frame(&f);
        }
    }

    fn stamp(&self, off: i32) -> u64 {
        self.now.saturating_add_signed(i64::from(off))
    }

    fn msg(&mut self, m: &Msg) {
        let msg = match m {
            Msg::Sync { tick_off, time_off } => Message::Sync(Sync {
                tick: self.k.wrapping_add_signed(i32::from(*tick_off)),
                time_us: self.stamp(*time_off),
            }),
            Msg::Joint { input, state } => {
                state.message(if *input { Arm::Input } else { Arm::Remote }, self.k)
            }
            Msg::Expert { expert, stamp_off } => expert.message(self.stamp(*stamp_off)),
            Msg::FrameEnd { count, stamp_off } => Message::VisionFrameEnd(VisionFrameEnd {
                count: *count,
                stamp_us: self.stamp(*stamp_off),
            }),
            Msg::Remove { id, stamp_off } => Message::VisionRemove(VisionRemove {
                id: *id,
                stamp_us: self.stamp(*stamp_off),
            }),
            Msg::Clear { stamp_off } => Message::VisionClear(VisionClear {
                stamp_us: self.stamp(*stamp_off),
            }),
            Msg::Heartbeat {
                node,
                state,
                flags,
                boot,
            } => Message::Status(messages::Status {
                node: NodeRole::from_index(node % 5).unwrap_or(NodeRole::Host),
                tick: self.k,
                state: NodeState::from_u8(state % 5).unwrap_or(NodeState::Ok),
                flags: *flags,
                frames_rx: 0,
                frames_tx: 0,
                errors: 0,
                config_version: 0,
                boot: *boot,
                safe_reasons: 0,
                heartbeat_lost: 0,
                epoch: 0,
                key_check: 0,
            }),
            Msg::Begin {
                kind,
                version,
                total_len,
                crc32,
            } => Message::TableBegin(TableBegin {
                kind: kind.get(),
                version: *version,
                total_len: u32::from(*total_len),
                crc32: *crc32,
            }),
            Msg::Chunk {
                version,
                seq,
                bytes,
            } => Message::TableChunk(TableChunk {
                version: *version,
                seq: *seq,
                bytes: heapless::Vec::from_slice(&bytes[..bytes.len().min(messages::TABLE_CHUNK_LEN)])
                    .expect("cut to a chunk"),
            }),
            Msg::Commit { version } => Message::TableCommit(TableCommit { version: *version }),
        };
        self.deliver(&msg);
    }

    fn upload(&mut self, kind: TableKind, version: u16, bytes: &[u8], faults: &[Fault]) {
        let Ok(msgs) = table::upload(kind, version, bytes) else {
            return;
        };
        let mut msgs: Vec<(u64, Message)> = msgs.map(|m| (0, m)).collect();
        for f in faults.iter().take(8) {
            let n = msgs.len();
            match *f {
                Fault::Drop(i) => {
                    msgs.remove(usize::from(i) % n);
                }
                Fault::Duplicate(i) => {
                    let m = msgs[usize::from(i) % n].clone();
                    msgs.insert(usize::from(i) % n, m);
                }
                Fault::Swap(i) => {
                    let i = usize::from(i) % n;
                    msgs.swap(i, (i + 1) % n);
                }
                Fault::Delay(i, ms) => msgs[usize::from(i) % n].0 += u64::from(ms) * 1000,
            }
            if msgs.is_empty() {
                return;
            }
        }
        for (delay, m) in msgs {
            self.now += delay;
            self.deliver(&m);
        }
    }

    /// One tick at the current time, with the per-tick oracles.
    fn tick(&mut self) {
        let start = self.got.len();
        let (rx, got) = (&mut self.rx, &mut self.got);
        let out: Outputs = self
            .node
            .tick(self.now, &mut |o: &Frame| Self::collect(rx, got, o))
            .clone();
        assert_eq!(
            self.node.last_outputs().tau_remote,
            out.tau_remote,
            "last_outputs is not the tick's"
        );
        let cfg = *self.node.controller().config();
        let env = *self.node.controller().envelope();
        let configured = self.node.is_configured();

        // Outputs finite and inside the envelope.
        let t = &out.telemetry;
        let all: Vec<f32> = out
            .tau_remote
            .iter()
            .chain(&out.tau_input)
            .chain(&t.w_vf)
            .chain(&t.w_remote)
            .chain(&t.w_input)
            .chain(&t.w_guides)
            .chain(&t.guide_weights)
            .chain(&t.guide_phase)
            .chain(&[out.status.ramp, out.status.tank])
            .copied()
            .collect();
        assert!(
            all.iter().all(|x| x.is_finite()),
            "non-finite output: {out:?}"
        );
        for tau in [&out.tau_remote, &out.tau_input] {
            for (i, (t, (e, c))) in tau
                .iter()
                .zip(env.max_torque.iter().zip(&cfg.max_torque))
                .enumerate()
            {
                let lim = e.min(*c);
                assert!(t.abs() <= lim + TOL, "joint {i}: {t} over {lim}");
            }
        }
        let within = |v: f32, max: f32| v <= max * (1.0 + TOL) + TOL;
        assert!(
            within(norm3(&t.w_vf[..3]), env.max_vf_force),
            "w_vf {:?}",
            t.w_vf
        );
        assert!(
            within(norm3(&t.w_vf[3..]), env.max_vf_moment),
            "w_vf {:?}",
            t.w_vf
        );
        for w in [&t.w_remote, &t.w_input] {
            assert!(
                within(norm3(&w[..3]), env.max_ee_force.min(cfg.max_ee_force)),
                "{w:?}"
            );
            assert!(
                within(norm3(&w[3..]), env.max_ee_moment.min(cfg.max_ee_moment)),
                "{w:?}"
            );
        }
        // Torque steps.
        match &self.prev {
            None => assert!(
                out.tau_remote == [0.0; 7] && out.tau_input == [0.0; 7],
                "the first tick commands torque: {out:?}"
            ),
            Some((r, i, at, c)) if *c == cfg => {
                let dt =
                    ((self.now.saturating_sub(*at)) as f32 * 1e-6).clamp(0.0, 4.0 * cfg.period);
                let step = cfg.max_torque_rate.min(env.max_torque_rate) * dt;
                for (now, before) in [(&out.tau_remote, r), (&out.tau_input, i)] {
                    for (j, (a, b)) in now.iter().zip(before.iter()).enumerate() {
                        let d = (a - b).abs();
                        assert!(
                            d <= step * (1.0 + TOL) + 1e-3,
                            "joint {j} stepped {d} > {step}"
                        );
                    }
                }
            }
            Some(_) => {}
        }
        self.prev = Some((out.tau_remote, out.tau_input, self.now, cfg));
        // Safe until configured, and after shutdown.
        let safe = out.status.mode == Mode::Safe;
        if !configured || self.shut_down {
            assert!(safe, "running while unconfigured or shut down");
            assert_eq!(t.w_vf, [0.0; 6], "a fixture wrench in the safe state");
        }
        // The tick's frames.
        let sent = &self.got[start..];
        let cmds: Vec<&messages::TorqueCommand> = sent
            .iter()
            .filter_map(|m| match m {
                Message::TorqueCommand(c) => Some(c),
                _ => None,
            })
            .collect();
        assert_eq!(cmds.len(), 2, "torque commands of a tick: {sent:?}");
        let status = sent
            .iter()
            .find_map(|m| match m {
                Message::Status(s) => Some(*s),
                _ => None,
            })
            .expect("a Status every tick");
        assert!(
            sent.iter().any(|m| matches!(m, Message::Telemetry(_))),
            "no Telemetry this tick (a non-finite value?): {out:?}"
        );
        assert_eq!(status.node, NodeRole::Controller);
        assert_eq!(status.config_version, self.node.config_version());
        assert_eq!(
            status.flags & status_flags::NOT_CONFIGURED != 0,
            !configured
        );
        for (c, arm) in cmds.iter().zip([Arm::Remote, Arm::Input]) {
            assert_eq!(c.arm, arm);
            assert_eq!(c.tick, messages::tick16(status.tick));
            assert_eq!(c.flags & torque_flags::SAFE_STOP != 0, safe);
            assert_eq!(c.flags & torque_flags::ENABLE != 0, !safe);
            let tau = if arm == Arm::Remote {
                &out.tau_remote
            } else {
                &out.tau_input
            };
            for ((w, t), e) in c.tau.iter().zip(tau.iter()).zip(&env.max_torque) {
                assert!(w.is_finite());
                assert!(
                    (w - t).abs() <= 0.005 + 1e-5,
                    "wire torque {c:?} vs {tau:?}"
                );
                assert!(w.abs() <= e + 0.005 + TOL);
            }
        }
    }

    fn op(&mut self, op: &Op) {
        match op {
            Op::Cycle {
                dt,
                remote,
                input,
                camera,
            } => {
                self.now += dt.get();
                self.k = self.k.wrapping_add(1);
                self.deliver(&Message::Sync(Sync {
                    tick: self.k,
                    time_us: self.now,
                }));
                for (arm, s) in [(Arm::Remote, remote), (Arm::Input, input)] {
                    if let Some(s) = s {
                        self.deliver(&s.message(arm, self.k));
                    }
                }
                if !camera.is_empty() {
                    let n = camera.len().min(20);
                    for (i, e) in camera.iter().take(n).enumerate() {
                        let e = Expert {
                            seq: i as u8,
                            ..e.clone()
                        };
                        self.deliver(&e.message(self.now));
                    }
                    self.deliver(&Message::VisionFrameEnd(VisionFrameEnd {
                        count: n as u8,
                        stamp_us: self.now,
                    }));
                }
                self.tick();
            }
            Op::Tick { dt } => {
                self.now += dt.get();
                self.tick();
            }
            Op::Advance { ms } => self.now += u64::from(*ms) * 1000,
            Op::Msg(m) => self.msg(m),
            Op::Frame { id, fd, brs, data } => {
                let want = if *fd {
                    FD_LENGTHS
                        .iter()
                        .copied()
                        .filter(|&l| l <= data.len())
                        .max()
                        .unwrap_or(0)
                } else {
                    data.len().min(8)
                };
                if let Ok(f) = Frame::new(u32::from(*id & 0x7FF), false, *fd, *brs, &data[..want]) {
                    self.deliver_frame(&f);
                }
            }
            Op::Upload {
                kind,
                version,
                payload,
                faults,
            } => self.upload(kind.get(), *version, &payload.bytes(), faults),
            Op::Health(h) => self.node.set_bus_health(match h % 5 {
                0 => BusHealth::Active,
                1 => BusHealth::Warning,
                2 => BusHealth::Passive,
                3 => BusHealth::BusOff,
                _ => BusHealth::Down,
            }),
            Op::TxError => self.node.note_tx_error(),
            Op::Overrun => self.node.note_overrun(),
            Op::Shutdown => {
                let (rx, got) = (&mut self.rx, &mut self.got);
                self.node
                    .shutdown(self.now, &mut |o: &Frame| Self::collect(rx, got, o));
                self.shut_down = true;
                let n = self
                    .got
                    .iter()
                    .filter(|m| matches!(m, Message::TorqueCommand(c) if c.flags & torque_flags::SAFE_STOP != 0 && c.tau == [0.0; 7]))
                    .count();
                assert_eq!(n, 2, "shutdown sends two zero SAFE_STOP commands");
            }
        }
    }
}

/// No half-applied table: every change of what an upload installs comes with its ack.
fn check_tables(before: &Snapshot, after: &Snapshot, got: &[Message], op: &Op) {
    let ticked = matches!(op, Op::Cycle { .. } | Op::Tick { .. });
    let acks: Vec<TableAck> = got
        .iter()
        .filter_map(|m| match m {
            Message::TableAck(a) => Some(*a),
            _ => None,
        })
        .collect();
    let acked = |kind: TableKind| acks.iter().any(|a| a.kind == kind);
    if before.config_version != after.config_version || before.config != after.config {
        assert!(
            acked(TableKind::Config),
            "configuration changed without an ack in {op:?}"
        );
    }
    if before.trajectory != after.trajectory {
        assert!(
            acked(TableKind::Trajectory),
            "trajectory changed without an ack in {op:?}"
        );
    }
    for i in 0..8 {
        let (b, a) = (before.guides[i], after.guides[i]);
        // A guide being removed (not loaded) vanishes when its fade completes, in a tick.
        let faded = ticked && matches!((b, a), (Some((_, false)), None));
        if b != a && !faded {
            assert!(
                acked(TableKind::Guide(i as u8)),
                "guide {i} changed {b:?} -> {a:?} without an ack in {op:?}"
            );
        }
    }
    if before.configured != after.configured {
        assert!(
            !acks.is_empty(),
            "configured changed without an ack in {op:?}"
        );
    }
    for a in &acks {
        match a.kind {
            TableKind::Config => assert_eq!(after.config_version, a.version),
            TableKind::Trajectory => {
                assert_eq!(after.trajectory.as_ref().map(|t| t.0), Some(a.version))
            }
            TableKind::Guide(i) => {
                let g = after.guides[usize::from(i)];
                assert!(
                    g == Some((a.version, true)) || !matches!(g, Some((_, true))),
                    "ack {a:?} but slot {i} holds {g:?}"
                );
            }
        }
    }
}

fuzz_target!(|input: Input| {
    let (node, enc) = rig::build(input.setup);
    let mut b = Bench {
        node,
        enc,
        rx: Reassembler::default(),
        now: 1000,
        k: 0,
        got: Vec::new(),
        prev: None,
        shut_down: false,
    };
    for op in input.ops.iter().take(400) {
        let before = Snapshot::of(&b.node);
        b.got.clear();
        b.op(op);
        let after = Snapshot::of(&b.node);
        check_tables(&before, &after, &b.got, op);
    }
});
