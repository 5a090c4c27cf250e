//! The manifolds the EM runs on: R^n (any width) and R¹×R³×S³ (time × pose).
//!
//! The EM ([`super::em`]) is written once against the [`Manifold`] trait: a point is a slice
//! of [`Manifold::ambient_dim`] numbers, a tangent vector a slice of [`Manifold::dim`]
//! numbers, and the algorithm only needs the logarithmic and exponential maps and parallel
//! transport (seed 000 §III-B; Zeestraten et al. 2017, its ref. \[21\]). The Euclidean case
//! (seed 001's guides, the scikit-learn cross-check) is the special case where `log` is a
//! subtraction, `exp` an addition and transport the identity.
//!
//! [`TimePose`] takes its R³×S³ math from `shared::manifold` (one definition of the
//! quaternion conventions for host and firmware): points are
//! `[t, x, y, z, qw, qx, qy, qz]`, tangent vectors `[Δt, Δx, Δy, Δz, ωx, ωy, ωz]` with `ω`
//! the full-angle world-frame rotation vector.

use nalgebra::{DMatrix, Quaternion, UnitQuaternion, Vector3, Vector6};
use serde::{Deserialize, Serialize};
use shared::Pose;

/// A Riemannian manifold as the EM and GMR see it.
///
/// Implementations are cheap values (`Copy`-like) shared by the worker threads.
pub trait Manifold: Clone + Send + Sync {
    /// Numbers stored per point (`n` for R^n, 8 for R¹×R³×S³).
    fn ambient_dim(&self) -> usize;
    /// Dimension of the tangent space, the `D` of the Gaussian density (seed 001 eq. 10).
    fn dim(&self) -> usize;
    /// `out = log_base(x)`: the tangent vector at `base` pointing to `x` (the on-manifold
    /// `x − base` of seed 000 eq. 3–10).
    fn log(&self, base: &[f64], x: &[f64], out: &mut [f64]);
    /// `out = Exp_base(v)`: the point reached from `base` along `v` (seed 000 eq. 5, 9).
    fn exp(&self, base: &[f64], v: &[f64], out: &mut [f64]);
    /// The parallel-transport matrix `A` (`dim × dim`, orthogonal) from `T_from` to `T_to`;
    /// covariances move as `A Σ Aᵀ` (seed 000 eq. 10). `None` when it is the identity.
    fn transport(&self, from: &[f64], to: &[f64]) -> Option<DMatrix<f64>>;
    /// True when `log`, `exp` are plain subtraction/addition (the Euclidean case): the EM
    /// then knows one Fréchet step is the exact mean.
    fn is_flat(&self) -> bool {
        false
    }
    /// How many leading tangent coordinates are plain differences `x[i] − base[i]` of the
    /// leading ambient coordinates (a flat first factor: all of R^n; time and position of
    /// R¹×R³×S³). The EM evaluates these first and skips the curved part of `log` for
    /// components that are already too far (exact pruning, see [`super::em`]).
    fn flat_prefix(&self) -> usize {
        0
    }
    /// The tangent coordinates after the flat prefix: `out = log_base(x)[flat_prefix()..]`.
    fn log_tail(&self, base: &[f64], x: &[f64], out: &mut [f64]) {
        let mut full = vec![0.0; self.dim()];
        self.log(base, x, &mut full);
        out.copy_from_slice(&full[self.flat_prefix()..]);
    }
    /// Validates a point read from a file and brings it to its canonical storage
    /// (quaternions renormalised).
    ///
    /// # Errors
    /// [`PointError`] naming the offending coordinate.
    fn check(&self, x: &mut [f64]) -> Result<(), PointError>;
    /// The layout recorded in model files.
    fn layout(&self) -> Layout;
}

/// Why a point is not on the manifold.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PointError {
    /// Wrong number of coordinates.
    Width {
        /// Expected.
        expected: usize,
        /// Found.
        found: usize,
    },
    /// Coordinate `index` is NaN or infinite.
    NonFinite {
        /// The coordinate.
        index: usize,
    },
    /// The quaternion's norm is not 1 within [`shared::manifold::UNIT_TOLERANCE`].
    NonUnit {
        /// Its norm.
        norm: f64,
    },
}

