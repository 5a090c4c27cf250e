//! Teleoperation coupling between the input device and the remote arm (seed 000 eq. (1)–(2)).
//!
//! Both arms are gravity-compensated and torque-controlled (§III-A); each tick the controller
//! computes the Cartesian state of both end effectors from their joint states, the coupling
//! wrench `α(KΔx + DΔẋ)` that pulls the remote towards the (registered) input pose, and the
//! wrench reflected to the operator through the adjoint of the registration, `−α Ad_ir w`.

use nalgebra::{Matrix3, Vector3, Vector6};
use shared::Pose;
use shared::kinematics::{ArmModel, Jacobian};

use crate::config::Config;

/// Cartesian state of one arm's end effector.
#[derive(Debug, Clone, Copy)]
pub struct ArmState {
    /// TCP pose, world frame of that arm.
    pub pose: Pose<f32>,
    /// TCP twist `[v; ω]` = `J q̇`, world frame of that arm.
    pub twist: Vector6<f32>,
    /// Geometric Jacobian at the TCP.
    pub jacobian: Jacobian<f32>,
}

/// Forward kinematics, Jacobian and twist from a joint state.
pub fn arm_state(arm: &ArmModel<f32>, q: &[f32; 7], dq: &[f32; 7]) -> ArmState {
    let (pose, jacobian) = arm.fk_and_jacobian(q);
    let twist = jacobian * nalgebra::SVector::<f32, 7>::from_column_slice(dq);
    ArmState {
        pose,
        twist,
        jacobian,
    }
}

/// Rotates both halves of a 6-vector: `[R a; R b]` (the adjoint of a pure rotation acting on a
/// twist or on a wrench taken at the end-effector point).
#[inline]
pub fn rotate6(r: &Matrix3<f32>, v: &Vector6<f32>) -> Vector6<f32> {
    let a = r * Vector3::new(v[0], v[1], v[2]);
    let b = r * Vector3::new(v[3], v[4], v[5]);
    Vector6::new(a.x, a.y, a.z, b.x, b.y, b.z)
}

/// The input device's end-effector pose and twist expressed in the remote frame through the
/// registration `reg` (input base → remote world).
pub fn registered(input: &ArmState, reg: &Pose<f32>) -> (Pose<f32>, Vector6<f32>) {
    let r = reg.orientation.to_rotation_matrix().into_inner();
    let pose = Pose::new(
        r * input.pose.position + reg.position,
        reg.orientation * input.pose.orientation,
    );
    (pose, rotate6(&r, &input.twist))
}

/// The coupling term of eq. (1): `α (K Δx + D Δẋ)` with `Δx = log_{x_remote}(x_input)` and
/// `Δẋ = ẋ_input − ẋ_remote` (input registered into the remote frame), diagonal `K`, `D`.
pub fn coupling(
    remote: &ArmState,
    input: &ArmState,
    reg: &Pose<f32>,
    cfg: &Config,
) -> Vector6<f32> {
    coupling_and_dissipation(remote, input, reg, cfg).0
}

/// [`coupling`] and the power its damper dissipates, `α Σ Dᵢ Δẋᵢ²` (W, ≥ 0), split into the
/// translational and the rotational part: the energy the fixtures' tank may take back
/// (`crate::tank`).
pub fn coupling_and_dissipation(
    remote: &ArmState,
    input: &ArmState,
    reg: &Pose<f32>,
    cfg: &Config,
) -> (Vector6<f32>, [f32; 2]) {
    let (x_in, v_in) = registered(input, reg);
    let dx = remote.pose.log(&x_in);
    let dv = v_in - remote.twist;
    let mut w = Vector6::zeros();
    // The damper's power, force part (axes 0–2) and moment part (axes 3–5).
    let (mut p_force, mut p_moment) = (0.0, 0.0);
    for (i, ((w_i, (&dv_i, &dx_i)), (&k_i, &d_i))) in w
        .iter_mut()
        .zip(dv.iter().zip(dx.iter()))
        .zip(cfg.k_couple.iter().zip(&cfg.d_couple))
        .enumerate()
    {
        let damp = d_i * dv_i;
        *w_i = cfg.alpha * (k_i * dx_i + damp);
        let p = if i < 3 { &mut p_force } else { &mut p_moment };
        *p += cfg.alpha * damp * dv_i;
    }
    (w, [p_force, p_moment])
}

/// Eq. (2): the wrench for the input device, `−α Ad_ir w`, mapping a remote-frame wrench at the
/// remote end effector to the input device's frame at its end effector (a rotation by the
/// inverse registration; the translation of the registration moves the frame, not the
/// point of application).
pub fn reflect(w_remote: &Vector6<f32>, reg: &Pose<f32>, cfg: &Config) -> Vector6<f32> {
    let rt = reg
        .orientation
        .to_rotation_matrix()
        .into_inner()
        .transpose();
    rotate6(&rt, w_remote) * (-cfg.alpha)
}
