//! The typed messages (the smoltcp "Repr" side of the protocol).
//!
//! Every message is a plain value of fixed size: arrays of `f32`, integers, small enums and at
//! most one `heapless::Vec`. Each derives serde and postcard's [`MaxSize`], and a compile-time
//! assertion at the bottom of this file proves that each one fits the framing it is sent with.
//!
//! Two encodings are used (see `docs/protocol.md`):
//!
//! * **fixed little-endian layouts** for the four cyclic messages that a DBC file must be able
//!   to describe — [`Sync`], [`JointState`], [`TorqueCommand`], [`Status`]. Their byte offsets
//!   are constant and documented on each type; see [`crate::wire::layout`]. Each ends with an
//!   end-to-end CRC-16 over the identifier and the payload.
//! * **postcard** for everything else (varint integers, `f32` as 4 little-endian bytes).
//!   Messages whose [`MaxSize`] is at most 64 bytes travel in one frame; the one larger
//!   message, [`VisionExpert`], is fragmented by [`crate::wire::codec`].
//!
//! The controller configuration ([`crate::config::Config`]) is not a message: it travels as a
//! table upload of kind [`TableKind::Config`] (see [`crate::wire::table`]).
//!
//! Receivers reject non-finite floats ([`crate::wire::WireError::NonFinite`]) in every message:
//! a NaN torque or covariance entry is malformed input, not a value.

use heapless::Vec;
use postcard::experimental::max_size::MaxSize;
use serde::{Deserialize, Serialize};

use super::ids::{Arm, JOINTS, MessageKind, NodeRole, message_table};

/// Number of entries of the row-major upper triangle of a 6×6 matrix.
pub const COV_UPPER_LEN: usize = 21;
/// Number of entries of the row-major upper triangle of a 3×3 matrix.
pub const COV3_UPPER_LEN: usize = 6;
/// Bytes of table data in one [`TableChunk`]: a chunk's postcard bytes (≤ 7 + 52) and the
/// authenticator trailer (5) fill one 64-byte CAN FD frame.
pub const TABLE_CHUNK_LEN: usize = 52;
/// Number of guide tables (seed 001's library of guides), indices `0..MAX_GUIDES`.
pub const MAX_GUIDES: u8 = 8;

/// Bits of [`JointState::flags`].
pub mod joint_flags {
    /// The drive has valid encoder readings.
    pub const VALID: u8 = 1 << 0;
    /// The drive's power stage is enabled.
    pub const ENABLED: u8 = 1 << 1;
    /// A joint is at or beyond a position limit.
    pub const AT_LIMIT: u8 = 1 << 2;
    /// The drive reports a fault.
    pub const FAULT: u8 = 1 << 3;
    /// The drive applied the last command late or not at all.
    pub const COMMAND_STALE: u8 = 1 << 4;
}

/// Bits of [`TorqueCommand::flags`].
pub mod torque_flags {
    /// Apply the torques (otherwise the drive holds zero torque).
    pub const ENABLE: u8 = 1 << 0;
    /// Safe state: brake / zero torque regardless of `tau`.
    pub const SAFE_STOP: u8 = 1 << 1;
    /// The torques were clamped by the controller's torque or torque-rate limit.
    pub const SATURATED: u8 = 1 << 2;
}

/// Bits of [`Telemetry::active`].
pub mod fixture_flags {
    /// Vision-based (MoE) fixture, seed 000 §IV.
    pub const VISION: u8 = 1 << 0;
    /// Position-based trajectory fixture (GMR), seed 000 §V-A.
    pub const TRAJECTORY: u8 = 1 << 1;
    /// Library of guiding fixtures, seed 001.
    pub const GUIDES: u8 = 1 << 2;
    /// The initialisation expert, seed 000 eq. (18).
    pub const INIT_EXPERT: u8 = 1 << 3;
}