/// How a model's numbers are laid out, recorded in `model.json` so that a reader needs no
/// other source to interpret them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind")]
pub enum Layout {
    /// R^n: points and tangent vectors are the same `n` numbers.
    #[serde(rename = "euclidean")]
    Euclidean {
        /// Column names (from the CSV header).
        columns: Vec<String>,
    },
    /// R¹×R³×S³.
    #[serde(rename = "R1xR3xS3")]
    TimePose {
        /// Point coordinates: `["t","x","y","z","qw","qx","qy","qz"]`.
        point: Vec<String>,
        /// Tangent coordinates: `["t","x","y","z","wx","wy","wz"]`.
        tangent: Vec<String>,
        /// The tangent conventions in words.
        conventions: String,
    },
}

/// R^n with the standard metric.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Euclidean {
    /// `n`.
    pub dim: usize,
}

impl Manifold for Euclidean {
    fn ambient_dim(&self) -> usize {
        self.dim
    }
    fn dim(&self) -> usize {
        self.dim
    }
    #[inline]
    fn log(&self, base: &[f64], x: &[f64], out: &mut [f64]) {
        for ((o, a), b) in out.iter_mut().zip(x).zip(base) {
            *o = a - b;
        }
    }
    #[inline]
    fn exp(&self, base: &[f64], v: &[f64], out: &mut [f64]) {
        for ((o, a), b) in out.iter_mut().zip(base).zip(v) {
            *o = a + b;
        }
    }
    fn transport(&self, _: &[f64], _: &[f64]) -> Option<DMatrix<f64>> {
        None
    }
    fn is_flat(&self) -> bool {
        true
    }
    fn flat_prefix(&self) -> usize {
        self.dim
    }
    fn log_tail(&self, _: &[f64], _: &[f64], _: &mut [f64]) {}
    fn check(&self, x: &mut [f64]) -> Result<(), PointError> {
        if x.len() != self.dim {
            return Err(PointError::Width {
                expected: self.dim,
                found: x.len(),
            });
        }
        match x.iter().position(|v| !v.is_finite()) {
            Some(index) => Err(PointError::NonFinite { index }),
            None => Ok(()),
        }
    }
    fn layout(&self) -> Layout {
        Layout::Euclidean {
            columns: (0..self.dim).map(|i| format!("x{i}")).collect(),
        }
    }
}

/// R¹×R³×S³: normalised time and an end-effector pose (seed 000 §V-A).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct TimePose;

/// Point coordinates of [`TimePose`].
pub(crate) const TIME_POSE_POINT: [&str; 8] = ["t", "x", "y", "z", "qw", "qx", "qy", "qz"];
/// Tangent coordinates of [`TimePose`].
pub const TIME_POSE_TANGENT: [&str; 7] = ["t", "x", "y", "z", "wx", "wy", "wz"];

/// The pose `[x, y, z, qw, qx, qy, qz]` of a slice whose quaternion is already unit.
#[inline]
pub fn pose_of(a: &[f64]) -> Pose<f64> {
    Pose::new(
        Vector3::new(a[0], a[1], a[2]),
        UnitQuaternion::new_unchecked(Quaternion::new(a[3], a[4], a[5], a[6])),
    )
}

/// Writes a pose as `[x, y, z, qw, qx, qy, qz]`.
#[inline]
pub(crate) fn write_pose(p: &Pose<f64>, out: &mut [f64]) {
    out[..7].copy_from_slice(&p.to_array());
}

/// `shared::manifold::s3::log(g, h)` for `(w, x, y, z)` slices, with the platform's `atan2`
/// instead of `libm`'s.
///
/// The same formula as `shared` (relative rotation `h·g⁻¹` flipped to `w ≥ 0`, full-angle
/// world-frame rotation vector `2·atan2(s, w)/s · v`); only the arctangent is evaluated
/// differently. Up to 22.6° of relative rotation it is the series `atan_over_t` (the
/// samples near a component: the EM's innermost call), beyond it `std`'s `atan2`, about
/// twice as fast as the `libm` one that `shared` is pinned to for host/firmware
/// bit-identity (which the f64 host EM does not need). `tests::hot_log_is_shared_log` keeps
/// it equal to `shared`'s to 1e-15 over both ranges.
#[inline]
pub(crate) fn s3_log_hot(g: &[f64], h: &[f64]) -> [f64; 3] {
    // r = h · g*  (Hamilton product with the conjugate of the unit quaternion g).
    let (gw, gx, gy, gz) = (g[0], -g[1], -g[2], -g[3]);
    let (hw, hx, hy, hz) = (h[0], h[1], h[2], h[3]);
    let mut w = hw * gw - hx * gx - hy * gy - hz * gz;
    let mut v = [
        hw * gx + hx * gw + hy * gz - hz * gy,
        hw * gy - hx * gz + hy * gw + hz * gx,
        hw * gz + hx * gy - hy * gx + hz * gw,
    ];
    if w < 0.0 {
        w = -w;
        v = v.map(|c| -c);
    }
    let s = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    // 2·atan2(s, w)/s = (2/w)·atan(t)/t with t = s/w (w ≥ 0 here).
    let factor = if s <= ATAN_SERIES_MAX_T * w {
        let inv_w = 1.0 / w;
        let t = s * inv_w;
        2.0 * inv_w * atan_over_t(t * t)
    } else {
        2.0 * s.atan2(w) / s
    };
    v.map(|c| c * factor)
}

