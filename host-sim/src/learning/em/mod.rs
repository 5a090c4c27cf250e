//! Expectation–maximisation for Gaussian mixtures on a [`Manifold`] (seed 001 eq. 8–11 and
//! 24–29; seed 000 §V-A with the Riemannian EM of its ref. \[21\]).
//!
//! One implementation serves every space: R^n for the guides of seed 001 and the
//! scikit-learn cross-check, R¹×R³×S³ for the trajectory fixture of seed 000.
//!
//! ## The iteration
//! Each iteration is a single pass over the data (parallel over fixed chunks):
//!
//! - **E-step** (seed 001 eq. 24–25): for every sample `x` and component `k`,
//!   `u = log_{μ_k}(x)`, `ln p_k(x) = ln π_k − ½(D ln 2π + ln|Σ_k| + uᵀ Σ_k⁻¹ u)` (eq. 10
//!   evaluated in the tangent space of the mean, seed 000 eq. 4), responsibilities
//!   `γ_k = p_k / Σ_l p_l` by log-sum-exp, and the per-component sums `E_k = Σ γ`,
//!   `S1_k = Σ γ u`, `S2_k = Σ γ u uᵀ`.
//! - **M-step** (eq. 26–28): `π_k = E_k / N`; the mean moves by one Gauss–Newton step of
//!   the weighted Fréchet mean (seed 000 eq. 5/9), `μ_k ← Exp_{μ_k}(Δ)`, `Δ = S1_k/E_k`; the
//!   covariance about the new mean is `S2_k/E_k − Δ Δᵀ`, transported from `T_{μ_k}` to the
//!   new tangent space (seed 000 eq. 10), plus `reg_covar · I`.
//!
//! In R^n this is exactly the classical EM (and scikit-learn's): `Δ` is the new mean minus
//! the old, and `S2/E − ΔΔᵀ` the weighted scatter about the new mean. On a curved manifold
//! it is the first-order form of the Riemannian EM (which would re-take every log at the new
//! mean before the covariance): the two have the same fixed points, since at `Δ = 0` the
//! mean is the weighted Fréchet mean and the covariance is the exact tangent-space scatter.
//! Taking one pass instead of three per iteration is what makes 100 iterations on 200,000
//! poses fit in the time budget.
//!
//! ## Stop criterion (seed 001 eq. 29)
//! The mean log-likelihood `L = (1/N) Σ ln p(x)` (eq. 11) is computed in every E-step.
//! The EM stops when `|L_t − L_{t−1}| < tol · |L_{t−1}|` (eq. 29 with absolute values, since
//! `L` may be of either sign), or after `max_iter` M-steps. `tol = 0` therefore runs exactly
//! `max_iter` iterations. The returned log-likelihood history has one entry per evaluated
//! parameter set: `L(θ_0), …, L(θ_T)`, the last being the returned model's. [`iterate`] is
//! this loop for any M-step: [`fit`] runs it with [`Gmm::m_step`], the incremental EM of
//! the guides (seed 001 eq. 30–35) with its own.
//!
//! ## Regularisation
//! `reg_covar · I` is added to every covariance after each M-step and at initialisation,
//! exactly as scikit-learn's `reg_covar` (in the tangent units: s², m², rad²). Defaults:
//! [`DEFAULT_REG_EUCLIDEAN`] (scikit-learn's default) and [`DEFAULT_REG_POSE`].
//!
//! ## Exact pruning
//! For every component, `uᵀ Σ⁻¹ u ≥ u₀² / Σ₀₀` (the Mahalanobis distance is at least that of
//! the first coordinate's marginal), so `c_k − ½ u₀²/Σ₀₀` bounds `ln p_k` from above, where
//! `u₀` is the flat first tangent coordinate ([`Manifold::flat_prefix`]). A
//! component whose bound is more than [`PRUNE_NATS`] below the best density of the sample
//! has `γ < e⁻⁴⁰ ≈ 4·10⁻¹⁸` — below the `2·10⁻¹⁶` resolution of the sums it would join —
//! and is skipped. The same
//! holds for any leading block: the forward substitution `L y = u` of the first `f`
//! coordinates gives the marginal Mahalanobis distance of those coordinates, a lower bound
//! of the full one. So the components are visited best time-bound first, and for each
//! other one the flat prefix (time and position of R¹×R³×S³) is substituted before the
//! curved part of `log` (the quaternion logarithm) is computed at all; a component already
//! [`PRUNE_NATS`] below the best is dropped there. Only the few components near a sample
//! pay for a quaternion logarithm.
//!
//! ## Determinism
//! Samples are processed in chunks of [`CHUNK`] and the chunk sums are added in chunk
//! order, so the result is bit-identical for any number of threads. k-means++ draws from a
//! ChaCha8 generator seeded with the given seed.
//!
//! ## Files
//! The model, the M-step and the loop are here; the single pass and the densities in
//! `em/estep.rs`, the starting mixture (k-means++, time bins, hard labels) in `em/init.rs`.

