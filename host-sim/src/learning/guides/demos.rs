//! Simulated demonstrations of seed 001's pick-and-place study (§7.1, Fig. 10–11): six discs
//! picked at a workstation and placed gently into three open boxes (blue, brown, black) of
//! increasing difficulty — further away, higher walls, and the black box behind the brown
//! one so that its path must go around it.
//!
//! A demonstration is a smooth path from the workstation over the via points of its box
//! to the drop point inside the box: a uniform Catmull-Rom spline through the via points,
//! traversed with a minimum-jerk time law (the bell-shaped speed of human reaching), sampled
//! at 100 Hz with `M = 2000` samples by default (seed 001 §7: "M = 2000 samples … at 100 Hz").
//! Human variability: every via point but the drop point is moved by a seeded Gaussian of
//! [`PathDemoConfig::via_sd`] per axis, the drop point by a third of it, the duration by
//! ±10 %, and every sample carries sensor noise [`PathDemoConfig::noise_sd`].
//!
//! Frame: the robot base, metres, `z` up; boxes stand on the table `z = 0`.

use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal, Uniform};

use super::gmr4::PathDemo;
use crate::learning::error::{LearnError, Result};
use crate::scenario::pick_place::PickPlaceLayout;

/// Parameters of the simulated demonstrator.
#[derive(Debug, Clone, PartialEq)]
pub struct PathDemoConfig {
    /// Samples per demonstration (`M`).
    pub samples: usize,
    /// Nominal duration, s (`M = 2000` at 100 Hz is 20 s).
    pub duration: f64,
    /// Via-point scatter, m per axis.
    pub via_sd: f64,
    /// Sensor noise, m per axis.
    pub noise_sd: f64,
    /// Seed; demonstration `index` of box `b` uses its own stream.
    pub seed: u64,
}

impl Default for PathDemoConfig {
    /// 2000 samples over 20 s, 6 mm via scatter, 0.5 mm noise, seed 0.
    fn default() -> Self {
        Self {
            samples: 2000,
            duration: 20.0,
            via_sd: 0.006,
            noise_sd: 0.0005,
            seed: 0,
        }
    }
}

/// A Gaussian vector of standard deviation `sd` per axis (zero for `sd = 0`).
fn gauss(rng: &mut ChaCha8Rng, sd: f64) -> Vector3<f64> {
    match Normal::new(0.0, sd) {
        Ok(n) if sd > 0.0 => Vector3::new(n.sample(rng), n.sample(rng), n.sample(rng)),
        _ => Vector3::zeros(),
    }
}

/// The minimum-jerk time law `10τ³ − 15τ⁴ + 6τ⁵` (Flash & Hogan 1985), `τ` clamped to [0, 1].
pub(crate) fn min_jerk(tau: f64) -> f64 {
    let t = tau.clamp(0.0, 1.0);
    t * t * t * (10.0 - 15.0 * t + 6.0 * t * t)
}

/// Uniform Catmull-Rom through `p` (end points repeated) at `u ∈ [0, p.len() − 1]`.
pub fn catmull_rom(p: &[Vector3<f64>], u: f64) -> Vector3<f64> {
    let n = p.len();
    let seg = (u.floor() as usize).min(n - 2);
    let t = u - seg as f64;
    let at = |i: isize| p[i.clamp(0, n as isize - 1) as usize];
    let (p0, p1, p2, p3) = (
        at(seg as isize - 1),
        at(seg as isize),
        at(seg as isize + 1),
        at(seg as isize + 2),
    );
    let t2 = t * t;
    let t3 = t2 * t;
    (p1 * 2.0
        + (p2 - p0) * t
        + (p0 * 2.0 - p1 * 5.0 + p2 * 4.0 - p3) * t2
        + (p1 * 3.0 - p0 - p2 * 3.0 + p3) * t3)
        * 0.5
}

