//! The controller: one pure, allocation-free `step(now, inputs) -> outputs` per control tick.
//!
//! Data flow of a tick (seed 000 Fig. 2 and §IV–V):
//!
//! 1. apply vision updates to the [`ExpertSet`], drop faded experts;
//! 2. joint states → TCP pose, twist, Jacobian of both arms ([`teleop::arm_state`]);
//! 3. visual-servoing MoE (eq. (7)–(10), (17)–(18)) → `μ_VS, Σ_VS` → stiffness (eq. (11)) →
//!    `w_VS = K_VS log_xee(μ_VS)` (eq. (3));
//! 4. trajectory expert from the GMR table (§V-A) → `w_PB = K_PB log_xee(μ_PB)`;
//! 5. PoE at wrench level (eq. (15)–(16)) with `Σ_VF,j = Σ_j` (§V-B) → `ŵ_VF`, plus the
//!    weighted force of the library of guides of seed 001 (eq. (6)–(7), (20)–(23), see
//!    [`crate::guides`]) added to its force part;
//! 6. coupling (eq. (1)) and reflection (eq. (2)); `τ = Jᵀw` for both arms;
//! 7. guards: non-finite → zero, wrench and torque saturation, torque-rate limit.
//!
//! The controller never reads a clock (time is the `now_us` argument), never allocates and
//! never panics; its state lives in fixed-capacity fields. A missing joint state for
//! `joint_timeout_ticks` ticks puts it in [`Mode::Safe`] (no fixture, no coupling, joint
//! damping only); when data returns it ramps the wrenches back in over `recover_ramp`.
//! With `Config::comanipulation` (seed 001's direct co-manipulation, no input device) only the
//! remote arm is watched and commanded: no coupling, zero input torques.

use heapless::Vec;
use nalgebra::{Matrix6, SVector, Vector6};
use serde::{Deserialize, Serialize};
use shared::Pose;
use shared::gaussian::product;
use shared::kinematics::ArmModel;

use crate::config::{Config, ConfigError};
use crate::envelope::Envelope;
use crate::guides::{BadGuideIndex, GuideLibrary, GuideLoadError, GuideTable, MAX_GUIDES};
use crate::safety;
use crate::teleop::{self, ArmState};
use crate::trajectory::{self, TrajectoryTable};
use crate::vision::{self, ExpertError, ExpertSet, MAX_COMPONENTS};
use shared::wire::table::GuideSample;

/// One arm's joint measurement. serde: the golden scenario records it (postcard).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct JointState {
    /// Joint positions (rad).
    pub q: [f32; 7],
    /// Joint velocities (rad/s).
    pub dq: [f32; 7],
}

impl JointState {
    fn is_finite(&self) -> bool {
        self.q.iter().chain(self.dq.iter()).all(|x| x.is_finite())
    }
}

/// An update of the vision expert set, as decoded from the camera computer's messages.
/// serde: the golden scenario records it (postcard).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum VisionInput {
    /// Insert or replace expert `id`: mean `[x, y, z, qw, qx, qy, qz]`, Σ as row-major upper triangle.
    Upsert {
        /// Track id.
        id: u16,
        /// Mean pose.
        mean: [f32; 7],
        /// Upper triangle of the 6×6 tangent covariance.
        cov_upper: [f32; 21],
    },
    /// Remove expert `id`.
    Remove {
        /// Track id.
        id: u16,
    },
    /// Remove all experts.
    Clear,
}

/// What arrived since the previous tick.
#[derive(Debug, Clone, Copy, Default)]
pub struct Inputs<'a> {
    /// Remote arm joint state, if one arrived this tick.
    pub remote: Option<JointState>,
    /// Input-device joint state, if one arrived this tick.
    pub input: Option<JointState>,
    /// Vision updates, in arrival order.
    pub vision: &'a [VisionInput],
    /// Reasons from outside the controller to hold the safe state this tick
    /// ([`shared::wire::messages::safe_reasons`]: not configured, a drive fault, a stall, a bus
    /// fault, shutdown); 0 for none. The node sets them; the controller adds its own
    /// (joint-state timeout, implausible state) in [`Status::safe_reasons`].
    pub hold: u16,
}

/// Operating mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Mode {
    /// No (fresh) joint state from an arm: damping only.
    #[default]
    Safe,
    /// Normal operation.
    Running,
}

/// Status bits of [`Status::flags`].
pub mod flags {
    /// The remote arm's joint state is missing this tick (held from the last one) or stale.
    pub const REMOTE_STALE: u32 = 1 << 0;
    /// The input device's joint state is missing this tick or stale.
    pub const INPUT_STALE: u32 = 1 << 1;
    /// The visual-servoing fixture contributed this tick.
    pub const VISION_ACTIVE: u32 = 1 << 2;
    /// The trajectory fixture contributed this tick.
    pub const TRAJECTORY_ACTIVE: u32 = 1 << 3;
    /// The fixture wrench was saturated.
    pub const VF_SATURATED: u32 = 1 << 4;
    /// An end-effector wrench was saturated.
    pub const EE_SATURATED: u32 = 1 << 5;
    /// A joint torque was clamped to its limit.
    pub const TORQUE_CLAMPED: u32 = 1 << 6;
    /// The torque-rate limit acted.
    pub const RATE_LIMITED: u32 = 1 << 7;
    /// A non-finite intermediate was replaced by zero.
    pub const NONFINITE: u32 = 1 << 8;
    /// A vision update was rejected (invalid or capacity) this tick.
    pub const EXPERT_REJECTED: u32 = 1 << 9;
    /// A joint state was rejected as non-finite this tick.
    pub const JOINT_REJECTED: u32 = 1 << 10;
    /// Wrenches are being ramped back in after the safe state.
    pub const RAMPING: u32 = 1 << 11;
    /// The library of guides (seed 001) contributed a non-zero weight this tick.
    pub const GUIDES_ACTIVE: u32 = 1 << 12;
    /// The fixture wrench's rate limit acted (a change is being blended in).
    pub const SLEW_LIMITED: u32 = 1 << 13;
    /// The energy tank is low: the fixture wrench is scaled down.
    pub const TANK_LOW: u32 = 1 << 14;
    /// A joint state was rejected as implausible (limits, velocity) this tick.
    pub const JOINT_IMPLAUSIBLE: u32 = 1 << 15;
}

