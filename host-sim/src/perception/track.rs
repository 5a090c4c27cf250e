//! Tracking of detected connectors (seed 000 §IV-A, last paragraph): "we associate new
//! measurements with already tracked connectors based on their distance. If no existing
//! tracked connector is found, a new tracking instance is created using the mean and
//! covariance of the measurement as initial state. In case a tracked connector exists, we
//! employ Kalman filtering for data fusion."
//!
//! ## The filter: an error-state Kalman filter on R³×S³
//! The state is a pose `μ` and a covariance `P` in the tangent space at `μ`. Connectors do
//! not move, so the motion model is the identity with a random-walk process noise `Q·Δt`
//! (it keeps the filter responsive to the slow drift of the arm's pose estimate and stops
//! it from becoming certain on correlated frames). A measurement `(z, R)` updates it in the
//! tangent space at `μ`:
//!
//! ```text
//! ν  = log_μ(z)                         innovation (tangent at μ)
//! R∥ = transport_{z→μ}(R)               measurement covariance moved to T_μ
//! S  = P + R∥,  K = P S⁻¹
//! μ⁺ = Exp_μ(K ν),  P⁺ = transport_{μ→μ⁺}((I − K) P)
//! ```
//!
//! ## Association
//! Greedy nearest-first on position distance, gated by `gate_position` (m) and by
//! `gate_angle` (rad) on the orientation distance: a connector rotated by 180° next to a
//! tracked one never updates it (Fig. 6(d)). Unassociated detections start tracks; a track
//! unseen for `drop_after_s` is dropped. Tracks are reported once they have `confirm_hits`
//! updates.

use nalgebra::Matrix6;
use serde::{Deserialize, Serialize};
use shared::gaussian::cov;
use shared::{Gaussian, Pose};

use super::PerceptionError;

/// Settings of the tracker.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrackerConfig {
    /// Association gate on position (m). Below half the connector pitch.
    pub gate_position: f64,
    /// Association gate on orientation distance (rad).
    pub gate_angle: f64,
    /// Drop a track not updated for this long (s).
    pub drop_after_s: f64,
    /// Updates before a track is reported (1 = at once).
    pub confirm_hits: u32,
    /// Process noise, position (m² per s).
    pub q_position: f64,
    /// Process noise, orientation (rad² per s).
    pub q_rotation: f64,
}

impl Default for TrackerConfig {
    /// Gates 10 mm / 60°, drop after 0.5 s (15 frames at 30 Hz), confirm after 2 frames,
    /// process noise (1 mm)²/s and (0.5°)²/s.
    fn default() -> Self {
        Self {
            gate_position: 0.010,
            gate_angle: 60f64.to_radians(),
            drop_after_s: 0.5,
            confirm_hits: 2,
            q_position: 1e-6,
            q_rotation: 0.5f64.to_radians().powi(2),
        }
    }
}

impl TrackerConfig {
    /// Checks the settings.
    ///
    /// # Errors
    /// [`PerceptionError::InvalidConfig`].
    pub fn validate(&self) -> Result<(), PerceptionError> {
        let ok = [self.gate_position, self.gate_angle, self.drop_after_s]
            .iter()
            .all(|x| x.is_finite() && *x > 0.0)
            && [self.q_position, self.q_rotation]
                .iter()
                .all(|x| x.is_finite() && *x >= 0.0);
        if ok {
            Ok(())
        } else {
            Err(PerceptionError::InvalidConfig(format!("{self:?}")))
        }
    }
}

/// One tracked connector.
#[derive(Debug, Clone, PartialEq)]
pub struct Track {
    /// Track id (the expert id sent to the firmware); never `u16::MAX`, which the firmware
    /// reserves for its initialisation expert.
    pub id: u16,
    /// State mean.
    pub mean: Pose<f64>,
    /// State covariance (tangent space at `mean`).
    pub cov: Matrix6<f64>,
    /// Number of measurements fused.
    pub hits: u32,
    /// Time of the last update (s).
    pub last_seen: f64,
    /// Time of the last prediction (s).
    last_t: f64,
}

/// Tracks connectors over frames (see the module documentation).
#[derive(Debug, Clone)]
pub struct Tracker {
    cfg: TrackerConfig,
    tracks: Vec<Track>,
    next_id: u16,
}

impl Tracker {
    /// An empty tracker.
    pub fn new(cfg: TrackerConfig) -> Self {
        Self {
            cfg,
            tracks: Vec::new(),
            next_id: 0,
        }
    }

    /// All tracks, confirmed or not.
    pub fn tracks(&self) -> &[Track] {
        &self.tracks
    }

    /// Confirmed tracks (at least `confirm_hits` updates).
    pub fn confirmed(&self) -> impl Iterator<Item = &Track> {
        self.tracks
            .iter()
            .filter(|t| t.hits >= self.cfg.confirm_hits)
    }