/// Demonstration `index` of the path to box `box_index`.
///
/// # Errors
/// [`LearnError::InvalidParameter`] for a box index ≥ 3, fewer than 2 samples, or a
/// non-positive duration or negative scatter.
pub fn demonstration(
    layout: &PickPlaceLayout,
    box_index: usize,
    cfg: &PathDemoConfig,
    index: usize,
) -> Result<PathDemo> {
    let b = layout
        .boxes
        .get(box_index)
        .ok_or_else(|| LearnError::InvalidParameter(format!("no box {box_index}")))?;
    if cfg.samples < 2 || !(cfg.duration > 0.0) || !(cfg.via_sd >= 0.0) || !(cfg.noise_sd >= 0.0) {
        return Err(LearnError::InvalidParameter(format!(
            "demonstration config {cfg:?}"
        )));
    }
    let stream = cfg
        .seed
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add((box_index as u64) << 32 | index as u64);
    let mut rng = ChaCha8Rng::seed_from_u64(stream);
    let mut pts = vec![Vector3::from(layout.start) + gauss(&mut rng, cfg.via_sd / 3.0)];
    for v in &b.via {
        pts.push(Vector3::from(*v) + gauss(&mut rng, cfg.via_sd));
    }
    pts.push(Vector3::from(b.drop) + gauss(&mut rng, cfg.via_sd / 3.0));
    let duration = cfg.duration * Uniform::new_inclusive(0.9, 1.1).sample(&mut rng);
    let n = cfg.samples;
    let segs = (pts.len() - 1) as f64;
    let mut positions = Vec::with_capacity(n);
    let mut times = Vec::with_capacity(n);
    for i in 0..n {
        let tau = i as f64 / (n - 1) as f64;
        let p = catmull_rom(&pts, segs * min_jerk(tau)) + gauss(&mut rng, cfg.noise_sd);
        positions.push([p.x, p.y, p.z]);
        times.push(tau * duration);
    }
    Ok(PathDemo {
        name: format!("{}-{index}", b.name),
        positions,
        times: Some(times),
    })
}

/// Writes a demonstration as the guide CSV format `t,x,y,z`.
///
/// # Errors
/// [`LearnError::Io`].
pub(crate) fn write_path_demo(path: &std::path::Path, demo: &PathDemo) -> Result<()> {
    let (cols, values) = path_demo_columns(demo);
    crate::learning::data::write_numeric(path, &cols, &values)
}

/// The columns `t,x,y,z` and row-major values [`write_path_demo`] writes (`t` = the sample
/// index when the demonstration has no time stamps).
pub(crate) fn path_demo_columns(demo: &PathDemo) -> (Vec<String>, Vec<f64>) {
    let mut values = Vec::with_capacity(demo.positions.len() * 4);
    for (i, p) in demo.positions.iter().enumerate() {
        let t = demo.times.as_ref().map_or(i as f64, |t| t[i]);
        values.extend_from_slice(&[t, p[0], p[1], p[2]]);
    }
    let cols: Vec<String> = ["t", "x", "y", "z"].iter().map(|s| s.to_string()).collect();
    (cols, values)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn demonstrations_are_seeded_and_end_in_their_box_without_collision() {
        let layout = PickPlaceLayout::default();
        let cfg = PathDemoConfig {
            samples: 400,
            ..PathDemoConfig::default()
        };
        for (bi, b) in layout.boxes.iter().enumerate() {
            let d = demonstration(&layout, bi, &cfg, 3).unwrap();
            assert_eq!(d, demonstration(&layout, bi, &cfg, 3).unwrap());
            assert_ne!(d, demonstration(&layout, bi, &cfg, 4).unwrap());
            let last = d.positions[d.positions.len() - 1];
            assert!((Vector3::from(last) - Vector3::from(b.drop)).norm() < 0.01);
            assert!((Vector3::from(d.positions[0]) - Vector3::from(layout.start)).norm() < 0.01);
            for p in &d.positions {
                for other in &layout.boxes {
                    assert!(
                        !other.wall_contains(*p),
                        "{} demo hits {}: {p:?}",
                        b.name,
                        other.name
                    );
                }
            }
        }
        assert!(demonstration(&layout, 3, &cfg, 0).is_err());
    }
}
