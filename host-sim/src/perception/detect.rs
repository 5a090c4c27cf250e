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

use image::GrayImage;
use imageproc::contours::{BorderType, find_contours_with_threshold};
use imageproc::geometry::min_area_rect;
use imageproc::point::Point;
use nalgebra::{Matrix3, Matrix6, Rotation3, UnitQuaternion, Vector2, Vector3};
use serde::{Deserialize, Serialize};
use shared::gaussian::cov::DEFAULT_REGULARIZATION;
use shared::gaussian::estimate::{FrechetOptions, mle};
use shared::{Gaussian, Pose};

use super::PerceptionError;
use super::camera::{Camera, CameraPose, Intrinsics};
use crate::scenario::cubesat::CONNECTOR_SIZE;

/// A rotated rectangle in pixels (OpenCV's `RotatedRect`, with the long side first).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RotatedRect {
    /// Centre `(u, v)` (px).
    pub center: [f64; 2],
    /// `[long, short]` side lengths (px).
    pub size: [f64; 2],
    /// Direction of the long side in the image (rad, from +u towards +v). In `(−π/2, π/2]`
    /// as extracted; in `(−π, π]` pointing at the polarity mark once resolved.
    pub angle: f64,
}

impl RotatedRect {
    /// The rectangle of four corners in any order (as returned by
    /// `imageproc::geometry::min_area_rect`).
    ///
    /// # Errors
    /// [`PerceptionError::DegenerateRect`] for non-finite corners or a zero side.
    pub fn from_corners(c: &[Vector2<f64>; 4]) -> Result<Self, PerceptionError> {
        if c.iter().any(|p| !(p.x.is_finite() && p.y.is_finite())) {
            return Err(PerceptionError::DegenerateRect("non-finite corner".into()));
        }
        let centre: Vector2<f64> = c.iter().sum::<Vector2<f64>>() / 4.0;
        // Polygon order by angle around the centre (the crate's order is by x, then y).
        let mut p = *c;
        p.sort_by(|a, b| {
            let aa = (a.y - centre.y).atan2(a.x - centre.x);
            let bb = (b.y - centre.y).atan2(b.x - centre.x);
            aa.total_cmp(&bb)
        });
        let e: [Vector2<f64>; 4] = core::array::from_fn(|i| p[(i + 1) % 4] - p[i]);
        let side_a = (e[0].norm() + e[2].norm()) / 2.0;
        let side_b = (e[1].norm() + e[3].norm()) / 2.0;
        if !(side_a > 1e-9 && side_b > 1e-9) {
            return Err(PerceptionError::DegenerateRect(format!(
                "sides {side_a:.3} x {side_b:.3} px"
            )));
        }
        let (long, short, dir) = if side_a >= side_b {
            (side_a, side_b, e[0] - e[2])
        } else {
            (side_b, side_a, e[1] - e[3])
        };
        Ok(Self {
            center: [centre.x, centre.y],
            size: [long, short],
            angle: wrap_half_turn(dir.y.atan2(dir.x)),
        })
    }

    /// Unit vector of the long side.
    pub fn dir(&self) -> Vector2<f64> {
        Vector2::new(self.angle.cos(), self.angle.sin())
    }

    /// The four corners (for drawing).
    pub fn corners(&self) -> [Vector2<f64>; 4] {
        let d = self.dir() * (self.size[0] / 2.0);
        let n = Vector2::new(-self.dir().y, self.dir().x) * (self.size[1] / 2.0);
        let c = Vector2::new(self.center[0], self.center[1]);
        [c + d + n, c - d + n, c - d - n, c + d - n]
    }

    fn check(&self) -> Result<(), PerceptionError> {
        let ok = self.center.iter().chain(&self.size).all(|x| x.is_finite())
            && self.angle.is_finite()
            && self.size[0] > 0.0
            && self.size[1] > 0.0;
        if ok {
            Ok(())
        } else {
            Err(PerceptionError::DegenerateRect(format!("{self:?}")))
        }
    }
}

/// Wraps an angle into `(−π/2, π/2]` (a line direction).
pub fn wrap_half_turn(a: f64) -> f64 {
    use core::f64::consts::PI;
    let mut a = a % PI;
    if a <= -PI / 2.0 {
        a += PI;
    } else if a > PI / 2.0 {
        a -= PI;
    }
    a
}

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
    pub fn validate(&self) -> Result<(), PerceptionError> {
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
}

/// One rectangle of one threshold.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ThresholdRect {
    /// The threshold `T_i` (`B = I > T_i`).
    pub threshold: u8,
    /// The min-area rectangle of the blob.
    pub rect: RotatedRect,
}

