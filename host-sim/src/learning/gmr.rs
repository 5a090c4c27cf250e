//! Gaussian mixture regression: the conditional distribution of the outputs given the
//! inputs (seed 000 eq. 13, seed 001 eq. 12–17), its single-Gaussian approximation (seed 000
//! eq. 14) and the table of `D` samples the firmware interpolates (seed 000 §V-A, Fig. 4).
//!
//! For component `k` with blocks `μ = [μ_I; μ_O]`, `Σ = [Σ_II Σ_IO; Σ_OI Σ_OO]`:
//!
//! - weight `β_k(x_I) ∝ π_k N(x_I; μ_I, Σ_II)` (seed 001 eq. 14), normalised by log-sum-exp;
//! - mean `μ_{k|I} = μ_O + Σ_OI Σ_II⁻¹ (x_I − μ_I)` (eq. 13 term by term), on the manifold
//!   `Exp_{μ_O}(Σ_OI Σ_II⁻¹ (x_I − μ_I))` (the input, time, is Euclidean);
//! - covariance `Σ_{k|I} = Σ_OO − Σ_OI Σ_II⁻¹ Σ_IO`, expressed in `T_{μ_O}` and on the
//!   manifold transported to `T_{μ_{k|I}}` (seed 000 eq. 10).
//!
//! The mixture `Σ_k β_k N(μ_{k|I}, Σ_{k|I})` (seed 000 eq. 13) is approximated by one
//! Gaussian by moment matching (eq. 14): in R^n `μ = Σ β μ_k`, `Σ = Σ β (Σ_k + μ_k μ_kᵀ) −
//! μ μᵀ`; on R³×S³ with `shared`'s [`moment_match`] (seed 000 eq. 9–10: weighted Fréchet mean
//! and the transported second moment).

use nalgebra::{DMatrix, DVector, Matrix6, Vector6};
use shared::gaussian::estimate::{FrechetOptions, moment_match};
use shared::wire::cov::pack6;
use shared::wire::table::{TRAJECTORY_CAPACITY, TrajectorySample};
use shared::{Gaussian, Pose};

use super::em::{Gmm, log_normal};
use super::error::{LearnError, Result};
use super::manifold::{Euclidean, TimePose, pose_of};

/// The Fréchet iteration of eq. (9) as used here: 1e-12 (m, rad), 100 steps.
const FRECHET: FrechetOptions<f64> = FrechetOptions {
    tol: 1e-12,
    max_iter: 100,
};

/// The conditional mixture of R^n GMR (seed 000 eq. 13 / seed 001 eq. 13–14).
#[derive(Debug, Clone, PartialEq)]
pub struct Conditional {
    /// `β_k`, summing to 1.
    pub weights: Vec<f64>,
    /// `μ_{k|I}`.
    pub means: Vec<DVector<f64>>,
    /// `Σ_{k|I}`.
    pub covariances: Vec<DMatrix<f64>>,
}

impl Conditional {
    /// `E[x_O | x_I] = Σ β_k μ_{k|I}` (seed 001 eq. 13).
    pub fn mean(&self) -> DVector<f64> {
        let mut m = DVector::zeros(self.means[0].len());
        for (b, mu) in self.weights.iter().zip(&self.means) {
            m += mu * *b;
        }
        m
    }

    /// The moment-matched single Gaussian (seed 000 eq. 14):
    /// `Σ = Σ β_k (Σ_{k|I} + μ_{k|I} μ_{k|I}ᵀ) − μ μᵀ`. Equals the `gmr` package's
    /// `GMM.condition(...).to_mvn()`.
    pub fn moment_matched(&self) -> (DVector<f64>, DMatrix<f64>) {
        let mu = self.mean();
        let n = mu.len();
        let mut c = DMatrix::zeros(n, n);
        for ((b, m), s) in self.weights.iter().zip(&self.means).zip(&self.covariances) {
            let d = m - &mu;
            c += (s + &d * d.transpose()) * *b;
        }
        (mu, c)
    }

    /// Seed 001 eq. 17: `Σ_vm = Σ β_k² Σ_{k|I}` (the covariance of the guides, which ignores
    /// the spread of the component means).
    pub(crate) fn covariance_eq17(&self) -> DMatrix<f64> {
        let n = self.means[0].len();
        let mut c = DMatrix::zeros(n, n);
        for (b, s) in self.weights.iter().zip(&self.covariances) {
            c += s * (b * b);
        }
        c
    }
}

/// `ln N(x; μ, Σ)` with its regression pieces for one component split into inputs/outputs.
struct Split {
    log_w: f64,
    /// `Σ_OI Σ_II⁻¹` (`|O| × |I|`).
    gain: DMatrix<f64>,
    /// `x_I − μ_I`.
    dx: DVector<f64>,
    /// `Σ_OO − Σ_OI Σ_II⁻¹ Σ_IO`.
    cov: DMatrix<f64>,
    /// `Σ_II⁻¹ (x_I − μ_I)`.
    a: DVector<f64>,
}

