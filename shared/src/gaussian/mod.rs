//! Gaussians on R³×S³ (seed 000 §III-B, §IV-C, §V-B).
//!
//! A [`Gaussian`] is a mean [`Pose`] with a 6×6 covariance in the mean's tangent space
//! (the [`Tangent`] layout: position first, world-frame rotation vector second). It is
//! validated once at construction and keeps its Cholesky factor, so density, Mahalanobis
//! distance and precision never fail and cost no second factorisation.
//!
//! | function | equation of seed 000 |
//! |---|---|
//! | [`Gaussian::log_density`] | (4) |
//! | [`estimate::mle`] | (5) iterative Fréchet mean, (6) covariance |
//! | [`estimate::weighted_mean`] | (5) with weights, (9) |
//! | [`estimate::moment_match`] | (9)–(10), the second-moment form with the outer product |
//! | [`product::product_6d`] | (16) |
//! | [`product::product_on_manifold`] | (12) as an on-manifold Gaussian product (ref. \[21\]) |

pub mod cov;
pub mod estimate;
pub mod product;

use nalgebra::{Cholesky, Const, Matrix6};

use crate::{MathError, Pose, Real, Tangent};

/// Dimension of the tangent space of R³×S³ (the `d` of eq. (4)).
pub const DIM: usize = 6;

/// `ln(2π)`, the normalising constant of every Gaussian density here (`f64::ln` is not
/// available in `core`, so it is written out).
pub const LN_2PI: f64 = 1.837_877_066_409_345_5;

/// The log-density of a `dim`-dimensional normal distribution from the log-determinant of its
/// covariance and the squared Mahalanobis distance of the point:
/// `−½ (dim ln 2π + ln|Σ| + d²)` (seed 000 eq. (4), seed 001 eq. (15)). Every Gaussian density
/// of the host and the contract goes through here; the firmware's guide tick folds the constant
/// into its own precomputed term.
pub fn log_normal<T: Real>(dim: usize, log_det: T, mahalanobis_sq: T) -> T {
    -(T::lit(dim as f64) * T::lit(LN_2PI) + log_det + mahalanobis_sq) * T::lit(0.5)
}

/// A Gaussian on R³×S³: mean pose and covariance in the mean's tangent space.
#[derive(Debug, Clone, Copy)]
pub struct Gaussian<T: Real> {
    mean: Pose<T>,
    cov: Matrix6<T>,
    chol: Cholesky<T, Const<6>>,
}

impl<T: Real> PartialEq for Gaussian<T> {
    fn eq(&self, other: &Self) -> bool {
        self.mean == other.mean && self.cov == other.cov
    }
}

impl<T: Real> Gaussian<T> {
    /// A validated Gaussian. The covariance is symmetrised (see [`cov`]) but not regularised.
    ///
    /// # Errors
    /// [`MathError::NonFinite`] for a non-finite mean or covariance,
    /// [`MathError::NotPositiveDefinite`] for a covariance that is not SPD.
    pub fn new(mean: Pose<T>, cov: Matrix6<T>) -> Result<Self, MathError> {
        if !mean.is_finite() {
            return Err(MathError::NonFinite);
        }
        let (cov, chol) = cov::symmetrize_and_factor(&cov)?;
        Ok(Self { mean, cov, chol })
    }

    /// `N(identity, I)`: a valid Gaussian without a check (the factor of `I` is `I`), e.g. to
    /// fill fixed-capacity storage before [`Gaussian::set`] writes the real values.
    pub fn standard() -> Self {
        Self {
            mean: Pose::identity(),
            cov: Matrix6::identity(),
            chol: Cholesky::pack_dirty(Matrix6::identity()),
        }
    }

