//! The phase of a new demonstration as seen by an existing guide (seed 001 §7: "the phase s
//! for each time step was computed with dynamic time warping and the mapping
//! s(t) = (t − t₁)/(t_M − t₁)").
//!
//! A demonstration's own normalised time is a fine phase for the guide it creates, but not
//! for scoring or refining an existing guide: the same path walked with another time law
//! (slower start, a hesitation, a faster end) sits at other `[x, y, z, s]`, and eq. 36 then
//! sees another path. So the new positions `p_0 … p_{M−1}` are DTW-aligned to the guide's
//! GMR mean path `f(s_i)`, sampled on `G = M` phases `s_i = i/(G−1)` (the `symmetric1` DTW
//! of [`crate::learning::dtw`], squared position distance, Sakoe–Chiba band
//! [`DEFAULT_BAND`]). From the warping path come two data sets:
//! - **matched** (for the likelihood, eq. 36): one row `[p_j, s_i]` per path cell `(i, j)`.
//!   Every demonstration sample and every guide phase appear at least once, so neither the
//!   part of a demonstration that runs past the guide's end nor the part of a guide the
//!   demonstration never reaches is averaged away: both pair far-apart points and keep the
//!   likelihood low (a shorter or longer path is not the same path).
//! - **resampled** (for the incremental EM, eq. 30–35): one row per guide phase, the mean of
//!   the demonstration samples matched to it — the construction of the batch alignment
//!   [`super::gmr4::align`] with the guide's mean path as the reference, `M` rows, so the
//!   refinement sees the data a batch fit on DTW-aligned demonstrations would.
//!
//! The band: the guide's phase is its first demonstration's time law, the new one has its
//! own; warps between `s^0.7` and `s^1.4` on both sides put corresponding samples up to 0.25
//! apart in normalised time, a pause adds its length. `w = 0.4` covers that with margin and
//! still rules out warps that would have to skip most of either sequence; it keeps
//! `1 − (1 − w)² = 64 %` of the `M²` cells.

use nalgebra::Vector3;

use super::gmr4::{PHASE, WIDTH, Warp, check_guide, warp_onto};
use crate::learning::em::Gmm;
use crate::learning::error::{LearnError, Result};
use crate::learning::manifold::Euclidean;

/// Sakoe–Chiba band half-width (normalised indices) of the phase DTW (module doc).
pub const DEFAULT_BAND: f64 = 0.4;

/// A demonstration at a guide's phase (module doc).
#[derive(Debug, Clone, PartialEq)]
pub struct GuidePhase {
    /// Rows `[x, y, z, s]`, one per cell of the warping path: the data eq. 36 scores.
    pub matched: Vec<f64>,
    /// Rows `[x, y, z, s]`, one per guide phase `s_i` (as many as the demonstration has
    /// samples): the data the incremental EM refines with.
    pub resampled: Vec<f64>,
    /// Root-mean-square distance between the matched samples and `f(s_i)`, m.
    pub rms_distance: f64,
}

/// The positions `[x, y, z]` of rows `[x, y, z, s]`.
pub(crate) fn positions(points: &[f64]) -> Vec<[f64; 3]> {
    points
        .chunks_exact(WIDTH)
        .map(|r| [r[0], r[1], r[2]])
        .collect()
}

/// `f(s_i)` (eq. 13–15) on `n` evenly spaced phases `s_i = i/(n−1)`. The scalar input makes
/// the conditioning closed-form, so each component's gain and normaliser are computed once
/// instead of per phase as in [`crate::learning::gmr::condition`] (equal to it to round-off,
/// unit test).
///
/// # Errors
/// [`LearnError::DimensionMismatch`] for a non-guide, [`LearnError::Degenerate`] for a
/// component whose phase variance is not positive and finite.
pub fn mean_path(gmm: &Gmm<Euclidean>, n: usize) -> Result<Vec<[f64; 3]>> {
    check_guide(gmm)?;
    struct Comp {
        log_c: f64,
        mu_s: f64,
        var_s: f64,
        mu_x: Vector3<f64>,
        gain: Vector3<f64>,
    }
    let mut comps = Vec::with_capacity(gmm.len());
    for k in 0..gmm.len() {
        let mu = &gmm.means()[k];
        let c = &gmm.covariances()[k];
        let var_s = c[(PHASE, PHASE)];
        if !(var_s > 0.0 && var_s.is_finite()) {
            return Err(LearnError::Degenerate {
                component: k,
                source: shared::MathError::NotPositiveDefinite,
            });
        }
        comps.push(Comp {
            log_c: gmm.priors()[k].ln() - 0.5 * (std::f64::consts::TAU * var_s).ln(),
            mu_s: mu[PHASE],
            var_s,
            mu_x: Vector3::new(mu[0], mu[1], mu[2]),
            gain: Vector3::new(c[(0, PHASE)], c[(1, PHASE)], c[(2, PHASE)]) / var_s,
        });
    }
    let mut log_w = vec![0.0; comps.len()];
    Ok((0..n)
        .map(|i| {
            let s = if n > 1 {
                i as f64 / (n - 1) as f64
            } else {
                0.0
            };
            for (w, c) in log_w.iter_mut().zip(&comps) {
                *w = c.log_c - 0.5 * (s - c.mu_s).powi(2) / c.var_s;
            }
            // β_k of eq. 14 by log-sum-exp (far components underflow otherwise).
            let top = log_w.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let mut sum = 0.0;
            let mut f = Vector3::zeros();
            for (w, c) in log_w.iter().zip(&comps) {
                let b = (w - top).exp();
                sum += b;
                f += (c.mu_x + c.gain * (s - c.mu_s)) * b;
            }
            let f = f / sum;
            [f.x, f.y, f.z]
        })
        .collect())
}