fn split(
    prior: f64,
    mean_in: &DVector<f64>,
    cov: &DMatrix<f64>,
    inputs: &[usize],
    outputs: &[usize],
    x_in: &[f64],
    component: usize,
) -> Result<Split> {
    let ii = cov.select_rows(inputs).select_columns(inputs);
    let oi = cov.select_rows(outputs).select_columns(inputs);
    let oo = cov.select_rows(outputs).select_columns(outputs);
    let chol = nalgebra::Cholesky::new(ii.clone()).ok_or(LearnError::Degenerate {
        component,
        source: shared::MathError::NotPositiveDefinite,
    })?;
    let dx = DVector::from_column_slice(x_in) - mean_in;
    let a = chol.solve(&dx);
    let inv = chol.inverse();
    let gain = &oi * inv;
    let log_det: f64 = (0..ii.nrows())
        .map(|i| 2.0 * chol.l_dirty()[(i, i)].ln())
        .sum();
    let log_n = log_normal(inputs.len(), log_det, dx.dot(&a));
    let cond = &oo - &gain * oi.transpose();
    Ok(Split {
        log_w: prior.ln() + log_n,
        gain,
        dx,
        cov: (&cond + cond.transpose()) * 0.5,
        a,
    })
}

fn normalise(log_w: &[f64]) -> Vec<f64> {
    let max = log_w.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let e: Vec<f64> = log_w.iter().map(|l| (l - max).exp()).collect();
    let s: f64 = e.iter().sum();
    e.into_iter().map(|v| v / s).collect()
}

fn check_inputs(dim: usize, inputs: &[usize], x_in: &[f64]) -> Result<Vec<usize>> {
    if inputs.is_empty() || inputs.len() != x_in.len() || inputs.iter().any(|&i| i >= dim) {
        return Err(LearnError::InvalidParameter(format!(
            "GMR inputs {inputs:?} with values {x_in:?} for dimension {dim}"
        )));
    }
    let outputs: Vec<usize> = (0..dim).filter(|i| !inputs.contains(i)).collect();
    if outputs.is_empty() {
        return Err(LearnError::InvalidParameter(
            "GMR needs at least one output".into(),
        ));
    }
    if x_in.iter().any(|v| !v.is_finite()) {
        return Err(LearnError::InvalidParameter("non-finite GMR input".into()));
    }
    Ok(outputs)
}

/// GMR in R^n: the conditional mixture of the coordinates not in `inputs` given
/// `x[inputs] = x_in` (seed 000 eq. 13; seed 001 eq. 12–14).
///
/// # Errors
/// [`LearnError::InvalidParameter`] for bad indices, [`LearnError::Degenerate`].
pub fn condition(gmm: &Gmm<Euclidean>, inputs: &[usize], x_in: &[f64]) -> Result<Conditional> {
    let outputs = check_inputs(gmm.manifold().dim, inputs, x_in)?;
    let mut log_w = Vec::with_capacity(gmm.len());
    let mut means = Vec::with_capacity(gmm.len());
    let mut covs = Vec::with_capacity(gmm.len());
    for k in 0..gmm.len() {
        let mu = DVector::from_column_slice(&gmm.means()[k]);
        let s = split(
            gmm.priors()[k],
            &mu.select_rows(inputs),
            &gmm.covariances()[k],
            inputs,
            &outputs,
            x_in,
            k,
        )?;
        means.push(mu.select_rows(&outputs) + &s.gain * &s.dx);
        covs.push(s.cov);
        log_w.push(s.log_w);
    }
    Ok(Conditional {
        weights: normalise(&log_w),
        means,
        covariances: covs,
    })
}

/// The derivative of the GMR mean with respect to a scalar input `x_in` (coordinate
/// `input`): the analytic derivative of seed 001 eq. 13 that gives the virtual mechanism's
/// Jacobian `J_vm(s)` (seed 001 eq. 2):
/// `dx̄/ds = Σ_k [β_k' μ_{k|s} + β_k Σ_OI Σ_II⁻¹]`, `β_k' = β_k (a_k − Σ_l β_l a_l)`,
/// `a_k = −Σ_II⁻¹ (s − μ_I)`.
///
/// # Errors
/// As [`condition`].
pub(crate) fn mean_derivative(
    gmm: &Gmm<Euclidean>,
    input: usize,
    x_in: f64,
) -> Result<DVector<f64>> {
    let inputs = [input];
    let outputs = check_inputs(gmm.manifold().dim, &inputs, &[x_in])?;
    let mut parts = Vec::with_capacity(gmm.len());
    for k in 0..gmm.len() {
        let mu = DVector::from_column_slice(&gmm.means()[k]);
        let s = split(
            gmm.priors()[k],
            &mu.select_rows(&inputs),
            &gmm.covariances()[k],
            &inputs,
            &outputs,
            &[x_in],
            k,
        )?;
        let m = mu.select_rows(&outputs) + &s.gain * &s.dx;
        parts.push((s.log_w, -s.a[0], m, s.gain.column(0).into_owned()));
    }
    let beta = normalise(&parts.iter().map(|p| p.0).collect::<Vec<_>>());
    let abar: f64 = beta.iter().zip(&parts).map(|(b, p)| b * p.1).sum();
    let mut d = DVector::zeros(outputs.len());
    for (b, (_, a, m, g)) in beta.iter().zip(&parts) {
        d += m * (b * (a - abar)) + g * *b;
    }
    Ok(d)
}

