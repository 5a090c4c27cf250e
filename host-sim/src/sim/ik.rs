//! Inverse kinematics by damped least squares (Wampler 1986, Nakamura & Hanafusa 1986) on
//! shared's LWR4 model, for the initial joint configurations of a trial.
//!
//! `Δq = Jᵀ (J Jᵀ + λ² I)⁻¹ e + (I − J⁺J) k (q_rest − q)` with `e = log_{x(q)}(x_target)` (the
//! R³×S³ error of seed 000 §III-B), iterated until the error is below tolerance. The null-space
//! term pulls the redundant 7th degree of freedom towards a rest posture (elbow up, away from
//! the joint limits), so the same target always gives the same, comfortable configuration.

use nalgebra::{Matrix6, SMatrix};
use shared::Pose;
use shared::kinematics::{ArmModel, JOINTS, JointVector};

/// Why IK failed.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub(crate) enum IkError {
    /// No convergence within the iteration budget (target out of reach or at a limit).
    #[error(
        "IK did not converge: position error {position_m:.2e} m, rotation error {rotation_rad:.2e} rad"
    )]
    NoConvergence {
        /// Remaining position error (m).
        position_m: f64,
        /// Remaining rotation error (rad).
        rotation_rad: f64,
    },
}

/// IK settings.
#[derive(Debug, Clone, Copy)]
pub(crate) struct IkOptions {
    /// Damping λ (m).
    pub damping: f64,
    /// Null-space gain towards the rest posture.
    pub rest_gain: f64,
    /// Largest joint step per iteration (rad).
    pub max_step: f64,
    /// Position tolerance (m).
    pub tol_position: f64,
    /// Rotation tolerance (rad).
    pub tol_rotation: f64,
    /// Iteration budget.
    pub max_iter: usize,
}

impl Default for IkOptions {
    fn default() -> Self {
        Self {
            damping: 0.02,
            rest_gain: 0.1,
            max_step: 0.2,
            tol_position: 1e-7,
            tol_rotation: 1e-7,
            max_iter: 2000,
        }
    }
}

/// A rest posture for the LWR4 reaching down in front of its base: shoulder forward, elbow
/// bent, wrist pointing down.
pub(crate) const REST: [f64; JOINTS] = [0.0, 0.6, 0.0, -1.4, 0.0, 1.1, 0.0];

/// Solves `fk(q) = target` from the seed `q0`; returns the joint positions (inside the limits).
///
/// # Errors
/// [`IkError::NoConvergence`] when the error stays above tolerance.
pub(crate) fn solve(
    arm: &ArmModel<f64>,
    target: &Pose<f64>,
    q0: &[f64; JOINTS],
    rest: &[f64; JOINTS],
    opt: &IkOptions,
) -> Result<[f64; JOINTS], IkError> {
    let lim = arm.limits();
    let mut q = JointVector::from(*q0);
    let qr = JointVector::from(*rest);
    let mut e = shared::Tangent::<f64>::zeros();
    for _ in 0..opt.max_iter {
        let qa: [f64; JOINTS] = q.into();
        let (x, j) = arm.fk_and_jacobian(&qa);
        e = x.log(target);
        let (ep, er) = (e.fixed_rows::<3>(0).norm(), e.fixed_rows::<3>(3).norm());
        if ep < opt.tol_position && er < opt.tol_rotation {
            return Ok(qa);
        }
        // Near the solution the damping and the posture pull fade out, so the damped
        // projector's residual does not hold the error above tolerance.
        let scale = ((ep + 0.1 * er) / 0.01).min(1.0);
        let lambda = (opt.damping * scale).max(1e-5);
        let jjt = j * j.transpose() + Matrix6::identity() * (lambda * lambda);
        let Some(chol) = jjt.cholesky() else { break };
        let dq_task = j.transpose() * chol.solve(&e);
        // Null-space projector of the damped pseudo-inverse.
        let jpinv: SMatrix<f64, JOINTS, 6> = j.transpose() * chol.inverse();
        let n = SMatrix::<f64, JOINTS, JOINTS>::identity() - jpinv * j;
        let mut dq = dq_task + n * (qr - q) * (opt.rest_gain * scale);
        let m = dq.amax();
        if m > opt.max_step {
            dq *= opt.max_step / m;
        }
        q += dq;
        for i in 0..JOINTS {
            // Stay a little inside the limits so the dynamics do not start at an end stop.
            let margin = 0.02;
            q[i] = q[i].clamp(lim.position_min[i] + margin, lim.position_max[i] - margin);
        }
    }
    Err(IkError::NoConvergence {
        position_m: e.fixed_rows::<3>(0).norm(),
        rotation_rad: e.fixed_rows::<3>(3).norm(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::cubesat;

    #[test]
    fn reaches_the_start_and_insertion_poses() {
        let arm = ArmModel::<f64>::lwr4()
            .with_tool(Pose::new(
                nalgebra::Vector3::new(0.0, 0.0, 0.2),
                nalgebra::UnitQuaternion::identity(),
            ))
            .unwrap();
        let opt = IkOptions::default();
        let mut targets = vec![cubesat::start_pose()];
        targets.extend(cubesat::connectors().iter().map(|c| c.insertion()));
        for t in targets {
            let q = solve(&arm, &t, &REST, &REST, &opt).unwrap();
            let e = arm.fk(&q).log(&t);
            assert!(e.amax() < 1e-6, "{e}");
            assert!(arm.limits().contains(&q));
        }
    }

    #[test]
    fn unreachable_is_an_error() {
        let arm = ArmModel::<f64>::lwr4();
        let far = Pose::new(
            nalgebra::Vector3::new(3.0, 0.0, 0.0),
            nalgebra::UnitQuaternion::identity(),
        );
        let opt = IkOptions {
            max_iter: 200,
            ..IkOptions::default()
        };
        assert!(matches!(
            solve(&arm, &far, &REST, &REST, &opt),
            Err(IkError::NoConvergence { .. })
        ));
    }
}
