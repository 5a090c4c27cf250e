//! The safety envelope: ceilings compiled into the firmware that no configuration can lift.
//!
//! A configuration arrives over the bus, so it is untrusted input: it may only tighten these
//! limits. [`check`] runs inside [`crate::Controller::set_config`] after
//! [`crate::Config::validate`]; a configuration that asks for more is refused with
//! [`ConfigError::OutsideEnvelope`] naming the parameter (on the bus: `TableNack` with
//! `OutsideEnvelope`), and the configuration in use stays. The same ceilings are applied once
//! more to the outputs of every tick ([`crate::Controller::step`]), so even a defect in the
//! configuration path cannot command more.
//!
//! The values are for an LWR4-class arm next to a person (the arms of seed 000 and 001),
//! chosen with margin above the paper's defaults ([`crate::Config::default`]) and below what
//! would hurt: ISO/TS 15066 Annex A allows 140 N quasi-static contact force on the hand and
//! fingers; the fixture and end-effector force ceilings stay well inside it.

use crate::config::{Config, ConfigError};

/// Fixture force norm ceiling (N). Default 30 N; seed 000's fixtures need ≈ 20 N.
pub const MAX_VF_FORCE: f32 = 50.0;
/// Fixture moment norm ceiling (N·m). Default 3 N·m.
pub const MAX_VF_MOMENT: f32 = 5.0;
/// Commanded end-effector force norm ceiling per arm (N): fixture plus coupling. Default
/// 60 N; ISO/TS 15066's 140 N hand limit with a factor of 1.4 in hand.
pub const MAX_EE_FORCE: f32 = 100.0;
/// Commanded end-effector moment norm ceiling per arm (N·m). Default 6 N·m.
pub const MAX_EE_MOMENT: f32 = 10.0;
/// Joint torque ceilings (N·m): the LWR4's rated torques (`shared::kinematics::lwr4`).
pub const MAX_TORQUE: [f32; 7] = [176.0, 176.0, 100.0, 100.0, 100.0, 38.0, 38.0];
/// Torque rate ceiling (N·m/s per joint): 5 N·m per 1 ms tick. Default 2000 N·m/s.
pub const MAX_TORQUE_RATE: f32 = 5000.0;
/// Joint-state watchdog ceiling (ticks): at most 20 ticks (20 ms at 1 kHz) of running on a
/// held joint state, the order of libfranka's tolerance for lost packets. Default 10.
pub const MAX_JOINT_TIMEOUT_TICKS: u32 = 20;
/// Vision expert age ceiling (s) before an expert starts to fade. Default 0.2 s.
pub const MAX_EXPERT_AGE: f32 = 1.0;
/// Translational stiffness ceiling of every fixture and of the coupling (N/m): twice the
/// default 1500 N/m.
pub const MAX_STIFFNESS_LIN: f32 = 3000.0;
/// Rotational stiffness ceiling (N·m/rad): 2.5× the default 40 N·m/rad.
pub const MAX_STIFFNESS_ROT: f32 = 100.0;
/// Translational coupling damping ceiling (N·s/m). Default 40.
pub const MAX_DAMPING_LIN: f32 = 100.0;
/// Rotational coupling damping ceiling (N·m·s/rad). Default 1.
pub const MAX_DAMPING_ROT: f32 = 5.0;
/// Guide spring ceiling (N/m, seed 001's `K`, paper 10 000).
pub const MAX_GUIDE_K: f32 = 20_000.0;
/// Guide damping ceiling (N·s/m, seed 001's `B`, paper 400).
pub const MAX_GUIDE_B: f32 = 1000.0;
/// Motion/force scaling ceiling α (eq. (1)–(2) of seed 000). Default 1.
pub const MAX_ALPHA: f32 = 4.0;
/// Safe-state joint damping ceiling (N·m·s/rad). Default 2.
pub const MAX_SAFE_DAMPING: f32 = 20.0;
/// Fixture force rate ceiling (N/s): 2 N per 1 ms tick. Default 1000 N/s.
pub const MAX_VF_SLEW_FORCE: f32 = 2000.0;
/// Fixture moment rate ceiling (N·m/s). Default 100 N·m/s.
pub const MAX_VF_SLEW_MOMENT: f32 = 200.0;
/// Energy tank capacity ceiling (J): the most the fixtures may deliver beyond what they
/// absorbed. Default 8 J.
pub const MAX_TANK: f32 = 10.0;
/// Stall bound ceiling (s): a tick more than 20 ms after the previous one is always a stall.
/// Default 5 ms.
pub const MAX_STALL_BOUND: f32 = 0.02;
/// Longest control period (s) the envelope was sized for (100 Hz).
pub const MAX_PERIOD: f32 = 0.01;
/// Shortest recovery ramp (s): wrenches never come back faster than this after the safe
/// state. Default 0.5 s.
pub const MIN_RECOVER_RAMP: f32 = 0.05;

