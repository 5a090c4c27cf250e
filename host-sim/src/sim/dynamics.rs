//! Rigid-body joint dynamics of one 7-joint LWR4-class arm.
//!
//! ```text
//! (M(q) + B) q̈ + c(q, q̇) + τ_f(q̇) + τ_g,res(q) = sat(τ_cmd) + τ_ext
//! ```
//!
//! - `M(q)` from the per-link inertias of [`shared::kinematics::inertia::lwr4_links`] (CAD
//!   estimates, see that module) plus an optional rigid payload on the flange (the remote arm's
//!   gripper + subsystem + camera, see [`super::arm_node`]). `M` is computed column by column
//!   with the recursive Newton–Euler algorithm (RNEA, Luh–Walker–Paul) at `q̇ = 0`, `g = 0`,
//!   `q̈ = eᵢ` (Walker & Orin's method 1); [`ArmDynamics::mass_matrix_jacobians`] is an
//!   independent second computation `M = Σ Jᵥᵢᵀ mᵢ Jᵥᵢ + J_ωᵢᵀ Iᵢ J_ωᵢ` from link Jacobians, and
//!   the tests compare the two, check energy conservation of the free motion, and compare with
//!   pinocchio (`host-sim/tests/reference/`).
//! - `B`: the apparent rotor inertia of the drives ("armature"). The LWR4's joint-torque
//!   feedback scales the reflected motor inertia down (Albu-Schäffer et al. 2007); the values
//!   of [`DEFAULT_ARMATURE`] are our estimate of what remains, not data. They also keep the
//!   light wrist joints from being a stiff ODE at the 1 kHz control rate.
//! - `c(q, q̇)`: Coriolis and centrifugal torques (RNEA with `q̈ = 0`, `g = 0`).
//! - `τ_f = D_v q̇ + τ_c tanh(q̇ / v_ε)`: viscous plus Coulomb friction, the Coulomb term
//!   smoothed so the ODE stays Lipschitz (residual friction of a friction-compensated drive).
//! - **Gravity is compensated, as seed 000 §III-A assumes** ("two gravity-compensated,
//!   impedance-controlled manipulators"): the drives add `ĝ(q)` computed from their own model.
//!   With the same model the two cancel; [`ArmDynamics::gravity_model_error`] (default 0)
//!   scales a residual `ε g(q)` to model a mass mismatch.
//! - Limits: commanded torques saturate at the arm's torque limits, joint velocities at the
//!   velocity limits, joint positions stop at the position limits (inelastic end stop).
//!
//! Integration: semi-implicit (symplectic) Euler, `q̇ += h q̈; q += h q̇`, with `substeps` per
//! control period; the external torque is re-evaluated every substep (contact is stiff).

use nalgebra::{Matrix3, SMatrix, Vector3};
use shared::kinematics::inertia::{LinkInertia, lwr4_links};
use shared::kinematics::{ArmModel, JOINTS, JointVector};

/// A 7×7 joint-space matrix.
pub(crate) type JointMatrix = SMatrix<f64, JOINTS, JOINTS>;

/// Standard gravity (m/s²), world −z.
pub(crate) const GRAVITY: f64 = 9.81;

/// Apparent rotor inertia per joint (kg·m²): an estimate (see the module docs).
pub(crate) const DEFAULT_ARMATURE: [f64; JOINTS] = [0.05, 0.05, 0.02, 0.02, 0.01, 0.005, 0.005];
/// Viscous friction per joint (N·m·s/rad): an estimate of a friction-compensated drive.
pub(crate) const DEFAULT_VISCOUS: [f64; JOINTS] = [0.5, 0.5, 0.3, 0.3, 0.2, 0.1, 0.1];
/// Coulomb friction per joint (N·m): an estimate of a friction-compensated drive.
pub(crate) const DEFAULT_COULOMB: [f64; JOINTS] = [0.3, 0.3, 0.2, 0.2, 0.1, 0.05, 0.05];
/// Velocity scale of the smoothed Coulomb term (rad/s).
pub(crate) const COULOMB_VELOCITY: f64 = 0.01;

/// A rigid body fixed to the flange (DH frame 7).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Payload {
    /// Mass (kg).
    pub mass: f64,
    /// Centre of mass in the flange frame (m).
    pub com: Vector3<f64>,
    /// Inertia about the centre of mass, flange axes (kg·m²).
    pub inertia: Matrix3<f64>,
}

