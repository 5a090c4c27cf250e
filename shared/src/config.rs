//! Controller configuration: every hyperparameter of seed 000 and every safety limit, as one
//! plain struct whose [`Default`] is the paper's values.
//!
//! It lives in `shared` because both sides need the one definition: the host writes it, the
//! firmware runs on it. On the bus it travels as a table upload of kind
//! [`crate::wire::messages::TableKind::Config`] (postcard bytes of [`Config`], versioned,
//! CRC-checked, applied atomically); either way it goes through [`Config::validate`] before
//! the controller accepts it, so the tick never sees a negative length scale or a NaN limit.

use core::fmt;

use postcard::experimental::max_size::MaxSize;
use serde::{Deserialize, Serialize};

/// The fixtures a run enables (the conditions of Table I of seed 000).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
pub struct FixtureEnable {
    /// The probabilistic visual-servoing fixture (seed 000 §IV).
    pub vision: bool,
    /// The GMM/GMR trajectory fixture (seed 000 §V-A).
    pub trajectory: bool,
    /// The library of virtual guides (seed 001 §3, §5): uploaded guide tables act as virtual
    /// mechanisms whose weighted force (eq. (21) or (23)) joins the fixture wrench.
    pub guides: bool,
}

impl FixtureEnable {
    /// "Probabilistic multi-modal" of Table I: vision and trajectory fused by the PoE.
    pub const MULTIMODAL: Self = Self {
        vision: true,
        trajectory: true,
        guides: false,
    };
    /// "Probabilistic visual servoing" of Table I.
    pub const VISION: Self = Self {
        vision: true,
        trajectory: false,
        guides: false,
    };
    /// The library of virtual guides of seed 001 alone (the co-manipulation mode).
    pub const GUIDES: Self = Self {
        vision: false,
        trajectory: false,
        guides: true,
    };
    /// No fixture: plain teleoperation.
    pub const NONE: Self = Self {
        vision: false,
        trajectory: false,
        guides: false,
    };
}

/// How the forces of the guides in the library are weighted (seed 001 §5.2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
pub enum GuideWeighting {
    /// "Hard guides", eq. (20)–(21): the weights are the posterior responsibilities
    /// `p(n | x_r)` and sum to one, so the end effector always belongs to some guide.
    Hard,
    /// "Soft guides", eq. (22)–(23): each responsibility is further scaled by the unnormalised
    /// Gaussian `h_n = exp(−½ d²_Mahalanobis)`, so far from every guide the force vanishes
    /// ("zero-gravity mode").
    Soft,
}