/// The min-area rectangles of the blobs of `I > t` that may be connectors
/// (Alg. 1, lines 3–4, plus plausibility filters from [`DetectorConfig`]), on the whole image.
pub fn min_area_rects(img: &GrayImage, t: u8, cfg: &DetectorConfig) -> Vec<RotatedRect> {
    let mut out = Vec::new();
    for c in find_contours_with_threshold::<i32>(img, t) {
        if c.border_type == BorderType::Outer
            && let Some(r) = plausible_rect(&c.points, img.width(), img.height(), cfg)
        {
            out.push(r);
        }
    }
    out
}

/// The filters of [`min_area_rects`] on one outer contour (full-image coordinates).
fn plausible_rect(
    points: &[Point<i32>],
    w: u32,
    h: u32,
    cfg: &DetectorConfig,
) -> Option<RotatedRect> {
    let (w, h) = (w as f64, h as f64);
    let aspect = cfg.connector_size[0] / cfg.connector_size[1];
    let m = cfg.border_margin_px;
    let min_perimeter = 2.0 * (cfg.min_long_px + cfg.min_long_px / aspect);
    if (points.len() as f64) < min_perimeter * 0.7 {
        return None;
    }
    // Cut by the image border: the rectangle would be a fragment.
    if points.iter().any(|p| {
        (p.x as f64) < m || (p.y as f64) < m || p.x as f64 > w - 1.0 - m || p.y as f64 > h - 1.0 - m
    }) {
        return None;
    }
    let r = rect_of_points(points)?;
    let a = r.size[0] / r.size[1];
    (r.size[0] >= cfg.min_long_px && (a / aspect - 1.0).abs() <= cfg.aspect_tolerance).then_some(r)
}

/// `imageproc`'s min-area rectangle of a point set as a [`RotatedRect`]; `None` when it is
/// degenerate (fewer than three distinct hull points).
///
/// `imageproc`'s rectangle is its Graham-scan hull followed by rotating calipers; the hull is
/// given only the points extreme in both their row and their column ([`hull_candidates`]),
/// which leaves the hull — and so the rectangle — unchanged (a point between two others of
/// its row or column is on their segment) and sorts a few dozen points instead of all
/// contour points (`tests/perception_reference.rs`: `hull_candidates_keep_the_rectangle`, and
/// `min_area_rect_matches_opencv` against OpenCV's `minAreaRect`).
pub fn rect_of_points(points: &[Point<i32>]) -> Option<RotatedRect> {
    if points.len() < 3 {
        return None;
    }
    let c = min_area_rect(&hull_candidates(points));
    let v = c.map(|p| Vector2::new(p.x as f64, p.y as f64));
    RotatedRect::from_corners(&v).ok()
}

/// The points of `points` that are the leftmost or rightmost of their row **and** the lowest
/// or highest of their column, without repeats, in row-major order: a superset of the
/// vertices of the convex hull (a vertex with another point on each side of it in its row,
/// or in its column, would lie on the segment between them).
pub fn hull_candidates(points: &[Point<i32>]) -> Vec<Point<i32>> {
    let Some(first) = points.first() else {
        return Vec::new();
    };
    let (mut x0, mut x1, mut y0, mut y1) = (first.x, first.x, first.y, first.y);
    for p in points {
        x0 = x0.min(p.x);
        x1 = x1.max(p.x);
        y0 = y0.min(p.y);
        y1 = y1.max(p.y);
    }
    let (cols, rows) = ((x1 - x0 + 1) as usize, (y1 - y0 + 1) as usize);
    // Per row the x range, per column the y range.
    let mut row = vec![(i32::MAX, i32::MIN); rows];
    let mut col = vec![(i32::MAX, i32::MIN); cols];
    for p in points {
        let r = &mut row[(p.y - y0) as usize];
        *r = (r.0.min(p.x), r.1.max(p.x));
        let c = &mut col[(p.x - x0) as usize];
        *c = (c.0.min(p.y), c.1.max(p.y));
    }
    let mut out = Vec::with_capacity(2 * rows);
    for (r, &(a, b)) in row.iter().enumerate() {
        if a > b {
            continue; // no point on this row
        }
        let y = y0 + r as i32;
        let pair = [a, b];
        for &x in if a == b { &pair[..1] } else { &pair[..] } {
            let (c0, c1) = col[(x - x0) as usize];
            if y == c0 || y == c1 {
                out.push(Point::new(x, y));
            }
        }
    }
    out
}

/// Rectangles of all thresholds (Alg. 1, lines 1–5), each threshold on the whole image.
/// The reference for [`extract_all`].
pub fn extract_all_full(
    img: &GrayImage,
    thresholds: &[u8],
    cfg: &DetectorConfig,
) -> Vec<ThresholdRect> {
    let mut out = Vec::new();
    for &t in thresholds {
        out.extend(
            min_area_rects(img, t, cfg)
                .into_iter()
                .map(|rect| ThresholdRect { threshold: t, rect }),
        );
    }
    out
}