/// Joint friction parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Friction {
    /// Viscous coefficient per joint (N·m·s/rad).
    pub viscous: [f64; JOINTS],
    /// Coulomb level per joint (N·m).
    pub coulomb: [f64; JOINTS],
}

impl Default for Friction {
    fn default() -> Self {
        Self {
            viscous: DEFAULT_VISCOUS,
            coulomb: DEFAULT_COULOMB,
        }
    }
}

impl Friction {
    /// No friction (for energy tests).
    pub fn none() -> Self {
        Self {
            viscous: [0.0; JOINTS],
            coulomb: [0.0; JOINTS],
        }
    }

    /// `τ_f(q̇)`.
    pub(crate) fn torque(&self, dq: &JointVector<f64>) -> JointVector<f64> {
        JointVector::from_fn(|i, _| {
            self.viscous[i] * dq[i] + self.coulomb[i] * (dq[i] / COULOMB_VELOCITY).tanh()
        })
    }
}

/// Shifts an inertia tensor about a centre of mass by `d` (parallel-axis theorem).
fn parallel_axis(inertia: &Matrix3<f64>, mass: f64, d: &Vector3<f64>) -> Matrix3<f64> {
    inertia + (Matrix3::identity() * d.norm_squared() - d * d.transpose()) * mass
}

/// Link 7 with a payload rigidly attached: one body with the combined mass, centre of mass and
/// inertia.
pub(crate) fn combine(link: &LinkInertia<f64>, p: &Payload) -> LinkInertia<f64> {
    let m = link.mass + p.mass;
    let c = (link.com * link.mass + p.com * p.mass) / m;
    let inertia = parallel_axis(&link.inertia, link.mass, &(link.com - c))
        + parallel_axis(&p.inertia, p.mass, &(p.com - c));
    LinkInertia {
        mass: m,
        com: c,
        inertia,
    }
}

/// The joint dynamics of one arm.
#[derive(Debug, Clone)]
pub struct ArmDynamics {
    model: ArmModel<f64>,
    links: [LinkInertia<f64>; JOINTS],
    /// Apparent rotor inertia added to the diagonal of `M` (kg·m²).
    pub armature: [f64; JOINTS],
    /// Friction.
    pub friction: Friction,
    /// Relative error of the drives' gravity compensation (0: ideal, the paper's assumption).
    pub gravity_model_error: f64,
}

/// Position and velocity of the joints.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointStateF64 {
    /// Positions (rad).
    pub q: JointVector<f64>,
    /// Velocities (rad/s).
    pub dq: JointVector<f64>,
}

impl ArmDynamics {
    /// An arm with the LWR4 link inertias, `payload` on the flange (if any), the default
    /// armature and friction, and ideal gravity compensation. `model` gives the kinematics
    /// (base and tool placement do not change the dynamics except through the base rotation,
    /// which turns gravity).
    pub(crate) fn lwr4(model: ArmModel<f64>, payload: Option<Payload>) -> Self {
        let mut links = lwr4_links::<f64>();
        if let Some(p) = payload {
            links[JOINTS - 1] = combine(&links[JOINTS - 1], &p);
        }
        Self {
            model,
            links,
            armature: DEFAULT_ARMATURE,
            friction: Friction::default(),
            gravity_model_error: 0.0,
        }
    }

    /// The kinematic model.
    pub(crate) fn model(&self) -> &ArmModel<f64> {
        &self.model
    }

    /// The link inertias (payload merged into link 7).
    pub fn links(&self) -> &[LinkInertia<f64>; JOINTS] {
        &self.links
    }