    fn fresh_id(&mut self) -> u16 {
        loop {
            let id = self.next_id;
            self.next_id = if self.next_id >= u16::MAX - 1 {
                0
            } else {
                self.next_id + 1
            };
            if !self.tracks.iter().any(|t| t.id == id) {
                return id;
            }
        }
    }

    /// One frame at time `t_s` with the frame's measurements: predict, associate, update,
    /// create and drop. Measurements with a non-SPD covariance are ignored.
    pub fn update(&mut self, t_s: f64, measurements: &[Gaussian<f64>]) {
        // Predict: identity motion, random-walk noise.
        for tr in &mut self.tracks {
            let dt = (t_s - tr.last_t).max(0.0);
            for i in 0..3 {
                tr.cov[(i, i)] += self.cfg.q_position * dt;
                tr.cov[(i + 3, i + 3)] += self.cfg.q_rotation * dt;
            }
            tr.last_t = t_s;
        }
        // Associate: nearest pairs first within both gates.
        let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
        for (mi, m) in measurements.iter().enumerate() {
            for (ti, tr) in self.tracks.iter().enumerate() {
                let d = tr.mean.log(m.mean());
                let dp = d.fixed_rows::<3>(0).norm();
                let da = d.fixed_rows::<3>(3).norm();
                if dp <= self.cfg.gate_position && da <= self.cfg.gate_angle {
                    pairs.push((dp, mi, ti));
                }
            }
        }
        pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut used_m = vec![false; measurements.len()];
        let mut used_t = vec![false; self.tracks.len()];
        for (_, mi, ti) in pairs {
            if used_m[mi] || used_t[ti] {
                continue;
            }
            used_m[mi] = true;
            used_t[ti] = true;
            let tr = &mut self.tracks[ti];
            if let Some((mean, cov)) = kalman_update(&tr.mean, &tr.cov, &measurements[mi]) {
                tr.mean = mean;
                tr.cov = cov;
                tr.hits = tr.hits.saturating_add(1);
                tr.last_seen = t_s;
            }
        }
        for (mi, m) in measurements.iter().enumerate() {
            if !used_m[mi] {
                let id = self.fresh_id();
                self.tracks.push(Track {
                    id,
                    mean: *m.mean(),
                    cov: *m.cov(),
                    hits: 1,
                    last_seen: t_s,
                    last_t: t_s,
                });
            }
        }
        let drop = self.cfg.drop_after_s;
        self.tracks.retain(|t| t_s - t.last_seen <= drop);
    }
}

/// The error-state Kalman update on R³×S³ of the module documentation. `None` when the
/// innovation covariance is not SPD (the measurement is skipped).
pub(crate) fn kalman_update(
    mean: &Pose<f64>,
    p: &Matrix6<f64>,
    z: &Gaussian<f64>,
) -> Option<(Pose<f64>, Matrix6<f64>)> {
    let nu = mean.log(z.mean());
    let r = z.mean().transport_covariance(mean, z.cov());
    let s = cov::symmetrize(&(p + r));
    let s_inv = cov::spd_inverse(&s).ok()?;
    let k = p * s_inv;
    let delta = k * nu;
    let new_mean = mean.exp(&delta);
    let p_post = cov::symmetrize(&((Matrix6::identity() - k) * p));
    let moved = mean.transport_covariance(&new_mean, &p_post);
    (new_mean.is_finite() && cov::is_finite(&moved)).then_some((new_mean, moved))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{UnitQuaternion, Vector3};

    fn g(x: f64, yaw: f64, sd: f64) -> Gaussian<f64> {
        let q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw)
            * crate::scenario::cubesat::tcp_down();
        Gaussian::isotropic(Pose::new(Vector3::new(x, 0.0, 0.2), q), sd * sd, 1e-4).unwrap()
    }

    #[test]
    fn update_of_equal_gaussians_halves_the_covariance() {
        let a = g(0.5, 0.0, 1e-3);
        let (m, p) = kalman_update(a.mean(), a.cov(), &a).unwrap();
        assert!(m.log(a.mean()).norm() < 1e-12);
        assert!((p - a.cov() * 0.5).norm() < 1e-15);
    }

    #[test]
    fn update_moves_between_on_the_manifold() {
        let a = g(0.5, 0.0, 1e-3);
        let b = g(0.502, 0.1, 1e-3);
        let (m, _) = kalman_update(a.mean(), a.cov(), &b).unwrap();
        assert!((m.position.x - 0.501).abs() < 1e-9);
        assert!((a.mean().log(&m).fixed_rows::<3>(3).norm() - 0.05).abs() < 1e-9);
    }

    #[test]
    fn ids_skip_the_firmware_reserved_one() {
        let mut t = Tracker::new(TrackerConfig::default());
        t.next_id = u16::MAX - 1;
        let a = t.fresh_id();
        let b = t.fresh_id();
        assert_eq!((a, b), (u16::MAX - 1, 0));
    }
}