/// Rectangles of all thresholds (Alg. 1, lines 1–5), with the same result as
/// [`extract_all_full`] but no threshold traced on the whole frame.
///
/// Why it is exact: `I > T` implies `I > T_min`, so every blob of any threshold lies inside one
/// blob of the lowest. [`foreground_regions`] finds the 8-connected groups of 16×16 tiles that hold
/// foreground of `T_min` (one vectorised max per tile row, no per-pixel labels); a blob, being
/// 8-connected, lies in one group's bounding box, so `T_min` is traced only in those boxes (shrunk
/// to the foreground they hold), and every higher threshold only in the bounding boxes of `T_min`'s
/// blobs. Each box is traced with a one-pixel margin (so the blob's 8-neighbourhood is there and
/// its border is the same as on the whole image); contours touching the margin belong to other
/// blobs (found in their own boxes) and are skipped; a blob inside two boxes is kept once. The
/// rectangles of each threshold are ordered by their contour's first pixel in raster order, the
/// order of a full-frame trace. Most of the frame is board, below every threshold: not tracing it
/// is what keeps Alg. 1 within the 2 ms budget.
pub fn extract_all(img: &GrayImage, thresholds: &[u8], cfg: &DetectorConfig) -> Vec<ThresholdRect> {
    let mut sorted = thresholds.to_vec();
    sorted.sort_unstable();
    sorted.dedup();
    let Some((&t_min, rest)) = sorted.split_first() else {
        return Vec::new();
    };
    let (w, h) = (img.width(), img.height());
    let aspect = cfg.connector_size[0] / cfg.connector_size[1];
    let min_short = cfg.min_long_px / aspect * (1.0 - cfg.aspect_tolerance);
    // A box too small for a connector holds no connector at any threshold.
    let big_enough = |b: &[u32; 4]| {
        let (bw, bh) = ((b[2] - b[0] + 1) as f64, (b[3] - b[1] + 1) as f64);
        bw.max(bh) * core::f64::consts::SQRT_2 >= cfg.min_long_px && bw.min(bh) * 1.5 >= min_short
    };
    let mut out = Vec::new();
    let mut found: Vec<((i32, i32), RotatedRect)> = Vec::new();
    // T_min in the tile regions; the bounding boxes of its blobs for the other thresholds.
    let mut boxes: Vec<[u32; 4]> = Vec::new();
    for region in foreground_regions(img, t_min)
        .iter()
        .filter_map(|b| tight_box(img, b, t_min))
        .filter(|b| big_enough(b))
    {
        let Some(crop) = Crop::new(img, &region) else {
            continue;
        };
        for pts in crop.outer_contours(t_min) {
            let (mut x0, mut y0, mut x1, mut y1) = (i32::MAX, i32::MAX, i32::MIN, i32::MIN);
            for p in &pts {
                x0 = x0.min(p.x);
                y0 = y0.min(p.y);
                x1 = x1.max(p.x);
                y1 = y1.max(p.y);
            }
            let b = [x0 as u32, y0 as u32, x1 as u32, y1 as u32];
            if big_enough(&b) && !boxes.contains(&b) {
                boxes.push(b);
            }
            if let (Some(start), Some(r)) = (pts.first(), plausible_rect(&pts, w, h, cfg))
                && !found.iter().any(|(_, o)| *o == r)
            {
                found.push(((start.y, start.x), r));
            }
        }
    }
    let mut flush = |found: &mut Vec<((i32, i32), RotatedRect)>, t: u8| {
        found.sort_by_key(|(start, _)| *start);
        out.extend(
            found
                .drain(..)
                .map(|(_, rect)| ThresholdRect { threshold: t, rect }),
        );
    };
    flush(&mut found, t_min);
    let crops: Vec<Crop> = boxes.iter().filter_map(|b| Crop::new(img, b)).collect();
    for &t in rest {
        for crop in &crops {
            for pts in crop.outer_contours(t) {
                if let (Some(start), Some(r)) = (pts.first(), plausible_rect(&pts, w, h, cfg))
                    && !found.iter().any(|(_, o)| *o == r)
                {
                    found.push(((start.y, start.x), r));
                }
            }
        }
        flush(&mut found, t);
    }
    out
}

/// A box of the image with a one-pixel margin, copied row by row, for [`extract_all`].
struct Crop {
    img: GrayImage,
    /// Top-left corner of the copy in the image.
    at: (u32, u32),
    /// The box itself (image coordinates, inclusive); the margin lies outside it.
    inner: [u32; 4],
    /// The copy is the whole frame (there is no margin to check).
    whole: bool,
}