/// Mode and flags of one tick.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Status {
    /// Operating mode.
    pub mode: Mode,
    /// [`flags`] bits.
    pub flags: u32,
    /// Wrench ramp factor in [0, 1] (1 in steady operation).
    pub ramp: f32,
    /// Why the controller is in the safe state ([`shared::wire::messages::safe_reasons`]),
    /// 0 while running.
    pub safe_reasons: u16,
    /// Energy left in the fixtures' tank (J).
    pub tank: f32,
}

pub use shared::counters::ControllerCounters as Counters;

/// Everything the tick computed, for telemetry and tests.
#[derive(Debug, Clone, Default)]
pub struct Telemetry {
    /// Remote TCP pose `x_ee`.
    pub x_ee: [f32; 7],
    /// Fused fixture wrench `ŵ_VF` (after saturation).
    pub w_vf: [f32; 6],
    /// Visual-servoing wrench `w_VS` (zero if inactive).
    pub w_vs: [f32; 6],
    /// Trajectory wrench `w_PB` (zero if inactive).
    pub w_pb: [f32; 6],
    /// Trajectory contribution to the fused wrench: `Σ̂ Σ_PB⁻¹ w_PB` (zero if not fused).
    pub w_pb_in_poe: [f32; 6],
    /// Commanded remote end-effector wrench (eq. (1)).
    pub w_remote: [f32; 6],
    /// Commanded input-device wrench (eq. (2)).
    pub w_input: [f32; 6],
    /// Visual-servoing attractor `μ_VS` (if active).
    pub mu_vs: Option<[f32; 7]>,
    /// Diagonal of `Σ_VS` (if active).
    pub sigma_vs_diag: [f32; 6],
    /// Diagonal of `K_VS` (eq. (11)).
    pub k_vs_diag: [f32; 6],
    /// Trajectory attractor `μ_PB` (if active).
    pub mu_pb: Option<[f32; 7]>,
    /// Interpolated normalised time of the trajectory expert.
    pub traj_t: f32,
    /// Normalised gates `(id, ĥ)`; the initialisation expert has id `u16::MAX`, last.
    pub gates: Vec<(u16, f32), MAX_COMPONENTS>,
    /// Resultant guide force `F_res` of seed 001 eq. (21)/(23), N (zero if inactive); it is
    /// included in `w_vf`.
    pub w_guides: [f32; 3],
    /// Per-guide weight of its force in `F_res` (0 for an empty slot).
    pub guide_weights: [f32; MAX_GUIDES],
    /// Per-guide phase `s_vm` (0 for an empty slot).
    pub guide_phase: [f32; MAX_GUIDES],
    /// Bit `n`: guide slot `n` holds a guide (not being removed).
    pub guides_loaded: u8,
}

/// The outputs of one tick.
#[derive(Debug, Clone, Default)]
pub struct Outputs {
    /// Remote arm joint torques (N·m).
    pub tau_remote: [f32; 7],
    /// Input-device joint torques (N·m).
    pub tau_input: [f32; 7],
    /// Mode and flags.
    pub status: Status,
    /// Intermediate results.
    pub telemetry: Telemetry,
}

/// Id reported for the initialisation expert in [`Telemetry::gates`].
pub const INIT_EXPERT_ID: u16 = u16::MAX;

/// Per-tick timing facts the Cartesian part needs.
#[derive(Debug, Clone, Copy)]
struct Tick {
    /// Measured (clamped) period, s.
    dt: f32,
    /// The remote arm's joint state arrived this tick (not held from an earlier one).
    remote_fresh: bool,
}

#[derive(Debug, Clone, Copy, Default)]
struct ArmChannel {
    last: Option<JointState>,
    missing: u32,
    prev_tau: [f32; 7],
    /// Ticks the channel stays in fault after an implausible state (counts down on good
    /// states only).
    bad_hold: u32,
}

/// Good joint states in a row an arm needs after an implausible one before the controller
/// leaves the safe state (then the wrenches ramp in over `recover_ramp`).
pub const IMPLAUSIBLE_HOLD_TICKS: u32 = 100;

/// Margin beyond the arm model's position limits (rad) before a joint position is
/// implausible: the drives' own stops let a joint overshoot a little.
pub const POSITION_MARGIN: f32 = 0.1;

/// Factor on the arm model's velocity limits beyond which a joint velocity is implausible.
pub const VELOCITY_FACTOR: f32 = 1.5;

use shared::wire::messages::safe_reasons;