/// Up to this `t = tan(θ/2)` (relative rotations up to 2·atan(0.2) ≈ 22.6°, nearly every
/// sample–component pair of the EM) [`s3_log_hot`] uses the series of [`atan_over_t`]
/// instead of `atan2`.
const ATAN_SERIES_MAX_T: f64 = 0.2;

/// `atan(t)/t` for `z = t² ≤ 0.04`: the Maclaurin series `Σ (−1)ⁿ zⁿ/(2n+1)`, n = 0..11.
///
/// The first omitted term is below `0.04¹²/25 ≈ 7·10⁻¹⁹` (relative), so the result is exact
/// to rounding (a few ulp, `tests::hot_log_is_shared_log`). Evaluated by Estrin's scheme
/// (pairs in `z`, then in `z²`, then in `z⁴`): a dependency chain of four multiply–adds
/// instead of twelve, and no division — about a third of the cost of `atan2` in the E-step.
#[inline(always)]
fn atan_over_t(z: f64) -> f64 {
    const C: [f64; 12] = [
        1.0,
        -1.0 / 3.0,
        1.0 / 5.0,
        -1.0 / 7.0,
        1.0 / 9.0,
        -1.0 / 11.0,
        1.0 / 13.0,
        -1.0 / 15.0,
        1.0 / 17.0,
        -1.0 / 19.0,
        1.0 / 21.0,
        -1.0 / 23.0,
    ];
    let z2 = z * z;
    let z4 = z2 * z2;
    let p = |i: usize| C[i] + C[i + 1] * z;
    let q0 = p(0) + p(2) * z2;
    let q1 = p(4) + p(6) * z2;
    let q2 = p(8) + p(10) * z2;
    q0 + (q1 + q2 * z4) * z4
}

