//! The worst-case timing sweep: a deterministic family of tick workloads, generated in code
//! (no blob, no allocation), that both the host counter (callgrind,
//! `firmware/examples/sweep_count.rs`) and the Cortex-M image (SysTick under QEMU `-icount`)
//! run identically, so that "instructions per tick, maximum over the sweep" means the same
//! set of ticks on every platform.
//!
//! One scenario is `(experts, variant)`: [`EXPERT_COUNTS`] × [`VARIANTS`]. A variant fixes
//! - the remote arm's joint configuration and its motion (a different end-effector pose and
//!   Jacobian per variant; the input device follows it with an offset, so coupling acts),
//! - the expert layout around the end effector: a tight spiral, a ring with tilted and
//!   sign-flipped quaternions, or two clusters (a Fréchet mean between two connectors needs
//!   the most iterations); every second variant lets the experts go stale between camera
//!   frames so the fade path (`expf` and the covariance inflation per expert) is paid too,
//! - where the end effector sits along the 64-sample trajectory table (start, middle, end,
//!   past the end), whose orientation rotates along the path so the interpolation does real
//!   S³ work, and where the expected target is (inside or outside the initialisation
//!   expert's dead zone).
//!
//! Every scenario runs [`WARMUP`] unmeasured ticks, then [`MEASURED`] measured ones; every
//! [`FRAME_EVERY`]-th tick a full camera frame re-sends all experts (the upsert path, one
//! Cholesky factorisation each), so the maximum includes the tick that pays for a frame.
//! Every [`REACQUIRE_EVERY`]-th frame starts with a `Clear`, so all its experts arrive as new
//! ids (the tracker re-acquired them) and the insertion path is measured too.
//! All fixtures are on: vision MoE with the initialisation expert, trajectory, PoE, coupling,
//! reflection and `τ = Jᵀw` for both 7-joint arms.
//!
//! Two more variants ([`ALL_VARIANTS`]; labelled by [`label`], not by a number, so the
//! scripts' bounds on the teleoperation sweep keep their meaning) add seed 001's library of
//! guides to variant [`GUIDE_BASE`] (its pose, experts, table and target):
//! - [`GUIDES_VARIANT`] (`guides`): [`MAX_GUIDES`] guides of [`GUIDE_CAPACITY`] samples each,
//!   curved rails 2–23 mm from the end effector in eight directions (every guide's phase
//!   dynamics, Cholesky factor and responsibility is paid each tick), soft weighting, on top
//!   of every fixture of the teleoperation tick;
//! - [`COMANIPULATION_VARIANT`] (`comanipulation`): the same with `Config::comanipulation`
//!   (no input device: no coupling, no input torques) — the co-manipulation tick with every
//!   fixture on.
//!
//! In both, all guides are uploaded again before measured tick [`REUPLOAD_AT`], a
//! re-acquiring camera-frame tick, so that tick pays the frame and the projection of the end
//! effector onto every rail at once (what an upload, or the recovery from the safe state,
//! costs): `max` is that worst case, `max_noframe` the steady guide tick.

use heapless::Vec;
use nalgebra::{Matrix6, UnitQuaternion, Vector3};
use shared::Pose;
use shared::kinematics::ArmModel;

use crate::config::{Config, GuideWeighting};
use crate::controller::{Controller, Inputs, JointState, VisionInput};
use crate::guides::MAX_GUIDES;
use crate::trajectory::MAX_TABLE;
use crate::vision::MAX_EXPERTS;
use shared::wire::cov::{pack3, pack6};
use shared::wire::table::{GUIDE_CAPACITY, GuideSample};

