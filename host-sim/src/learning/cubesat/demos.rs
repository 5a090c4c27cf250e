//! Simulated demonstrations of the CubeSat approach (seed 000 §VI: "a dataset (100
//! trajectories) obtained during a previous user study").
//!
//! Each demonstration is a human operator bringing the subsystem from around
//! [`start_pose`] to the **insertion region above the damaged connector E** (the
//! demonstrations were recorded before the damage, which is why the trajectory fixture leads
//! there). As in the hand-tuned multi-modal fixture of that earlier study (seed 000 ref. \[3\]),
//! the recording covers the approach, the part a position-based fixture guides; it stops at
//! the hand-over to the vision fixture, 10–20 mm above the connector, where each operator
//! lined up in their own way (N(0, 4 mm) laterally). The fine insertion is not in the data:
//! that is what the vision fixture is for, and it is why the trajectory's covariance near the
//! board is orders of magnitude above a close-range detection's (seed 000 §VI-C: "four orders
//! of magnitude larger covariance"), so that the product of experts follows vision there. A
//! demonstration has three phases:
//!
//! 1. **Approach** from a perturbed start (±2 cm, ±5° per axis) to a hover point 3.5–7 cm
//!    above E (±6 mm laterally), along a curved path (a quadratic Bézier whose control point
//!    bulges sideways by N(0, 3 cm) and up by 0–4 cm), lasting 2.5–5 s with a minimum-jerk
//!    time law whose phase is skewed (`τ^γ`, `γ ∈ [0.8, 1.25]`: some operators start fast,
//!    others finish fast). The orientation follows the geodesic to the final orientation,
//!    95 % done at the hover point.
//! 2. **Pause** (70 % of demonstrations) of 0.2–1.5 s at the hover point, lining up.
//! 3. **Descent** to the hand-over point in 1.5–3.5 s (minimum jerk), sometimes (30 %) with a
//!    0.2–0.6 s hesitation on the way. The hand-over point lies U(10, 20) mm above E's
//!    contact pose and N(0, 4 mm) beside it, with N(0, 1°) tilt and N(0, 3°) yaw.
//!
//! On top: an orientation wobble (two sinusoids of 0.3–1.2 Hz about random axes, 1.5°
//! decaying to 0.2° towards the end), a 3–7 Hz positional tremor (0.4 mm decaying to
//! 0.05 mm) and 0.03 mm sensor noise. Samples are taken at a fixed rate (so demonstrations
//! have different lengths, as recordings do) or, with [`DemoConfig::samples`], a fixed number
//! per demonstration.
//!
//! Every demonstration draws from its own ChaCha8 stream (`seed`, stream = index), so a
//! demonstration does not change when the count changes.

use std::path::Path;

use nalgebra::{UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal, Uniform};
use rayon::prelude::*;
use shared::Pose;
use shared::manifold::s3;

use crate::learning::data::{Demo, write_demo};
use crate::learning::error::{LearnError, Result};
use crate::scenario::cubesat::{connector, start_pose};

/// Height band of the hand-over point above E's contact pose (m).
pub const HANDOVER_HEIGHT: (f64, f64) = (0.010, 0.020);
/// Lateral standard deviation of the hand-over point around E (m).
pub const HANDOVER_LATERAL_SD: f64 = 4e-3;

/// What to generate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DemoConfig {
    /// Number of demonstrations (the paper's dataset has 100).
    pub count: usize,
    /// Sampling rate, Hz (ignored when `samples` is set).
    pub rate_hz: f64,
    /// A fixed number of samples per demonstration, evenly spaced over its duration.
    pub samples: Option<usize>,
    /// Seed.
    pub seed: u64,
}

impl Default for DemoConfig {
    /// 100 demonstrations at 100 Hz, seed 0.
    fn default() -> Self {
        Self {
            count: 100,
            rate_hz: 100.0,
            samples: None,
            seed: 0,
        }
    }
}

fn deg(x: f64) -> f64 {
    x.to_radians()
}

fn min_jerk(tau: f64) -> f64 {
    let t = tau.clamp(0.0, 1.0);
    t * t * t * (10.0 - 15.0 * t + 6.0 * t * t)
}

fn gauss3(rng: &mut ChaCha8Rng, sd: f64) -> Vector3<f64> {
    let n = Normal::new(0.0, sd).expect("finite standard deviation");
    Vector3::new(n.sample(rng), n.sample(rng), n.sample(rng))
}

fn unit3(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    loop {
        let v = gauss3(rng, 1.0);
        if v.norm() > 1e-6 {
            return v.normalize();
        }
    }
}