/// The envelope as a value: [`Envelope::COMPILED`] (the constants above) is the only one a
/// product build uses. Equation-level tests and benchmarks (feature `workloads`) may build a
/// controller with [`Envelope::UNBOUNDED`] to see the paper's equations without ramps, rate
/// limits and saturation; nothing that reaches a controller over the bus can choose it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Envelope {
    /// [`MAX_VF_FORCE`].
    pub max_vf_force: f32,
    /// [`MAX_VF_MOMENT`].
    pub max_vf_moment: f32,
    /// [`MAX_EE_FORCE`].
    pub max_ee_force: f32,
    /// [`MAX_EE_MOMENT`].
    pub max_ee_moment: f32,
    /// [`MAX_TORQUE`].
    pub max_torque: [f32; 7],
    /// [`MAX_TORQUE_RATE`].
    pub max_torque_rate: f32,
    /// [`MAX_JOINT_TIMEOUT_TICKS`].
    pub max_joint_timeout_ticks: u32,
    /// [`MAX_EXPERT_AGE`].
    pub max_expert_age: f32,
    /// [`MAX_STIFFNESS_LIN`].
    pub max_stiffness_lin: f32,
    /// [`MAX_STIFFNESS_ROT`].
    pub max_stiffness_rot: f32,
    /// [`MAX_DAMPING_LIN`].
    pub max_damping_lin: f32,
    /// [`MAX_DAMPING_ROT`].
    pub max_damping_rot: f32,
    /// [`MAX_GUIDE_K`].
    pub max_guide_k: f32,
    /// [`MAX_GUIDE_B`].
    pub max_guide_b: f32,
    /// [`MAX_ALPHA`].
    pub max_alpha: f32,
    /// [`MAX_SAFE_DAMPING`].
    pub max_safe_damping: f32,
    /// [`MAX_VF_SLEW_FORCE`].
    pub max_vf_slew_force: f32,
    /// [`MAX_VF_SLEW_MOMENT`].
    pub max_vf_slew_moment: f32,
    /// [`MAX_TANK`].
    pub max_tank: f32,
    /// [`MAX_STALL_BOUND`].
    pub max_stall_bound: f32,
    /// [`MAX_PERIOD`].
    pub max_period: f32,
    /// [`MIN_RECOVER_RAMP`].
    pub min_recover_ramp: f32,
}

impl Envelope {
    /// The compiled envelope.
    pub const COMPILED: Envelope = Envelope {
        max_vf_force: MAX_VF_FORCE,
        max_vf_moment: MAX_VF_MOMENT,
        max_ee_force: MAX_EE_FORCE,
        max_ee_moment: MAX_EE_MOMENT,
        max_torque: MAX_TORQUE,
        max_torque_rate: MAX_TORQUE_RATE,
        max_joint_timeout_ticks: MAX_JOINT_TIMEOUT_TICKS,
        max_expert_age: MAX_EXPERT_AGE,
        max_stiffness_lin: MAX_STIFFNESS_LIN,
        max_stiffness_rot: MAX_STIFFNESS_ROT,
        max_damping_lin: MAX_DAMPING_LIN,
        max_damping_rot: MAX_DAMPING_ROT,
        max_guide_k: MAX_GUIDE_K,
        max_guide_b: MAX_GUIDE_B,
        max_alpha: MAX_ALPHA,
        max_safe_damping: MAX_SAFE_DAMPING,
        max_vf_slew_force: MAX_VF_SLEW_FORCE,
        max_vf_slew_moment: MAX_VF_SLEW_MOMENT,
        max_tank: MAX_TANK,
        max_stall_bound: MAX_STALL_BOUND,
        max_period: MAX_PERIOD,
        min_recover_ramp: MIN_RECOVER_RAMP,
    };

    /// No ceilings at all: for equation-level tests and benchmarks only.
    #[cfg(feature = "workloads")]
    pub const UNBOUNDED: Envelope = Envelope {
        max_vf_force: f32::INFINITY,
        max_vf_moment: f32::INFINITY,
        max_ee_force: f32::INFINITY,
        max_ee_moment: f32::INFINITY,
        max_torque: [f32::INFINITY; 7],
        max_torque_rate: f32::INFINITY,
        max_joint_timeout_ticks: u32::MAX,
        max_expert_age: f32::INFINITY,
        max_stiffness_lin: f32::INFINITY,
        max_stiffness_rot: f32::INFINITY,
        max_damping_lin: f32::INFINITY,
        max_damping_rot: f32::INFINITY,
        max_guide_k: f32::INFINITY,
        max_guide_b: f32::INFINITY,
        max_alpha: f32::INFINITY,
        max_safe_damping: f32::INFINITY,
        max_vf_slew_force: f32::INFINITY,
        max_vf_slew_moment: f32::INFINITY,
        max_tank: f32::INFINITY,
        max_stall_bound: f32::INFINITY,
        max_period: f32::INFINITY,
        min_recover_ramp: 0.0,
    };