/// Expert counts of the sweep.
pub const EXPERT_COUNTS: [usize; 4] = [1, 4, 16, 32];
/// Teleoperation variants per expert count (numbered `0..VARIANTS`).
pub const VARIANTS: usize = 6;
/// The variant with the library of guides ([`label`] `guides`).
pub const GUIDES_VARIANT: usize = VARIANTS;
/// The co-manipulation variant with the library of guides ([`label`] `comanipulation`).
pub const COMANIPULATION_VARIANT: usize = VARIANTS + 1;
/// All variants: the teleoperation ones, then [`GUIDES_VARIANT`] and [`COMANIPULATION_VARIANT`].
pub const ALL_VARIANTS: usize = VARIANTS + 2;
/// The teleoperation variant the two guide variants build on (a ring of experts that go stale
/// between frames, the target 20 cm off: the fade path and the initialisation expert paid).
pub const GUIDE_BASE: usize = 1;
/// Tick (counted from the scenario's start, measured) before which the guide variants upload
/// all their guides again: a camera frame that starts with a `Clear`.
pub const REUPLOAD_AT: u32 = FRAME_EVERY * REACQUIRE_EVERY;
const _: () = assert!(REUPLOAD_AT >= WARMUP && REUPLOAD_AT < WARMUP + MEASURED);
const LABELS: [&str; ALL_VARIANTS] = ["0", "1", "2", "3", "4", "5", "guides", "comanipulation"];

/// The label of `variant` in the `sweep n=… v=…` lines: its number for the teleoperation
/// variants, `guides` and `comanipulation` for the two others.
pub fn label(variant: usize) -> &'static str {
    LABELS.get(variant).copied().unwrap_or("?")
}
/// Unmeasured ticks at the start of each scenario (experts arrive, the ramp completes).
pub const WARMUP: u32 = 4;
/// Measured ticks per scenario.
pub const MEASURED: u32 = 40;
/// A camera frame (all experts re-sent) arrives every this many ticks.
pub const FRAME_EVERY: u32 = 10;
/// Every this many camera frames, the frame starts with a `Clear` (all ids new).
pub const REACQUIRE_EVERY: u32 = 2;

/// Remote-arm joint configurations, one per variant (rad).
const Q0: [[f32; 7]; VARIANTS] = [
    [0.0, 0.6, 0.0, -1.2, 0.0, 1.0, 0.0],
    [0.8, 0.3, -0.4, -1.6, 0.5, 0.7, -1.0],
    [-0.6, 0.9, 0.3, -0.8, -0.7, 1.3, 2.0],
    [1.5, 0.2, 1.0, -1.9, 1.2, 0.4, -2.5],
    [0.0, 1.1, 0.0, -0.5, 0.0, -0.9, 0.0],
    [-1.2, 0.5, -1.1, -1.4, -1.5, 1.6, 1.0],
];

/// A small deterministic generator (xorshift32) for the layouts.
struct Rng(u32);

impl Rng {
    fn uniform(&mut self) -> f32 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 17;
        self.0 ^= self.0 << 5;
        // Uniform in [-1, 1).
        (self.0 >> 8) as f32 / (1u32 << 23) as f32 - 1.0
    }
}

/// One scenario of the sweep (the controller it runs on is the caller's, configured in place
/// by [`Scenario::new`], so a target keeps one controller in static memory).
#[derive(Debug, Clone)]
pub struct Scenario {
    /// The re-acquiring camera frame: a `Clear`, then an upsert of every expert; the
    /// other frames are the same without the `Clear` ([`Scenario::vision`]).
    pub frame: Vec<VisionInput, { MAX_EXPERTS + 1 }>,
    /// The teleoperation variant (pose, motion, layout).
    variant: usize,
    /// Guides installed ([`GUIDES_VARIANT`], [`COMANIPULATION_VARIANT`]).
    guides: bool,
    /// No input device ([`COMANIPULATION_VARIANT`]).
    comanipulation: bool,
    /// The end effector's position at tick 0 (where the rails are laid).
    origin: Vector3<f32>,
}

/// The joint state of the remote arm of `variant` at tick `k`.
pub fn remote_joints(variant: usize, k: u32) -> JointState {
    let q0 = Q0.get(variant % VARIANTS).copied().unwrap_or_default();
    let t = k as f32 * 1e-3;
    let mut q = q0;
    let mut dq = [0.0; 7];
    for (i, (q, dq)) in q.iter_mut().zip(dq.iter_mut()).enumerate() {
        let (a, w) = (0.05 + 0.02 * i as f32, 2.0 + 0.7 * i as f32);
        *q += a * libm::sinf(w * t);
        *dq = a * w * libm::cosf(w * t);
    }
    JointState { q, dq }
}

/// The input device of `variant` at tick `k`: the remote's state with a small offset, so the
/// coupling wrench is not zero.
pub fn input_joints(variant: usize, k: u32) -> JointState {
    let mut s = remote_joints(variant, k);
    for (i, q) in s.q.iter_mut().enumerate() {
        *q += 0.01 * (i as f32 - 3.0);
    }
    s
}