/// The range of joint states an arm can be in, from its model's limits (computed once per
/// configuration, not per tick).
#[derive(Debug, Clone, Copy, Default)]
struct Plausible {
    q_lo: [f32; 7],
    q_hi: [f32; 7],
    dq_max: [f32; 7],
}

impl Plausible {
    fn of(limits: &shared::kinematics::JointLimits<f32>) -> Self {
        Self {
            q_lo: limits.position_min.map(|q| q - POSITION_MARGIN),
            q_hi: limits.position_max.map(|q| q + POSITION_MARGIN),
            dq_max: limits.velocity_max.map(|dq| dq * VELOCITY_FACTOR),
        }
    }

    /// True when `s` is a state the arm can be in: inside the position limits (with
    /// [`POSITION_MARGIN`]) and below [`VELOCITY_FACTOR`] times the velocity limits.
    /// Comparisons are false for NaN, so a non-finite entry fails.
    fn holds(&self, s: &JointState) -> bool {
        let mut ok = true;
        for ((q, dq), ((lo, hi), dq_max)) in
            s.q.iter()
                .zip(&s.dq)
                .zip(self.q_lo.iter().zip(&self.q_hi).zip(&self.dq_max))
        {
            ok &= q >= lo && q <= hi;
            ok &= *dq <= *dq_max && *dq >= -*dq_max;
        }
        ok
    }
}

/// The fixture controller. All state is inline and fixed-size.
#[derive(Debug, Clone)]
pub struct Controller {
    cfg: Config,
    x_targ: Pose<f32>,
    reg: Pose<f32>,
    torque_limit: [[f32; 7]; 2],
    arms: [ArmModel<f32>; 2],
    channels: [ArmChannel; 2],
    experts: ExpertSet,
    table: Option<TrajectoryTable>,
    guides: GuideLibrary,
    last_now: Option<u64>,
    mode: Mode,
    ramp: f32,
    counters: Counters,
    /// The fixture wrench of the last tick after blending, before the tank's scale.
    w_vf_prev: Vector6<f32>,
    /// The fixture wrench the arm felt last tick (after the tank's scale), for the tank.
    w_vf_applied: Vector6<f32>,
    tank: crate::tank::Tank,
    plausible: [Plausible; 2],
    /// Energy the coupling's damper dissipated in the last period (J), for the tank.
    dissipated: f32,
    env: Envelope,
}

fn to6(v: &Vector6<f32>) -> [f32; 6] {
    [v[0], v[1], v[2], v[3], v[4], v[5]]
}

fn diag6(m: &Matrix6<f32>) -> [f32; 6] {
    [
        m[(0, 0)],
        m[(1, 1)],
        m[(2, 2)],
        m[(3, 3)],
        m[(4, 4)],
        m[(5, 5)],
    ]
}

impl Controller {
    /// A controller for a remote arm and an input device with the given kinematic models.
    /// Their tool transforms are replaced by the configuration's `remote_tool` and
    /// `input_tool` (here and on every [`Controller::set_config`]).
    ///
    /// # Errors
    /// [`ConfigError`] if the configuration is invalid.
    pub fn new(
        cfg: Config,
        remote: ArmModel<f32>,
        input: ArmModel<f32>,
    ) -> Result<Self, ConfigError> {
        Self::build(cfg, remote, input, Envelope::COMPILED)
    }

    /// [`Controller::new`] inside another envelope: equation-level tests and benchmarks use
    /// [`Envelope::UNBOUNDED`] to see the paper's equations without the guards.
    ///
    /// # Errors
    /// As [`Controller::new`].
    #[cfg(feature = "workloads")]
    pub fn with_envelope(
        cfg: Config,
        remote: ArmModel<f32>,
        input: ArmModel<f32>,
        env: Envelope,
    ) -> Result<Self, ConfigError> {
        Self::build(cfg, remote, input, env)
    }

    fn build(
        cfg: Config,
        remote: ArmModel<f32>,
        input: ArmModel<f32>,
        env: Envelope,
    ) -> Result<Self, ConfigError> {
        let mut c = Self::blank(cfg, remote, input, env);
        c.set_config(cfg)?;
        Ok(c)
    }

    /// [`Controller::new`] built where it lives: a target keeps its controller (60 KB) in a
    /// static, and a by-value constructor would pass it through the stack (twice, with the
    /// `Result`). The fields are written straight into `slot`, then configured there.
    ///
    /// # Errors
    /// As [`Controller::new`]; `slot` then holds an unconfigured controller the caller must
    /// not use (it stays a `MaybeUninit` to them).
    pub fn place(
        slot: &mut core::mem::MaybeUninit<Self>,
        cfg: Config,
        remote: ArmModel<f32>,
        input: ArmModel<f32>,
    ) -> Result<&mut Self, ConfigError> {
        let c = slot.write(Self::blank(cfg, remote, input, Envelope::COMPILED));
        c.set_config(cfg)?;
        Ok(c)
    }

    /// [`Controller::blank`] in the compiled envelope, for [`crate::node::Node::place`]: the
    /// caller must call [`Controller::set_config`] before the first tick.
    #[inline(always)]
    pub(crate) fn blank_compiled(cfg: Config, remote: ArmModel<f32>, input: ArmModel<f32>) -> Self {
        Self::blank(cfg, remote, input, Envelope::COMPILED)
    }