    /// Inverse dynamics by the recursive Newton–Euler algorithm, in world coordinates:
    /// the joint torques that produce `ddq` at `(q, dq)` under the gravity vector `g`
    /// (world frame, e.g. `[0, 0, −9.81]`), without armature and friction.
    pub(crate) fn rnea(
        &self,
        q: &JointVector<f64>,
        dq: &JointVector<f64>,
        ddq: &JointVector<f64>,
        g: &Vector3<f64>,
    ) -> JointVector<f64> {
        let qa: [f64; JOINTS] = (*q).into();
        let frames = self.model.fk_frames(&qa);
        // Forward pass: velocities and accelerations; the base "accelerates" at −g.
        let mut w = Vector3::zeros();
        let mut wd = Vector3::zeros();
        let mut a = -g;
        let mut o_prev = self.model.base().position;
        let mut force = [Vector3::zeros(); JOINTS];
        let mut moment = [Vector3::zeros(); JOINTS];
        let mut r_com = [Vector3::zeros(); JOINTS];
        let mut origin = [Vector3::zeros(); JOINTS];
        let mut axis = [Vector3::zeros(); JOINTS];
        for i in 0..JOINTS {
            let rot = frames.joints[i].rotation.matrix();
            let o = frames.joints[i].translation.vector;
            let z = rot.column(2).into_owned();
            // Joint i's origin is fixed in link i−1: its acceleration follows link i−1's motion.
            let d = o - o_prev;
            a += wd.cross(&d) + w.cross(&w.cross(&d));
            let w_new = w + z * dq[i];
            wd = wd + z * ddq[i] + w.cross(&(z * dq[i]));
            w = w_new;
            let link = &self.links[i];
            let r = rot * link.com;
            let ac = a + wd.cross(&r) + w.cross(&w.cross(&r));
            let iw = rot * link.inertia * rot.transpose();
            force[i] = ac * link.mass;
            moment[i] = iw * wd + w.cross(&(iw * w));
            r_com[i] = r;
            origin[i] = o;
            axis[i] = z;
            o_prev = o;
        }
        // Backward pass: forces and moments about each joint origin.
        let mut tau = JointVector::zeros();
        let mut f_next = Vector3::zeros();
        let mut n_next = Vector3::zeros();
        let mut o_next = origin[JOINTS - 1];
        for i in (0..JOINTS).rev() {
            let n = moment[i]
                + r_com[i].cross(&force[i])
                + n_next
                + (o_next - origin[i]).cross(&f_next);
            let f = force[i] + f_next;
            tau[i] = n.dot(&axis[i]);
            f_next = f;
            n_next = n;
            o_next = origin[i];
        }
        tau
    }

    /// The world gravity vector in the arm's own base-independent world frame.
    pub(crate) fn gravity_vector() -> Vector3<f64> {
        Vector3::new(0.0, 0.0, -GRAVITY)
    }

    /// Gravity torques `g(q)` (what the drives compensate).
    pub(crate) fn gravity(&self, q: &JointVector<f64>) -> JointVector<f64> {
        let z = JointVector::zeros();
        self.rnea(q, &z, &z, &Self::gravity_vector())
    }

    /// Coriolis and centrifugal torques `c(q, q̇)`.
    pub(crate) fn coriolis(&self, q: &JointVector<f64>, dq: &JointVector<f64>) -> JointVector<f64> {
        self.rnea(q, dq, &JointVector::zeros(), &Vector3::zeros())
    }

    /// The rigid-body mass matrix `M(q)` (without armature), column `j` = RNEA(q, 0, eⱼ, 0).
    pub(crate) fn mass_matrix(&self, q: &JointVector<f64>) -> JointMatrix {
        let z = JointVector::zeros();
        let mut m = JointMatrix::zeros();
        for j in 0..JOINTS {
            let mut e = JointVector::zeros();
            e[j] = 1.0;
            m.set_column(j, &self.rnea(q, &z, &e, &Vector3::zeros()));
        }
        // Symmetric by theory; remove rounding asymmetry.
        (m + m.transpose()) * 0.5
    }

    /// `M(q)` a second way, for checking: `Σᵢ mᵢ Jᵥᵢᵀ Jᵥᵢ + J_ωᵢᵀ (Rᵢ Iᵢ Rᵢᵀ) J_ωᵢ` with the
    /// Jacobians of each link's centre of mass built directly from the joint axes.
    pub fn mass_matrix_jacobians(&self, q: &JointVector<f64>) -> JointMatrix {
        let qa: [f64; JOINTS] = (*q).into();
        let frames = self.model.fk_frames(&qa);
        let mut m = JointMatrix::zeros();
        for i in 0..JOINTS {
            let rot = frames.joints[i].rotation.matrix();
            let pc = frames.joints[i].translation.vector + rot * self.links[i].com;
            let mut jv = SMatrix::<f64, 3, JOINTS>::zeros();
            let mut jw = SMatrix::<f64, 3, JOINTS>::zeros();
            for j in 0..=i {
                let z = frames.joints[j].rotation.matrix().column(2).into_owned();
                let oj = frames.joints[j].translation.vector;
                jv.set_column(j, &z.cross(&(pc - oj)));
                jw.set_column(j, &z);
            }
            let iw = rot * self.links[i].inertia * rot.transpose();
            m += jv.transpose() * jv * self.links[i].mass + jw.transpose() * iw * jw;
        }
        m
    }