/// GMR on R¹×R³×S³ at time `t` (seed 000 eq. 13): the conditional components
/// `(β_k, N(μ_{k|t}, Σ_{k|t}))`, each covariance in the tangent space of its own mean.
///
/// # Errors
/// [`LearnError::InvalidParameter`] for a non-finite `t`, [`LearnError::Degenerate`] and
/// [`LearnError::Math`] for a conditional covariance that is not SPD.
pub fn condition_time(gmm: &Gmm<TimePose>, t: f64) -> Result<Vec<(f64, Gaussian<f64>)>> {
    let inputs = [0usize];
    let outputs = check_inputs(7, &inputs, &[t])?;
    let mut log_w = Vec::with_capacity(gmm.len());
    let mut comps = Vec::with_capacity(gmm.len());
    for k in 0..gmm.len() {
        let m = &gmm.means()[k];
        let s = split(
            gmm.priors()[k],
            &DVector::from_element(1, m[0]),
            &gmm.covariances()[k],
            &inputs,
            &outputs,
            &[t],
            k,
        )?;
        let base = pose_of(&m[1..8]);
        let v = &s.gain * &s.dx;
        let mean = base.exp(&Vector6::from_column_slice(v.as_slice()));
        let cov = Matrix6::from_column_slice(s.cov.as_slice());
        let moved = base.transport_covariance(&mean, &cov);
        comps.push(
            Gaussian::new(mean, moved).map_err(|source| LearnError::Degenerate {
                component: k,
                source,
            })?,
        );
        log_w.push(s.log_w);
    }
    Ok(normalise(&log_w).into_iter().zip(comps).collect())
}

/// GMR on R¹×R³×S³ with the single-Gaussian approximation (seed 000 eq. 13–14):
/// `N(μ_PB, Σ_PB)` at time `t`, by `shared`'s on-manifold moment matching (eq. 9–10).
///
/// # Errors
/// As [`condition_time`], and [`LearnError::Math`] from the moment matching.
pub fn predict_time(gmm: &Gmm<TimePose>, t: f64) -> Result<Gaussian<f64>> {
    let comps = condition_time(gmm, t)?;
    let w: Vec<f64> = comps.iter().map(|c| c.0).collect();
    let g: Vec<Gaussian<f64>> = comps.iter().map(|c| c.1).collect();
    Ok(moment_match(&w, &g, FRECHET)?)
}

/// The firmware's sample of a Gaussian at time `t` (f32; the covariance as the wire's
/// upper triangle, [`pack6`]).
pub fn to_sample(t: f64, g: &Gaussian<f64>) -> TrajectorySample {
    TrajectorySample {
        t: t as f32,
        mean: g.mean().to_array().map(|v| v as f32),
        cov_upper: pack6(g.cov()),
    }
}

/// The trajectory table (seed 000 §V-A): eq. 14 at `samples` equally spaced normalised
/// times `t_d = d/(D−1)`, `d = 0..D`, over the training interval `[0, 1]`.
///
/// # Errors
/// [`LearnError::TableTooLarge`] for more than the firmware's
/// [`TRAJECTORY_CAPACITY`] (64), [`LearnError::TableTooSmall`] for fewer than 2, and those
/// of [`predict_time`].
pub fn trajectory_table(gmm: &Gmm<TimePose>, samples: usize) -> Result<Vec<TrajectorySample>> {
    check_table_size(samples)?;
    (0..samples)
        .map(|d| {
            let t = d as f64 / (samples - 1) as f64;
            predict_time(gmm, t).map(|g| to_sample(t, &g))
        })
        .collect()
}

/// Checks that a table of `samples` can be interpolated and fits the firmware.
///
/// # Errors
/// [`LearnError::TableTooLarge`] above [`TRAJECTORY_CAPACITY`], [`LearnError::TableTooSmall`]
/// below 2.
pub fn check_table_size(samples: usize) -> Result<()> {
    check_samples(samples, TRAJECTORY_CAPACITY)
}