    /// The fields before [`Controller::set_config`]; inlined into [`Controller::place`] so
    /// that the optimiser writes them into the slot instead of a temporary.
    #[inline(always)]
    fn blank(cfg: Config, remote: ArmModel<f32>, input: ArmModel<f32>, env: Envelope) -> Self {
        Self {
            cfg,
            x_targ: Pose::identity(),
            reg: Pose::identity(),
            torque_limit: [[0.0; 7]; 2],
            arms: [remote, input],
            channels: [ArmChannel::default(); 2],
            experts: ExpertSet::new(),
            table: None,
            guides: GuideLibrary::new(),
            last_now: None,
            mode: Mode::Safe,
            ramp: 0.0,
            counters: Counters::default(),
            w_vf_prev: Vector6::zeros(),
            w_vf_applied: Vector6::zeros(),
            tank: crate::tank::Tank::new(cfg.tank_capacity),
            dissipated: 0.0,
            plausible: [Plausible::default(); 2],
            env,
        }
    }

    /// Two LWR4 models with the default configuration.
    ///
    /// # Errors
    /// Never for the default configuration; kept fallible for symmetry with [`Controller::new`].
    pub fn lwr4_default() -> Result<Self, ConfigError> {
        Self::new(Config::default(), ArmModel::lwr4(), ArmModel::lwr4())
    }

    /// Replaces the configuration after validating it and checking it against the
    /// compiled envelope ([`crate::envelope::check`]); the old one stays on error. The
    /// fixture wrench blends to what the new configuration gives at `vf_slew_*`.
    ///
    /// # Errors
    /// [`ConfigError`] naming the bad parameter ([`ConfigError::OutsideEnvelope`] for one
    /// above its ceiling).
    pub fn set_config(&mut self, cfg: Config) -> Result<(), ConfigError> {
        cfg.validate()?;
        self.env.check(&cfg)?;
        self.x_targ = Pose::from_array(cfg.x_targ).map_err(|_| ConfigError::BadPose("x_targ"))?;
        self.reg = Pose::from_array(cfg.input_to_remote)
            .map_err(|_| ConfigError::BadPose("input_to_remote"))?;
        // The end effectors the fixtures act on: the configured tools on the flange.
        let remote = self.arms[0]
            .with_tool(
                Pose::from_array(cfg.remote_tool)
                    .map_err(|_| ConfigError::BadPose("remote_tool"))?,
            )
            .map_err(|_| ConfigError::BadPose("remote_tool"))?;
        let input = self.arms[1]
            .with_tool(
                Pose::from_array(cfg.input_tool).map_err(|_| ConfigError::BadPose("input_tool"))?,
            )
            .map_err(|_| ConfigError::BadPose("input_tool"))?;
        self.arms = [remote, input];
        for (arm, lim) in self.arms.iter().zip(self.torque_limit.iter_mut()) {
            let model = &arm.limits().torque_max;
            for ((l, cfg_max), (model_max, env_max)) in lim
                .iter_mut()
                .zip(&cfg.max_torque)
                .zip(model.iter().zip(&self.env.max_torque))
            {
                *l = cfg_max.min(*model_max).min(*env_max);
            }
        }
        self.tank.set_capacity(cfg.tank_capacity);
        for (p, arm) in self.plausible.iter_mut().zip(self.arms.iter()) {
            *p = Plausible::of(arm.limits());
        }
        self.cfg = cfg;
        Ok(())
    }

    /// Returns the controller to the state of a new one with the same models, configuration
    /// and table: no experts, no joint data, safe mode, zero ramp and torques, zero counters.
    /// In place, so a target can reuse one statically allocated controller.
    pub fn reset(&mut self) {
        self.channels = [ArmChannel::default(); 2];
        self.experts.clear();
        self.last_now = None;
        self.mode = Mode::Safe;
        self.ramp = 0.0;
        self.counters = Counters::default();
        self.w_vf_prev = Vector6::zeros();
        self.w_vf_applied = Vector6::zeros();
        self.tank = crate::tank::Tank::new(self.cfg.tank_capacity);
        self.dissipated = 0.0;
    }

    /// The active configuration.
    pub fn config(&self) -> &Config {
        &self.cfg
    }

    /// The envelope this controller enforces ([`Envelope::COMPILED`] in every product
    /// build).
    pub fn envelope(&self) -> &Envelope {
        &self.env
    }

    /// Installs a validated trajectory table (the double buffering of uploads happens in the
    /// protocol layer; this swap is atomic for the tick).
    pub fn set_table(&mut self, table: TrajectoryTable) {
        self.table = Some(table);
    }

    /// Builds and installs a trajectory table in place ([`TrajectoryTable::refill`]): the
    /// same result as `set_table(TrajectoryTable::from_samples(..)?)` without moving 20 KB
    /// through the stack. On error no table is installed (the fixture becomes inactive).
    ///
    /// # Errors
    /// [`trajectory::TableError`] as [`TrajectoryTable::from_samples`].
    pub fn load_table<I>(&mut self, version: u16, samples: I) -> Result<(), trajectory::TableError>
    where
        I: IntoIterator<Item = (f32, [f32; 7], Matrix6<f32>)>,
    {
        let t = self.table.get_or_insert_with(TrajectoryTable::default);
        let r = t.refill(version, samples);
        if r.is_err() {
            self.table = None;
        }
        r
    }

    /// Removes the trajectory table (the trajectory fixture becomes inactive).
    pub fn clear_table(&mut self) {
        self.table = None;
    }