/// Bits of [`Status::flags`].
pub mod status_flags {
    /// A joint state missed its deadline.
    pub const JOINT_STATE_TIMEOUT: u16 = 1 << 0;
    /// The vision expert set is older than the configured maximum age.
    pub const VISION_STALE: u16 = 1 << 1;
    /// A configuration upload ([`super::TableKind::Config`]) was received but rejected.
    pub const CONFIG_REJECTED: u16 = 1 << 2;
    /// The controller tick overran its period.
    pub const OVERRUN: u16 = 1 << 3;
    /// Wire errors (authentication failures included) have been counted since boot.
    pub const BUS_ERRORS: u16 = 1 << 4;
    /// A trajectory table is loaded.
    pub const TRAJECTORY_LOADED: u16 = 1 << 5;
    /// At least one guide of the library (seed 001) is loaded ([`super::TableKind::Guide`]).
    pub const GUIDES_LOADED: u16 = 1 << 6;
    /// No validated configuration has been installed since boot: the node holds its safe
    /// state ([`super::safe_reasons::NOT_CONFIGURED`]).
    pub const NOT_CONFIGURED: u16 = 1 << 7;
    /// The node is in its safe state; [`super::Status::safe_reasons`] says why.
    pub const SAFE_STATE: u16 = 1 << 8;
    /// The energy tank of the fixtures is low: the fixture wrench is being scaled down.
    pub const TANK_LOW: u16 = 1 << 9;
    /// No key is provisioned: the node rejects every authenticated frame (and so stays
    /// unconfigured).
    pub const NO_KEY: u16 = 1 << 10;
}

/// Bits of [`Status::safe_reasons`]: why a node is in its safe state (0: it is not). Several
/// can hold at once; the node leaves the safe state only when none does.
pub mod safe_reasons {
    /// No validated configuration (and, where the configuration needs one, trajectory
    /// table) installed since boot.
    pub const NOT_CONFIGURED: u16 = 1 << 0;
    /// A watched arm's joint state has been missing (or stale) for the configured number
    /// of ticks.
    pub const JOINT_TIMEOUT: u16 = 1 << 1;
    /// A drive reported `FAULT`, or a joint state came without `VALID`.
    pub const DRIVE_FAULT: u16 = 1 << 2;
    /// A joint state was implausible: non-finite, outside the arm's position limits, or
    /// faster than the arm's velocity limits.
    pub const IMPLAUSIBLE_STATE: u16 = 1 << 3;
    /// A control tick came later than the stall bound after the previous one.
    pub const STALL: u16 = 1 << 4;
    /// The bus failed: transmit errors, error-passive or bus-off.
    pub const BUS_FAULT: u16 = 1 << 5;
    /// The node is shutting down (SIGTERM, exit).
    pub const SHUTDOWN: u16 = 1 << 6;
}

/// The 1 kHz tick, the simulator (host) → all, **in lockstep simulation only** (the simulator drives
/// time). In real-time operation no SYNC is sent: the [`TorqueCommand`] of tick `k` is the cycle
/// marker, and the drives sample their joint state on its arrival. Fixed layout of 15 bytes
/// and the authenticator trailer ([`crate::wire::secoc`]): one 20-byte CAN FD frame.
///
/// | bytes | field |
/// |---|---|
/// | 0..4 | `tick` u32 LE |
/// | 4..12 | `time_us` u64 LE |
/// | 12..14 | end-to-end CRC-16 LE over the identifier and bytes 0..12 ([`crate::wire::e2e_crc16`]) |
/// | 14 | zero padding (non-zero → `TrailingBytes`) |
/// | 15 | freshness value: low 8 bits of the sender's SYNC counter |
/// | 16..20 | MAC: AES-128-CMAC over the identifier, bytes 0..15 and the full freshness value, truncated to 4 bytes (mismatch → `Unauthentic`) |
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
pub struct Sync {
    /// The simulator's tick counter, which the controller adopts (wraps after 49.7 days at 1 kHz).
    pub tick: u32,
    /// Controller time in microseconds.
    pub time_us: u64,
}

/// One arm's joint state, drives → controller, once per tick. Fixed layout, 64 bytes, every
/// byte used.
///
/// | bytes | field |
/// |---|---|
/// | 0..4 | `tick` u32 LE (the tick whose cycle marker this state answers) |
/// | 4 | `arm` u8 (0 remote, 1 input; must match the identifier) |
/// | 5 | `flags` u8 ([`joint_flags`]) |
/// | 6..34 | `q[0..7]` f32 LE, rad |
/// | 34..62 | `dq[0..7]` f32 LE, rad/s |
/// | 62..64 | end-to-end CRC-16 LE over the identifier and bytes 0..62 ([`crate::wire::e2e_crc16`]) |
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, MaxSize)]
pub struct JointState {
    /// Which arm.
    pub arm: Arm,
    /// The tick this state was sampled at: the SYNC tick in lockstep simulation, the tick of
    /// the torque command on whose arrival it was sampled in real-time operation. The drives
    /// then know only the command's 16 low bits and extend them with [`unwrap_tick16`]; the
    /// controller matches a state to its cycle by the low 16 bits ([`tick16`],
    /// [`tick16_delta`]), so the upper bits are informational.
    pub tick: u32,
    /// Joint positions, rad.
    pub q: [f32; JOINTS],
    /// Joint velocities, rad/s.
    pub dq: [f32; JOINTS],
    /// [`joint_flags`].
    pub flags: u8,
}

