//! The 180° polarity of a rectangle, convertTo6d and the covariance calibration of Alg. 1.

use image::GrayImage;
use nalgebra::{Matrix3, Matrix6, Rotation3, UnitQuaternion, Vector2, Vector3};
use shared::Pose;

use super::{CovFloor, DepthMode, DetectorConfig, PerceptionError, RotatedRect};
use crate::perception::camera::{CameraPose, Intrinsics};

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
/// [`PolarityMode::Mark`](super::PolarityMode::Mark)): returns the angle pointing at the mark,
/// in `(−π, π]`, or `None` when the two ends do not differ by `min_contrast`. `length_px` is the
/// corrected length.
pub(crate) fn resolve_polarity(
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
pub(crate) fn convert_to_6d(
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
pub(crate) fn calibrate_covariance(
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
pub(crate) fn floor_variances(fl: &CovFloor, z: f64, length_px: f64, f: f64) -> [f64; 6] {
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