    /// The active trajectory table.
    pub fn table(&self) -> Option<&TrajectoryTable> {
        self.table.as_ref()
    }

    /// Installs a validated guide in slot `index` (seed 001 library), replacing the one there;
    /// its phase is reset to the projection of the end effector onto the new rail at the next
    /// tick. Atomic for the tick.
    ///
    /// # Errors
    /// [`BadGuideIndex`] for `index ≥ MAX_GUIDES` (nothing changes).
    pub fn set_guide(&mut self, index: usize, table: GuideTable) -> Result<(), BadGuideIndex> {
        self.guides.set(index, table)
    }

    /// Builds and installs a guide in slot `index` in place ([`GuideLibrary::load`]): the
    /// same result as `set_guide(index, GuideTable::from_samples(version, ..)?)` without
    /// moving a 4 KB table through the stack. On a rejected table the slot is left empty.
    ///
    /// # Errors
    /// [`GuideLoadError`]: a bad slot index (nothing changes) or a rejected table.
    pub fn load_guide<I>(
        &mut self,
        index: usize,
        version: u16,
        samples: I,
    ) -> Result<(), GuideLoadError>
    where
        I: IntoIterator<Item = GuideSample>,
    {
        self.guides.load(index, version, samples)
    }

    /// Empties the library of guides at once, without a fade ([`GuideLibrary::clear`]):
    /// with [`Controller::reset`] and [`Controller::clear_table`], the state of a new
    /// controller (a replay starting a new scenario on the same controller).
    pub fn clear_guides(&mut self) {
        self.guides.clear();
    }

    /// Removes the guide in slot `index`: its force fades out over `guide_fade`. Returns
    /// whether there was one.
    ///
    /// # Errors
    /// [`BadGuideIndex`] for `index ≥ MAX_GUIDES`.
    pub fn remove_guide(&mut self, index: usize) -> Result<bool, BadGuideIndex> {
        self.guides.remove(index)
    }

    /// The library of guides.
    pub fn guides(&self) -> &GuideLibrary {
        &self.guides
    }

    /// The tracked vision experts.
    pub fn experts(&self) -> &ExpertSet {
        &self.experts
    }

    /// Event counters.
    pub fn counters(&self) -> &Counters {
        &self.counters
    }