/// One arm's joint torque command, controller → drives, once per tick. Fixed layout, one
/// 20-byte CAN FD frame, every byte used. In real-time operation it is also the cycle marker:
/// the drives sample their joint state when the command of tick `k` arrives.
///
/// | bytes | field |
/// |---|---|
/// | 0..2 | `tick` u16 LE (low 16 bits of the controller tick the command was computed for) |
/// | 2 | `arm` u8 |
/// | 3 | `flags` u8 ([`torque_flags`]) |
/// | 4..18 | `tau[0..7]` i16 LE, units of 0.01 N·m (−32768 is invalid) |
/// | 18..20 | end-to-end CRC-16 LE over the identifier and bytes 0..18 ([`crate::wire::e2e_crc16`]) |
///
/// **Torque resolution:** `tau` stays `f32` here; the encoder rounds each torque to the
/// nearest 0.01 N·m and saturates at ±327.67 N·m ([`crate::wire::layout::quantise_torque`]),
/// the decoder returns the multiple of 0.01 N·m. A torque therefore arrives within
/// ±0.005 N·m of what was sent; the LWR4 limits (176 N·m at most) are well inside the range.
/// (CiA 402's target torque, object 0x6071, is also an i16, in per mille of the motor's rated
/// torque: 0.176 N·m per LSB for a 176 N·m joint, 0.038 N·m for a 38 N·m one. 0.01 N·m is
/// finer than that for every joint rated above 10 N·m.)
///
/// **Tick wrap:** the 16-bit tick wraps every 65.536 s at 1 kHz. Receivers compare ticks
/// modulo 2¹⁶ only ([`tick16_delta`]): a command is newer than the last one applied when the
/// signed difference is positive, which is unambiguous while the two are less than 2¹⁵ ticks
/// (32.8 s) apart — far beyond any joint-state or command timeout, after which a drive drops
/// its reference tick and accepts the next command as new.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, MaxSize)]
pub struct TorqueCommand {
    /// Which arm.
    pub arm: Arm,
    /// Low 16 bits of the tick this command was computed for ([`tick16`]).
    pub tick: u16,
    /// Joint torques, N·m; sent with a resolution of 0.01 N·m, saturated at ±327.67 N·m.
    pub tau: [f32; JOINTS],
    /// [`torque_flags`].
    pub flags: u8,
}

/// The low 16 bits of a controller tick, as a [`TorqueCommand`] carries it.
pub const fn tick16(tick: u32) -> u16 {
    tick as u16
}

/// `a − b` for two 16-bit ticks, modulo 2¹⁶, as a signed number of ticks in
/// `−32768..=32767`: positive when `a` is newer than `b` (while they are less than 2¹⁵ ticks
/// apart).
pub const fn tick16_delta(a: u16, b: u16) -> i16 {
    a.wrapping_sub(b) as i16
}

/// The 32-bit tick with low 16 bits `low` that is nearest to `reference` (e.g. a drive's
/// previous 32-bit tick): how a node that only sees [`TorqueCommand::tick`] keeps a 32-bit
/// count. Wraps modulo 2³² like the tick itself.
pub const fn unwrap_tick16(reference: u32, low: u16) -> u32 {
    reference.wrapping_add_signed(tick16_delta(low, tick16(reference)) as i32)
}

/// A node's health.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
#[repr(u8)]
pub enum NodeState {
    /// Starting up; not yet ready.
    Init = 0,
    /// Running normally.
    Ok = 1,
    /// Running with a degraded input (e.g. stale vision), fixtures partly off.
    Degraded = 2,
    /// Safe state: zero torque, waiting for operator reset.
    SafeState = 3,
    /// Unrecoverable fault.
    Fault = 4,
}

impl NodeState {
    /// The state with wire value `v`.
    pub const fn from_u8(v: u8) -> Option<NodeState> {
        match v {
            0 => Some(NodeState::Init),
            1 => Some(NodeState::Ok),
            2 => Some(NodeState::Degraded),
            3 => Some(NodeState::SafeState),
            4 => Some(NodeState::Fault),
            _ => None,
        }
    }
}

