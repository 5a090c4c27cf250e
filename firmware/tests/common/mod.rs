//! A node on a test bench: real encoded frames in, the node's frames decoded out, a lockstep
//! clock. Shared by the fail-safe tests, the property test and the in-process soak.
#![allow(dead_code)] // each test binary uses part of it

use firmware::node::Node;
use firmware::{Config, Controller, FixtureEnable, Outputs};
use nalgebra::Matrix6;
use shared::Pose;
use shared::frame::Frame;
use shared::kinematics::ArmModel;
use shared::wire::codec::{Encoder, Reassembler};
use shared::wire::cov::pack6;
use shared::wire::messages::{
    JointState, Message, Sync, TableKind, VisionExpert, VisionFrameEnd, joint_flags,
};
use shared::wire::secoc::{Key, Signer};
use shared::wire::{Arm, table};

/// A comfortable LWR4 pose.
pub const Q0: [f32; 7] = [0.0, 0.5, 0.0, -1.0, 0.0, 1.0, 0.0];
/// Control period, µs.
pub const PERIOD_US: u64 = 1000;

/// The key the test nodes and their senders share.
pub fn test_key() -> Key {
    Key::new([0x42; 16]).unwrap()
}

/// The node under test and its bus.
pub struct Rig {
    pub node: Node,
    enc: Encoder<Signer>,
    rx: Reassembler<4>,
    /// The simulator's tick (the next SYNC).
    pub k: u32,
    /// The node's messages of the last call.
    pub got: Vec<Message>,
}

/// The end effector's pose at `Q0`.
pub fn x0() -> Pose<f32> {
    ArmModel::<f32>::lwr4().fk(&Q0)
}

/// A vision-only configuration (no table needed) aimed at the end effector's start.
pub fn vision_cfg() -> Config {
    Config {
        enable: FixtureEnable::VISION,
        x_targ: x0().to_array(),
        ..Config::default()
    }
}

/// Postcard bytes of a configuration.
pub fn config_bytes(c: &Config) -> Vec<u8> {
    let mut buf = vec![0u8; table::CONFIG_MAX_LEN];
    let n = table::encode_config(c, &mut buf).unwrap();
    buf.truncate(n);
    buf
}

/// A trajectory table of 16 samples along x from the start pose.
pub fn trajectory_bytes() -> Vec<u8> {
    let x = x0();
    let cov = pack6(&Matrix6::from_diagonal_element(1e-4));
    let samples: Vec<table::TrajectorySample> = (0..16)
        .map(|i| {
            let mut p = x;
            p.position.x += 0.01 * i as f32;
            table::TrajectorySample {
                t: i as f32 / 15.0,
                mean: p.to_array(),
                cov_upper: cov,
            }
        })
        .collect();
    let mut buf = vec![0u8; table::TRAJECTORY_TABLE_MAX_LEN];
    let n = table::encode_table(&samples, &mut buf).unwrap();
    buf.truncate(n);
    buf
}

impl Default for Rig {
    fn default() -> Self {
        Self::new()
    }
}

impl Rig {
    /// A fresh node (boot counter 3) with the compiled envelope.
    pub fn new() -> Self {
        Self::with_boot(3)
    }

    /// A fresh node with boot counter `boot` (a restart is a new rig with another boot).
    pub fn with_boot(boot: u32) -> Self {
        let m = ArmModel::lwr4();
        Self {
            node: Node::with_boot(
                Controller::new(Config::default(), m, m).unwrap(),
                1,
                boot,
                Some(&test_key()),
            ),
            enc: Encoder::with_signer(Signer::new(&test_key())),
            rx: Reassembler::default(),
            k: 1,
            got: Vec::new(),
        }
    }

    /// The controller clock of the current tick, µs.
    pub fn now(&self) -> u64 {
        u64::from(self.k) * PERIOD_US
    }

    /// Sends `msg` to the node at the current time; its answers land in `got`.
    pub fn deliver(&mut self, msg: &Message) {
        let now = self.now();
        self.deliver_at(msg, now);
    }

    /// Sends `msg` at `now_us`.
    pub fn deliver_at(&mut self, msg: &Message, now_us: u64) {
        let mut frames = Vec::new();
        // The sender follows the node's announced freshness (boot, epoch).
        self.enc.signer_mut().observe(self.node.freshness());
        self.enc
            .encode(msg, &mut |f: Frame| frames.push(f))
            .unwrap();
        for f in frames {
            let mut out = Vec::new();
            self.node.receive(&f, now_us, &mut |f: &Frame| out.push(*f));
            self.collect(&out);
        }
    }

    /// The frames the rig's sender would send for `msg` now (signed for the node's current
    /// freshness), without delivering them: a capture for replay tests.
    pub fn frames_of(&mut self, msg: &Message) -> Vec<Frame> {
        let mut frames = Vec::new();
        self.enc.signer_mut().observe(self.node.freshness());
        self.enc
            .encode(msg, &mut |f: Frame| frames.push(f))
            .unwrap();
        frames
    }

    /// Delivers raw frames at the current time (forged, replayed, captured ones).
    pub fn receive_frames(&mut self, frames: &[Frame]) {
        let now = self.now();
        for f in frames {
            let mut out = Vec::new();
            self.node.receive(f, now, &mut |f: &Frame| out.push(*f));
            self.collect(&out);
        }
    }

    fn collect(&mut self, frames: &[Frame]) {
        for f in frames {
            if let Ok(Some(m)) = self.rx.push(f, 0) {
                self.got.push(m);
            }
        }
    }