/// All controller parameters. Units: metres, radians, newtons, seconds unless stated.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, MaxSize)]
pub struct Config {
    /// Gating length scale in x, y, z (m): `L = diag(l)⁻²` of eq. (8). Paper: 0.06.
    pub l_xyz: f32,
    /// Gating length scale about x, y, z (rad) of eq. (8). Paper: 0.2.
    pub l_w: f32,
    /// Gating regulariser γ of eq. (8). Paper: 1e-20.
    pub gamma: f32,
    /// Precision threshold κ of eq. (11). Paper: 3e3.
    pub kappa: f32,
    /// Precision-to-stiffness slope η of eq. (11). Paper: 1e-6.
    pub eta: f32,
    /// Dead-zone radius of the connector experts in x/y (m), eq. (17). Paper: 5e-3.
    pub l_dead: f32,
    /// Initialisation-expert activation rate λ of eq. (18) (1/m²). Paper: 1e-2.
    pub lambda: f32,
    /// Dead-zone radius of the initialisation expert, x/y/z (m). Paper: 9e-2.
    pub l_dead_init: f32,
    /// Variance of the initialisation expert: position (m²) — "high covariance" of §VI-A-c.
    pub init_var_pos: f32,
    /// Variance of the initialisation expert: orientation (rad²).
    pub init_var_rot: f32,
    /// Expected target pose `x_targ` of eq. (18), `[x, y, z, qw, qx, qy, qz]` (supplied externally).
    pub x_targ: [f32; 7],
    /// Diagonal of the full visual-servoing stiffness `K` of eq. (11): N/m ×3, N·m/rad ×3.
    pub k_vs: [f32; 6],
    /// Zero visual-servoing force along the insertion axis (`K_VS,3j = 0`, §VI-A-a).
    pub free_insertion_axis: bool,
    /// Diagonal of the trajectory-fixture stiffness `K_PB` of eq. (3): N/m ×3, N·m/rad ×3.
    pub k_pb: [f32; 6],
    /// Teleoperation coupling stiffness `K` of eq. (1) (diagonal): N/m ×3, N·m/rad ×3.
    pub k_couple: [f32; 6],
    /// Teleoperation coupling damping `D` of eq. (1) (diagonal): N·s/m ×3, N·m·s/rad ×3.
    pub d_couple: [f32; 6],
    /// Motion/force scaling α of eq. (1)–(2).
    pub alpha: f32,
    /// Reflect the whole remote wrench to the operator (eq. (2) read literally, `w_VF`
    /// included) instead of the coupling wrench only. Off by default: with the remote arm free
    /// to move, the literal reading cancels the fixture's feel at quasi-static equilibrium
    /// (`αKΔx ≈ −w_VF`), while reflecting the coupling lets the operator feel the fixture as the
    /// displacement it causes between the arms — "feedback through the coupling" of §III-A.
    pub reflect_vf: bool,
    /// Registration of the input device in the remote frame, `[x, y, z, qw, qx, qy, qz]`:
    /// the remote target is this transform applied to the input device's end-effector pose.
    pub input_to_remote: [f32; 7],
    /// The remote arm's TCP in its flange frame, `[x, y, z, qw, qx, qy, qz]`: the end effector
    /// every fixture acts on (seed 000 defines the fixtures on the connector pose, so the
    /// mounted tool belongs in the controller's kinematics, not only in the host's frames).
    pub remote_tool: [f32; 7],
    /// The input device's TCP (handle) in its flange frame.
    pub input_tool: [f32; 7],
    /// Which fixtures are on.
    pub enable: FixtureEnable,
    /// Co-manipulation (seed 001 §2, §7): the operator pushes the remote arm directly, there
    /// is no input device. The controller then ignores the input channel — no coupling
    /// wrench (eq. (1) of seed 000), zero input torques, and a missing input joint state
    /// neither raises `INPUT_STALE` nor enters the safe state — so the fixture wrench (the
    /// guides' `F_res` of eq. (21)/(23)) is the remote arm's only commanded wrench. The
    /// remote arm's watchdog and every saturation and rate limit still apply.
    pub comanipulation: bool,
    /// Weighting between the guides of the library (seed 001 §5.2).
    pub guide_weighting: GuideWeighting,
    /// Stiffness `K` of the spring between end effector and virtual cart, eq. (3)/(7) of
    /// seed 001 (isotropic, N/m). Paper: 10 000.
    pub guide_k: f32,
    /// Damping `B` of the cart coupling, eq. (3)/(6)/(7) of seed 001 (isotropic, N·s/m).
    /// Paper: 400.
    pub guide_b: f32,
    /// Regularisation of the phase dynamics eq. (6) of seed 001 (footnote 2): the scalar
    /// `J_vmᵀ B J_vm` is replaced by `B (J_vmᵀ J_vm + j_min²)`, so a rail whose tangent
    /// vanishes (`dmean = 0`) stops the cart instead of dividing by zero. Units: m per unit
    /// phase; must be positive.
    pub guide_j_min: f32,
    /// Time (s) over which a newly uploaded guide's force fades in, a removed guide's force
    /// fades out, and all guide forces fade out while the remote arm's joint state is missing.
    pub guide_fade: f32,
    /// Saturation of the fixture wrench: force norm (N).
    pub max_vf_force: f32,
    /// Saturation of the fixture wrench: moment norm (N·m).
    pub max_vf_moment: f32,
    /// Saturation of the commanded end-effector wrench of each arm: force norm (N).
    pub max_ee_force: f32,
    /// Saturation of the commanded end-effector wrench of each arm: moment norm (N·m).
    pub max_ee_moment: f32,
    /// Per-joint torque limit (N·m); the arm model's own limits also apply, the smaller wins.
    pub max_torque: [f32; 7],
    /// Torque-rate limit (N·m/s per joint).
    pub max_torque_rate: f32,
    /// Joint damping in the safe state (N·m·s/rad).
    pub safe_damping: f32,
    /// A vision expert older than this (s) starts to fade out.
    pub expert_max_age: f32,
    /// Fade time constant (s): past `expert_max_age` its covariance is inflated by `e^{Δt/τ}`
    /// and its gate scaled by `e^{−Δt/τ}`; it is dropped after 10 τ.
    pub expert_fade_tau: f32,
    /// Ticks without a joint state of an arm before the controller enters the safe state.
    pub joint_timeout_ticks: u32,
    /// Time (s) to ramp the fixture and coupling wrenches back in after the safe state.
    pub recover_ramp: f32,
    /// Nominal control period (s); measured periods are clamped to [0, 4×] this.
    pub period: f32,
    /// Rate limit of the fixture force (N/s): every change of the fixture wrench — a new
    /// table, configuration, guide or expert, an expert disappearing, `VisionClear` — blends
    /// in at no more than this. 1000 N/s is 1 N per 1 ms tick.
    pub vf_slew_force: f32,
    /// Rate limit of the fixture moment (N·m/s).
    pub vf_slew_moment: f32,
    /// Capacity of the fixtures' energy tank (J): the most energy the fixtures can deliver
    /// to the arm beyond what they absorbed from it (passivity, see `firmware::tank`).
    pub tank_capacity: f32,
    /// Tank level (J) below which the fixture wrench is scaled down, linearly to zero at an
    /// empty tank.
    pub tank_low: f32,
    /// A tick later than this (s) after the previous one is a stall: the safe state.
    pub stall_bound: f32,
}