/// Status / heartbeat, every node, 100 Hz (controller) or 10 Hz (others). Fixed layout,
/// 48 bytes (37 used). Its identifier is `STATUS_BASE + node`.
///
/// | bytes | field |
/// |---|---|
/// | 0..4 | `tick` u32 LE |
/// | 4 | `node` u8 (must match the identifier) |
/// | 5 | `state` u8 ([`NodeState`]) |
/// | 6..8 | `flags` u16 LE ([`status_flags`]) |
/// | 8..12 | `frames_rx` u32 LE |
/// | 12..16 | `frames_tx` u32 LE |
/// | 16..20 | `errors` u32 LE (wire errors of all kinds) |
/// | 20..22 | `config_version` u16 LE (upload version of the last accepted [`TableKind::Config`] table) |
/// | 22..26 | `boot` u32 LE (the node's boot counter) |
/// | 26..28 | `safe_reasons` u16 LE ([`safe_reasons`]) |
/// | 28 | `heartbeat_lost` u8 (bit `n`: node `n`'s heartbeat timed out) |
/// | 29..33 | `epoch` u32 LE (the node's freshness epoch, [`crate::wire::secoc`]) |
/// | 33..35 | `key_check` u16 LE ([`crate::wire::secoc::Key::check`]) |
/// | 35..37 | end-to-end CRC-16 LE over the identifier and bytes 0..35 ([`crate::wire::e2e_crc16`]) |
/// | 37..48 | zero padding (non-zero → `TrailingBytes`) |
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
pub struct Status {
    /// The sending node.
    pub node: NodeRole,
    /// The node's view of the tick.
    pub tick: u32,
    /// Health.
    pub state: NodeState,
    /// [`status_flags`].
    pub flags: u16,
    /// Frames received.
    pub frames_rx: u32,
    /// Frames sent.
    pub frames_tx: u32,
    /// Wire errors counted (all [`crate::wire::WireError`] kinds).
    pub errors: u32,
    /// Upload version ([`TableBegin::version`]) of the configuration in force (0: none
    /// installed since boot).
    pub config_version: u16,
    /// Boot counter: a node that restarted announces a different value, so a peer notices
    /// the restart even when it missed the node's silence.
    pub boot: u32,
    /// Why the node is in its safe state ([`safe_reasons`]; 0 when it is not).
    pub safe_reasons: u16,
    /// Bit `n`: the heartbeat ([`Status`]) of node `n` ([`NodeRole`] index) timed out.
    pub heartbeat_lost: u8,
    /// The node's freshness epoch within this boot ([`crate::wire::secoc`]; 0 for a node that
    /// verifies nothing): senders sign for `(boot, epoch)`.
    pub epoch: u32,
    /// Check value of the node's key ([`crate::wire::secoc::Key::check`]; 0: no key, or a
    /// node that verifies nothing).
    pub key_check: u16,
}

/// Controller telemetry, 100 Hz. Postcard, one frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, MaxSize)]
pub struct Telemetry {
    /// Controller tick.
    pub tick: u32,
    /// The fused fixture wrench `w_VF` at the remote end effector (eq. 15–16 of seed 000):
    /// `[fx, fy, fz, tx, ty, tz]`, N and N·m, world frame.
    pub wrench: [f32; 6],
    /// Vision experts currently in the mixture.
    pub n_experts: u8,
    /// Identifier of the expert with the largest gate weight (`u16::MAX`: none).
    pub top_expert: u16,
    /// Its normalised gate weight ĥ (eq. 7–8), 0..1.
    pub top_weight: f32,
    /// Normalised gate weight of the initialisation expert (eq. 18), 0..1.
    pub init_weight: f32,
    /// Assistance level: trace of `K_VS` over trace of `K` (eq. 11), 0..1.
    pub assistance: f32,
    /// Fixtures active this tick ([`fixture_flags`]).
    pub active: u8,
    /// Deadline overruns since start.
    pub overruns: u16,
    /// Energy left in the fixtures' tank (J, `firmware::tank`): the most the fixtures may
    /// still deliver beyond what they absorb.
    pub tank: f32,
}