fn expert_cov(rng: &mut Rng) -> Matrix6<f32> {
    let sd = [1e-3, 1e-3, 2e-3, 1e-2, 1e-2, 2e-2];
    let mut c = Matrix6::zeros();
    for (j, (mut col, &sd_j)) in c.column_iter_mut().zip(&sd).enumerate() {
        for (i, (x, &sd_i)) in col.iter_mut().zip(&sd).enumerate() {
            let rho = if i == j {
                1.0
            } else if (i < 3) == (j < 3) {
                0.2
            } else {
                0.05
            };
            *x = rho * sd_i * sd_j;
        }
    }
    c * (1.0 + 0.5 * rng.uniform().abs())
}

/// Sample `d` of guide `g`: a rail bent in a circular arc (radius 0.5 m) through the point
/// `2 + 3g` mm from `origin` in direction `g·45°` about z, running perpendicular to that
/// offset over 20 cm; the end effector sits near the middle of its phase range. The
/// covariance is a full SPD 3×3 growing along the rail.
fn rail_sample(origin: &Vector3<f32>, g: usize, d: usize) -> GuideSample {
    let s = d as f32 / (GUIDE_CAPACITY - 1) as f32;
    let a = g as f32 * core::f32::consts::FRAC_PI_4;
    let (ca, sa) = (libm::cosf(a), libm::sinf(a));
    let off = Vector3::new(ca, sa, 0.0) * (0.002 + 0.003 * g as f32);
    let along = Vector3::new(-sa, ca, 0.3).normalize();
    let bend = Vector3::new(ca, sa, 0.0);
    // Arc length u from the middle; the arc bends towards +bend with radius r.
    let (len, r) = (0.2f32, 0.5f32);
    let u = len * (s - 0.5);
    let (cu, su) = (libm::cosf(u / r), libm::sinf(u / r));
    let m = origin + off + along * (r * su) + bend * (r * (1.0 - cu));
    let dm = (along * cu + bend * su) * len;
    let sd = 0.004 * (1.0 + s) * (1.0 + 0.1 * g as f32);
    let var = sd * sd;
    let c = nalgebra::Matrix3::new(
        var,
        0.2 * var,
        0.1 * var,
        0.2 * var,
        1.2 * var,
        -0.1 * var,
        0.1 * var,
        -0.1 * var,
        0.8 * var,
    );
    GuideSample {
        s,
        mean: [m.x, m.y, m.z],
        dmean: [dm.x, dm.y, dm.z],
        cov_upper: pack3(&c),
    }
}

/// Installs the [`MAX_GUIDES`] rails of [`rail_sample`] around `origin`, each built in place
/// ([`Controller::load_guide`]: no 4 KB table on the stack). The rails are valid; a rejected
/// one would only leave its slot empty.
fn load_guides(c: &mut Controller, origin: &Vector3<f32>) {
    for g in 0..MAX_GUIDES {
        let _ = c.load_guide(g, 1, (0..GUIDE_CAPACITY).map(|d| rail_sample(origin, g, d)));
    }
}