impl Crop {
    fn new(img: &GrayImage, b: &[u32; 4]) -> Option<Self> {
        let (w, h) = (img.width(), img.height());
        if w == 0 || h == 0 || b[0] > b[2] || b[1] > b[3] || b[2] >= w || b[3] >= h {
            return None;
        }
        let (x0, y0) = (b[0].saturating_sub(1), b[1].saturating_sub(1));
        let (x1, y1) = ((b[2] + 1).min(w - 1), (b[3] + 1).min(h - 1));
        let (cw, ch) = ((x1 - x0 + 1) as usize, (y1 - y0 + 1) as usize);
        let raw = img.as_raw();
        let mut buf = Vec::with_capacity(cw * ch);
        for y in y0..=y1 {
            let s = y as usize * w as usize + x0 as usize;
            buf.extend_from_slice(raw.get(s..s + cw)?);
        }
        Some(Self {
            img: GrayImage::from_raw(cw as u32, ch as u32, buf)?,
            at: (x0, y0),
            inner: *b,
            whole: x0 == 0 && y0 == 0 && x1 == w - 1 && y1 == h - 1,
        })
    }

    /// The outer contours of `I > t` inside the box (image coordinates), in raster order of
    /// their first pixel; contours that reach into the margin are left out.
    fn outer_contours(&self, t: u8) -> Vec<Vec<Point<i32>>> {
        let (ox, oy) = (self.at.0 as i32, self.at.1 as i32);
        let b = self.inner.map(|v| v as i32);
        find_contours_with_threshold::<i32>(&self.img, t)
            .into_iter()
            .filter(|c| c.border_type == BorderType::Outer)
            .map(|c| {
                c.points
                    .iter()
                    .map(|p| Point::new(p.x + ox, p.y + oy))
                    .collect::<Vec<_>>()
            })
            .filter(|pts| {
                self.whole
                    || !pts
                        .iter()
                        .any(|p| p.x < b[0] || p.y < b[1] || p.x > b[2] || p.y > b[3])
            })
            .collect()
    }
}