mod estep;
mod init;
#[cfg(test)]
mod tests;

use nalgebra::{DMatrix, DVector};

use super::error::{LearnError, Result};
use super::manifold::Manifold;
pub(crate) use estep::log_normal;
pub(crate) use init::{from_labels, kmeans};
use init::{nearest, time_bins};

/// Samples per parallel work unit. Fixed, so that sums are reduced in the same order
/// whatever the thread count.
pub(crate) const CHUNK: usize = 2048;
/// Components more than this many nats below a sample's best are skipped (see module doc).
pub(crate) const PRUNE_NATS: f64 = 40.0;
/// Default `reg_covar` for R^n: scikit-learn's default.
pub const DEFAULT_REG_EUCLIDEAN: f64 = 1e-6;
/// Default `reg_covar` for R¹×R³×S³: `1e-8` (0.1 mm, 0.1 mrad, 10⁻⁴ of the normalised time
/// as standard-deviation floor), well below the 0.7 mm insertion tolerance.
pub const DEFAULT_REG_POSE: f64 = 1e-8;

/// How the EM is started.
#[derive(Debug, Clone, PartialEq)]
pub enum Init {
    /// k-means++ seeding and Lloyd iterations with the manifold distance `|log_c(x)|`.
    KMeans,
    /// `K` equal-width bins of ambient coordinate `coordinate` (time-based initialisation
    /// of Calinon's toolbox; coordinate 0 is the time of R¹×R³×S³).
    TimeBins {
        /// Ambient coordinate to bin.
        coordinate: usize,
    },
    /// Given means (ambient coordinates). Priors and covariances come from assigning every
    /// sample to its nearest mean, as scikit-learn derives them from its initial labels:
    /// `π_k = n_k/N`, `Σ_k` the scatter about the class's own mean plus `reg_covar`.
    Means(Vec<Vec<f64>>),
}

/// Parameters of [`fit`].
#[derive(Debug, Clone, PartialEq)]
pub struct EmOptions {
    /// Number of components `K`.
    pub components: usize,
    /// Maximum number of M-steps.
    pub max_iter: usize,
    /// Relative log-likelihood change that stops the EM (eq. 29); 0 runs `max_iter` steps.
    pub tol: f64,
    /// Added to every covariance diagonal (see module doc).
    pub reg_covar: f64,
    /// Initialisation.
    pub init: Init,
    /// Seed of the k-means++ draws.
    pub seed: u64,
}

impl EmOptions {
    /// Defaults: 100 iterations, `tol = 1e-6`, k-means, seed 0.
    pub fn new(components: usize, reg_covar: f64) -> Self {
        Self {
            components,
            max_iter: 100,
            tol: 1e-6,
            reg_covar,
            init: Init::KMeans,
            seed: 0,
        }
    }
}

/// What happened during [`fit`].
#[derive(Debug, Clone, PartialEq)]
pub struct EmReport {
    /// Mean log-likelihood `L(θ_0), …, L(θ_T)` (eq. 11), the last of the returned model.
    pub log_likelihood: Vec<f64>,
    /// M-steps run.
    pub iterations: usize,
    /// True when the stop criterion (eq. 29) ended the EM before `max_iter`.
    pub converged: bool,
}

