//! Incremental EM (seed 001 §6.1, eq. 30–35, after Calinon 2007): refine a guide from its
//! stored parameters `θ⁰ = {π⁰, μ⁰, Σ⁰, M}` and one new demonstration `ζ̃` only — the old
//! data is never needed (the library stores parameters, not demonstrations).
//!
//! Iteration `t` (starting from `θ̃⁰ = θ⁰`, `Ẽ_k⁰ = π_k⁰ M`):
//! - E-step (eq. 30–31): the responsibilities `p̃_{k,m}` of the new samples under `θ̃ᵗ` and
//!   `Ẽ_k = Σ_m p̃_{k,m}`. Eq. 30 as printed omits the normalisation by `Σ_l π_l N_l`; it is
//!   the posterior `p(k | ζ̃_m)` of Calinon's incremental EM (and of eq. 24–25, whose
//!   `E_k` must sum to `M` for eq. 26 to give priors summing to 1), so it is normalised here.
//! - M-step: `π̃_k = (Ẽ_k⁰ + Ẽ_k)/(M + M̃)` (eq. 32), `μ̃_k = (Ẽ_k⁰ μ_k⁰ + Σ p̃ ζ̃)/(Ẽ_k⁰ +
//!   Ẽ_k)` (eq. 33), `Σ̃_k = [Ẽ_k⁰ (Σ_k⁰ + (μ_k⁰ − μ̃_k)(μ_k⁰ − μ̃_k)ᵀ) + Σ p̃ (ζ̃ − μ̃_k)(ζ̃ −
//!   μ̃_k)ᵀ]/(Ẽ_k⁰ + Ẽ_k)` (eq. 34–35).
//! - Stop (eq. 29) when `|L^{t+1}/L^t − 1| < C`, with `L` the mean log-likelihood (eq. 11)
//!   of the new data, the only data there is. (Eq. 29 is printed without the absolute value;
//!   the mean log-likelihood of positions in metres is usually positive, but a ratio test
//!   on a possibly negative `L` needs the magnitude, as the batch EM uses.)
//!
//! ## Regularisation
//! `Σ_k⁰` already carries the batch fit's `reg_covar`. Adding it again to the whole of eq. 34
//! at every refinement would thicken a guide by `reg` per refinement; instead the floor is
//! added with the new data's share only, `reg · Ẽ_k/(Ẽ_k⁰ + Ẽ_k)`, so that the refined
//! covariance holds it exactly once, as a batch fit on all the data would.

use nalgebra::{DMatrix, DVector};

use super::gmr4::{GuideOptions, R4, check_guide, check_points};
use crate::learning::em::{EStep, EmReport, Gmm, iterate};
use crate::learning::error::{LearnError, Result};
use crate::learning::manifold::Euclidean;

/// What an incremental refinement did: the EM report of [`iterate`], whose log-likelihood
/// history is that of the new data (eq. 11) under `θ̃⁰, θ̃¹, …`, the last one of the
/// returned model, and whose iterations are `T̃`.
pub type IncrementalReport = EmReport;

