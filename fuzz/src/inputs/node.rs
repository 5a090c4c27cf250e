//! The input of `node`: how the node starts and the operations on it, with the messages,
//! tables and presets they are built from (everything but the node itself and how frames
//! reach it, which live in the target's `rig`).

use arbitrary::Arbitrary;
use nalgebra::{Matrix3, Matrix6};
use serde::Serialize;
use shared::Pose;
use shared::config::{Config, FixtureEnable, GuideWeighting};
use shared::kinematics::ArmModel;
use shared::wire::cov::{pack3, pack6};
use shared::wire::messages::{self, Message, VisionExpert};
use shared::wire::{Arm, table};

use crate::common::{F, Kind, config_bytes, floats, patched};

/// A comfortable LWR4 pose (the tests' `Q0`).
pub const Q0: [f32; 7] = [0.0, 0.5, 0.0, -1.0, 0.0, 1.0, 0.0];

/// The end effector at `Q0`.
pub fn x0() -> Pose<f32> {
    ArmModel::<f32>::lwr4().fk(&Q0)
}

/// A configuration the node is built or configured with.
#[derive(Arbitrary, Serialize, Debug, Clone, Copy, PartialEq)]
pub enum Preset {
    Vision,
    Multimodal,
    /// The library of guides in co-manipulation (no input device).
    Guides,
    NoFixture,
}

impl Preset {
    /// The preset's configuration (the defaults, the target at the end effector).
    pub fn config(self) -> Config {
        let base = Config {
            x_targ: x0().to_array(),
            ..Config::default()
        };
        match self {
            Preset::Vision => Config {
                enable: FixtureEnable::VISION,
                ..base
            },
            Preset::Multimodal => Config {
                enable: FixtureEnable::MULTIMODAL,
                ..base
            },
            Preset::Guides => Config {
                enable: FixtureEnable::GUIDES,
                comanipulation: true,
                guide_weighting: GuideWeighting::Soft,
                ..base
            },
            Preset::NoFixture => Config {
                enable: FixtureEnable::NONE,
                ..base
            },
        }
    }
}

/// How the node starts.
#[derive(Arbitrary, Serialize, Debug, Clone, Copy)]
pub enum Setup {
    Unconfigured,
    /// `Node::configure` (a configuration compiled into the target; the controller holds
    /// the trajectory table).
    Compiled(Preset),
    /// Configuration, trajectory and guide uploads over the bus, each acknowledged.
    Uploaded(Preset),
}

/// 16 trajectory samples along x from the end effector (the tests' table), the whole path
/// shifted by `dx` m.
pub fn trajectory_samples(dx: f32) -> Vec<table::TrajectorySample> {
    let cov = pack6(&Matrix6::from_diagonal_element(1e-4));
    (0..16)
        .map(|i| {
            let mut p = x0();
            p.position.x += 0.01 * i as f32 + dx;
            table::TrajectorySample {
                t: i as f32 / 15.0,
                mean: p.to_array(),
                cov_upper: cov,
            }
        })
        .collect()
}

/// A straight 10 cm rail through the end effector along x, shifted by `dy` m.
pub fn guide_samples(dy: f32) -> Vec<table::GuideSample> {
    let x = x0().position;
    (0..11)
        .map(|i| {
            let s = i as f32 / 10.0;
            table::GuideSample {
                s,
                mean: [x.x - 0.05 + 0.1 * s, x.y + dy, x.z],
                dmean: [0.1, 0.0, 0.0],
                cov_upper: pack3(&Matrix3::from_diagonal_element(1e-4)),
            }
        })
        .collect()
}

/// The upload bytes of a sample table.
pub fn encode_samples<S: table::TableSample>(samples: &[S]) -> Vec<u8> {
    let mut buf = vec![0u8; table::RECEIVER_CAPACITY];
    let n = table::encode_table(samples, &mut buf).expect("a valid table encodes");
    buf.truncate(n);
    buf
}

/// A joint value: near the start pose, or anything.
#[derive(Arbitrary, Serialize, Debug, Clone, Copy)]
pub enum J {
    /// `v / 10⁴` from the base value (±3.3 rad or rad/s).
    Near(i16),
    Raw(F),
}

impl J {
    pub fn get(self, base: f32) -> f32 {
        match self {
            J::Near(v) => base + f32::from(v) / 1e4,
            J::Raw(f) => f.get(),
        }
    }
}

/// A joint state of one arm.
#[derive(Arbitrary, Serialize, Debug, Clone)]
pub struct State {
    /// The state's tick relative to the cycle's.
    pub tick_off: i8,
    /// `None`: at rest at `Q0`.
    pub q: Option<[J; 7]>,
    pub dq: Option<[J; 7]>,
    /// `None`: VALID | ENABLED.
    pub flags: Option<u8>,
}

impl State {
    /// At rest at `Q0`, valid, answering the cycle's tick.
    pub const REST: State = State {
        tick_off: 0,
        q: None,
        dq: None,
        flags: None,
    };

    /// The message of `arm` in cycle `k`.
    pub fn message(&self, arm: Arm, k: u32) -> Message {
        Message::JointState(messages::JointState {
            arm,
            tick: k.wrapping_add_signed(i32::from(self.tick_off)),
            q: match &self.q {
                Some(q) => core::array::from_fn(|i| q[i].get(Q0[i])),
                None => Q0,
            },
            dq: match &self.dq {
                Some(d) => core::array::from_fn(|i| d[i].get(0.0)),
                None => [0.0; 7],
            },
            flags: self
                .flags
                .unwrap_or(messages::joint_flags::VALID | messages::joint_flags::ENABLED),
        })
    }
}