impl Default for Config {
    /// The seed 000 values where the paper gives them (§VI and §VI-A), conservative limits
    /// for an LWR4-class arm elsewhere.
    fn default() -> Self {
        Self {
            l_xyz: 0.06,
            l_w: 0.2,
            gamma: 1e-20,
            kappa: 3e3,
            eta: 1e-6,
            l_dead: 5e-3,
            lambda: 1e-2,
            l_dead_init: 9e-2,
            init_var_pos: 0.25,
            init_var_rot: 1.0,
            x_targ: [0.5, 0.0, 0.2, 0.0, 1.0, 0.0, 0.0],
            k_vs: [1500.0, 1500.0, 1500.0, 40.0, 40.0, 40.0],
            free_insertion_axis: true,
            k_pb: [400.0, 400.0, 400.0, 10.0, 10.0, 10.0],
            k_couple: [1500.0, 1500.0, 1500.0, 40.0, 40.0, 40.0],
            d_couple: [40.0, 40.0, 40.0, 1.0, 1.0, 1.0],
            alpha: 1.0,
            reflect_vf: false,
            input_to_remote: [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0],
            remote_tool: [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0],
            input_tool: [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0],
            enable: FixtureEnable::MULTIMODAL,
            comanipulation: false,
            guide_weighting: GuideWeighting::Soft,
            guide_k: 10_000.0,
            guide_b: 400.0,
            guide_j_min: 1e-3,
            guide_fade: 0.2,
            max_vf_force: 30.0,
            max_vf_moment: 3.0,
            max_ee_force: 60.0,
            max_ee_moment: 6.0,
            max_torque: [100.0, 100.0, 60.0, 60.0, 40.0, 20.0, 20.0],
            max_torque_rate: 2000.0,
            safe_damping: 2.0,
            expert_max_age: 0.2,
            expert_fade_tau: 0.1,
            joint_timeout_ticks: 10,
            recover_ramp: 0.5,
            period: 1e-3,
            vf_slew_force: 1000.0,
            vf_slew_moment: 100.0,
            tank_capacity: 8.0,
            tank_low: 1.0,
            stall_bound: 5e-3,
        }
    }
}