/// Refines `gmm`, fitted on `samples` (`M`) points, with `new` (rows `[x, y, z, s]`, `M̃`
/// of them) by eq. 30–35 (module doc). Returns the refined model and `M + M̃`.
///
/// # Errors
/// [`LearnError::DimensionMismatch`] / [`LearnError::InvalidParameter`] for bad points, a
/// non-guide, `samples == 0` or a negative `C`; [`LearnError::Degenerate`] when a refined
/// covariance is not SPD.
pub fn refine(
    gmm: &Gmm<Euclidean>,
    samples: u64,
    new: &[f64],
    opts: &GuideOptions,
) -> Result<(Gmm<Euclidean>, u64, IncrementalReport)> {
    check_guide(gmm)?;
    check_points(new)?;
    if samples == 0 {
        return Err(LearnError::InvalidParameter(
            "a guide fitted on 0 samples cannot be refined".into(),
        ));
    }
    if opts.stop.is_nan() || opts.stop < 0.0 || opts.reg_covar.is_nan() || opts.reg_covar < 0.0 {
        return Err(LearnError::InvalidParameter(
            "C and reg_covar must be ≥ 0".into(),
        ));
    }
    let m_old = samples as f64;
    let m_new = (new.len() / R4.dim) as f64;
    let total = m_old + m_new;
    let k = gmm.len();
    let d = R4.dim;
    let e0: Vec<f64> = gmm.priors().iter().map(|p| p * m_old).collect();
    let mu0: Vec<DVector<f64>> = gmm
        .means()
        .iter()
        .map(|m| DVector::from_column_slice(m))
        .collect();
    let sigma0 = gmm.covariances();

    // Eq. 30–31 (and eq. 11 for the stop test) are the E-step of [`iterate`]: statistics
    // about the current means, `first = Σ p̃ (ζ̃ − μ̃ᵗ)`, `second = Σ p̃ (ζ̃ − μ̃ᵗ)(ζ̃ − μ̃ᵗ)ᵀ`;
    // eq. 29 is its stop test, |L^{t+1}/L^t − 1| < C written without the division.
    let m_step = |current: &Gmm<Euclidean>, e: &EStep| {
        let mut priors = Vec::with_capacity(k);
        let mut means = Vec::with_capacity(k);
        let mut covs = Vec::with_capacity(k);
        for (j, st) in e.stats.iter().enumerate() {
            let mu_t = DVector::from_column_slice(&current.means()[j]);
            let en = st.weight;
            let denom = e0[j] + en;
            // Eq. 32.
            priors.push(denom / total);
            if denom <= 10.0 * f64::EPSILON {
                // Neither old nor new data: keep the component as it is.
                means.push(current.means()[j].clone());
                covs.push(current.covariances()[j].clone());
                continue;
            }
            // Eq. 33: Σ p̃ ζ̃ = first + Ẽ μ̃ᵗ.
            let sum_x = &st.first + &mu_t * en;
            let mu = (&mu0[j] * e0[j] + sum_x) / denom;
            // Eq. 35's scatter about μ̃^{t+1}: with δ = μ̃ᵗ − μ̃^{t+1},
            // Σ p̃ (u + δ)(u + δ)ᵀ = second + first δᵀ + δ firstᵀ + Ẽ δ δᵀ.
            let delta = &mu_t - &mu;
            let scatter = &st.second
                + &st.first * delta.transpose()
                + &delta * st.first.transpose()
                + &delta * delta.transpose() * en;
            // Eq. 34.
            let d0 = &mu0[j] - &mu;
            let old = (&sigma0[j] + &d0 * d0.transpose()) * e0[j];
            let mut cov: DMatrix<f64> = (old + scatter) / denom;
            cov = (&cov + cov.transpose()) * 0.5;
            let reg = opts.reg_covar * en / denom;
            for i in 0..d {
                cov[(i, i)] += reg;
            }
            means.push(mu.as_slice().to_vec());
            covs.push(cov);
        }
        let sum: f64 = priors.iter().sum();
        for p in &mut priors {
            *p /= sum;
        }
        Gmm::new(R4, priors, means, covs)
    };
    let (refined, report) = iterate(
        gmm.clone(),
        new,
        opts.stop,
        opts.max_iter,
        |_, _| {},
        m_step,
    )?;
    Ok((refined, samples + new.len() as u64 / R4.dim as u64, report))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::learning::guides::gmr4::fit_guide;

    fn line(n: usize, off: f64) -> Vec<f64> {
        (0..n)
            .flat_map(|i| {
                let s = i as f64 / (n - 1) as f64;
                // Full-rank scatter (a pure line would make Σ singular at reg 0).
                let i = i as f64;
                [
                    s + off + 0.01 * (7.0 * i).sin(),
                    0.5 * s + 0.01 * (11.0 * i).cos(),
                    off + 0.01 * (13.0 * i + 1.0).sin(),
                    s,
                ]
            })
            .collect()
    }

    #[test]
    fn one_component_refinement_is_the_pooled_moments() {
        // K = 1: responsibilities are 1, so eq. 32–35 must give exactly the mean and
        // covariance of old ∪ new data (closed form), whatever the iteration count.
        let opts = GuideOptions {
            components: 1,
            reg_covar: 0.0,
            stop: 0.0,
            max_iter: 3,
        };
        let a = line(50, 0.0);
        let b = line(30, 0.02);
        let (g, _) = fit_guide(&a, &opts).unwrap();
        let (r, m, rep) = refine(&g, 50, &b, &opts).unwrap();
        assert_eq!(m, 80);
        assert_eq!(rep.iterations, 3);
        let all: Vec<f64> = a.iter().chain(&b).copied().collect();
        let n = 80.0;
        let mut mean = DVector::zeros(4);
        for x in all.chunks_exact(4) {
            mean += DVector::from_column_slice(x);
        }
        mean /= n;
        let mut cov = DMatrix::zeros(4, 4);
        for x in all.chunks_exact(4) {
            let u = DVector::from_column_slice(x) - &mean;
            cov += &u * u.transpose();
        }
        cov /= n;
        let got_mu = DVector::from_column_slice(&r.means()[0]);
        assert!((got_mu - mean).norm() < 1e-12);
        assert!((&r.covariances()[0] - cov).norm() < 1e-12);
        assert!((r.priors()[0] - 1.0).abs() < 1e-15);
    }

    #[test]
    fn regularisation_is_held_once() {
        // K = 1 with reg: the refined covariance is the pooled one plus reg, not plus 2 reg.
        let reg = 1e-3;
        let opts = GuideOptions {
            components: 1,
            reg_covar: reg,
            stop: 0.0,
            max_iter: 2,
        };
        let a = line(40, 0.0);
        let (g, _) = fit_guide(&a, &opts).unwrap();
        let (r, _, _) = refine(&g, 40, &a, &opts).unwrap();
        // Refining with the same data again leaves the moments unchanged.
        assert!((&r.covariances()[0] - &g.covariances()[0]).norm() < 1e-12);
    }

    #[test]
    fn bad_arguments_are_refused() {
        let opts = GuideOptions::default();
        let (g, _) = fit_guide(&line(200, 0.0), &opts).unwrap();
        assert!(matches!(
            refine(&g, 0, &line(10, 0.0), &opts),
            Err(LearnError::InvalidParameter(_))
        ));
        assert!(matches!(
            refine(&g, 200, &[0.0; 5], &opts),
            Err(LearnError::DimensionMismatch { .. })
        ));
        let neg = GuideOptions {
            stop: -1.0,
            ..GuideOptions::default()
        };
        assert!(matches!(
            refine(&g, 200, &line(10, 0.0), &neg),
            Err(LearnError::InvalidParameter(_))
        ));
    }
}
