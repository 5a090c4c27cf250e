//! Settings of Alg. 1: thresholds, plausibility filters, depth and polarity modes and the
//! covariance calibration.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use super::PerceptionError;
use crate::scenario::cubesat::CONNECTOR_SIZE;

/// How convertTo6d gets the depth from the rectangle's size.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DepthMode {
    /// `Z = f·L / (ℓ + size_bias_px)`: the long side alone. Every edge of a thresholded blob
    /// moves by the same amount `b` when the threshold, the lighting or the blur changes,
    /// so `ℓ` carries that bias and the depth error grows with distance (measured in
    /// docs/perception.md).
    LongSide,
    /// Cancels the common edge offset: with `ℓ = ℓ₀ + b`, `w = w₀ + b` and the known aspect
    /// `ℓ₀/w₀ = L/W`, the true length is `ℓ₀ = (ℓ − w) / (1 − W/L)`. Noisier per sample
    /// (the difference of two sides, scaled by 1/(1 − W/L) = 1.43 for the CubeSat
    /// connector) but free of the threshold- and lighting-dependent bias.
    SideDifference,
}

/// How the rectangle's 180° ambiguity is resolved.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "mode", rename_all = "snake_case")]
pub enum PolarityMode {
    /// Read the dark polarity mark at `±offset·L` from the centre along the long side; the
    /// darker end (by at least `min_contrast` DN) is the connector's +x. Connectors whose mark
    /// cannot be told apart are left out: a wrong half turn sends the subsystem to the wrong
    /// connector, which is worse than no fixture.
    Mark {
        /// Mark centre along the long side, fraction of the length.
        offset: f64,
        /// Minimum gray-value difference between the two ends (DN).
        min_contrast: f64,
    },
    /// No mark (user images): the angle stays in `(−π/2, π/2]` of the image, i.e. the
    /// connector's x axis points to the image's right half. Rotated connectors are then
    /// indistinguishable from unrotated ones.
    Ignore,
}

/// The outcome of polarity resolution for one connector.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Polarity {
    /// The mark was found; the angle points at it.
    Mark,
    /// Not resolved ([`PolarityMode::Ignore`]).
    Unresolved,
}

/// Variance multipliers on the eq. (6) covariance, per camera-frame axis (the inflation
/// of docs/perception.md, "Calibration"): the samples of one image are strongly correlated
/// (same noise, same blur, same pixel grid), so their spread understates the error by an
/// amount that differs per axis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Inflation {
    /// Lateral position (camera x and y).
    pub lateral: f64,
    /// Depth (along the optical axis).
    pub depth: f64,
    /// Rotation about the optical axis.
    pub yaw: f64,
    /// Rotation about the image axes.
    pub tilt: f64,
}

impl Inflation {
    /// No inflation: the raw eq. (6) covariance.
    pub const NONE: Self = Self {
        lateral: 1.0,
        depth: 1.0,
        yaw: 1.0,
        tilt: 1.0,
    };
}

/// The covariance floor added after inflation (standard deviations), in the camera frame.
/// Pixel-based, because its main source is the pixel grid: `imageproc`'s min-area
/// rectangle has integer corners, so a rectangle close to axis-aligned gives the same
/// angle and centre at every threshold and the eq. (6) spread of those axes is zero.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CovFloor {
    /// Lateral position (px; `σ = lateral_px · Z / f`).
    pub lateral_px: f64,
    /// Depth (px of connector length; `σ_Z = Z · depth_px / ℓ`).
    pub depth_px: f64,
    /// Rotation about the optical axis (px of corner displacement over the length;
    /// `σ = yaw_px / ℓ` rad).
    pub yaw_px: f64,
    /// Rotation about the two image axes (rad): a rectangle carries no tilt information,
    /// so this is a prior on how far the board is from fronto-parallel.
    pub tilt_rad: f64,
}

/// Settings of Algorithm 1.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DetectorConfig {
    /// Explicit thresholds; when empty, `t_nom ± deltas` (and `t_nom`) are used.
    pub thresholds: Vec<u8>,
    /// Nominal threshold `T_nom` (DN).
    pub t_nom: f64,
    /// Threshold increments `ΔT_i` (DN); each gives `T_nom − ΔT_i` and `T_nom + ΔT_i`.
    pub deltas: Vec<f64>,
    /// Known connector top face `[length, width]` (m).
    pub connector_size: [f64; 2],
    /// Accepted relative deviation of a rectangle's aspect ratio from the connector's.
    pub aspect_tolerance: f64,
    /// Shortest accepted long side (px).
    pub min_long_px: f64,
    /// Rectangles closer than this to the image border are cut off by it and dropped (px).
    pub border_margin_px: f64,
    /// How depth is obtained from the rectangle's size.
    pub depth_mode: DepthMode,
    /// [`DepthMode::LongSide`] only: added to the measured long side before computing depth
    /// (px).
    pub size_bias_px: f64,
    /// groupByXy gate: centres closer than this fraction of the short side are one connector.
    pub group_gate: f64,
    /// groupByXy size gate: a rectangle whose long side differs from the group's first by
    /// more than this fraction is not the same blob (e.g. a fragment split off by the mark).
    pub group_size_gate: f64,
    /// Fewest rectangles (thresholds) for a connector to be reported (at least 2 for eq. (6)).
    pub min_samples: usize,
    /// 180° ambiguity handling.
    pub polarity: PolarityMode,
    /// Per-axis factors on the eq. (6) covariance (the calibration of docs/perception.md).
    pub cov_inflation: Inflation,
    /// Floor added after inflation.
    pub cov_floor: CovFloor,
    /// Prior knowledge of the board's plane: the world direction of a connector's TCP z axis
    /// (into the board; `[0, 0, −1]` for a level board under a TCP pointing down). A
    /// rectangle carries no tilt information, so without it (`None`) convertTo6d assumes the
    /// connector faces the camera and every detection inherits the camera's tilt — a tilted
    /// camera then holds the fixture at its own tilt. With it, the orientation is the board
    /// normal turned by the image angle, and `cov_floor.tilt_rad` is the prior's spread.
    #[serde(default)]
    pub board_normal: Option<[f64; 3]>,
}