/// A vision expert's mean: near the end effector, or anything.
#[derive(Arbitrary, Serialize, Debug, Clone)]
pub enum Mean {
    /// Offset in mm from the end effector at `Q0`, same orientation.
    Near([i8; 3]),
    Raw([F; 7]),
}

/// A vision expert's covariance.
#[derive(Arbitrary, Serialize, Debug, Clone)]
pub enum Cov {
    /// Variances `v / 10⁷` (m², rad²) on the diagonal.
    Diag([u16; 6]),
    Raw(Box<[F; 21]>),
}

/// A vision expert.
#[derive(Arbitrary, Serialize, Debug, Clone)]
pub struct Expert {
    pub id: u16,
    pub seq: u8,
    pub mean: Mean,
    pub cov: Cov,
}

impl Expert {
    /// The message, stamped `stamp_us`.
    pub fn message(&self, stamp_us: u64) -> Message {
        let mean = match &self.mean {
            Mean::Near(d) => {
                let mut p = x0();
                p.position.x += f32::from(d[0]) * 1e-3;
                p.position.y += f32::from(d[1]) * 1e-3;
                p.position.z += f32::from(d[2]) * 1e-3;
                p.to_array()
            }
            Mean::Raw(m) => floats(m),
        };
        let cov_upper = match &self.cov {
            Cov::Diag(d) => {
                let m = Matrix6::from_diagonal(&nalgebra::Vector6::from_fn(|i, _| {
                    f32::from(d[i]) / 1e7
                }));
                pack6(&m)
            }
            Cov::Raw(c) => floats(c),
        };
        Message::VisionExpert(VisionExpert {
            id: self.id,
            seq: self.seq,
            stamp_us,
            mean,
            cov_upper,
        })
    }
}

/// A time step, µs.
#[derive(Arbitrary, Serialize, Debug, Clone, Copy)]
pub enum Dt {
    /// 1 ms.
    Period,
    Us(u16),
}

impl Dt {
    pub fn get(self) -> u64 {
        match self {
            Dt::Period => 1000,
            Dt::Us(v) => u64::from(v),
        }
    }
}

/// Table payloads for uploads.
#[derive(Arbitrary, Serialize, Debug, Clone)]
pub enum Payload {
    /// A preset's configuration with `(offset, value)` byte patches.
    Config(Preset, Vec<(u16, u8)>),
    /// The trajectory table shifted by `dx` mm, patched.
    Trajectory(i8, Vec<(u16, u8)>),
    /// The guide rail shifted by `dy` mm, patched.
    Guide(i8, Vec<(u16, u8)>),
    /// A zero-sample table (removes a guide).
    Empty,
    Raw(Vec<u8>),
}

impl Payload {
    pub fn bytes(&self) -> Vec<u8> {
        match self {
            Payload::Config(p, patches) => patched(config_bytes(&p.config()), patches),
            Payload::Trajectory(dx, patches) => patched(
                encode_samples(&trajectory_samples(f32::from(*dx) * 1e-3)),
                patches,
            ),
            Payload::Guide(dy, patches) => patched(
                encode_samples(&guide_samples(f32::from(*dy) * 1e-3)),
                patches,
            ),
            Payload::Empty => vec![0],
            Payload::Raw(v) => v.clone(),
        }
    }
}

/// A fault in an upload's message sequence.
#[derive(Arbitrary, Serialize, Debug, Clone, Copy)]
pub enum Fault {
    Drop(u8),
    Duplicate(u8),
    Swap(u8),
    /// Time (ms) passing before message `i`.
    Delay(u8, u16),
}

/// One message to the node, relative to the bench's tick and clock.
#[derive(Arbitrary, Serialize, Debug, Clone)]
pub enum Msg {
    Sync {
        tick_off: i16,
        time_off: i32,
    },
    Joint {
        input: bool,
        state: State,
    },
    Expert {
        expert: Expert,
        stamp_off: i32,
    },
    FrameEnd {
        count: u8,
        stamp_off: i32,
    },
    Remove {
        id: u16,
        stamp_off: i32,
    },
    Clear {
        stamp_off: i32,
    },
    Heartbeat {
        node: u8,
        state: u8,
        flags: u16,
        boot: u32,
    },
    Begin {
        kind: Kind,
        version: u16,
        total_len: u16,
        crc32: u32,
    },
    Chunk {
        version: u16,
        seq: u16,
        bytes: Vec<u8>,
    },
    Commit {
        version: u16,
    },
}

/// One operation on the node.
#[derive(Arbitrary, Serialize, Debug, Clone)]
pub enum Op {
    /// One lockstep cycle: time advances, SYNC, the arms' states, an optional camera frame
    /// of experts stamped now, the tick.
    Cycle {
        dt: Dt,
        remote: Option<State>,
        input: Option<State>,
        camera: Vec<Expert>,
    },
    Tick {
        dt: Dt,
    },
    Advance {
        ms: u16,
    },
    Msg(Msg),
    Frame {
        id: u16,
        fd: bool,
        brs: bool,
        data: Vec<u8>,
    },
    Upload {
        kind: Kind,
        version: u16,
        payload: Payload,
        faults: Vec<Fault>,
    },
    Health(u8),
    TxError,
    Overrun,
    Shutdown,
}

/// The whole input.
#[derive(Arbitrary, Serialize, Debug)]
pub struct Input {
    pub setup: Setup,
    pub ops: Vec<Op>,
}

/// The enums of this input with their variant counts (for `seed::to_bytes`).
pub const ENUMS: &[(&str, u32)] = &[
    ("F", 4),
    ("Preset", 4),
    ("Setup", 3),
    ("J", 2),
    ("Mean", 2),
    ("Cov", 2),
    ("Dt", 2),
    ("Payload", 5),
    ("Fault", 4),
    ("Msg", 10),
    ("Op", 10),
];