/// The bounding box of the pixels `> t` inside the box `b` (inclusive), `None` when there is
/// none: [`foreground_regions`]' tile-aligned boxes shrunk to their foreground, so that
/// `imageproc` scans fewer pixels for the same contours.
fn tight_box(img: &GrayImage, b: &[u32; 4], t: u8) -> Option<[u32; 4]> {
    let w = img.width() as usize;
    let raw = img.as_raw();
    let (mut x0, mut y0, mut x1, mut y1) = (u32::MAX, u32::MAX, 0, 0);
    for y in b[1]..=b[3] {
        let row = raw.get(y as usize * w + b[0] as usize..=y as usize * w + b[2] as usize)?;
        let Some(first) = row.iter().position(|&v| v > t) else {
            continue;
        };
        let last = row.iter().rposition(|&v| v > t).unwrap_or(first);
        x0 = x0.min(b[0] + first as u32);
        x1 = x1.max(b[0] + last as u32);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    (x0 <= x1).then_some([x0, y0, x1, y1])
}

/// Side of the tiles of [`foreground_regions`] (px).
const TILE: u32 = 16;

/// Bounding boxes `[x0, y0, x1, y1]` (px, inclusive) of the 8-connected groups of 16×16 tiles
/// that hold a pixel `> t`, in raster order of their first tile. Every 8-connected blob of
/// `I > t` (and of `I > t'` for any `t' ≥ t`) lies inside one box.
pub fn foreground_regions(img: &GrayImage, t: u8) -> Vec<[u32; 4]> {
    let (w, h) = (img.width() as usize, img.height() as usize);
    if w == 0 || h == 0 {
        return Vec::new();
    }
    let tile = TILE as usize;
    let (tw, th) = (w.div_ceil(tile), h.div_ceil(tile));
    // Per tile the maximum gray value (the rows of a tile folded chunk by chunk).
    let mut tmax = vec![0u8; tw * th];
    for (y, row) in img.as_raw().chunks_exact(w).enumerate() {
        let trow = &mut tmax[(y / tile) * tw..][..tw];
        for (m, chunk) in trow.iter_mut().zip(row.chunks(tile)) {
            *m = chunk.iter().fold(*m, |a, &b| a.max(b));
        }
    }
    let mut seen = vec![false; tw * th];
    let mut stack = Vec::new();
    let mut out = Vec::new();
    for start in 0..tw * th {
        if seen[start] || tmax[start] <= t {
            continue;
        }
        seen[start] = true;
        stack.push(start);
        let (mut x0, mut y0, mut x1, mut y1) = (tw, th, 0, 0);
        while let Some(i) = stack.pop() {
            let (tx, ty) = (i % tw, i / tw);
            x0 = x0.min(tx);
            y0 = y0.min(ty);
            x1 = x1.max(tx);
            y1 = y1.max(ty);
            for ny in ty.saturating_sub(1)..=(ty + 1).min(th - 1) {
                for nx in tx.saturating_sub(1)..=(tx + 1).min(tw - 1) {
                    let j = ny * tw + nx;
                    if !seen[j] && tmax[j] > t {
                        seen[j] = true;
                        stack.push(j);
                    }
                }
            }
        }
        out.push([
            (x0 * tile) as u32,
            (y0 * tile) as u32,
            (((x1 + 1) * tile).min(w) - 1) as u32,
            (((y1 + 1) * tile).min(h) - 1) as u32,
        ]);
    }
    out
}

/// groupByXy of Alg. 1: clusters rectangles by centre, **exactly one rectangle per threshold
/// per connector** (the nearest within the gate).
///
/// Thresholds are visited from the nominal one outwards; a rectangle joins the nearest group
/// whose reference centre (its first rectangle's) is within `gate · short side`, whose long
/// side is within `size_gate` (relative) of the reference's, and that has no rectangle of
/// this threshold yet, or starts a new group. Groups with fewer than `min_samples`
/// rectangles are dropped. Each group is sorted by threshold.
pub fn group_by_xy(
    rects: &[ThresholdRect],
    t_nom: f64,
    gate: f64,
    size_gate: f64,
    min_samples: usize,
) -> Vec<Vec<ThresholdRect>> {
    let mut order: Vec<&ThresholdRect> = rects.iter().collect();
    order.sort_by(|a, b| {
        let da = (a.threshold as f64 - t_nom).abs();
        let db = (b.threshold as f64 - t_nom).abs();
        da.total_cmp(&db).then(a.threshold.cmp(&b.threshold))
    });
    let mut groups: Vec<Vec<ThresholdRect>> = Vec::new();
    // Rectangles of one threshold are assigned together, nearest pairs first, so two
    // rectangles of the same threshold never compete for one group in arrival order.
    let mut i = 0;
    while i < order.len() {
        let t = order[i].threshold;
        let mut j = i;
        while j < order.len() && order[j].threshold == t {
            j += 1;
        }
        let batch = &order[i..j];
        let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
        for (bi, r) in batch.iter().enumerate() {
            for (gi, g) in groups.iter().enumerate() {
                let r0 = &g[0].rect;
                let d = dist(&r.rect.center, &r0.center);
                let size_ok = (r.rect.size[0] / r0.size[0] - 1.0).abs() <= size_gate;
                if d <= gate * r0.size[1].min(r.rect.size[1]) && size_ok {
                    pairs.push((d, bi, gi));
                }
            }
        }
        pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut used_r = vec![false; batch.len()];
        let mut used_g = vec![false; groups.len()];
        for (_, bi, gi) in pairs {
            if !used_r[bi] && !used_g[gi] {
                used_r[bi] = true;
                used_g[gi] = true;
                groups[gi].push(*batch[bi]);
            }
        }
        for (bi, r) in batch.iter().enumerate() {
            if !used_r[bi] {
                groups.push(vec![**r]);
            }
        }
        i = j;
    }
    groups.retain(|g| g.len() >= min_samples);
    for g in &mut groups {
        g.sort_by_key(|r| r.threshold);
    }
    groups
}

fn dist(a: &[f64; 2], b: &[f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

/// Bilinear gray value at `(u, v)`, clamped to the image.
fn sample(img: &GrayImage, u: f64, v: f64) -> f64 {
    let (w, h) = (img.width() as f64, img.height() as f64);
    let u = u.clamp(0.0, w - 1.0);
    let v = v.clamp(0.0, h - 1.0);
    let (u0, v0) = (u.floor(), v.floor());
    let (fu, fv) = (u - u0, v - v0);
    let px = |x: f64, y: f64| {
        img.get_pixel(x.min(w - 1.0) as u32, y.min(h - 1.0) as u32)
            .0[0] as f64
    };
    let a = px(u0, v0) * (1.0 - fu) + px(u0 + 1.0, v0) * fu;
    let b = px(u0, v0 + 1.0) * (1.0 - fu) + px(u0 + 1.0, v0 + 1.0) * fu;
    a * (1.0 - fv) + b * fv
}

/// Mean gray value of a small square patch (3×3 bilinear samples).
fn patch_mean(img: &GrayImage, c: Vector2<f64>, half: f64) -> f64 {
    let mut s = 0.0;
    for dj in [-1.0, 0.0, 1.0] {
        for di in [-1.0, 0.0, 1.0] {
            s += sample(img, c.x + di * half, c.y + dj * half);
        }
    }
    s / 9.0
}

/// Resolves the 180° ambiguity of `rect` by reading the polarity mark (see
/// [`PolarityMode::Mark`]): returns the angle pointing at the mark, in `(−π, π]`, or `None`
/// when the two ends do not differ by `min_contrast`. `length_px` is the corrected length.
pub fn resolve_polarity(
    img: &GrayImage,
    rect: &RotatedRect,
    length_px: f64,
    offset: f64,
    min_contrast: f64,
) -> Option<f64> {
    let c = Vector2::new(rect.center[0], rect.center[1]);
    let d = rect.dir() * (offset * length_px);
    let half = (0.15 * rect.size[1]).max(0.3);
    let plus = patch_mean(img, c + d, half);
    let minus = patch_mean(img, c - d, half);
    if minus - plus >= min_contrast {
        Some(rect.angle)
    } else if plus - minus >= min_contrast {
        Some(if rect.angle > 0.0 {
            rect.angle - core::f64::consts::PI
        } else {
            rect.angle + core::f64::consts::PI
        })
    } else {
        None
    }
}

/// convertTo6d of Alg. 1, composed with `x_ee` (`x_ee · convertTo6d(rect)`): the world TCP
/// target pose of a connector seen as `rect` (angle already pointing at the mark).
///
/// - depth `Z = L / ℓₙ`, where `ℓₙ` is the connector length in normalised image coordinates
///   (exact for a fronto-parallel connector, also for `fx ≠ fy`), measured as set by
///   [`DepthMode`] from the rectangle and the known `connector_size = [L, W]`;
/// - position `p_cam = Z · K⁻¹ [u v 1]ᵀ` of the rectangle centre, then `x_ee ∘ mount`;
/// - orientation: TCP z along the optical axis (a rectangle detector assumes the connector
///   faces the camera), TCP x along the rectangle's long side towards the mark, y = z × x.
///   With the camera looking straight down this is exactly the connector's `contact()` pose.
///   With `board_normal` (world, into the board), TCP z is that normal instead and TCP x the
///   long side's world direction projected onto the board plane: the tilt comes from the
///   prior, the yaw from the image.
///
/// # Errors
/// [`PerceptionError::DegenerateRect`] for a non-finite or zero-size rectangle or a length
/// that leaves no positive depth.
pub fn convert_to_6d(
    rect: &RotatedRect,
    k: &Intrinsics,
    cam: &CameraPose,
    connector_size: [f64; 2],
    depth_mode: DepthMode,
    size_bias_px: f64,
    board_normal: Option<&Vector3<f64>>,
) -> Result<Pose<f64>, PerceptionError> {
    rect.check()?;
    let (c, s) = (rect.angle.cos(), rect.angle.sin());
    let [big, small] = connector_size;
    let l = match depth_mode {
        DepthMode::LongSide => rect.size[0] + size_bias_px,
        DepthMode::SideDifference if big > small => {
            (rect.size[0] - rect.size[1]) / (1.0 - small / big)
        }
        DepthMode::SideDifference => {
            return Err(PerceptionError::InvalidConfig(
                "SideDifference needs a connector longer than wide".into(),
            ));
        }
    };
    let ln = l * ((c / k.fx).powi(2) + (s / k.fy).powi(2)).sqrt();
    if !(ln.is_finite() && ln > 0.0) {
        return Err(PerceptionError::DegenerateRect(format!(
            "long side {l} px gives no depth"
        )));
    }
    let z = big / ln;
    let p_cam = k.ray(rect.center[0], rect.center[1]) * z;
    let x_cam = Vector3::new(c / k.fx, s / k.fy, 0.0).normalize();
    let z_cam = Vector3::z();
    let y_cam = z_cam.cross(&x_cam);
    let r = match board_normal {
        None => {
            let r_cam = Matrix3::from_columns(&[x_cam, y_cam, z_cam]);
            Rotation3::from_matrix_unchecked(cam.rotation * r_cam)
        }
        Some(n) => {
            let z = n.try_normalize(1e-12).ok_or_else(|| {
                PerceptionError::InvalidConfig(format!("board normal {n:?} has no direction"))
            })?;
            let xw = cam.rotation * x_cam;
            let x = (xw - z * xw.dot(&z)).try_normalize(1e-6).ok_or_else(|| {
                PerceptionError::DegenerateRect(format!(
                    "{rect:?}: long side along the board normal"
                ))
            })?;
            Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, z.cross(&x), z]))
        }
    };
    let q = UnitQuaternion::from_rotation_matrix(&r);
    let pose = Pose::new(cam.to_world(&p_cam), q);
    if pose.is_finite() {
        Ok(pose)
    } else {
        Err(PerceptionError::DegenerateRect(format!("{rect:?}")))
    }
}