/// The random parameters of one demonstration, drawn once.
struct Plan {
    p0: Vector3<f64>,
    ctrl: Vector3<f64>,
    hover: Vector3<f64>,
    p_final: Vector3<f64>,
    q0: UnitQuaternion<f64>,
    /// `log_{q0}(q_final)`.
    omega: Vector3<f64>,
    t_a: f64,
    t_p: f64,
    t_d: f64,
    gamma: f64,
    /// Hesitation in the descent: (start fraction of the descent, duration).
    hesitation: Option<(f64, f64)>,
    wobble: [(Vector3<f64>, f64, f64); 2],
    tremor: [(f64, f64); 3],
    lateral: Vector3<f64>,
}

impl Plan {
    fn draw(rng: &mut ChaCha8Rng) -> Self {
        let start = start_pose();
        let target = connector('E').expect("connector E exists").contact();
        let u = |rng: &mut ChaCha8Rng, a: f64, b: f64| Uniform::new_inclusive(a, b).sample(rng);
        let mut p0 = start.position + gauss3(rng, 0.02);
        p0.z = start.position.z + Normal::new(0.0, 0.015).expect("sd").sample(rng);
        let q0 = s3::exp_identity(&gauss3(rng, deg(5.0))) * start.orientation;
        let final_err = Vector3::new(
            Normal::new(0.0, deg(1.0)).expect("sd").sample(rng),
            Normal::new(0.0, deg(1.0)).expect("sd").sample(rng),
            Normal::new(0.0, deg(3.0)).expect("sd").sample(rng),
        );
        let q_final = s3::exp_identity(&final_err) * target.orientation;
        // The hand-over point: above E, where the operator lined up (module docs).
        let mut p_final = target.position + gauss3(rng, HANDOVER_LATERAL_SD);
        p_final.z = target.position.z + u(rng, HANDOVER_HEIGHT.0, HANDOVER_HEIGHT.1);
        let mut hover = target.position + gauss3(rng, 6e-3);
        hover.z = target.position.z + u(rng, 0.035, 0.07);
        let dir = hover - p0;
        let side = Vector3::new(-dir.y, dir.x, 0.0).normalize();
        let ctrl = (p0 + hover) * 0.5
            + side * Normal::new(0.0, 0.03).expect("sd").sample(rng)
            + Vector3::z() * u(rng, 0.0, 0.04);
        let t_p = if rng.gen_bool(0.7) {
            u(rng, 0.2, 1.5)
        } else {
            0.0
        };
        let hesitation = if rng.gen_bool(0.3) {
            Some((u(rng, 0.2, 0.8), u(rng, 0.2, 0.6)))
        } else {
            None
        };
        let mut wob = || (unit3(rng) * deg(1.5), u(rng, 0.3, 1.2), u(rng, 0.0, 6.3));
        let wobble = [wob(), wob()];
        let mut trem = || (u(rng, 3.0, 7.0), u(rng, 0.0, 6.3));
        let tremor = [trem(), trem(), trem()];
        let lateral = Vector3::new(
            Normal::new(0.0, 3e-3).expect("sd").sample(rng),
            Normal::new(0.0, 3e-3).expect("sd").sample(rng),
            0.0,
        );
        Self {
            p0,
            ctrl,
            hover,
            p_final,
            q0,
            omega: s3::log(&q0, &q_final),
            t_a: u(rng, 2.5, 5.0),
            t_p,
            t_d: u(rng, 1.5, 3.5),
            gamma: u(rng, 0.8, 1.25),
            hesitation,
            wobble,
            tremor,
            lateral,
        }
    }

    fn duration(&self) -> f64 {
        self.t_a + self.t_p + self.t_d + self.hesitation.map_or(0.0, |h| h.1)
    }

    /// The noise-free pose at time `t`.
    fn pose(&self, t: f64) -> Pose<f64> {
        let total = self.duration();
        let progress = (t / total).clamp(0.0, 1.0);
        let (p, alpha) = if t < self.t_a {
            let s = min_jerk((t / self.t_a).powf(self.gamma));
            let p = self.p0 * (1.0 - s) * (1.0 - s)
                + self.ctrl * 2.0 * s * (1.0 - s)
                + self.hover * s * s;
            (p, 0.95 * s)
        } else if t < self.t_a + self.t_p {
            (self.hover, 0.95)
        } else {
            // Descent time, with the hesitation cut out of the motion.
            let mut td = t - self.t_a - self.t_p;
            if let Some((at, dur)) = self.hesitation {
                let start = at * self.t_d;
                if td > start {
                    td = (td - dur).max(start);
                }
            }
            let s = min_jerk(td / self.t_d);
            let drift = self.lateral * (std::f64::consts::PI * s).sin();
            (
                self.hover + (self.p_final - self.hover) * s + drift,
                0.95 + 0.05 * s,
            )
        };
        let decay = 1.0 - 0.87 * progress;
        let mut wob = Vector3::zeros();
        for (axis, f, ph) in &self.wobble {
            wob += axis * decay * (std::f64::consts::TAU * f * t + ph).sin();
        }
        let trem_amp = 0.4e-3 * (1.0 - 0.875 * progress);
        let mut tremor = Vector3::zeros();
        for (i, (f, ph)) in self.tremor.iter().enumerate() {
            tremor[i] = trem_amp * (std::f64::consts::TAU * f * t + ph).sin();
        }
        let q = s3::exp_identity(&wob) * s3::exp(&self.q0, &(self.omega * alpha));
        Pose::new(p + tremor, q)
    }
}