/// Which parameter of a [`Config`] is out of range.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum ConfigError {
    /// A parameter is NaN or infinite.
    NonFinite(&'static str),
    /// A parameter that must be positive is not.
    NotPositive(&'static str),
    /// A parameter that must be non-negative is negative.
    Negative(&'static str),
    /// A pose parameter does not hold a unit quaternion.
    BadPose(&'static str),
    /// A parameter lies outside the firmware's compiled safety envelope (a configuration
    /// may only tighten it).
    OutsideEnvelope(&'static str),
    /// Two parameters contradict each other (e.g. `tank_low` above `tank_capacity`).
    Inconsistent(&'static str),
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ConfigError::NonFinite(p) => write!(f, "config: {p} is not finite"),
            ConfigError::NotPositive(p) => write!(f, "config: {p} must be positive"),
            ConfigError::Negative(p) => write!(f, "config: {p} must not be negative"),
            ConfigError::BadPose(p) => write!(f, "config: {p} is not a valid pose"),
            ConfigError::OutsideEnvelope(p) => {
                write!(f, "config: {p} exceeds the firmware's safety envelope")
            }
            ConfigError::Inconsistent(p) => write!(f, "config: {p} contradicts another parameter"),
        }
    }
}

impl core::error::Error for ConfigError {}

fn positive(name: &'static str, v: f32) -> Result<(), ConfigError> {
    if !v.is_finite() {
        Err(ConfigError::NonFinite(name))
    } else if v <= 0.0 {
        Err(ConfigError::NotPositive(name))
    } else {
        Ok(())
    }
}

fn non_negative(name: &'static str, v: f32) -> Result<(), ConfigError> {
    if !v.is_finite() {
        Err(ConfigError::NonFinite(name))
    } else if v < 0.0 {
        Err(ConfigError::Negative(name))
    } else {
        Ok(())
    }
}

impl Config {
    /// Checks every parameter's range.
    ///
    /// # Errors
    /// The first offending parameter, by name.
    pub fn validate(&self) -> Result<(), ConfigError> {
        positive("l_xyz", self.l_xyz)?;
        positive("l_w", self.l_w)?;
        non_negative("gamma", self.gamma)?;
        non_negative("kappa", self.kappa)?;
        positive("eta", self.eta)?;
        non_negative("l_dead", self.l_dead)?;
        non_negative("lambda", self.lambda)?;
        non_negative("l_dead_init", self.l_dead_init)?;
        positive("init_var_pos", self.init_var_pos)?;
        positive("init_var_rot", self.init_var_rot)?;
        for (name, arr) in [
            ("k_vs", &self.k_vs),
            ("k_pb", &self.k_pb),
            ("k_couple", &self.k_couple),
            ("d_couple", &self.d_couple),
        ] {
            for &v in arr.iter() {
                non_negative(name, v)?;
            }
        }
        non_negative("alpha", self.alpha)?;
        positive("max_vf_force", self.max_vf_force)?;
        positive("max_vf_moment", self.max_vf_moment)?;
        positive("max_ee_force", self.max_ee_force)?;
        positive("max_ee_moment", self.max_ee_moment)?;
        for &v in self.max_torque.iter() {
            positive("max_torque", v)?;
        }
        positive("max_torque_rate", self.max_torque_rate)?;
        non_negative("safe_damping", self.safe_damping)?;
        non_negative("expert_max_age", self.expert_max_age)?;
        positive("expert_fade_tau", self.expert_fade_tau)?;
        non_negative("recover_ramp", self.recover_ramp)?;
        non_negative("guide_k", self.guide_k)?;
        positive("guide_b", self.guide_b)?;
        positive("guide_j_min", self.guide_j_min)?;
        non_negative("guide_fade", self.guide_fade)?;
        positive("period", self.period)?;
        positive("vf_slew_force", self.vf_slew_force)?;
        positive("vf_slew_moment", self.vf_slew_moment)?;
        positive("tank_capacity", self.tank_capacity)?;
        positive("tank_low", self.tank_low)?;
        if self.tank_low > self.tank_capacity {
            return Err(ConfigError::Inconsistent("tank_low"));
        }
        positive("stall_bound", self.stall_bound)?;
        if self.stall_bound <= self.period {
            return Err(ConfigError::Inconsistent("stall_bound"));
        }
        if self.joint_timeout_ticks == 0 {
            return Err(ConfigError::NotPositive("joint_timeout_ticks"));
        }
        for (name, p) in [
            ("x_targ", &self.x_targ),
            ("input_to_remote", &self.input_to_remote),
            ("remote_tool", &self.remote_tool),
            ("input_tool", &self.input_tool),
        ] {
            crate::Pose::from_array(*p).map_err(|_| ConfigError::BadPose(name))?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use std::string::ToString;
    use std::vec::Vec;

    use super::*;

    #[test]
    fn config_errors_have_distinct_messages_naming_the_parameter() {
        let all = [
            ConfigError::NonFinite("k_vs"),
            ConfigError::NotPositive("k_vs"),
            ConfigError::Negative("k_vs"),
            ConfigError::BadPose("k_vs"),
            ConfigError::OutsideEnvelope("k_vs"),
            ConfigError::Inconsistent("k_vs"),
        ];
        // Exhaustive: a new variant does not compile until it is listed above.
        for e in &all {
            match e {
                ConfigError::NonFinite(_)
                | ConfigError::NotPositive(_)
                | ConfigError::Negative(_)
                | ConfigError::BadPose(_)
                | ConfigError::OutsideEnvelope(_)
                | ConfigError::Inconsistent(_) => {}
            }
        }
        let messages: Vec<_> = all
            .iter()
            .map(|e| (e as &dyn core::error::Error).to_string())
            .collect();
        for (i, m) in messages.iter().enumerate() {
            assert!(m.contains("k_vs"), "{m}");
            assert!(
                messages.iter().take(i).all(|o| o != m),
                "two variants print {m:?}"
            );
        }
    }
}