impl Default for DetectorConfig {
    /// 7 thresholds `138 ± {0, 12, 24, 36}` (between the default board and connector gray
    /// levels), the CubeSat connector size, and the calibration measured in
    /// docs/perception.md.
    fn default() -> Self {
        Self {
            thresholds: Vec::new(),
            t_nom: 138.0,
            deltas: vec![12.0, 24.0, 36.0],
            connector_size: CONNECTOR_SIZE,
            aspect_tolerance: 0.2,
            min_long_px: 12.0,
            border_margin_px: 2.0,
            depth_mode: DepthMode::SideDifference,
            size_bias_px: 0.0,
            group_gate: 0.5,
            group_size_gate: 0.15,
            min_samples: 3,
            polarity: PolarityMode::Mark {
                offset: 0.32,
                min_contrast: 20.0,
            },
            // Fitted by `cargo test -p host-sim --test perception fit_calibration -- --ignored`
            // (docs/perception.md, "Calibration").
            cov_inflation: Inflation {
                lateral: 0.67,
                depth: 0.25,
                yaw: 2.2,
                tilt: 1.0,
            },
            cov_floor: CovFloor {
                lateral_px: 0.36,
                depth_px: 0.60,
                yaw_px: 0.60,
                tilt_rad: 0.035,
            },
            board_normal: None,
        }
    }
}

impl DetectorConfig {
    /// The thresholds of Algorithm 1, ascending and de-duplicated.
    ///
    /// # Errors
    /// [`PerceptionError::InvalidThresholds`] when none remain or one is outside `1..=254`.
    pub fn threshold_list(&self) -> Result<Vec<u8>, PerceptionError> {
        let mut t: Vec<f64> = if self.thresholds.is_empty() {
            let mut v = vec![self.t_nom];
            for d in &self.deltas {
                v.push(self.t_nom - d);
                v.push(self.t_nom + d);
            }
            v
        } else {
            self.thresholds.iter().map(|&x| x as f64).collect()
        };
        if t.is_empty() {
            return Err(PerceptionError::InvalidThresholds("no thresholds".into()));
        }
        if let Some(bad) = t
            .iter()
            .find(|x| !(x.is_finite() && (1.0..=254.0).contains(&x.round())))
        {
            return Err(PerceptionError::InvalidThresholds(format!(
                "{bad} is not in 1..=254"
            )));
        }
        t.sort_by(f64::total_cmp);
        let mut out: Vec<u8> = t.iter().map(|x| x.round() as u8).collect();
        out.dedup();
        Ok(out)
    }

    /// Checks the numeric settings.
    ///
    /// # Errors
    /// [`PerceptionError::InvalidConfig`].
    pub(crate) fn validate(&self) -> Result<(), PerceptionError> {
        let pos = |x: f64| x.is_finite() && x > 0.0;
        let nonneg = |x: f64| x.is_finite() && x >= 0.0;
        let f = &self.cov_floor;
        let ok = pos(self.connector_size[0])
            && pos(self.connector_size[1])
            && pos(self.aspect_tolerance)
            && nonneg(self.min_long_px)
            && nonneg(self.border_margin_px)
            && self.size_bias_px.is_finite()
            && pos(self.group_gate)
            && pos(self.group_size_gate)
            && self.min_samples >= 2
            && [
                self.cov_inflation.lateral,
                self.cov_inflation.depth,
                self.cov_inflation.yaw,
                self.cov_inflation.tilt,
            ]
            .iter()
            .all(|&x| pos(x))
            && [f.lateral_px, f.depth_px, f.yaw_px, f.tilt_rad]
                .iter()
                .all(|&x| nonneg(x))
            && self
                .board_normal
                .is_none_or(|n| n.iter().all(|x| x.is_finite()) && Vector3::from(n).norm() > 1e-9);
        if ok {
            Ok(())
        } else {
            Err(PerceptionError::InvalidConfig(format!("{self:?}")))
        }
    }

    /// The nominal threshold used for ordering: `t_nom`, or the median of explicit thresholds.
    pub(super) fn t_nom_effective(&self, thresholds: &[u8]) -> f64 {
        if self.thresholds.is_empty() || thresholds.is_empty() {
            self.t_nom
        } else {
            thresholds[thresholds.len() / 2] as f64
        }
    }
}