    /// Runs one control tick at controller time `now_us` (µs, monotonic).
    pub fn step(&mut self, now_us: u64, inputs: &Inputs<'_>) -> Outputs {
        let cfg = self.cfg;
        let mut out = Outputs::default();
        let mut fl = 0u32;
        self.counters.ticks = self.counters.ticks.saturating_add(1);

        // Period from the time argument, clamped against clock jumps. Written out rather than
        // `f32::clamp`, which panics for `min > max` — impossible for a validated config, but
        // not provable to the optimiser; this keeps the tick free of panic paths.
        // The first tick has no measured period: its torques may not step at all (the
        // rate limit's bound is the time that really passed, never an assumed one).
        let measured = self.last_now.is_some();
        let dt = match self.last_now {
            Some(prev) => {
                let (x, hi) = (now_us.saturating_sub(prev) as f32 * 1e-6, 4.0 * cfg.period);
                if x < 0.0 {
                    0.0
                } else if x > hi {
                    hi
                } else {
                    x
                }
            }
            None => cfg.period,
        };
        self.last_now = Some(now_us);

        // 1. Vision updates.
        for v in inputs.vision {
            let r = match *v {
                VisionInput::Upsert {
                    id,
                    mean,
                    cov_upper,
                } => self.experts.upsert(id, now_us, &mean, &cov_upper),
                VisionInput::Remove { id } => {
                    self.experts.remove(id);
                    Ok(())
                }
                VisionInput::Clear => {
                    self.experts.clear();
                    Ok(())
                }
            };
            match r {
                Ok(()) => {}
                Err(ExpertError::Full) => {
                    self.counters.experts_full = self.counters.experts_full.saturating_add(1);
                    fl |= flags::EXPERT_REJECTED;
                }
                Err(_) => {
                    self.counters.experts_invalid = self.counters.experts_invalid.saturating_add(1);
                    fl |= flags::EXPERT_REJECTED;
                }
            }
        }
        self.experts.prune(now_us, &cfg);

        // 2. Joint states and the watchdog. In co-manipulation the input channel is not
        // watched: there is no input device (`Config::comanipulation`).
        let watched = if cfg.comanipulation { 1 } else { 2 };
        for (i, ((js, range), ch)) in [inputs.remote, inputs.input]
            .into_iter()
            .zip(self.plausible.iter())
            .zip(self.channels.iter_mut())
            .enumerate()
            .take(watched)
        {
            match js {
                Some(s) if range.holds(&s) => {
                    ch.last = Some(s);
                    ch.missing = 0;
                    ch.bad_hold = ch.bad_hold.saturating_sub(1);
                }
                other => {
                    if let Some(s) = other {
                        // An implausible state is a sensor or drive fault, not a lost
                        // frame: the arm goes to the safe state at once, and comes back
                        // only after IMPLAUSIBLE_HOLD_TICKS good states.
                        if s.is_finite() {
                            self.counters.joints_implausible =
                                self.counters.joints_implausible.saturating_add(1);
                            fl |= flags::JOINT_IMPLAUSIBLE;
                        } else {
                            self.counters.joints_invalid =
                                self.counters.joints_invalid.saturating_add(1);
                            fl |= flags::JOINT_REJECTED;
                        }
                        ch.bad_hold = IMPLAUSIBLE_HOLD_TICKS;
                        ch.last = None;
                    }
                    ch.missing = ch.missing.saturating_add(1);
                    fl |= if i == 0 {
                        flags::REMOTE_STALE
                    } else {
                        flags::INPUT_STALE
                    };
                }
            }
        }
        let timeout = cfg
            .joint_timeout_ticks
            .min(self.env.max_joint_timeout_ticks);
        let fresh = |ch: &ArmChannel| ch.last.is_some() && ch.missing < timeout;
        let mut reasons = inputs.hold;
        for ch in self.channels.iter().take(watched) {
            if ch.bad_hold > 0 {
                reasons |= safe_reasons::IMPLAUSIBLE_STATE;
            }
            if !fresh(ch) {
                reasons |= safe_reasons::JOINT_TIMEOUT;
            }
        }
        if inputs.hold != 0 {
            self.counters.held_safe = self.counters.held_safe.saturating_add(1);
        }
        let healthy = reasons == 0;
        match (self.mode, healthy) {
            (Mode::Running, false) => {
                self.mode = Mode::Safe;
                self.ramp = 0.0;
                self.w_vf_prev = Vector6::zeros();
                self.w_vf_applied = Vector6::zeros();
                self.dissipated = 0.0;
                self.counters.safe_entries = self.counters.safe_entries.saturating_add(1);
            }
            (Mode::Safe, true) => {
                self.mode = Mode::Running;
                self.ramp = 0.0;
                // The arm may have moved while the phases were frozen.
                self.guides.reproject_all();
            }
            _ => {}
        }
        if self.mode == Mode::Running {
            self.ramp = if cfg.recover_ramp > 0.0 {
                (self.ramp + dt / cfg.recover_ramp).min(1.0)
            } else {
                1.0
            };
            if self.ramp < 1.0 {
                fl |= flags::RAMPING;
            }
        }

        // Guide fades: the library's force fades out while the remote state is held (not
        // fresh this tick), in the safe state and when the fixture is disabled.
        let remote_fresh = self.channels[0].missing == 0;
        self.guides.advance_fades(
            dt,
            cfg.enable.guides && remote_fresh && self.mode == Mode::Running,
            &cfg,
        );
        out.telemetry.guides_loaded = self.guides.loaded_mask();
        for (i, s) in out.telemetry.guide_phase.iter_mut().enumerate() {
            *s = self.guides.phase(i).unwrap_or(0.0);
        }

        let mut target = [[0.0f32; 7]; 2];
        if self.mode == Mode::Running {
            let input = if cfg.comanipulation {
                None
            } else {
                self.channels[1].last
            };
            if let Some(rs) = self.channels[0].last
                && (cfg.comanipulation || input.is_some())
            {
                let remote = teleop::arm_state(&self.arms[0], &rs.q, &rs.dq);
                let input = input.map(|is| teleop::arm_state(&self.arms[1], &is.q, &is.dq));
                let tick = Tick { dt, remote_fresh };
                self.cartesian(
                    &remote,
                    input.as_ref(),
                    tick,
                    &mut out.telemetry,
                    &mut fl,
                    &mut target,
                );
            }
        } else {
            // Safe state: joint damping on fresh data only, nothing else (the input channel
            // not at all in co-manipulation: its torques stay zero).
            for (tgt, ch) in target.iter_mut().zip(self.channels.iter()).take(watched) {
                if let (true, 0, Some(s)) = (fresh(ch), ch.bad_hold, ch.last) {
                    for (t, dq) in tgt.iter_mut().zip(s.dq) {
                        *t = -cfg.safe_damping * dq;
                    }
                }
            }
        }

        // 7. Torque guards: non-finite, limits, rate (the compiled ceiling bounds the rate
        // even if a configuration path were wrong).
        let max_step = if measured {
            cfg.max_torque_rate.min(self.env.max_torque_rate) * dt
        } else {
            0.0
        };
        // The two arms by value (not `zip` over the arrays' iterators, not indexing): LLVM
        // then lays out the loop as it did for the constant indices this replaces (zipping the
        // iterators cost 80 instructions in the M4F's worst tick).
        let [ch_remote, ch_input] = &mut self.channels;
        let [lim_remote, lim_input] = &self.torque_limit;
        for ((tgt, limit), ch) in target
            .iter()
            .zip([lim_remote, lim_input])
            .zip([ch_remote, ch_input])
        {
            let mut t = SVector::<f32, 7>::from_column_slice(tgt);
            if safety::zero_if_nonfinite(&mut t) {
                fl |= flags::NONFINITE;
                self.counters.nonfinite = self.counters.nonfinite.saturating_add(1);
            }
            let mut t: [f32; 7] = t.into();
            if safety::clamp_torques(&mut t, limit) {
                fl |= flags::TORQUE_CLAMPED;
            }
            let mut limited = [0.0; 7];
            if safety::rate_limit(&t, &ch.prev_tau, max_step, &mut limited) {
                fl |= flags::RATE_LIMITED;
            }
            // prev_tau is within the limits, so the rate-limited value is too; clamp anyway in
            // case the limits were lowered by a new configuration.
            safety::clamp_torques(&mut limited, limit);
            ch.prev_tau = limited;
        }
        out.tau_remote = self.channels[0].prev_tau;
        out.tau_input = self.channels[1].prev_tau;
        out.status = Status {
            mode: self.mode,
            flags: fl,
            ramp: self.ramp,
            safe_reasons: if self.mode == Mode::Safe { reasons } else { 0 },
            tank: self.tank.level(),
        };
        out
    }