    /// [`Gaussian::new`] into `self`: on success `self` becomes `N(mean, cov)`, on an error it
    /// is left unchanged. The same checks and the same bits as `Gaussian::new`, written in
    /// place: replacing a stored Gaussian this way saves the moves of a new 316-byte value
    /// through `Result` and into its slot (about 800 instructions per camera-frame expert on
    /// the Cortex-M4F, where they are `memcpy` calls).
    ///
    /// # Errors
    /// As [`Gaussian::new`].
    pub fn set(&mut self, mean: Pose<T>, cov: &Matrix6<T>) -> Result<(), MathError> {
        if !mean.is_finite() {
            return Err(MathError::NonFinite);
        }
        let (mut s, mut l) = (Matrix6::zeros(), Matrix6::zeros());
        cov::symmetrize_and_factor_into(cov, &mut s, &mut l)?;
        self.mean = mean;
        self.cov = s;
        self.chol = Cholesky::pack_dirty(l);
        Ok(())
    }

    /// As [`Gaussian::new`] after adding `eps·I` to the covariance ([`cov::regularize`]).
    ///
    /// # Errors
    /// As [`Gaussian::new`].
    pub fn new_regularized(mean: Pose<T>, cov: Matrix6<T>, eps: T) -> Result<Self, MathError> {
        Self::new(mean, cov::regularize(&cov, eps))
    }

    /// An isotropic Gaussian with separate position (m²) and orientation (rad²) variances.
    ///
    /// # Errors
    /// As [`Gaussian::new`] (e.g. a non-positive variance).
    pub fn isotropic(mean: Pose<T>, var_pos: T, var_rot: T) -> Result<Self, MathError> {
        let mut c = Matrix6::zeros();
        for i in 0..3 {
            c[(i, i)] = var_pos;
            c[(i + 3, i + 3)] = var_rot;
        }
        Self::new(mean, c)
    }

    /// The mean pose μ.
    #[inline]
    pub fn mean(&self) -> &Pose<T> {
        &self.mean
    }

    /// The covariance Σ (symmetric positive definite).
    #[inline]
    pub fn cov(&self) -> &Matrix6<T> {
        &self.cov
    }

    /// `ln |Σ|`, from the Cholesky factor (`2 Σ ln Lᵢᵢ`), which stays finite for
    /// covariances whose determinant under- or overflows.
    pub fn log_det(&self) -> T {
        let l = self.chol.l_dirty();
        let mut s = T::zero();
        for i in 0..DIM {
            s += l[(i, i)].ln();
        }
        s * T::lit(2.0)
    }

    /// The precision matrix `P = Σ⁻¹` (used for the stiffness of eq. (11)).
    pub fn precision(&self) -> Matrix6<T> {
        cov::symmetrize(&self.chol.inverse())
    }

    /// Squared Mahalanobis distance of the tangent vector `v` (at the mean): `vᵀ Σ⁻¹ v`.
    pub fn mahalanobis_sq_tangent(&self, v: &Tangent<T>) -> T {
        // Forward substitution L y = v (Lᵢᵢ > 0 was checked at construction);
        // then vᵀ Σ⁻¹ v = |y|², which is non-negative by construction.
        let l = self.chol.l_dirty();
        let mut y = Tangent::zeros();
        for i in 0..DIM {
            let mut s = v[i];
            for j in 0..i {
                s -= l[(i, j)] * y[j];
            }
            y[i] = s / l[(i, i)];
        }
        y.norm_squared()
    }

    /// Squared Mahalanobis distance of the pose `x`: `log_μ(x)ᵀ Σ⁻¹ log_μ(x)`.
    pub fn mahalanobis_sq(&self, x: &Pose<T>) -> T {
        self.mahalanobis_sq_tangent(&self.mean.log(x))
    }

    /// The log-density of eq. (4) of seed 000:
    /// `−½ (d ln 2π + ln|Σ| + log_μ(x)ᵀ Σ⁻¹ log_μ(x))`, `d = 6`.
    pub fn log_density(&self, x: &Pose<T>) -> T {
        log_normal(DIM, self.log_det(), self.mahalanobis_sq(x))
    }
}