    /// Potential energy in gravity (J), zero at the base height.
    pub fn potential_energy(&self, q: &JointVector<f64>) -> f64 {
        let qa: [f64; JOINTS] = (*q).into();
        let frames = self.model.fk_frames(&qa);
        (0..JOINTS)
            .map(|i| {
                let pc = frames.joints[i].translation.vector
                    + frames.joints[i].rotation.matrix() * self.links[i].com;
                -self.links[i].mass * pc.dot(&Self::gravity_vector())
            })
            .sum()
    }

    /// Kinetic energy `½ q̇ᵀ (M + B) q̇` (J).
    pub fn kinetic_energy(&self, s: &JointStateF64) -> f64 {
        0.5 * s.dq.dot(&(self.inertia_with_armature(&s.q) * s.dq))
    }

    /// `M(q) + B`.
    pub(crate) fn inertia_with_armature(&self, q: &JointVector<f64>) -> JointMatrix {
        let mut m = self.mass_matrix(q);
        for i in 0..JOINTS {
            m[(i, i)] += self.armature[i];
        }
        m
    }

    /// Forward dynamics: `q̈` for the applied joint torque `tau` (already saturated) and the
    /// external torque `tau_ext`, with friction and the residual gravity.
    pub(crate) fn acceleration(
        &self,
        s: &JointStateF64,
        tau: &JointVector<f64>,
        tau_ext: &JointVector<f64>,
    ) -> JointVector<f64> {
        let m = self.inertia_with_armature(&s.q);
        let mut rhs = tau + tau_ext - self.coriolis(&s.q, &s.dq) - self.friction.torque(&s.dq);
        if self.gravity_model_error != 0.0 {
            rhs -= self.gravity(&s.q) * self.gravity_model_error;
        }
        // M + B is SPD; Cholesky never fails for the physical inertias used here.
        match m.cholesky() {
            Some(c) => c.solve(&rhs),
            None => JointVector::zeros(),
        }
    }