    /// Steps 3–6 of the tick: fixtures, PoE, coupling and `τ = Jᵀw`. `input` is `None` in
    /// co-manipulation: no coupling, the input device's target torque stays zero.
    fn cartesian(
        &mut self,
        remote: &ArmState,
        input: Option<&ArmState>,
        tick: Tick,
        tel: &mut Telemetry,
        fl: &mut u32,
        target: &mut [[f32; 7]; 2],
    ) {
        let cfg = &self.cfg;
        let x_ee = remote.pose;
        tel.x_ee = x_ee.to_array();

        // 3. Visual-servoing fixture.
        let mut experts_w: Vec<Vector6<f32>, 2> = Vec::new();
        let mut experts_c: Vec<Matrix6<f32>, 2> = Vec::new();
        if cfg.enable.vision
            && let Some(m) = vision::moe(
                &x_ee,
                &self.experts,
                &self.x_targ,
                self.last_now.unwrap_or(0),
                cfg,
            )
        {
            let (w, k) = vision::wrench(&x_ee, &m, cfg);
            tel.mu_vs = Some(m.gaussian.mean().to_array());
            tel.sigma_vs_diag = diag6(m.gaussian.cov());
            tel.k_vs_diag = diag6(&k);
            tel.w_vs = to6(&w);
            for (e, &h) in self.experts.as_slice().iter().zip(m.weights.iter()) {
                let _ = tel.gates.push((e.id, h));
            }
            if let Some(&h) = m.weights.last() {
                let _ = tel.gates.push((INIT_EXPERT_ID, h));
            }
            if w.iter().all(|x| x.is_finite()) {
                let _ = experts_w.push(w);
                let _ = experts_c.push(decouple(m.gaussian.cov()));
                *fl |= flags::VISION_ACTIVE;
            }
        }

        // 4. Trajectory fixture.
        if cfg.enable.trajectory
            && let Some((mu, cov, t)) = self
                .table
                .as_ref()
                .and_then(|tb| trajectory::expert(tb, &x_ee))
        {
            let l = x_ee.log(&mu);
            let mut w = Vector6::zeros();
            for ((w, k), l) in w.iter_mut().zip(&cfg.k_pb).zip(l.iter()) {
                *w = k * l;
            }
            tel.mu_pb = Some(mu.to_array());
            tel.traj_t = t;
            tel.w_pb = to6(&w);
            if w.iter().all(|x| x.is_finite()) {
                let _ = experts_w.push(w);
                let _ = experts_c.push(decouple(&cov));
                *fl |= flags::TRAJECTORY_ACTIVE;
            }
        }

        // 5. PoE at wrench level (eq. (16), Σ_VF,j = Σ_j with its translation–rotation blocks
        //    decoupled, see `decouple`).
        let mut w_vf = match experts_w.as_slice() {
            [] => Vector6::zeros(),
            [w] => *w,
            _ => {
                // The trajectory's precision Σ_PB⁻¹, kept from the product's own factorisation.
                let mut p_pb = None;
                match product::product_6d_with(&experts_w, &experts_c, |j, p| {
                    if j == 1 {
                        p_pb = Some(*p);
                    }
                }) {
                    Ok((w, sigma)) => {
                        // The trajectory's share of the fused wrench, Σ̂ Σ_PB⁻¹ w_PB (for
                        // telemetry); symmetrised and checked as `cov::spd_inverse` does.
                        if let Some(p) = p_pb.map(|p| shared::gaussian::cov::symmetrize(&p))
                            && shared::gaussian::cov::is_finite(&p)
                            && let Some(w_pb) = experts_w.get(1)
                        {
                            tel.w_pb_in_poe = to6(&(sigma * p * w_pb));
                        }
                        w
                    }
                    Err(_) => {
                        *fl |= flags::NONFINITE;
                        self.counters.nonfinite = self.counters.nonfinite.saturating_add(1);
                        Vector6::zeros()
                    }
                }
            }
        };

        // 5b. Library of guides (seed 001): F_res of eq. (21)/(23) joins the force part. The
        // papers do not fuse seed 001 guides with seed 000's PoE; superposing the wrenches
        // keeps each fixture's own law, and the saturation below bounds the sum.
        if cfg.enable.guides || self.guides.gain() > 0.0 {
            let x_r = x_ee.position;
            let v_r = remote.twist.fixed_rows::<3>(0).into_owned();
            let g = self
                .guides
                .force(&x_r, &v_r, tick.dt, tick.remote_fresh, cfg);
            if g.nonfinite {
                *fl |= flags::NONFINITE;
                self.counters.nonfinite = self.counters.nonfinite.saturating_add(1);
            }
            let mut total_w = 0.0;
            for (i, r) in g.guides.iter().enumerate() {
                if let Some(r) = r {
                    if let (Some(w), Some(s)) =
                        (tel.guide_weights.get_mut(i), tel.guide_phase.get_mut(i))
                    {
                        *w = r.weight;
                        *s = r.s;
                    }
                    total_w += r.weight;
                }
            }
            if g.force.iter().all(|x| x.is_finite()) {
                tel.w_guides = [g.force.x, g.force.y, g.force.z];
                w_vf.x += g.force.x;
                w_vf.y += g.force.y;
                w_vf.z += g.force.z;
                if total_w > 0.0 {
                    *fl |= flags::GUIDES_ACTIVE;
                }
            } else {
                *fl |= flags::NONFINITE;
            }
        }
        if safety::zero_if_nonfinite(&mut w_vf) {
            *fl |= flags::NONFINITE;
        }
        if safety::saturate_wrench(&mut w_vf, cfg.max_vf_force, cfg.max_vf_moment) {
            *fl |= flags::VF_SATURATED;
        }
        // No jumps: whatever changed the fixture wrench (a new table, configuration, guide
        // or expert, an expert leaving, VisionClear, the ramp-in after the safe state), it
        // moves towards its new value at no more than the configured rate.
        let (slew_f, slew_m) = (
            cfg.vf_slew_force.min(self.env.max_vf_slew_force) * tick.dt,
            cfg.vf_slew_moment.min(self.env.max_vf_slew_moment) * tick.dt,
        );
        if safety::slew_wrench(&mut w_vf, &self.w_vf_prev, slew_f, slew_m) {
            *fl |= flags::SLEW_LIMITED;
            self.counters.slew_limited = self.counters.slew_limited.saturating_add(1);
        }
        self.w_vf_prev = w_vf;
        // 6a. Coupling (eq. (1)) and the power its damper dissipates.
        let (w_c, p_diss) = match input {
            Some(input) => teleop::coupling_and_dissipation(remote, input, &self.reg, cfg),
            None => (Vector6::zeros(), [0.0; 2]),
        };
        // Passivity: the energy the fixture delivered over the last period (the wrench the
        // arm felt times its twist) is drawn from the tank, the coupling damper's dissipation
        // refills it; a low tank scales the wrench.
        let scale = self.tank.step(
            &self.w_vf_applied,
            &remote.twist,
            tick.dt,
            cfg.tank_low,
            self.dissipated,
        );
        if scale < 1.0 {
            *fl |= flags::TANK_LOW;
            self.counters.tank_limited = self.counters.tank_limited.saturating_add(1);
        }
        let mut w_vf = w_vf * scale;
        // The compiled ceilings hold whatever the configuration says.
        if safety::saturate_wrench(&mut w_vf, self.env.max_vf_force, self.env.max_vf_moment) {
            *fl |= flags::VF_SATURATED;
        }
        self.w_vf_applied = w_vf * self.ramp;
        tel.w_vf = to6(&w_vf);

        // 6b. Reflection (eq. (2)), τ = Jᵀw.
        let mut w_remote = (w_c + w_vf) * self.ramp;
        let mut w_input = teleop::reflect(
            if cfg.reflect_vf { &w_remote } else { &w_c },
            &self.reg,
            cfg,
        ) * if cfg.reflect_vf { 1.0 } else { self.ramp };
        if input.is_none() {
            w_input = Vector6::zeros();
        }
        // The damper's power as applied: scaled by the ramp and by the saturation of either
        // side (the smaller factor: the dissipation both arms really see).
        let mut applied = [self.ramp; 2];
        for w in [&mut w_remote, &mut w_input] {
            if safety::zero_if_nonfinite(w) {
                *fl |= flags::NONFINITE;
                applied = [0.0; 2];
            }
            let k = safety::saturate_wrench_factors(
                w,
                cfg.max_ee_force.min(self.env.max_ee_force),
                cfg.max_ee_moment.min(self.env.max_ee_moment),
            );
            if k[0] < 1.0 || k[1] < 1.0 {
                *fl |= flags::EE_SATURATED;
            }
            for (a, k) in applied.iter_mut().zip(k) {
                *a = a.min(k * self.ramp);
            }
        }
        self.dissipated = (p_diss[0] * applied[0] + p_diss[1] * applied[1]) * tick.dt;
        tel.w_remote = to6(&w_remote);
        tel.w_input = to6(&w_input);
        target[0] = self.arms[0]
            .joint_torques(&remote.jacobian, &w_remote)
            .into();
        if let Some(input) = input {
            target[1] = self.arms[1].joint_torques(&input.jacobian, &w_input).into();
        }
    }
}

/// `Σ_j` for the PoE of eq. (16) with the translation–rotation cross-covariance removed:
/// force is fused with force and torque with torque.
///
/// Seed 000 sets `Σ_VF,j = Σ_j` "to keep the influence of the original spaces". With the full
/// 6×6 `Σ_j`, the product `Σ̂ Σ_j⁻¹` mixes metres and radians: a trajectory expert that pulls
/// with 12 N towards its (wrong) connector turns, through the position–orientation correlation
/// learned from the demonstrations, into about 2 N·m of torque on the tool (measured in the
/// CubeSat scenario: the tool tilted 10–15°, past the 2° insertion tolerance, while neither
/// expert's own attractor was tilted). Each expert's wrench `K log(μ)` is built axis by axis
/// (eq. (3), (11)), so the arbitration between experts is too: the diagonal blocks keep each
/// space's precisions exactly, and for block-diagonal `Σ_j` nothing changes.
#[inline]
pub fn decouple(c: &Matrix6<f32>) -> Matrix6<f32> {
    let mut d = *c;
    d.fixed_view_mut::<3, 3>(0, 3).fill(0.0);
    d.fixed_view_mut::<3, 3>(3, 0).fill(0.0);
    d
}