impl Scenario {
    /// The scenario `(experts, variant)`, configuring `controller` (built with two LWR4 models)
    /// for it: configuration, table, guides, and the state of a new controller; `experts` is
    /// clamped to [`MAX_EXPERTS`], `variant` taken modulo [`ALL_VARIANTS`]. `None` only if the
    /// built-in configuration were rejected (it is valid).
    pub fn new(controller: &mut Controller, experts: usize, variant: usize) -> Option<Self> {
        let kind = variant % ALL_VARIANTS;
        let guides = kind >= VARIANTS;
        let comanipulation = kind == COMANIPULATION_VARIANT;
        let variant = if guides { GUIDE_BASE } else { kind };
        let n = experts.min(MAX_EXPERTS);
        let model = ArmModel::<f32>::lwr4();
        let x_ee = model.fk(&remote_joints(variant, 0).q);
        let mut rng = Rng(0x9e37_79b9 ^ (variant as u32 * 7919 + n as u32));

        // Expected target: inside the init expert's dead zone for even variants, 20 cm
        // off for odd ones (the initialisation expert then pulls too).
        let far = if variant % 2 == 1 { 0.2 } else { 0.0 };
        let x_targ = Pose::new(
            x_ee.position + Vector3::new(far, 0.0, -0.02),
            x_ee.orientation,
        );
        let stale = variant % 2 == 1;
        let mut cfg = Config {
            x_targ: x_targ.to_array(),
            // Odd variants: experts fade 5 ms after each frame (the fade path is paid),
            // and are never dropped within the scenario.
            expert_max_age: if stale {
                0.005
            } else {
                crate::envelope::MAX_EXPERT_AGE
            },
            expert_fade_tau: 0.1,
            recover_ramp: crate::envelope::MIN_RECOVER_RAMP,
            ..Config::default()
        };
        if guides {
            cfg.enable.guides = true;
            cfg.comanipulation = comanipulation;
            cfg.guide_weighting = GuideWeighting::Soft;
            // Full presence within the warm-up.
            cfg.guide_fade = 0.002;
        }
        // The configuration above is valid; `None` rather than a panic keeps this module
        // usable from the panic-free images. Reset in place: the state of a new controller.
        controller.set_config(cfg).ok()?;
        controller.reset();
        controller.clear_table();
        controller.clear_guides();
        if guides {
            load_guides(controller, &x_ee.position);
        }

        // Trajectory: 64 samples along a 20 cm path whose orientation turns by 0.6 rad; the
        // end effector sits at its start, middle, end or past the end depending on variant.
        let along = [0.0f32, 0.5, 1.0, 1.2, 0.3, 0.8]
            .get(variant)
            .copied()
            .unwrap_or(0.0);
        let dir = Vector3::new(0.6, -0.3, 0.74).normalize();
        let axis = Vector3::new(0.2, 1.0, -0.3).normalize();
        let samples = (0..MAX_TABLE).map(|d| {
            let u = d as f32 / (MAX_TABLE - 1) as f32;
            let rot = UnitQuaternion::from_scaled_axis(axis * (0.6 * (u - along)));
            let p = Pose::new(
                x_ee.position + dir * (0.2 * (u - along)) + Vector3::new(0.0, 0.004, 0.0),
                rot * x_ee.orientation,
            );
            let c = Matrix6::from_fn(|i, j| {
                if i == j {
                    if i < 3 { 4e-4 } else { 1e-2 }
                } else if (i < 3) == (j < 3) {
                    2e-5
                } else {
                    0.0
                }
            });
            (u, p.to_array(), c * (1.0 + u))
        });
        // In place; a rejected table (impossible for these samples) leaves none installed.
        let _ = controller.load_table(1, samples);

        let mut frame = Vec::new();
        let _ = frame.push(VisionInput::Clear);
        for m in 0..n {
            let (dp, rot) = match variant % 3 {
                // Tight golden-angle spiral, every third expert turned by π about z.
                0 => {
                    let a = m as f32 * 2.399;
                    let r = 0.004 * libm::sqrtf(m as f32 + 1.0);
                    let ang = if m.is_multiple_of(3) {
                        core::f32::consts::PI
                    } else {
                        0.0
                    };
                    (
                        Vector3::new(r * libm::cosf(a), r * libm::sinf(a), -0.01),
                        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), ang),
                    )
                }
                // Ring of 5 cm with small tilts about varied axes.
                1 => {
                    let a = m as f32 * core::f32::consts::TAU / n as f32;
                    let tilt = Vector3::new(rng.uniform(), rng.uniform(), rng.uniform()) * 0.3;
                    (
                        Vector3::new(0.05 * libm::cosf(a), 0.05 * libm::sinf(a), -0.005),
                        UnitQuaternion::from_scaled_axis(tilt),
                    )
                }
                // Two clusters 3 cm apart (two connectors), orientations 0.4 rad apart.
                _ => {
                    let side = if m.is_multiple_of(2) { -1.0 } else { 1.0 };
                    (
                        Vector3::new(
                            0.015 * side + 0.002 * rng.uniform(),
                            0.002 * rng.uniform(),
                            -0.01,
                        ),
                        UnitQuaternion::from_scaled_axis(Vector3::z() * (0.2 * side)),
                    )
                }
            };
            let q = rot * x_ee.orientation;
            let mut mean = Pose::new(x_ee.position + dp, q).to_array();
            // Every fourth expert arrives with the other sign of its quaternion (same
            // orientation): exercises the hemisphere wrap of the logarithm.
            if m % 4 == 1 {
                for c in &mut mean[3..] {
                    *c = -*c;
                }
            }
            let _ = frame.push(VisionInput::Upsert {
                id: m as u16,
                mean,
                cov_upper: pack6(&expert_cov(&mut rng)),
            });
        }
        Some(Self {
            frame,
            variant,
            guides,
            comanipulation,
            origin: x_ee.position,
        })
    }

    /// Controller time of tick `k` (µs).
    pub fn now_us(k: u32) -> u64 {
        u64::from(k) * 1000
    }

    /// Whether tick `k` carries a camera frame.
    pub fn has_frame(k: u32) -> bool {
        k.is_multiple_of(FRAME_EVERY)
    }

    /// The vision updates of tick `k`: none, a frame, or (every [`REACQUIRE_EVERY`]-th
    /// frame) a `Clear` and the frame.
    pub fn vision(&self, k: u32) -> &[VisionInput] {
        if !Self::has_frame(k) {
            &[]
        } else if (k / FRAME_EVERY).is_multiple_of(REACQUIRE_EVERY) {
            &self.frame
        } else {
            self.frame.get(1..).unwrap_or(&[])
        }
    }

    /// The inputs of tick `k` (no input device in [`COMANIPULATION_VARIANT`]).
    pub fn inputs(&self, k: u32) -> Inputs<'_> {
        Inputs {
            remote: Some(remote_joints(self.variant, k)),
            input: (!self.comanipulation).then(|| input_joints(self.variant, k)),
            vision: self.vision(k),
            hold: 0,
        }
    }

    /// Runs the scenario: [`WARMUP`] ticks through `Controller::step`, then [`MEASURED`]
    /// ticks through `measured(controller, now, inputs, has_frame)`; the guide variants
    /// upload their guides again (unmeasured) before tick [`REUPLOAD_AT`].
    pub fn run(
        &self,
        c: &mut Controller,
        mut measured: impl FnMut(&mut Controller, u64, &Inputs<'_>, bool),
    ) {
        for k in 0..WARMUP + MEASURED {
            if self.guides && k == REUPLOAD_AT {
                load_guides(c, &self.origin);
            }
            let inputs = self.inputs(k);
            if k < WARMUP {
                let _ = c.step(Self::now_us(k), &inputs);
            } else {
                measured(c, Self::now_us(k), &inputs, Self::has_frame(k));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controller::{Mode, flags};

    /// The guide variants run every guide and, in co-manipulation, no input device; the
    /// teleoperation variants run no guide.
    #[test]
    fn the_guide_variants_exercise_the_guide_tick() {
        let mut c = Controller::lwr4_default().unwrap();
        for v in 0..ALL_VARIANTS {
            let s = Scenario::new(&mut c, 16, v).unwrap();
            let (mut ticks, mut active, mut all_weighted) = (0, 0, 0);
            s.run(&mut c, |c, now, i, _| {
                let out = c.step(now, i);
                ticks += 1;
                assert_eq!(out.status.mode, Mode::Running, "variant {}", label(v));
                if out.status.flags & flags::GUIDES_ACTIVE != 0 {
                    active += 1;
                }
                if out.telemetry.guide_weights.iter().all(|&w| w > 0.0) {
                    all_weighted += 1;
                }
                if v == COMANIPULATION_VARIANT {
                    assert!(i.input.is_none());
                    assert_eq!(out.tau_input, [0.0; 7]);
                    assert_eq!(out.status.flags & flags::INPUT_STALE, 0);
                }
            });
            assert_eq!(ticks, MEASURED);
            if v >= VARIANTS {
                assert_eq!(active, MEASURED, "variant {}", label(v));
                assert_eq!(all_weighted, MEASURED, "variant {}", label(v));
                assert_eq!(c.guides().loaded_mask(), 0xff);
            } else {
                assert_eq!(active, 0);
                assert_eq!(c.guides().loaded_mask(), 0);
            }
        }
        assert_eq!(label(GUIDES_VARIANT), "guides");
        assert_eq!(label(COMANIPULATION_VARIANT), "comanipulation");
        assert_eq!(label(3), "3");
    }
}