/// Guide telemetry (seed 001's library of guides), controller → host, sent with every
/// [`Telemetry`] while at least one guide slot is occupied. Postcard, one frame (≤ 54 B).
///
/// Weights and phases are unit fractions in units of 1/65535 ([`unit_to_u16`],
/// [`u16_to_unit`]): resolution 1.5·10⁻⁵, and no NaN can be sent. Receivers reject a
/// non-zero weight or phase for a slot whose `present` bit is clear
/// ([`crate::wire::WireError::InvalidField`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
pub struct GuideTelemetry {
    /// Controller tick (the same as the [`Telemetry`] it accompanies).
    pub tick: u32,
    /// Bit `n`: guide slot `n` holds a guide (also while it fades out after a removal).
    pub present: u8,
    /// Weight of each guide's force in the resultant (seed 001 eq. (21) `p_n` or eq. (23)
    /// `h_n p_n`, times its fade), 1/65535.
    pub weights: [u16; MAX_GUIDES as usize],
    /// Phase `s_vm` of each guide's virtual cart (seed 001 eq. (6)), 1/65535.
    pub phases: [u16; MAX_GUIDES as usize],
}

impl GuideTelemetry {
    /// True when every unoccupied slot reports zero weight and zero phase.
    pub fn is_consistent(&self) -> bool {
        self.weights
            .iter()
            .zip(&self.phases)
            .enumerate()
            .all(|(i, (&w, &p))| self.present & (1 << i) != 0 || (w == 0 && p == 0))
    }
}

/// A fraction in [0, 1] as `u16` units of 1/65535, rounded to nearest; NaN and values below
/// 0 give 0, values above 1 give 65535.
pub fn unit_to_u16(x: f32) -> u16 {
    if x.is_nan() {
        return 0;
    }
    // Within 0..=65535.5 after the clamp, so the cast neither wraps nor saturates.
    (x.clamp(0.0, 1.0) * 65535.0 + 0.5) as u16
}

/// The fraction in [0, 1] of `u16` units of 1/65535.
pub fn u16_to_unit(v: u16) -> f32 {
    f32::from(v) / 65535.0
}

/// One vision expert: a Gaussian on R³×S³ from the perception PC (seed 000 Alg. 1).
/// Postcard, fragmented: two FD frames while the varints of `id` and `stamp_us` take at most
/// 8 bytes together (ids < 128 with stamps < 2⁴⁹ µs, or ids < 16384 with stamps < 2⁴² µs),
/// otherwise three.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, MaxSize)]
pub struct VisionExpert {
    /// Tracking identifier of the connector (stable across camera frames).
    pub id: u16,
    /// Index of this expert within its camera frame, `0..VisionFrameEnd::count`.
    pub seq: u8,
    /// Camera time of the image, µs.
    pub stamp_us: u64,
    /// Mean pose `[x, y, z, qw, qx, qy, qz]` (see [`crate::Pose::from_array`]).
    pub mean: [f32; 7],
    /// Row-major upper triangle of the 6×6 tangent-space covariance:
    /// `c00 c01 … c05 c11 c12 … c55`.
    pub cov_upper: [f32; COV_UPPER_LEN],
}

/// The end of one camera frame's expert set: the controller replaces its expert set with the
/// `count` experts of stamp `stamp_us` atomically once all of them have arrived.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
pub struct VisionFrameEnd {
    /// Number of experts sent for this camera frame (`seq` 0..count).
    pub count: u8,
    /// Camera time of the image, µs.
    pub stamp_us: u64,
}

/// Removal of one vision expert (its target left the field of view).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
pub struct VisionRemove {
    /// Tracking identifier.
    pub id: u16,
    /// Camera time of the decision, µs.
    pub stamp_us: u64,
}

/// Buckets of [`LoopTiming::hist`]: tick cost over the budget in eighths, the last bucket
/// `≥ 7/8` (an overrun lands there too; [`Telemetry::overruns`] counts those).
pub const LOOP_TIMING_BUCKETS: usize = 8;

/// What the target measures its tick cost in ([`LoopTiming::unit`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
#[repr(u8)]
pub enum CostUnit {
    /// Core clock cycles (the Cortex-M DWT cycle counter).
    Cycles = 0,
    /// Instructions (QEMU `-icount`: SysTick counts × instructions per count).
    Instructions = 1,
    /// Nanoseconds of wall time (a Linux process).
    Nanoseconds = 2,
}