    /// Uploads `bytes` as `kind`/`version`; returns the node's answer.
    pub fn upload(&mut self, kind: TableKind, version: u16, bytes: &[u8]) -> Option<Message> {
        self.got.clear();
        for m in table::upload(kind, version, bytes).unwrap() {
            self.deliver(&m);
        }
        self.got
            .iter()
            .rev()
            .find(|m| matches!(m, Message::TableAck(_) | Message::TableNack(_)))
            .cloned()
    }

    /// Uploads `cfg` as version `version` and expects an ack.
    pub fn configure(&mut self, cfg: &Config, version: u16) {
        let a = self.upload(TableKind::Config, version, &config_bytes(cfg));
        assert!(matches!(a, Some(Message::TableAck(_))), "{a:?}");
    }

    /// Sends a joint state as raw frame bytes with a valid CRC, also when a value is not
    /// finite (the encoder refuses those; the node's decoder must reject them).
    pub fn deliver_state_raw(&mut self, arm: Arm, tick: u32, q: [f32; 7], dq: [f32; 7], flags: u8) {
        let id = shared::wire::MessageKind::JointState(arm).id();
        let mut b = Vec::with_capacity(64);
        b.extend_from_slice(&tick.to_le_bytes());
        b.extend_from_slice(&[arm.index(), flags]);
        for x in q.iter().chain(dq.iter()) {
            b.extend_from_slice(&x.to_le_bytes());
        }
        let crc = shared::wire::e2e_crc16(id, &b);
        b.extend_from_slice(&crc.to_le_bytes());
        let f = Frame::fd(u32::from(id), &b).unwrap();
        let now = self.now();
        let mut out = Vec::new();
        self.node.receive(&f, now, &mut |f: &Frame| out.push(*f));
        self.collect(&out);
    }

    /// A joint state of `arm` for tick `tick`.
    pub fn state(arm: Arm, tick: u32, q: [f32; 7], dq: [f32; 7], flags: u8) -> Message {
        Message::JointState(JointState {
            arm,
            tick,
            q,
            dq,
            flags,
        })
    }

    /// One lockstep tick: SYNC, both arms' valid states at `Q0` at rest, the tick.
    pub fn step(&mut self) -> Outputs {
        self.step_with(Q0, [0.0; 7], joint_flags::VALID | joint_flags::ENABLED)
    }

    /// One lockstep tick with the given state for both arms.
    pub fn step_with(&mut self, q: [f32; 7], dq: [f32; 7], flags: u8) -> Outputs {
        self.got.clear();
        let k = self.k;
        self.deliver(&Message::Sync(Sync {
            tick: k,
            time_us: self.now(),
        }));
        for arm in Arm::ALL {
            self.deliver(&Self::state(arm, k, q, dq, flags));
        }
        self.tick_only()
    }

    /// Runs the node's tick at the current time without sending anything first.
    pub fn tick_only(&mut self) -> Outputs {
        let now = self.now();
        self.tick_at(now)
    }

    /// Runs the node's tick at `now_us`.
    pub fn tick_at(&mut self, now_us: u64) -> Outputs {
        let mut out = Vec::new();
        let o = self
            .node
            .tick(now_us, &mut |f: &Frame| out.push(*f))
            .clone();
        self.collect(&out);
        self.k += 1;
        o
    }

    /// A camera frame of one expert `id` at `mean`, stamped now.
    pub fn camera_frame(&mut self, id: u16, mean: [f32; 7]) {
        let stamp = self.now();
        self.camera_frame_at(id, mean, stamp);
    }

    /// A camera frame of one expert stamped `stamp_us`.
    pub fn camera_frame_at(&mut self, id: u16, mean: [f32; 7], stamp_us: u64) {
        let cov = pack6(&Matrix6::from_diagonal(&nalgebra::Vector6::new(
            1e-6, 1e-6, 1e-6, 1e-4, 1e-4, 1e-4,
        )));
        self.deliver(&Message::VisionExpert(VisionExpert {
            id,
            seq: 0,
            stamp_us,
            mean,
            cov_upper: cov,
        }));
        self.deliver(&Message::VisionFrameEnd(VisionFrameEnd {
            count: 1,
            stamp_us,
        }));
    }

    /// The torque commands of the last call.
    pub fn torque_flags(&self) -> Vec<u8> {
        self.got
            .iter()
            .filter_map(|m| match m {
                Message::TorqueCommand(c) => Some(c.flags),
                _ => None,
            })
            .collect()
    }

    /// The controller Status of the last call, if one was sent.
    pub fn status(&self) -> Option<shared::wire::messages::Status> {
        self.got.iter().find_map(|m| match m {
            Message::Status(s) => Some(*s),
            _ => None,
        })
    }
}

/// A heartbeat (`Status`, state Ok) of `node`.
pub fn heartbeat(node: shared::wire::NodeRole, tick: u32) -> Message {
    Message::Status(shared::wire::messages::Status {
        node,
        tick,
        state: shared::wire::messages::NodeState::Ok,
        flags: 0,
        frames_rx: 0,
        frames_tx: 0,
        errors: 0,
        config_version: 0,
        boot: 1,
        safe_reasons: 0,
        heartbeat_lost: 0,
        epoch: 0,
        key_check: 0,
    })
}

/// Norm of the force part of a wrench.
pub fn force(w: &[f32; 6]) -> f32 {
    (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]).sqrt()
}

/// Norm of the moment part of a wrench.
pub fn moment(w: &[f32; 6]) -> f32 {
    (w[3] * w[3] + w[4] * w[4] + w[5] * w[5]).sqrt()
}