/// A Gaussian mixture on a manifold: priors, means (points) and covariances (in the
/// tangent space of each mean), seed 001 eq. 8.
#[derive(Debug, Clone, PartialEq)]
pub struct Gmm<M: Manifold> {
    manifold: M,
    priors: Vec<f64>,
    means: Vec<Vec<f64>>,
    covariances: Vec<DMatrix<f64>>,
}

/// Per-component sufficient statistics of one E-step, in the tangent space of the
/// component's current mean: `E_k = Σ γ` (eq. 25), `S1 = Σ γ u`, `S2 = Σ γ u uᵀ`,
/// `u = log_{μ_k}(x)`. The incremental EM of seed 001 (eq. 30–35) combines them with a
/// model's stored `E_k⁰`.
#[derive(Debug, Clone, PartialEq)]
pub struct ComponentStats {
    /// `E_k = Σ_m γ_{k,m}`.
    pub weight: f64,
    /// `Σ_m γ_{k,m} u_m`.
    pub first: DVector<f64>,
    /// `Σ_m γ_{k,m} u_m u_mᵀ`.
    pub second: DMatrix<f64>,
}

/// Result of [`Gmm::e_step`].
#[derive(Debug, Clone, PartialEq)]
pub struct EStep {
    /// Mean log-likelihood of the data under the model (eq. 11).
    pub log_likelihood: f64,
    /// Samples.
    pub samples: usize,
    /// Per component.
    pub stats: Vec<ComponentStats>,
}

impl<M: Manifold> Gmm<M> {
    /// A validated mixture.
    ///
    /// # Errors
    /// [`LearnError::DimensionMismatch`], [`LearnError::InvalidModel`] (priors not positive
    /// or not summing to 1 within 1e-6, a mean not on the manifold) and
    /// [`LearnError::Degenerate`] (a covariance that is not SPD).
    pub fn new(
        manifold: M,
        priors: Vec<f64>,
        mut means: Vec<Vec<f64>>,
        covariances: Vec<DMatrix<f64>>,
    ) -> Result<Self> {
        let k = priors.len();
        if k == 0 {
            return Err(LearnError::InvalidModel("no components".into()));
        }
        if means.len() != k || covariances.len() != k {
            return Err(LearnError::DimensionMismatch {
                expected: k,
                found: means.len().min(covariances.len()),
            });
        }
        let sum: f64 = priors.iter().sum();
        if priors.iter().any(|p| !(p.is_finite() && *p >= 0.0)) || (sum - 1.0).abs() > 1e-6 {
            return Err(LearnError::InvalidModel(format!(
                "priors must be non-negative and sum to 1 (sum {sum})"
            )));
        }
        let d = manifold.dim();
        for (i, (m, c)) in means.iter_mut().zip(&covariances).enumerate() {
            manifold
                .check(m)
                .map_err(|e| LearnError::InvalidModel(format!("mean {i}: {e:?}")))?;
            if c.nrows() != d || c.ncols() != d {
                return Err(LearnError::DimensionMismatch {
                    expected: d,
                    found: c.nrows(),
                });
            }
            cholesky(c).map_err(|source| LearnError::Degenerate {
                component: i,
                source,
            })?;
        }
        Ok(Self {
            manifold,
            priors,
            means,
            covariances,
        })
    }

    /// The manifold.
    pub fn manifold(&self) -> &M {
        &self.manifold
    }
    /// Number of components `K`.
    pub fn len(&self) -> usize {
        self.priors.len()
    }
    /// Always false (a mixture has at least one component).
    pub fn is_empty(&self) -> bool {
        self.priors.is_empty()
    }
    /// Priors `π_k`.
    pub fn priors(&self) -> &[f64] {
        &self.priors
    }
    /// Means `μ_k` (ambient coordinates).
    pub fn means(&self) -> &[Vec<f64>] {
        &self.means
    }
    /// Covariances `Σ_k` (tangent space of `μ_k`).
    pub fn covariances(&self) -> &[DMatrix<f64>] {
        &self.covariances
    }