    /// Checks `cfg` against this envelope (after [`Config::validate`]).
    ///
    /// # Errors
    /// [`ConfigError::OutsideEnvelope`] naming the first parameter above its ceiling (or
    /// below its floor).
    pub fn check(&self, cfg: &Config) -> Result<(), ConfigError> {
        let e = self;
        at_most("max_vf_force", cfg.max_vf_force, e.max_vf_force)?;
        at_most("max_vf_moment", cfg.max_vf_moment, e.max_vf_moment)?;
        at_most("max_ee_force", cfg.max_ee_force, e.max_ee_force)?;
        at_most("max_ee_moment", cfg.max_ee_moment, e.max_ee_moment)?;
        for (&v, &max) in cfg.max_torque.iter().zip(e.max_torque.iter()) {
            at_most("max_torque", v, max)?;
        }
        at_most("max_torque_rate", cfg.max_torque_rate, e.max_torque_rate)?;
        if cfg.joint_timeout_ticks > e.max_joint_timeout_ticks {
            return Err(ConfigError::OutsideEnvelope("joint_timeout_ticks"));
        }
        at_most("expert_max_age", cfg.expert_max_age, e.max_expert_age)?;
        let (lin, rot) = (e.max_stiffness_lin, e.max_stiffness_rot);
        gains("k_vs", &cfg.k_vs, lin, rot)?;
        gains("k_pb", &cfg.k_pb, lin, rot)?;
        gains("k_couple", &cfg.k_couple, lin, rot)?;
        gains(
            "d_couple",
            &cfg.d_couple,
            e.max_damping_lin,
            e.max_damping_rot,
        )?;
        at_most("guide_k", cfg.guide_k, e.max_guide_k)?;
        at_most("guide_b", cfg.guide_b, e.max_guide_b)?;
        at_most("alpha", cfg.alpha, e.max_alpha)?;
        at_most("safe_damping", cfg.safe_damping, e.max_safe_damping)?;
        at_most("vf_slew_force", cfg.vf_slew_force, e.max_vf_slew_force)?;
        at_most("vf_slew_moment", cfg.vf_slew_moment, e.max_vf_slew_moment)?;
        at_most("tank_capacity", cfg.tank_capacity, e.max_tank)?;
        at_most("stall_bound", cfg.stall_bound, e.max_stall_bound)?;
        at_most("period", cfg.period, e.max_period)?;
        if cfg.recover_ramp < e.min_recover_ramp {
            return Err(ConfigError::OutsideEnvelope("recover_ramp"));
        }
        Ok(())
    }
}

fn at_most(name: &'static str, v: f32, max: f32) -> Result<(), ConfigError> {
    // `!(v <= max)` also refuses NaN, though `validate` has already done so.
    if v <= max {
        Ok(())
    } else {
        Err(ConfigError::OutsideEnvelope(name))
    }
}

fn gains(name: &'static str, k: &[f32; 6], lin: f32, rot: f32) -> Result<(), ConfigError> {
    for (i, &v) in k.iter().enumerate() {
        at_most(name, v, if i < 3 { lin } else { rot })?;
    }
    Ok(())
}

/// Checks `cfg` against the compiled envelope ([`Envelope::COMPILED`]).
///
/// # Errors
/// As [`Envelope::check`].
pub fn check(cfg: &Config) -> Result<(), ConfigError> {
    Envelope::COMPILED.check(cfg)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_configuration_is_inside() {
        assert_eq!(check(&Config::default()), Ok(()));
    }

    #[test]
    fn each_ceiling_is_enforced() {
        let over = |f: fn(&mut Config)| {
            let mut c = Config::default();
            f(&mut c);
            check(&c)
        };
        let e = ConfigError::OutsideEnvelope;
        assert_eq!(over(|c| c.max_vf_force = 50.1), Err(e("max_vf_force")));
        assert_eq!(over(|c| c.max_torque[6] = 38.5), Err(e("max_torque")));
        assert_eq!(over(|c| c.k_vs[3] = 101.0), Err(e("k_vs")));
        assert_eq!(over(|c| c.k_couple[0] = 3001.0), Err(e("k_couple")));
        assert_eq!(
            over(|c| c.joint_timeout_ticks = 21),
            Err(e("joint_timeout_ticks"))
        );
        assert_eq!(over(|c| c.expert_max_age = 1.5), Err(e("expert_max_age")));
        assert_eq!(over(|c| c.tank_capacity = 11.0), Err(e("tank_capacity")));
        assert_eq!(over(|c| c.recover_ramp = 0.0), Err(e("recover_ramp")));
        assert_eq!(over(|c| c.stall_bound = 0.05), Err(e("stall_bound")));
        // Tightening is always allowed.
        assert_eq!(over(|c| c.max_vf_force = 1.0), Ok(()));
    }
}