/// The controller loop's timing, controller → host, every [`LOOP_TIMING_EVERY`] ticks while
/// its target measures each tick (`firmware::node::Node::record_tick_cost`): the cost of
/// the worst tick, where it was, and how the window's ticks spread over the budget. Postcard,
/// one frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
pub struct LoopTiming {
    /// Controller tick of this report.
    pub tick: u32,
    /// Unit of every cost below.
    pub unit: CostUnit,
    /// The budget of one control period (cycles or instructions at the target's clock, or ns).
    pub budget: u32,
    /// Cost of the last tick.
    pub last: u32,
    /// Worst tick since boot.
    pub max: u32,
    /// The tick that cost [`LoopTiming::max`].
    pub max_tick: u32,
    /// Worst tick of this window (since the previous report).
    pub window_max: u32,
    /// Ticks of this window by cost over budget, in eighths ([`LOOP_TIMING_BUCKETS`]).
    pub hist: [u8; LOOP_TIMING_BUCKETS],
}

/// Ticks between two [`LoopTiming`] reports (10 Hz at 1 kHz): a window's counts fit a `u8`.
pub const LOOP_TIMING_EVERY: u32 = 100;

/// Freshness resynchronisation request ([`crate::wire::secoc`]): a sender that restarted (or
/// lost more frames than the 8-bit freshness window) asks the controller to start a new
/// epoch. Authenticated with counter value 0 in the epoch it names, so it is valid once.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
pub struct FreshnessSync {
    /// The controller's boot counter the request is for.
    pub boot: u32,
    /// The controller's current epoch (the one the request ends).
    pub epoch: u32,
}

/// Removal of every vision expert.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
pub struct VisionClear {
    /// Camera time of the decision, µs.
    pub stamp_us: u64,
}

/// Which table an upload fills.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, MaxSize)]
pub enum TableKind {
    /// The trajectory fixture's GMR samples ([`crate::wire::table::TrajectorySample`]).
    Trajectory,
    /// Guide `i` (`i < MAX_GUIDES`) of seed 001's library
    /// ([`crate::wire::table::GuideSample`]).
    Guide(u8),
    /// The controller configuration: the postcard bytes of one [`crate::config::Config`]
    /// ([`crate::wire::table::encode_config`] / [`crate::wire::table::decode_config`]).
    Config,
}

impl TableKind {
    /// True when the guide index is in range.
    pub const fn is_valid(self) -> bool {
        match self {
            TableKind::Trajectory | TableKind::Config => true,
            TableKind::Guide(i) => i < MAX_GUIDES,
        }
    }
}

/// Start of a table upload.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
pub struct TableBegin {
    /// Target table.
    pub kind: TableKind,
    /// Upload version: every chunk and the commit carry it.
    pub version: u16,
    /// Bytes of table data that follow in chunks.
    pub total_len: u32,
    /// CRC-32C of those bytes ([`crate::wire::crc32c`]).
    pub crc32: u32,
}

/// One chunk of table data; chunks carry `seq` 0, 1, 2 … and all but the last are full.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
pub struct TableChunk {
    /// Upload version.
    pub version: u16,
    /// Chunk index.
    pub seq: u16,
    /// Table bytes `seq·TABLE_CHUNK_LEN ..`.
    pub bytes: Vec<u8, TABLE_CHUNK_LEN>,
}

/// End of a table upload: the controller checks length and CRC and swaps the table in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
pub struct TableCommit {
    /// Upload version.
    pub version: u16,
}

/// Table accepted and in use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
pub struct TableAck {
    /// Table that was replaced.
    pub kind: TableKind,
    /// Upload version.
    pub version: u16,
}

/// Why the controller rejected an upload.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
#[non_exhaustive]
pub enum NackReason {
    /// A chunk or commit for a version that no `TableBegin` started.
    UnknownVersion,
    /// A chunk was skipped or repeated.
    OutOfOrder,
    /// `total_len` exceeds the controller's table capacity.
    TooLong,
    /// The committed byte count differs from `total_len`.
    LengthMismatch,
    /// The CRC of the bytes differs from `TableBegin::crc32`.
    CrcMismatch,
    /// The bytes are not a valid table of that kind (for [`TableKind::Config`]: not a postcard
    /// [`crate::config::Config`], or one that [`crate::config::Config::validate`] rejects).
    DecodeFailed,
    /// Unknown table kind or guide index.
    InvalidKind,
    /// The controller cannot take the upload now: another upload is in progress.
    Busy,
    /// A configuration asks for more than the firmware's compiled safety envelope allows
    /// (a stiffness, force, torque or timeout above its ceiling).
    OutsideEnvelope,
    /// The version is not newer than the one of the table in use (versions must increase).
    StaleVersion,
}