/// Checks that a table of `samples` can be interpolated (at least 2) and fits a firmware
/// table of `capacity` (trajectory or guide).
///
/// # Errors
/// [`LearnError::TableTooLarge`], [`LearnError::TableTooSmall`].
pub fn check_samples(samples: usize, capacity: usize) -> Result<()> {
    if samples > capacity {
        return Err(LearnError::TableTooLarge {
            requested: samples,
            capacity,
        });
    }
    if samples < 2 {
        return Err(LearnError::TableTooSmall(samples));
    }
    Ok(())
}

/// The bytes uploaded to the firmware (`table.bin`): `shared::wire::table::encode_table`,
/// i.e. postcard's encoding of the sample list (a varint count, then per sample `t`, the 7
/// mean and 21 covariance `f32`s, little-endian: 1 + 116·D bytes for D < 128).
///
/// # Errors
/// [`LearnError::TableTooLarge`], [`LearnError::Wire`] (a non-finite value or decreasing
/// times).
pub fn encode(samples: &[TrajectorySample]) -> Result<Vec<u8>> {
    if samples.len() > TRAJECTORY_CAPACITY {
        return Err(LearnError::TableTooLarge {
            requested: samples.len(),
            capacity: TRAJECTORY_CAPACITY,
        });
    }
    let mut buf = vec![0u8; shared::wire::table::TRAJECTORY_TABLE_MAX_LEN];
    let n = shared::wire::table::encode_table(samples, &mut buf).map_err(LearnError::Wire)?;
    buf.truncate(n);
    Ok(buf)
}

/// Decodes `table.bin` (inverse of [`encode`]), with the firmware's capacity.
///
/// # Errors
/// [`LearnError::Wire`].
pub fn decode(bytes: &[u8]) -> Result<Vec<TrajectorySample>> {
    let mut t: shared::wire::table::TrajectoryTable = heapless::Vec::new();
    shared::wire::table::decode_table(bytes, &mut t).map_err(LearnError::Wire)?;
    Ok(t.to_vec())
}

/// The mean pose of a table sample.
///
/// # Errors
/// [`LearnError::Math`] for a non-unit quaternion.
pub fn sample_pose(s: &TrajectorySample) -> Result<Pose<f64>> {
    Ok(Pose::from_array(s.mean.map(f64::from))?)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn two_component() -> Gmm<Euclidean> {
        let c0 =
            DMatrix::from_row_slice(3, 3, &[0.04, 0.01, -0.02, 0.01, 0.5, 0.1, -0.02, 0.1, 0.3]);
        let c1 =
            DMatrix::from_row_slice(3, 3, &[0.02, -0.01, 0.0, -0.01, 0.2, 0.05, 0.0, 0.05, 0.4]);
        Gmm::new(
            Euclidean { dim: 3 },
            vec![0.4, 0.6],
            vec![vec![0.2, 1.0, -1.0], vec![0.7, -0.5, 2.0]],
            vec![c0, c1],
        )
        .unwrap()
    }

    #[test]
    fn mean_derivative_matches_finite_differences() {
        let g = two_component();
        for &s in &[0.1, 0.35, 0.5, 0.8] {
            let d = mean_derivative(&g, 0, s).unwrap();
            let h = 1e-6;
            let up = condition(&g, &[0], &[s + h]).unwrap().mean();
            let dn = condition(&g, &[0], &[s - h]).unwrap().mean();
            let fd = (up - dn) / (2.0 * h);
            assert!((&d - &fd).norm() < 1e-6 * (1.0 + fd.norm()), "{d} vs {fd}");
        }
    }

    #[test]
    fn single_component_gmr_is_the_gaussian_conditional() {
        let g = two_component();
        let one = Gmm::new(
            Euclidean { dim: 3 },
            vec![1.0],
            vec![g.means()[0].clone()],
            vec![g.covariances()[0].clone()],
        )
        .unwrap();
        let c = condition(&one, &[0], &[0.3]).unwrap();
        let (mu, sigma) = c.moment_matched();
        assert_eq!(c.covariance_eq17(), sigma);
        // μ_O + Σ_OI/Σ_II (x − μ_I) by hand.
        let s = &g.covariances()[0];
        let want1 = 1.0 + s[(1, 0)] / s[(0, 0)] * 0.1;
        assert!((mu[0] - want1).abs() < 1e-12);
        assert!((sigma[(0, 0)] - (s[(1, 1)] - s[(1, 0)] * s[(1, 0)] / s[(0, 0)])).abs() < 1e-12);
    }

    #[test]
    fn table_sizes() {
        assert!(matches!(
            check_table_size(65),
            Err(LearnError::TableTooLarge { .. })
        ));
        assert!(matches!(
            check_table_size(0),
            Err(LearnError::TableTooSmall(0))
        ));
        assert!(check_table_size(64).is_ok() && check_table_size(2).is_ok());
    }
}