/// One demonstration, `index` of the set drawn from `seed`.
///
/// # Errors
/// [`LearnError::InvalidParameter`] for a non-positive rate or fewer than 2 samples.
pub fn demonstration(cfg: &DemoConfig, index: usize) -> Result<Demo> {
    if !(cfg.rate_hz > 0.0 && cfg.rate_hz.is_finite()) {
        return Err(LearnError::InvalidParameter("rate must be > 0".into()));
    }
    if cfg.samples.is_some_and(|s| s < 2) {
        return Err(LearnError::InvalidParameter(
            "at least 2 samples per demonstration".into(),
        ));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    rng.set_stream(index as u64);
    let plan = Plan::draw(&mut rng);
    let total = plan.duration();
    let times: Vec<f64> = match cfg.samples {
        Some(n) => (0..n).map(|i| total * i as f64 / (n - 1) as f64).collect(),
        None => {
            let n = (total * cfg.rate_hz).floor() as usize + 1;
            (0..n).map(|i| i as f64 / cfg.rate_hz).collect()
        }
    };
    let noise = Normal::new(0.0, 0.03e-3).expect("sd");
    let poses = times
        .iter()
        .map(|&t| {
            let mut p = plan.pose(t);
            p.position += Vector3::new(
                noise.sample(&mut rng),
                noise.sample(&mut rng),
                noise.sample(&mut rng),
            );
            p
        })
        .collect();
    Ok(Demo {
        name: format!("demo_{index:03}"),
        t: times,
        poses,
    })
}

/// All `cfg.count` demonstrations.
///
/// # Errors
/// As [`demonstration`], and [`LearnError::InvalidParameter`] for a count of 0.
pub fn generate(cfg: &DemoConfig) -> Result<Vec<Demo>> {
    if cfg.count == 0 {
        return Err(LearnError::InvalidParameter(
            "at least one demonstration".into(),
        ));
    }
    (0..cfg.count)
        .into_par_iter()
        .map(|i| demonstration(cfg, i))
        .collect()
}

/// Generates and writes `demo_000.csv`, `demo_001.csv`, … into `dir` (created if needed).
///
/// # Errors
/// As [`generate`], and [`LearnError::Io`].
pub(crate) fn write_dir(cfg: &DemoConfig, dir: &Path) -> Result<Vec<Demo>> {
    std::fs::create_dir_all(dir).map_err(|e| LearnError::io(dir, e))?;
    let demos = generate(cfg)?;
    for d in &demos {
        write_demo(&dir.join(format!("{}.csv", d.name)), d)?;
    }
    Ok(demos)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn demonstrations_end_above_connector_e_and_are_seeded() {
        let cfg = DemoConfig {
            count: 5,
            rate_hz: 50.0,
            ..DemoConfig::default()
        };
        let a = generate(&cfg).unwrap();
        let b = generate(&cfg).unwrap();
        assert_eq!(a, b);
        let e = connector('E').unwrap().contact();
        for d in &a {
            let last = d.poses.last().unwrap();
            let err = e.log(last);
            // log_E(last) is in E's TCP frame, whose z points down into the board.
            let height = last.position.z - e.position.z;
            assert!(
                (HANDOVER_HEIGHT.0 - 1e-3..HANDOVER_HEIGHT.1 + 1e-3).contains(&height),
                "{height}"
            );
            let lateral = (last.position - e.position).xy().norm();
            assert!(lateral < 5.0 * HANDOVER_LATERAL_SD, "{lateral}");
            assert!(err.fixed_rows::<3>(3).norm() < deg(15.0), "{err}");
            let first = d.poses[0];
            assert!((first.position - start_pose().position).norm() < 0.12);
            assert!(d.t.windows(2).all(|w| w[1] > w[0]));
        }
        // Human variability: durations differ.
        assert!(
            a.iter()
                .map(|d| d.len())
                .collect::<std::collections::BTreeSet<_>>()
                .len()
                > 1
        );
    }
}