    /// The M-step (seed 001 eq. 26–28, in the Riemannian first-order form of the module
    /// doc) from the statistics of [`Gmm::e_step`] on `n` samples.
    ///
    /// A component that received no responsibility keeps its mean and covariance
    /// (its prior becomes 0).
    ///
    /// # Errors
    /// [`LearnError::Degenerate`] when a new covariance is not SPD.
    pub(crate) fn m_step(&self, e: &EStep, reg_covar: f64) -> Result<Self> {
        let d = self.manifold.dim();
        let n = e.samples as f64;
        let mut out = self.clone();
        for (k, s) in e.stats.iter().enumerate() {
            // scikit-learn's `nk + 10 ε`, which keeps the divisions finite.
            let nk = s.weight + 10.0 * f64::EPSILON;
            out.priors[k] = nk / n;
            if s.weight <= 10.0 * f64::EPSILON {
                continue;
            }
            let delta = &s.first / nk;
            let mut cov = &s.second / nk - &delta * delta.transpose();
            let mut mean = vec![0.0; self.manifold.ambient_dim()];
            self.manifold
                .exp(&self.means[k], delta.as_slice(), &mut mean);
            if let Some(a) = self.manifold.transport(&self.means[k], &mean) {
                cov = sandwich(&a, &cov);
            }
            cov = (&cov + cov.transpose()) * 0.5;
            for i in 0..d {
                cov[(i, i)] += reg_covar;
            }
            // Renormalise the stored point (quaternions drift by round-off over many steps).
            self.manifold
                .check(&mut mean)
                .map_err(|_| LearnError::Degenerate {
                    component: k,
                    source: shared::MathError::NonFinite,
                })?;
            cholesky(&cov).map_err(|source| LearnError::Degenerate {
                component: k,
                source,
            })?;
            out.means[k] = mean;
            out.covariances[k] = cov;
        }
        // The priors sum to 1 up to the 10ε terms; renormalise exactly.
        let sum: f64 = out.priors.iter().sum();
        for p in &mut out.priors {
            *p /= sum;
        }
        Ok(out)
    }
}

fn check_ragged(points: &[f64], amb: usize) -> Result<()> {
    if amb == 0 || !points.len().is_multiple_of(amb) {
        return Err(LearnError::DimensionMismatch {
            expected: amb,
            found: points.len() % amb.max(1),
        });
    }
    Ok(())
}

/// `a c aᵀ`, summed in nalgebra's own loop order. With its `std` feature (which imageproc
/// turns on) nalgebra hands `Dyn` products wider than 5×5 to matrixmultiply, whose FMA kernels
/// round differently: the EM's numbers must not depend on what else is linked.
fn sandwich(a: &DMatrix<f64>, c: &DMatrix<f64>) -> DMatrix<f64> {
    let mul = |x: &DMatrix<f64>, y: &DMatrix<f64>| {
        DMatrix::from_fn(x.nrows(), y.ncols(), |i, j| {
            (1..x.ncols()).fold(x[(i, 0)] * y[(0, j)], |s, k| s + x[(i, k)] * y[(k, j)])
        })
    };
    mul(&mul(a, c), &a.transpose())
}

fn cholesky(c: &DMatrix<f64>) -> std::result::Result<DMatrix<f64>, shared::MathError> {
    if c.iter().any(|v| !v.is_finite()) {
        return Err(shared::MathError::NonFinite);
    }
    let sym = (c + c.transpose()) * 0.5;
    let l = nalgebra::Cholesky::new(sym)
        .ok_or(shared::MathError::NotPositiveDefinite)?
        .unpack();
    if (0..l.nrows()).any(|i| !(l[(i, i)] > 0.0 && l[(i, i)].is_finite())) {
        return Err(shared::MathError::NotPositiveDefinite);
    }
    Ok(l)
}