/// The calibrated covariance `Σ = B (D Bᵀ Σ_eq6 B D + F) Bᵀ`: the eq. (6) sample
/// covariance expressed in camera axes (`B = blockdiag(R, R)`, `R` the camera-to-world
/// rotation), scaled per axis by `D = diag(√c)` with the factors of `cfg.cov_inflation`
/// (correlations are kept), plus the diagonal floor `F` of `cfg.cov_floor` for a connector
/// at depth `z` that is `length_px` long in the image, turned back into world axes.
pub fn calibrate_covariance(
    raw: &Matrix6<f64>,
    cam: &CameraPose,
    k: &Intrinsics,
    z: f64,
    length_px: f64,
    cfg: &DetectorConfig,
) -> Matrix6<f64> {
    let c = &cfg.cov_inflation;
    let floor = floor_variances(&cfg.cov_floor, z, length_px, 0.5 * (k.fx + k.fy));
    let d = [c.lateral, c.lateral, c.depth, c.tilt, c.tilt, c.yaw].map(|x| x.max(0.0).sqrt());
    let mut b = Matrix6::zeros();
    b.fixed_view_mut::<3, 3>(0, 0).copy_from(&cam.rotation);
    b.fixed_view_mut::<3, 3>(3, 3).copy_from(&cam.rotation);
    let mut m = b.transpose() * raw * b;
    for i in 0..6 {
        for j in 0..6 {
            m[(i, j)] *= d[i] * d[j];
        }
        m[(i, i)] += floor[i];
    }
    b * m * b.transpose()
}