/// `positions` at the phase of `gmm` (module doc), with the Sakoe–Chiba band `band`.
///
/// # Errors
/// [`LearnError::NoData`] for no positions, those of [`mean_path`], and
/// [`LearnError::InvalidParameter`] when the band leaves no warping path (or a position is
/// not finite).
pub fn align_to_guide(
    gmm: &Gmm<Euclidean>,
    positions: &[[f64; 3]],
    band: f64,
) -> Result<GuidePhase> {
    if positions.is_empty() {
        return Err(LearnError::NoData {
            path: "<demonstration>".into(),
        });
    }
    let grid = mean_path(gmm, positions.len())?;
    let Warp { rows, path, cost } = warp_onto(&grid, positions, Some(band))?;
    let n = grid.len();
    let mut matched = Vec::with_capacity(path.len() * WIDTH);
    for &(i, j) in &path {
        matched.extend_from_slice(&positions[j]);
        matched.push(if n > 1 {
            i as f64 / (n - 1) as f64
        } else {
            0.0
        });
    }
    Ok(GuidePhase {
        matched,
        resampled: rows,
        rms_distance: (cost / path.len() as f64).sqrt(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::learning::guides::gmr4::{GuideOptions, fit_guide, mean};

    fn arc(n: usize, warp: impl Fn(f64) -> f64) -> Vec<f64> {
        (0..n)
            .flat_map(|i| {
                let t = i as f64 / (n - 1) as f64;
                let u = warp(t);
                let k = i as f64;
                [
                    0.4 * (1.5 * u).cos() + 0.002 * (7.0 * k).sin(),
                    0.4 * (1.5 * u).sin() + 0.002 * (11.0 * k).cos(),
                    0.1 + 0.1 * u,
                    t,
                ]
            })
            .collect()
    }

    #[test]
    fn mean_path_is_the_gmr_mean() {
        let (g, _) = fit_guide(&arc(400, |t| t), &GuideOptions::default()).unwrap();
        let p = mean_path(&g, 41).unwrap();
        for (i, q) in p.iter().enumerate() {
            let m = mean(&g, i as f64 / 40.0).unwrap();
            assert!((m - Vector3::from(*q)).norm() < 1e-12, "{i}: {m} vs {q:?}");
        }
    }

    #[test]
    fn alignment_gives_a_warped_demo_the_guide_phase() {
        // Guide on an evenly timed arc; a new arc with a slow start (t^1.4). At its own time
        // the new samples lag the guide by up to ~5 cm; at the guide's phase they sit on it.
        let (g, _) = fit_guide(&arc(400, |t| t), &GuideOptions::default()).unwrap();
        let warped = arc(400, |t| t.powf(1.4));
        let own_gap = warped
            .chunks_exact(4)
            .map(|r| (mean(&g, r[3]).unwrap() - Vector3::new(r[0], r[1], r[2])).norm())
            .fold(0.0, f64::max);
        let ph = align_to_guide(&g, &positions(&warped), DEFAULT_BAND).unwrap();
        assert_eq!(ph.resampled.len(), warped.len());
        assert!(ph.matched.len() >= warped.len());
        let gap = |rows: &[f64]| {
            rows.chunks_exact(4)
                .map(|r| (mean(&g, r[3]).unwrap() - Vector3::new(r[0], r[1], r[2])).norm())
                .fold(0.0, f64::max)
        };
        assert!(own_gap > 0.04, "{own_gap}");
        assert!(gap(&ph.matched) < 0.01, "{}", gap(&ph.matched));
        assert!(gap(&ph.resampled) < 0.01, "{}", gap(&ph.resampled));
        assert!(ph.rms_distance < 0.005, "{}", ph.rms_distance);
        assert!(g.log_likelihood(&ph.matched).unwrap() > g.log_likelihood(&warped).unwrap());
    }

    #[test]
    fn bad_input_is_a_typed_error() {
        let (g, _) = fit_guide(&arc(200, |t| t), &GuideOptions::default()).unwrap();
        assert!(matches!(
            align_to_guide(&g, &[], DEFAULT_BAND),
            Err(LearnError::NoData { .. })
        ));
        assert!(matches!(
            align_to_guide(&g, &[[0.0; 3]; 10], -1.0),
            Err(LearnError::InvalidParameter(_))
        ));
        assert!(matches!(
            align_to_guide(&g, &[[f64::NAN, 0.0, 0.0]; 10], DEFAULT_BAND),
            Err(LearnError::InvalidParameter(_))
        ));
    }
}