/// Fits a mixture to `points` (row-major, already validated with [`Manifold::check`]) by
/// EM; `on_iteration(t, L)` is called after every E-step (for a progress bar).
///
/// # Errors
/// [`LearnError::TooFewSamples`] when `N < K·(d+1)` (each component needs `d+1` samples
/// for a full-rank covariance), [`LearnError::InvalidParameter`] for `K = 0`, a negative or
/// NaN `tol` or `reg_covar`, or wrong initial means, and the errors of the initialisation
/// and of the iterations.
pub fn fit<M: Manifold>(
    m: &M,
    points: &[f64],
    opts: &EmOptions,
    on_iteration: impl FnMut(usize, f64),
) -> Result<(Gmm<M>, EmReport)> {
    let amb = m.ambient_dim();
    let d = m.dim();
    let k = opts.components;
    check_ragged(points, amb)?;
    if k == 0 {
        return Err(LearnError::InvalidParameter(
            "components must be ≥ 1".into(),
        ));
    }
    if !(opts.tol >= 0.0) || !(opts.reg_covar >= 0.0) {
        return Err(LearnError::InvalidParameter(
            "tol and reg_covar must be ≥ 0".into(),
        ));
    }
    let n = points.len() / amb;
    let needed = k * (d + 1);
    if n < needed {
        return Err(LearnError::TooFewSamples {
            samples: n,
            components: k,
            dim: d,
            needed,
        });
    }
    let gmm = match &opts.init {
        Init::KMeans => {
            let labels = kmeans(m, points, k, opts.seed)?;
            from_labels(m, points, &labels, k, opts.reg_covar, None)?
        }
        Init::TimeBins { coordinate } => {
            let labels = time_bins(points, amb, *coordinate, k)?;
            from_labels(m, points, &labels, k, opts.reg_covar, None)?
        }
        Init::Means(means) => {
            if means.len() != k {
                return Err(LearnError::InvalidParameter(format!(
                    "{} initial means for {k} components",
                    means.len()
                )));
            }
            let mut checked = means.clone();
            for (i, mu) in checked.iter_mut().enumerate() {
                m.check(mu).map_err(|e| {
                    LearnError::InvalidParameter(format!("initial mean {i}: {e:?}"))
                })?;
            }
            let labels = nearest(m, points, &checked);
            from_labels(m, points, &labels, k, opts.reg_covar, Some(&checked))?
        }
    };
    iterate(
        gmm,
        points,
        opts.tol,
        opts.max_iter,
        on_iteration,
        |g: &Gmm<M>, e: &EStep| g.m_step(e, opts.reg_covar),
    )
}

/// The EM loop with the stop criterion of eq. 29 (module doc), for any M-step: from
/// `start`, the E-step on `points`, `on_iteration(t, L)`, the stop test
/// `|L_t − L_{t−1}| < tol · |L_{t−1}|`, and `m_step(θ_t, E-step)` for `θ_{t+1}`, at most
/// `max_iter` times. The batch EM ([`fit`]) and the incremental EM of the guides (seed 001
/// eq. 30–35, which combines the statistics with the stored model) differ only in the
/// M-step.
///
/// # Errors
/// Those of [`Gmm::e_step`] and of `m_step`.
pub(crate) fn iterate<M: Manifold>(
    start: Gmm<M>,
    points: &[f64],
    tol: f64,
    max_iter: usize,
    mut on_iteration: impl FnMut(usize, f64),
    mut m_step: impl FnMut(&Gmm<M>, &EStep) -> Result<Gmm<M>>,
) -> Result<(Gmm<M>, EmReport)> {
    let mut gmm = start;
    let mut history = Vec::new();
    let mut converged = false;
    let mut iterations = 0;
    loop {
        let e = gmm.e_step(points)?;
        let ll = e.log_likelihood;
        on_iteration(iterations, ll);
        if let Some(&prev) = history.last() {
            let prev: f64 = prev;
            if (ll - prev).abs() < tol * prev.abs() {
                history.push(ll);
                converged = true;
                break;
            }
        }
        history.push(ll);
        if iterations == max_iter {
            break;
        }
        gmm = m_step(&gmm, &e)?;
        iterations += 1;
    }
    Ok((
        gmm,
        EmReport {
            log_likelihood: history,
            iterations,
            converged,
        },
    ))
}
