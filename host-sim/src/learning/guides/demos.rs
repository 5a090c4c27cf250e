//! Simulated demonstrations of seed 001's pick-and-place study (§7.1, Fig. 10–11): six discs
//! picked at a workstation and placed gently into three open boxes (blue, brown, black) of
//! increasing difficulty — further away, higher walls, and the black box behind the brown
//! one so that its path must go around it.
//!
//! A demonstration is a smooth path from the workstation over the via points of its box
//! to the drop point inside the box: a uniform Catmull-Rom spline through the via points,
//! traversed with a minimum-jerk time law (the bell-shaped speed of human reaching), sampled
//! with `M = 2000` samples by default (seed 001 §7: "M = 2000 samples … at 100 Hz").
//! Human variability: every via point but the end points is moved by a seeded Gaussian of
//! [`PathDemoConfig::via_sd`] per axis, the start and drop points by a third of it, every
//! sample carries sensor noise [`PathDemoConfig::noise_sd`], and nobody repeats a time law
//! ([`TimeLawConfig`]): the minimum-jerk law runs on a monotone warp `v^γ` of the moving
//! time (`γ ∈ [0.7, 1.4]`: a slower start or a slower end), interrupted by up to two pauses
//! (hesitations of up to 8 % of the duration each), and the duration varies by ±30 %.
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
    /// How the time law varies between demonstrations.
    pub timing: TimeLawConfig,
    /// Seed; demonstration `index` of box `b` uses its own stream.
    pub seed: u64,
}

impl Default for PathDemoConfig {
    /// 2000 samples over 20 s, 6 mm via scatter, 0.5 mm noise, human timing, seed 0.
    fn default() -> Self {
        Self {
            samples: 2000,
            duration: 20.0,
            via_sd: 0.006,
            noise_sd: 0.0005,
            timing: TimeLawConfig::default(),
            seed: 0,
        }
    }
}

/// The spread of the demonstrator's time laws (module doc).
#[derive(Debug, Clone, PartialEq)]
pub struct TimeLawConfig {
    /// Range of the warp exponent `γ` (uniform): the path runs at `min_jerk(v^γ)` of the
    /// moving time `v ∈ [0, 1]`.
    pub warp: (f64, f64),
    /// Pauses per demonstration: uniform in `0..=max_pauses`.
    pub max_pauses: usize,
    /// Length of a pause: uniform in `[0, max_pause]`, fraction of the duration.
    pub max_pause: f64,
    /// Duration: the nominal one times a uniform factor in `1 ± duration_spread`.
    pub duration_spread: f64,
}

impl Default for TimeLawConfig {
    /// `γ ∈ [0.7, 1.4]`, up to 2 pauses of up to 8 %, ±30 % duration.
    fn default() -> Self {
        Self {
            warp: (0.7, 1.4),
            max_pauses: 2,
            max_pause: 0.08,
            duration_spread: 0.3,
        }
    }
}

impl TimeLawConfig {
    /// One minimum-jerk law without warp or pause, ±10 % duration: a metronomic
    /// demonstrator (the one before time laws varied).
    pub fn steady() -> Self {
        Self {
            warp: (1.0, 1.0),
            max_pauses: 0,
            max_pause: 0.0,
            duration_spread: 0.1,
        }
    }

    fn valid(&self) -> bool {
        let (a, b) = self.warp;
        a > 0.0
            && a <= b
            && b.is_finite()
            && (0.0..0.5).contains(&self.max_pause)
            && (self.max_pauses as f64) * self.max_pause < 0.9
            && (0.0..1.0).contains(&self.duration_spread)
    }
}

/// One demonstration's time law, drawn from a [`TimeLawConfig`].
#[derive(Debug, Clone, PartialEq)]
pub struct TimeLaw {
    /// Warp exponent `γ`.
    pub gamma: f64,
    /// Pauses `(v, length)`, sorted by `v`: at moving time `v` the hand stops for `length`
    /// (fraction of the duration).
    pub pauses: Vec<(f64, f64)>,
    /// Duration over the nominal one.
    pub duration_factor: f64,
}

impl TimeLaw {
    /// Draws a time law (`cfg` must be valid: [`demonstrate`] checks it).
    fn sample(rng: &mut ChaCha8Rng, cfg: &TimeLawConfig) -> Self {
        let gamma = Uniform::new_inclusive(cfg.warp.0, cfg.warp.1).sample(rng);
        let count = Uniform::new_inclusive(0, cfg.max_pauses).sample(rng);
        let mut pauses: Vec<(f64, f64)> = (0..count)
            .map(|_| {
                (
                    Uniform::new(0.1, 0.9).sample(rng),
                    Uniform::new_inclusive(0.0, cfg.max_pause).sample(rng),
                )
            })
            .collect();
        pauses.sort_by(|a, b| a.0.total_cmp(&b.0));
        let d = cfg.duration_spread;
        let duration_factor = Uniform::new_inclusive(1.0 - d, 1.0 + d).sample(rng);
        Self {
            gamma,
            pauses,
            duration_factor,
        }
    }

