//! Seed 000 Algorithm 1: probabilistic target connector detection on a grayscale image
//! `I(x_ee)` with threshold values `T_i`.
//!
//! ```text
//! for each T_i in T_nom ± {ΔT_0, ΔT_1, …}:   B ← I > T_i;  rects += minAreaRects(B)
//! sorted_rects ← groupByXy(rects)            one rect per T_i and connector
//! for each connector m:
//!     6d_det ← x_ee · convertTo6d(sorted_rects[m])
//!     μ_m, Σ_m ← MLE on R³×S³ (eq. (5)–(6), shared::gaussian::estimate::mle)
//! ```
//!
//! - [`min_area_rects`]: `imageproc`'s border following (Suzuki–Abe) and its rotating-calipers
//!   minimum-area rectangle, then plausibility filters (size, aspect ratio of the known
//!   connector, not cut by the image border).
//! - [`group_by_xy`]: clusters the rectangles of all thresholds by their centres, at most one
//!   rectangle per threshold per connector.
//! - [`resolve_polarity`]: a rectangle is symmetric under a half turn, but B and D are mounted
//!   rotated by 180° (Fig. 6(d)). The detector reads the dark polarity mark on the connector's
//!   top face and turns the angle to point at it, or leaves the connector out when the mark
//!   cannot be seen (see [`PolarityMode`]).
//! - [`convert_to_6d`]: depth from the known connector length, position by back-projecting
//!   the centre, orientation from the image angle and the optical axis (fronto-parallel
//!   assumption of a rectangle detector), composed with `x_ee` and the camera mount.
//! - [`calibrate_covariance`]: the raw eq. (6) covariance of 7 strongly correlated samples is
//!   not a calibrated measurement covariance; it is inflated by a measured factor and given a
//!   floor (docs/perception.md, "Calibration").

mod config;
mod contour;
mod group;
mod pose;
mod rect;
#[cfg(test)]
mod tests;

use image::GrayImage;
use nalgebra::{Matrix6, Vector2, Vector3};
use shared::gaussian::cov::DEFAULT_REGULARIZATION;
use shared::gaussian::estimate::{FrechetOptions, mle};
use shared::{Gaussian, Pose};

pub use config::{CovFloor, DepthMode, DetectorConfig, Inflation, Polarity, PolarityMode};
pub use contour::{
    ThresholdRect, extract_all, extract_all_full, foreground_regions, hull_candidates,
    min_area_rects, rect_of_points,
};
pub(crate) use group::group_by_xy;
pub(crate) use pose::{calibrate_covariance, convert_to_6d, floor_variances, resolve_polarity};
pub use rect::{RotatedRect, wrap_half_turn};

use super::PerceptionError;
use super::camera::Camera;

/// One detected connector: the Gaussian of Alg. 1 (mean `μ_m`, calibrated `Σ_m`).
#[derive(Debug, Clone, PartialEq)]
pub struct Detection {
    /// Mean pose and calibrated covariance.
    pub gaussian: Gaussian<f64>,
    /// The raw eq. (6) covariance of the samples (before inflation and floor).
    pub raw_cov: Matrix6<f64>,
    /// Number of samples `N_m` (thresholds that gave a rectangle).
    pub samples: usize,
    /// The rectangle of the threshold nearest to `T_nom`, angle pointing at the mark.
    pub rect: RotatedRect,
    /// The rectangles of all thresholds of this connector (as extracted).
    pub rects: Vec<ThresholdRect>,
    /// How the half-turn ambiguity was resolved.
    pub polarity: Polarity,
    /// Depth of the connector along the optical axis (m).
    pub depth: f64,
    /// Connector length in the image (px, after the [`DepthMode`] correction).
    pub length_px: f64,
}

/// Algorithm 1 of seed 000 on an image `img` taken by `cam` at TCP pose `x_ee`.
///
/// Returns one [`Detection`] per connector found; none found is an empty list, not an
/// error. Groups whose samples are degenerate are skipped.
///
/// # Errors
/// [`PerceptionError::IntrinsicsMismatch`] when the image is not the camera's size,
/// [`PerceptionError::InvalidThresholds`] / [`PerceptionError::InvalidConfig`] for bad
/// settings.
pub fn detect(
    img: &GrayImage,
    cam: &Camera,
    x_ee: &Pose<f64>,
    cfg: &DetectorConfig,
) -> Result<Vec<Detection>, PerceptionError> {
    let k = &cam.intrinsics;
    k.check_image(img.width(), img.height())?;
    cfg.validate()?;
    let thresholds = cfg.threshold_list()?;
    let cp = cam.world_pose(x_ee);
    let board_normal = cfg.board_normal.map(Vector3::from);
    let rects = extract_all(img, &thresholds, cfg);
    let groups = group_by_xy(
        &rects,
        cfg.t_nom_effective(&thresholds),
        cfg.group_gate,
        cfg.group_size_gate,
        cfg.min_samples,
    );
    let t_nom = cfg.t_nom_effective(&thresholds);
    let mut out = Vec::new();
    for g in groups {
        let Some(reference) = g
            .iter()
            .min_by(|a, b| {
                (a.threshold as f64 - t_nom)
                    .abs()
                    .total_cmp(&(b.threshold as f64 - t_nom).abs())
            })
            .map(|r| r.rect)
        else {
            continue;
        };
        let length_px = match cfg.depth_mode {
            DepthMode::LongSide => reference.size[0] + cfg.size_bias_px,
            DepthMode::SideDifference => {
                let [big, small] = cfg.connector_size;
                (reference.size[0] - reference.size[1]) / (1.0 - small / big).max(1e-6)
            }
        };
        let (ref_angle, polarity) = match cfg.polarity {
            PolarityMode::Mark {
                offset,
                min_contrast,
            } => match resolve_polarity(img, &reference, length_px, offset, min_contrast) {
                Some(a) => (a, Polarity::Mark),
                None => continue,
            },
            PolarityMode::Ignore => (reference.angle, Polarity::Unresolved),
        };
        let ref_dir = Vector2::new(ref_angle.cos(), ref_angle.sin());
        let mut samples = Vec::with_capacity(g.len());
        for r in &g {
            let mut rr = r.rect;
            if rr.dir().dot(&ref_dir) < 0.0 {
                rr.angle = if rr.angle > 0.0 {
                    rr.angle - core::f64::consts::PI
                } else {
                    rr.angle + core::f64::consts::PI
                };
            }
            if let Ok(p) = convert_to_6d(
                &rr,
                k,
                &cp,
                cfg.connector_size,
                cfg.depth_mode,
                cfg.size_bias_px,
                board_normal.as_ref(),
            ) {
                samples.push(p);
            }
        }
        if samples.len() < cfg.min_samples.max(2) {
            continue;
        }
        let Ok(g6) = mle(&samples, DEFAULT_REGULARIZATION, FrechetOptions::default()) else {
            continue;
        };
        let depth = cp.to_camera(&g6.mean().position).z;
        let cov = calibrate_covariance(g6.cov(), &cp, k, depth, length_px, cfg);
        let Ok(gaussian) = Gaussian::new(*g6.mean(), cov) else {
            continue;
        };
        let mut rect = reference;
        rect.angle = ref_angle;
        out.push(Detection {
            gaussian,
            raw_cov: *g6.cov(),
            samples: samples.len(),
            rect,
            rects: g,
            polarity,
            depth,
            length_px,
        });
    }
    Ok(out)
}