    /// Integrates one control period `dt` with `substeps` semi-implicit Euler steps under the
    /// commanded torque `tau_cmd` (saturated at the torque limits here) and an external torque
    /// re-evaluated every substep from the current state. Returns true when a joint hit a
    /// position limit.
    pub fn step(
        &self,
        s: &mut JointStateF64,
        tau_cmd: &JointVector<f64>,
        dt: f64,
        substeps: usize,
        mut tau_ext: impl FnMut(&JointStateF64) -> JointVector<f64>,
    ) -> bool {
        let lim = self.model.limits();
        let tau = lim.saturate_torques(tau_cmd);
        let n = substeps.max(1);
        let h = dt / n as f64;
        let mut at_limit = false;
        for _ in 0..n {
            let ext = tau_ext(s);
            let ddq = self.acceleration(s, &tau, &ext);
            s.dq += ddq * h;
            for i in 0..JOINTS {
                s.dq[i] = s.dq[i].clamp(-lim.velocity_max[i], lim.velocity_max[i]);
            }
            s.q += s.dq * h;
            for i in 0..JOINTS {
                let (lo, hi) = (lim.position_min[i], lim.position_max[i]);
                if s.q[i] < lo || s.q[i] > hi {
                    s.q[i] = s.q[i].clamp(lo, hi);
                    // Inelastic end stop: the velocity into the stop is removed.
                    if (s.q[i] <= lo && s.dq[i] < 0.0) || (s.q[i] >= hi && s.dq[i] > 0.0) {
                        s.dq[i] = 0.0;
                    }
                    at_limit = true;
                }
            }
        }
        at_limit
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn arm() -> ArmDynamics {
        let payload = Payload {
            mass: 1.2,
            com: Vector3::new(0.01, -0.02, 0.08),
            inertia: Matrix3::from_diagonal(&Vector3::new(4e-3, 5e-3, 3e-3)),
        };
        ArmDynamics::lwr4(ArmModel::lwr4(), Some(payload))
    }

    fn configs() -> Vec<JointVector<f64>> {
        vec![
            JointVector::zeros(),
            JointVector::from([0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7]),
            JointVector::from([-1.0, 0.8, -0.5, -1.5, 1.2, -0.9, 2.0]),
            JointVector::from([0.0, 0.5, 0.0, -1.6, 0.0, 1.0, 0.0]),
        ]
    }

    #[test]
    fn rnea_mass_matrix_equals_jacobian_sum() {
        let a = arm();
        for q in configs() {
            let m1 = a.mass_matrix(&q);
            let m2 = a.mass_matrix_jacobians(&q);
            let err = (m1 - m2).amax();
            assert!(err < 1e-12, "{err:e}\n{m1}\n{m2}");
            assert!(m1.cholesky().is_some());
        }
    }

    #[test]
    fn gravity_at_zero_is_zero_and_matches_potential_gradient() {
        let a = arm();
        // Straight up: every centre of mass sits (nearly) on the vertical axes; the torques
        // are the small CoM offsets times g, and −∂V/∂q must equal −g(q) (g(q) = ∂V/∂q).
        for q in configs() {
            let g = a.gravity(&q);
            let h = 1e-6;
            for j in 0..JOINTS {
                let (mut qp, mut qm) = (q, q);
                qp[j] += h;
                qm[j] -= h;
                let dv = (a.potential_energy(&qp) - a.potential_energy(&qm)) / (2.0 * h);
                assert!((dv - g[j]).abs() < 1e-6, "joint {j}: {dv} vs {}", g[j]);
            }
        }
    }

    #[test]
    fn coriolis_satisfies_the_passivity_identity() {
        // q̇ᵀ(Ṁ q̇ − 2 c(q, q̇)) = 0 for the RNEA bias term (the skew-symmetry of Ṁ − 2C).
        let a = arm();
        let dq = JointVector::from([0.3, -0.5, 0.8, 0.4, -1.0, 0.7, 1.2]);
        for q in configs() {
            let h = 1e-6;
            let mdot = (a.mass_matrix(&(q + dq * h)) - a.mass_matrix(&(q - dq * h))) / (2.0 * h);
            let c = a.coriolis(&q, &dq);
            let r = dq.dot(&(mdot * dq)) - 2.0 * dq.dot(&c);
            assert!(r.abs() < 1e-6, "{r}");
        }
    }

    #[test]
    fn free_motion_conserves_energy() {
        // No friction, zero command. (a) Gravity compensated: T constant. (b) Gravity acting
        // (compensation off: error 1.0 leaves −g(q)): T + V constant. Both up to the symplectic
        // integrator's bounded O(h) error, and while no velocity limit clips the motion.
        for gravity in [0.0, 1.0] {
            let mut a = arm();
            a.friction = Friction::none();
            a.gravity_model_error = gravity;
            let mut s = JointStateF64 {
                q: JointVector::from([0.1, 0.6, -0.3, -1.2, 0.4, 0.8, 0.0]),
                dq: JointVector::from([0.2, -0.1, 0.3, 0.2, -0.4, 0.3, 0.5]),
            };
            let energy =
                |s: &JointStateF64| a.kinetic_energy(s) + gravity * a.potential_energy(&s.q);
            let e0 = energy(&s);
            let mut worst: f64 = 0.0;
            // Falling under full gravity reaches the velocity limits after ~0.1 s.
            let steps = if gravity > 0.0 { 60 } else { 500 };
            for _ in 0..steps {
                a.step(&mut s, &JointVector::zeros(), 1e-3, 10, |_| {
                    JointVector::zeros()
                });
                worst = worst.max((energy(&s) - e0).abs());
                let lim = a.model().limits();
                assert!(
                    (0..JOINTS).all(|i| s.dq[i].abs() < lim.velocity_max[i]),
                    "clipped"
                );
            }
            assert!(
                worst < 2e-3 * e0.abs().max(1.0),
                "gravity {gravity}: drift {worst} J of {e0} J"
            );
        }
    }

    #[test]
    fn ideal_compensation_holds_any_pose() {
        let a = arm();
        let q = JointVector::from([0.3, 0.9, 0.2, -1.0, 0.4, 0.5, 0.1]);
        let mut s = JointStateF64 {
            q,
            dq: JointVector::zeros(),
        };
        a.step(&mut s, &JointVector::zeros(), 1e-3, 2, |_| {
            JointVector::zeros()
        });
        assert!((s.q - q).amax() < 1e-12);
    }

    #[test]
    fn limits_apply() {
        let a = arm();
        let mut s = JointStateF64 {
            q: JointVector::from([0.0, 2.09, 0.0, 0.0, 0.0, 0.0, 0.0]),
            dq: JointVector::zeros(),
        };
        let mut hit = false;
        for _ in 0..500 {
            hit |= a.step(
                &mut s,
                &JointVector::from([500.0, 500.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
                1e-3,
                1,
                |_| JointVector::zeros(),
            );
        }
        let lim = a.model().limits();
        assert!(hit);
        assert!(s.q[1] <= lim.position_max[1] + 1e-12);
        assert!(s.dq[0].abs() <= lim.velocity_max[0] + 1e-12);
    }

    fn reference_cases() -> (Vec<JointVector<f64>>, Vec<JointVector<f64>>) {
        let q = configs();
        let dq = vec![
            JointVector::from([0.3, -0.5, 0.8, 0.4, -1.0, 0.7, 1.2]),
            JointVector::from([-0.2, 0.1, 0.0, 0.6, 0.3, -0.4, 0.9]),
            JointVector::from([1.0, 1.0, -1.0, 0.5, 0.5, -0.5, 2.0]),
            JointVector::from([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
        ];
        (q, dq)
    }

    /// Writes the model for `tests/reference/dynamics_pinocchio.py` (see its docstring).
    #[test]
    #[ignore = "generator for the pinocchio reference, run by hand"]
    fn export_dynamics_model() {
        let a = arm();
        let dh: Vec<[f64; 4]> = a
            .model()
            .dh()
            .iter()
            .map(|r| [r.a, r.alpha, r.d, r.theta_offset])
            .collect();
        let links: Vec<serde_json::Value> = a
            .links()
            .iter()
            .map(|l| {
                let i = l.inertia;
                serde_json::json!({
                    "mass": l.mass,
                    "com": [l.com.x, l.com.y, l.com.z],
                    "inertia": [[i[(0,0)], i[(0,1)], i[(0,2)]], [i[(1,0)], i[(1,1)], i[(1,2)]], [i[(2,0)], i[(2,1)], i[(2,2)]]],
                })
            })
            .collect();
        let (q, dq) = reference_cases();
        let v = serde_json::json!({
            "dh": dh,
            "links": links,
            "gravity": [0.0, 0.0, -GRAVITY],
            "q": q.iter().map(|x| x.as_slice().to_vec()).collect::<Vec<_>>(),
            "dq": dq.iter().map(|x| x.as_slice().to_vec()).collect::<Vec<_>>(),
        });
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/data/dynamics_model.json"
        );
        std::fs::write(path, serde_json::to_string_pretty(&v).unwrap()).unwrap();
    }

    /// M(q), g(q), c(q, q̇) against pinocchio's CRBA and RNEA (tests/reference/).
    #[test]
    fn matches_pinocchio() {
        let text = include_str!("../../tests/data/dynamics_ref.json");
        let v: serde_json::Value = serde_json::from_str(text).unwrap();
        let a = arm();
        let vec7 = |x: &serde_json::Value| {
            JointVector::from_iterator(x.as_array().unwrap().iter().map(|y| y.as_f64().unwrap()))
        };
        let cases = v["cases"].as_array().unwrap();
        assert_eq!(cases.len(), 4);
        for c in cases {
            let (q, dq) = (vec7(&c["q"]), vec7(&c["dq"]));
            let m_ref = JointMatrix::from_fn(|i, j| c["M"][i][j].as_f64().unwrap());
            let m = a.mass_matrix(&q);
            assert!((m - m_ref).amax() < 1e-10, "M: {:e}", (m - m_ref).amax());
            let g = a.gravity(&q);
            assert!(
                (g - vec7(&c["g"])).amax() < 1e-10,
                "g: {g} vs {}",
                vec7(&c["g"])
            );
            let cc = a.coriolis(&q, &dq);
            assert!(
                (cc - vec7(&c["c"])).amax() < 1e-10,
                "c: {cc} vs {}",
                vec7(&c["c"])
            );
        }
    }

    #[test]
    fn torque_saturates() {
        // A 1000 N·m command accelerates no faster than the 176 N·m limit does.
        let a = arm();
        let s0 = JointStateF64 {
            q: JointVector::zeros(),
            dq: JointVector::zeros(),
        };
        let (mut s1, mut s2) = (s0, s0);
        let mut big = JointVector::zeros();
        big[0] = 1000.0;
        let mut lim = JointVector::zeros();
        lim[0] = 176.0;
        a.step(&mut s1, &big, 1e-3, 1, |_| JointVector::zeros());
        a.step(&mut s2, &lim, 1e-3, 1, |_| JointVector::zeros());
        assert!((s1.dq - s2.dq).amax() < 1e-12);
    }
}