/// Table rejected; the previous table stays in use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
pub struct TableNack {
    /// Upload version.
    pub version: u16,
    /// Why.
    pub reason: NackReason,
}

macro_rules! message_enum {
    ($( $name:ident $(($param:ident $field:ident))? = $base:ident => $sender:expr, $encoding:ident; )*) => {
        /// Any message of the protocol.
        #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
        #[allow(missing_docs)]
        pub enum Message {
            $( $name($name), )*
        }

        impl Message {
            /// The kind (and so the identifier) this message is sent under.
            pub fn kind(&self) -> MessageKind {
                match self {
                    $( Message::$name(_m) => MessageKind::$name $((_m.$field))?, )*
                }
            }
        }
    };
}
message_table!(message_enum);

impl Message {
    /// The 11-bit identifier this message is sent under.
    pub fn id(&self) -> u16 {
        self.kind().id()
    }

    /// True when every float in the message is finite (NaN and ±∞ are not sent).
    pub fn is_finite(&self) -> bool {
        fn all(xs: &[f32]) -> bool {
            xs.iter().all(|x| x.is_finite())
        }
        match self {
            Message::JointState(m) => all(&m.q) && all(&m.dq),
            Message::TorqueCommand(m) => all(&m.tau),
            Message::Telemetry(m) => {
                all(&m.wrench) && all(&[m.top_weight, m.init_weight, m.assistance, m.tank])
            }
            Message::VisionExpert(m) => all(&m.mean) && all(&m.cov_upper),
            Message::Sync(_)
            | Message::GuideTelemetry(_)
            | Message::Status(_)
            | Message::VisionFrameEnd(_)
            | Message::VisionRemove(_)
            | Message::VisionClear(_)
            | Message::TableBegin(_)
            | Message::TableChunk(_)
            | Message::TableCommit(_)
            | Message::TableAck(_)
            | Message::TableNack(_)
            | Message::FreshnessSync(_)
            | Message::LoopTiming(_) => true,
        }
    }

    /// True when the enum-like fields hold values the protocol defines (guide index in range).
    pub fn is_valid(&self) -> bool {
        match self {
            Message::TableBegin(m) => m.kind.is_valid(),
            Message::TableAck(m) => m.kind.is_valid(),
            Message::GuideTelemetry(m) => m.is_consistent(),
            _ => true,
        }
    }
}

/// Largest payload of a single CAN FD frame.
const FD: usize = crate::frame::MAX_FD_LEN;

// Single-frame postcard messages fit one CAN FD frame in the worst case.
const _: () = assert!(Telemetry::POSTCARD_MAX_SIZE <= FD);
const _: () = assert!(GuideTelemetry::POSTCARD_MAX_SIZE == 54);
const _: () = assert!(VisionFrameEnd::POSTCARD_MAX_SIZE <= FD);
const _: () = assert!(VisionRemove::POSTCARD_MAX_SIZE <= FD);
const _: () = assert!(VisionClear::POSTCARD_MAX_SIZE <= FD);
const _: () = assert!(TableBegin::POSTCARD_MAX_SIZE <= FD);
const _: () = assert!(TableChunk::POSTCARD_MAX_SIZE <= FD);
const _: () = assert!(TableCommit::POSTCARD_MAX_SIZE <= FD);
const _: () = assert!(TableAck::POSTCARD_MAX_SIZE <= FD);
const _: () = assert!(TableNack::POSTCARD_MAX_SIZE <= FD);
const _: () = assert!(FreshnessSync::POSTCARD_MAX_SIZE <= FD);
const _: () = assert!(LoopTiming::POSTCARD_MAX_SIZE <= FD);
const _: () = assert!(LOOP_TIMING_EVERY <= u8::MAX as u32);
// The fixed-layout messages would also fit as postcard (host logs may store them so).
const _: () = assert!(Sync::POSTCARD_MAX_SIZE <= FD);
const _: () = assert!(JointState::POSTCARD_MAX_SIZE <= FD);
const _: () = assert!(TorqueCommand::POSTCARD_MAX_SIZE <= FD);
const _: () = assert!(Status::POSTCARD_MAX_SIZE <= FD);
// That the multi-frame message fits the fragmentation layer is asserted in `codec`, which
// depends on this module (not the other way round).