    /// Progress along the path, `∈ [0, 1]`, at time fraction `tau ∈ [0, 1]`: non-decreasing,
    /// 0 at 0 and 1 at 1, constant during a pause.
    pub fn progress(&self, tau: f64) -> f64 {
        let paused: f64 = self.pauses.iter().map(|p| p.1).sum();
        let moving = 1.0 - paused;
        let at = |v: f64| min_jerk(v.clamp(0.0, 1.0).powf(self.gamma));
        let mut before = 0.0;
        for &(v, len) in &self.pauses {
            let start = v * moving + before;
            if tau < start {
                break;
            }
            if tau < start + len {
                return at(v);
            }
            before += len;
        }
        at((tau - before) / moving)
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

/// Demonstration `index` of the path to box `box_index`: [`demonstrate`] on the route
/// workstation → via points → drop point.
///
/// # Errors
/// [`LearnError::InvalidParameter`] for a box index ≥ 3 and those of [`demonstrate`].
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
    let stream = cfg
        .seed
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add((box_index as u64) << 32 | index as u64);
    let mut route = vec![layout.start];
    route.extend(b.via.iter().copied());
    route.push(b.drop);
    demonstrate(&route, cfg, stream, format!("{}-{index}", b.name))
}

/// A simulated demonstration of the path through `route` (start, via points, end; module
/// doc), from the random stream `stream`.
///
/// # Errors
/// [`LearnError::InvalidParameter`] for fewer than 2 route points or samples, a non-positive
/// duration, a negative scatter or an invalid [`TimeLawConfig`].
pub fn demonstrate(
    route: &[[f64; 3]],
    cfg: &PathDemoConfig,
    stream: u64,
    name: String,
) -> Result<PathDemo> {
    if route.len() < 2
        || cfg.samples < 2
        || !(cfg.duration > 0.0)
        || !(cfg.via_sd >= 0.0)
        || !(cfg.noise_sd >= 0.0)
        || !cfg.timing.valid()
    {
        return Err(LearnError::InvalidParameter(format!(
            "demonstration config {cfg:?} on a route of {} points",
            route.len()
        )));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(stream);
    let last = route.len() - 1;
    let pts: Vec<Vector3<f64>> = route
        .iter()
        .enumerate()
        .map(|(i, v)| {
            let sd = if i == 0 || i == last {
                cfg.via_sd / 3.0
            } else {
                cfg.via_sd
            };
            Vector3::from(*v) + gauss(&mut rng, sd)
        })
        .collect();
    let law = TimeLaw::sample(&mut rng, &cfg.timing);
    let duration = cfg.duration * law.duration_factor;
    let n = cfg.samples;
    let segs = (pts.len() - 1) as f64;
    let mut positions = Vec::with_capacity(n);
    let mut times = Vec::with_capacity(n);
    for i in 0..n {
        let tau = i as f64 / (n - 1) as f64;
        let p = catmull_rom(&pts, segs * law.progress(tau)) + gauss(&mut rng, cfg.noise_sd);
        positions.push([p.x, p.y, p.z]);
        times.push(tau * duration);
    }
    Ok(PathDemo {
        name,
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

    #[test]
    fn time_laws_vary_within_their_bounds() {
        let cfg = TimeLawConfig::default();
        let mut gammas = Vec::new();
        let mut paused = 0;
        for seed in 0..200 {
            let law = TimeLaw::sample(&mut ChaCha8Rng::seed_from_u64(seed), &cfg);
            assert!((0.7..=1.4).contains(&law.gamma));
            assert!((0.7..=1.3).contains(&law.duration_factor));
            assert!(law.pauses.len() <= 2);
            paused += usize::from(!law.pauses.is_empty());
            gammas.push(law.gamma);
            // Monotone from 0 to 1, and flat during each pause.
            let u: Vec<f64> = (0..=1000)
                .map(|i| law.progress(i as f64 / 1000.0))
                .collect();
            assert_eq!(u[0], 0.0);
            assert!((u[1000] - 1.0).abs() < 1e-12);
            assert!(u.windows(2).all(|w| w[1] >= w[0]));
            let flat = u.windows(2).filter(|w| w[1] == w[0]).count();
            let pause: f64 = law.pauses.iter().map(|p| p.1).sum();
            assert!(flat as f64 >= 1000.0 * pause - 2.0 * law.pauses.len() as f64);
        }
        let lo = gammas.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = gammas.iter().copied().fold(0.0, f64::max);
        assert!(lo < 0.75 && hi > 1.35, "{lo} {hi}");
        assert!(paused > 100, "{paused}");
        let bad = PathDemoConfig {
            timing: TimeLawConfig {
                warp: (1.2, 0.8),
                ..TimeLawConfig::default()
            },
            ..PathDemoConfig::default()
        };
        assert!(demonstrate(&[[0.0; 3], [1.0; 3]], &bad, 0, "x".into()).is_err());
    }
}