impl Manifold for TimePose {
    fn ambient_dim(&self) -> usize {
        8
    }
    fn dim(&self) -> usize {
        7
    }
    #[inline]
    fn log(&self, base: &[f64], x: &[f64], out: &mut [f64]) {
        // shared's `Pose::log` (position difference, `s3::log`), with the hot-loop arctangent
        // of [`s3_log_hot`].
        for i in 0..4 {
            out[i] = x[i] - base[i];
        }
        out[4..7].copy_from_slice(&s3_log_hot(&base[4..8], &x[4..8]));
    }
    #[inline]
    fn exp(&self, base: &[f64], v: &[f64], out: &mut [f64]) {
        out[0] = base[0] + v[0];
        let p = pose_of(&base[1..8]).exp(&Vector6::from_column_slice(&v[1..7]));
        write_pose(&p, &mut out[1..8]);
    }
    fn transport(&self, from: &[f64], to: &[f64]) -> Option<DMatrix<f64>> {
        let r = pose_of(&from[1..8]).transport_rotation(&pose_of(&to[1..8]));
        let mut a = DMatrix::identity(7, 7);
        a.view_mut((4, 4), (3, 3)).copy_from(&r);
        Some(a)
    }
    fn flat_prefix(&self) -> usize {
        4
    }
    #[inline]
    fn log_tail(&self, base: &[f64], x: &[f64], out: &mut [f64]) {
        out[..3].copy_from_slice(&s3_log_hot(&base[4..8], &x[4..8]));
    }
    fn check(&self, x: &mut [f64]) -> Result<(), PointError> {
        if x.len() != 8 {
            return Err(PointError::Width {
                expected: 8,
                found: x.len(),
            });
        }
        if let Some(index) = x.iter().position(|v| !v.is_finite()) {
            return Err(PointError::NonFinite { index });
        }
        let norm = x[4..8].iter().map(|c| c * c).sum::<f64>().sqrt();
        if (norm - 1.0).abs() > shared::manifold::UNIT_TOLERANCE {
            return Err(PointError::NonUnit { norm });
        }
        for c in &mut x[4..8] {
            *c /= norm;
        }
        Ok(())
    }
    fn layout(&self) -> Layout {
        Layout::TimePose {
            point: TIME_POSE_POINT.iter().map(|s| s.to_string()).collect(),
            tangent: TIME_POSE_TANGENT.iter().map(|s| s.to_string()).collect(),
            conventions: "quaternion (w,x,y,z); tangent = [dt; dp (m); world-frame full-angle \
                          rotation vector (rad)]; covariances in the tangent space of the mean"
                .into(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn time_pose_log_exp_round_trip() {
        let m = TimePose;
        let q = UnitQuaternion::from_euler_angles(0.3, -0.2, 1.0);
        let base = [0.1, 0.5, 0.0, 0.2, q.w, q.i, q.j, q.k];
        let v = [0.2, 0.01, -0.02, 0.03, 0.1, -0.05, 0.2];
        let mut x = [0.0; 8];
        m.exp(&base, &v, &mut x);
        let mut back = [0.0; 7];
        m.log(&base, &x, &mut back);
        for (a, b) in v.iter().zip(&back) {
            assert!((a - b).abs() < 1e-12);
        }
        let mut tail = [0.0; 3];
        m.log_tail(&base, &x, &mut tail);
        assert_eq!(tail, back[4..7]);
        // The log agrees with shared's Pose::log.
        let want = pose_of(&base[1..8]).log(&pose_of(&x[1..8]));
        for i in 0..6 {
            assert!((want[i] - back[i + 1]).abs() < 1e-15);
        }
        // The transport is orthogonal and fixes the time and position blocks.
        let a = m.transport(&base, &x).unwrap();
        assert!((&a * a.transpose() - DMatrix::identity(7, 7)).norm() < 1e-12);
        assert_eq!(a[(0, 0)], 1.0);
    }

    #[test]
    fn hot_log_is_shared_log() {
        let mut k = 0.0f64;
        for i in 0..500 {
            k += 0.37;
            let g = UnitQuaternion::from_euler_angles(k.sin() * 3.0, (1.3 * k).cos(), 2.0 * k);
            // Relative angles from 1e-7 rad to beyond π (wrapping), both signs of h.
            let angle = 10f64.powf(-7.0 + 7.6 * (i as f64 / 499.0));
            let axis = Vector3::new((2.1 * k).sin(), (0.7 * k).cos(), 0.3).normalize();
            let mut h = UnitQuaternion::from_scaled_axis(axis * angle) * g;
            if i % 2 == 1 {
                h = UnitQuaternion::new_unchecked(-h.into_inner());
            }
            let want = shared::manifold::s3::log(&g, &h);
            let got = s3_log_hot(&[g.w, g.i, g.j, g.k], &[h.w, h.i, h.j, h.k]);
            let err = (want - Vector3::from(got)).norm();
            assert!(err <= 1e-15 * (1.0 + want.norm()), "angle {angle}: {err:e}");
        }
    }

    #[test]
    fn series_arctangent_matches_std() {
        // atan(t)/t over the whole series range, against std's correctly rounded-or-nearly
        // atan; the series must be within a few ulp.
        for i in 0..=20_000 {
            let t = ATAN_SERIES_MAX_T * i as f64 / 20_000.0;
            let want = if t == 0.0 { 1.0 } else { t.atan() / t };
            let got = atan_over_t(t * t);
            assert!(
                (got - want).abs() <= 4.0 * f64::EPSILON * want,
                "t = {t}: {got} vs {want}"
            );
        }
    }

    #[test]
    fn check_normalises_and_rejects() {
        let m = TimePose;
        let mut x = [0.0, 0.0, 0.0, 0.0, 1.0005, 0.0, 0.0, 0.0];
        m.check(&mut x).unwrap();
        assert!((x[4] - 1.0).abs() < 1e-15);
        let mut bad = [0.0, 0.0, 0.0, 0.0, 0.9, 0.0, 0.0, 0.0];
        assert!(matches!(m.check(&mut bad), Err(PointError::NonUnit { .. })));
        let mut nan = [0.0, f64::NAN, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0];
        assert_eq!(m.check(&mut nan), Err(PointError::NonFinite { index: 1 }));
    }
}