/// The floor's variances in camera axes `[x, y, z, tilt x, tilt y, yaw]` for a connector at
/// depth `z` (m), `length_px` long in the image, with focal length `f` (px).
pub fn floor_variances(fl: &CovFloor, z: f64, length_px: f64, f: f64) -> [f64; 6] {
    let l = length_px.max(1.0);
    let lat = (fl.lateral_px * z / f).powi(2);
    [
        lat,
        lat,
        (z * fl.depth_px / l).powi(2),
        fl.tilt_rad.powi(2),
        fl.tilt_rad.powi(2),
        (fl.yaw_px / l).powi(2),
    ]
}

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

impl DetectorConfig {
    /// The nominal threshold used for ordering: `t_nom`, or the median of explicit thresholds.
    fn t_nom_effective(&self, thresholds: &[u8]) -> f64 {
        if self.thresholds.is_empty() || thresholds.is_empty() {
            self.t_nom
        } else {
            thresholds[thresholds.len() / 2] as f64
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rect_from_corners_any_order() {
        let c = [
            Vector2::new(10.0, 5.0),
            Vector2::new(30.0, 5.0),
            Vector2::new(10.0, 11.0),
            Vector2::new(30.0, 11.0),
        ];
        let r = RotatedRect::from_corners(&c).unwrap();
        assert_eq!(r.center, [20.0, 8.0]);
        assert!((r.size[0] - 20.0).abs() < 1e-12 && (r.size[1] - 6.0).abs() < 1e-12);
        assert!(r.angle.abs() < 1e-12);
        let deg = [Vector2::new(1.0, 1.0); 4];
        assert!(matches!(
            RotatedRect::from_corners(&deg),
            Err(PerceptionError::DegenerateRect(_))
        ));
    }

    #[test]
    fn wrap() {
        use core::f64::consts::PI;
        assert!((wrap_half_turn(PI) - 0.0).abs() < 1e-12);
        assert!((wrap_half_turn(0.75 * PI) + 0.25 * PI).abs() < 1e-12);
        assert!((wrap_half_turn(PI / 2.0) - PI / 2.0).abs() < 1e-12);
        assert!((wrap_half_turn(-PI / 2.0) - PI / 2.0).abs() < 1e-12);
    }

    #[test]
    fn foreground_regions_hold_every_blob() {
        let mut img = GrayImage::new(100, 70);
        // Two blobs far apart, one touching the right border, one a single pixel.
        for (x0, y0, x1, y1) in [(5, 5, 20, 9), (60, 40, 99, 50), (40, 66, 40, 66)] {
            for y in y0..=y1 {
                for x in x0..=x1 {
                    img.put_pixel(x, y, image::Luma([200]));
                }
            }
        }
        let r = foreground_regions(&img, 150);
        assert_eq!(r, vec![[0, 0, 31, 15], [32, 32, 99, 69]]);
        assert!(
            foreground_regions(&img, 200).is_empty(),
            "nothing above 200"
        );
        assert_eq!(
            foreground_regions(&GrayImage::new(0, 0), 0),
            Vec::<[u32; 4]>::new()
        );
    }

    #[test]
    fn board_normal_prior_replaces_the_camera_tilt() {
        use crate::scenario::cubesat::{start_pose, tcp_down};
        let cam = Camera::default();
        // The TCP (and the camera on it) tilted by 10° about world x.
        let tilt =
            nalgebra::UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 10f64.to_radians());
        let mut x_ee = start_pose();
        x_ee.orientation = tilt * tcp_down();
        let cp = cam.world_pose(&x_ee);
        let r = RotatedRect {
            center: [cam.intrinsics.cx + 20.0, cam.intrinsics.cy - 10.0],
            size: [60.0, 18.0],
            angle: 0.3,
        };
        let try_conv = |n: Option<&Vector3<f64>>| {
            convert_to_6d(
                &r,
                &cam.intrinsics,
                &cp,
                CONNECTOR_SIZE,
                DepthMode::LongSide,
                0.0,
                n,
            )
        };
        let conv = |n: Option<&Vector3<f64>>| try_conv(n).unwrap();
        let down = -Vector3::z();
        let z_of = |p: &Pose<f64>| p.orientation * Vector3::z();
        // Fronto-parallel: the detection's TCP z is the camera's (tilted) optical axis.
        let free = conv(None);
        let angle = z_of(&free).angle(&down).to_degrees();
        assert!((angle - 10.0).abs() < 0.5, "{angle}");
        // With the level-board prior: exactly down, same position, yaw from the image kept.
        let level = conv(Some(&down));
        assert!(z_of(&level).angle(&down) < 1e-12);
        assert_eq!(level.position, free.position);
        let x_free = free.orientation * Vector3::x();
        let x_level = level.orientation * Vector3::x();
        let proj = (x_free - down * x_free.dot(&down)).normalize();
        assert!(x_level.angle(&proj) < 1e-12);
        // A normal of zero length is a configuration error, not a panic.
        assert!(matches!(
            try_conv(Some(&Vector3::zeros())),
            Err(PerceptionError::InvalidConfig(_))
        ));
    }

    #[test]
    fn degenerate_rect_is_an_error_not_a_panic() {
        let cam = Camera::default();
        let cp = cam.world_pose(&crate::scenario::cubesat::start_pose());
        for r in [
            RotatedRect {
                center: [1.0, 1.0],
                size: [0.0, 1.0],
                angle: 0.0,
            },
            RotatedRect {
                center: [f64::NAN, 1.0],
                size: [3.0, 1.0],
                angle: 0.0,
            },
            RotatedRect {
                center: [1.0, 1.0],
                size: [3.0, 1.0],
                angle: f64::INFINITY,
            },
        ] {
            assert!(matches!(
                convert_to_6d(
                    &r,
                    &cam.intrinsics,
                    &cp,
                    [0.02, 0.006],
                    DepthMode::LongSide,
                    0.0,
                    None
                ),
                Err(PerceptionError::DegenerateRect(_))
            ));
        }
        // A negative bias that eats the whole side leaves no depth.
        let r = RotatedRect {
            center: [1.0, 1.0],
            size: [3.0, 1.0],
            angle: 0.0,
        };
        assert!(
            convert_to_6d(
                &r,
                &cam.intrinsics,
                &cp,
                [0.02, 0.006],
                DepthMode::LongSide,
                -3.0,
                None
            )
            .is_err()
        );
        // A square rectangle has no side difference.
        let sq = RotatedRect {
            center: [1.0, 1.0],
            size: [3.0, 3.0],
            angle: 0.0,
        };
        assert!(
            convert_to_6d(
                &sq,
                &cam.intrinsics,
                &cp,
                [0.02, 0.006],
                DepthMode::SideDifference,
                0.0,
                None
            )
            .is_err()
        );
        assert!(rect_of_points(&[Point::new(1, 1), Point::new(2, 2)]).is_none());
        assert!(rect_of_points(&[Point::new(1, 1), Point::new(2, 2), Point::new(3, 3)]).is_none());
    }

    #[test]
    fn group_by_xy_one_rect_per_threshold() {
        let r = |t: u8, u: f64| ThresholdRect {
            threshold: t,
            rect: RotatedRect {
                center: [u, 50.0],
                size: [40.0, 12.0],
                angle: 0.0,
            },
        };
        // Two connectors 100 px apart; threshold 120 also has a duplicate near the first.
        let rects = vec![
            r(100, 10.0),
            r(120, 10.5),
            r(120, 11.0),
            r(140, 10.2),
            r(100, 110.0),
            r(120, 110.0),
            r(140, 110.3),
        ];
        let g = group_by_xy(&rects, 120.0, 0.5, 0.15, 2);
        let sizes: Vec<usize> = g.iter().map(|g| g.len()).collect();
        assert_eq!(sizes.iter().sum::<usize>(), 6, "{g:?}");
        for grp in &g {
            let mut t: Vec<u8> = grp.iter().map(|r| r.threshold).collect();
            t.dedup();
            assert_eq!(t.len(), grp.len(), "one rect per threshold");
        }
    }
}
