//! The E-step and the densities: the pruned single pass of the module doc over fixed chunks,
//! the exact responsibilities, and the one normalised Gaussian log-density of the EM and
//! GMR ([`log_normal`]).

use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

use super::{CHUNK, ComponentStats, EStep, Gmm, PRUNE_NATS, check_ragged, cholesky};
use crate::learning::error::{LearnError, Result};
use crate::learning::manifold::Manifold;

/// `ln N(x; μ, Σ)` from `ln|Σ|` and `d²` (seed 001 eq. 10): the contract's one definition.
pub(crate) use shared::gaussian::log_normal;

/// A component prepared for density evaluation.
struct Prepared {
    mean: Vec<f64>,
    /// Row-major lower Cholesky factor of Σ.
    chol: Vec<f64>,
    inv_diag: Vec<f64>,
    /// `ln π − ½(D ln 2π + ln|Σ|)`.
    c: f64,
    /// `½ / Σ₀₀`.
    half_inv_s00: f64,
}

impl<M: Manifold> Gmm<M> {
    fn prepare(&self) -> Result<Vec<Prepared>> {
        let d = self.manifold.dim();
        (0..self.len())
            .map(|k| {
                let c = &self.covariances[k];
                let l = cholesky(c).map_err(|source| LearnError::Degenerate {
                    component: k,
                    source,
                })?;
                let mut chol = vec![0.0; d * d];
                let mut inv_diag = vec![0.0; d];
                let mut log_det = 0.0;
                for i in 0..d {
                    for j in 0..=i {
                        chol[i * d + j] = l[(i, j)];
                    }
                    inv_diag[i] = 1.0 / l[(i, i)];
                    log_det += 2.0 * l[(i, i)].ln();
                }
                Ok(Prepared {
                    mean: self.means[k].clone(),
                    chol,
                    inv_diag,
                    c: self.priors[k].ln() + log_normal(d, log_det, 0.0),
                    half_inv_s00: 0.5 / c[(0, 0)],
                })
            })
            .collect()
    }

    /// The E-step (seed 001 eq. 24–25, 11) on `points` (row-major, `ambient_dim` each):
    /// mean log-likelihood and per-component sufficient statistics.
    ///
    /// # Errors
    /// [`LearnError::DimensionMismatch`] for a ragged `points`, [`LearnError::Degenerate`].
    pub fn e_step(&self, points: &[f64]) -> Result<EStep> {
        let (ll, acc) = self.pass(points, true)?;
        let n = points.len() / self.manifold.ambient_dim();
        let d = self.manifold.dim();
        let stats = (0..self.len())
            .map(|k| unpack(&acc[k * stride(d)..(k + 1) * stride(d)], d))
            .collect();
        Ok(EStep {
            log_likelihood: ll / n as f64,
            samples: n,
            stats,
        })
    }

    /// Mean log-likelihood of `points` under the mixture (seed 001 eq. 11).
    ///
    /// # Errors
    /// As [`Gmm::e_step`].
    pub fn log_likelihood(&self, points: &[f64]) -> Result<f64> {
        let n = points.len() / self.manifold.ambient_dim().max(1);
        Ok(self.pass(points, false)?.0 / n.max(1) as f64)
    }

    /// Log-density `ln p(x) = ln Σ_k π_k N(x; μ_k, Σ_k)` of one point (seed 001 eq. 8–10).
    ///
    /// # Errors
    /// As [`Gmm::e_step`].
    pub fn log_density(&self, x: &[f64]) -> Result<f64> {
        self.pass(x, false).map(|r| r.0)
    }

    /// Responsibilities `γ_{m,k}` (row-major `N × K`, seed 001 eq. 24 normalised), exact
    /// (no pruning: every component is evaluated).
    ///
    /// # Errors
    /// As [`Gmm::e_step`].
    pub fn responsibilities(&self, points: &[f64]) -> Result<Vec<f64>> {
        let prep = self.prepare()?;
        let (amb, d, k) = (self.manifold.ambient_dim(), self.manifold.dim(), self.len());
        check_ragged(points, amb)?;
        let mut out = Vec::with_capacity(points.len() / amb * k);
        let (mut u, mut y, mut l) = (vec![0.0; d], vec![0.0; d], vec![0.0; k]);
        for x in points.chunks_exact(amb) {
            for (j, p) in prep.iter().enumerate() {
                l[j] = log_component(&self.manifold, p, x, &mut u, &mut y);
            }
            let max = l.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let s: f64 = l.iter().map(|v| (v - max).exp()).sum();
            let lse = max + s.ln();
            out.extend(l.iter().map(|v| (v - lse).exp()));
        }
        Ok(out)
    }

    /// One pass: total log-likelihood and (if `stats`) the packed accumulators.
    fn pass(&self, points: &[f64], stats: bool) -> Result<(f64, Vec<f64>)> {
        let amb = self.manifold.ambient_dim();
        check_ragged(points, amb)?;
        let prep = self.prepare()?;
        let (d, k) = (self.manifold.dim(), self.len());
        let m = &self.manifold;
        let parts: Vec<(f64, Vec<f64>)> = points
            .par_chunks(CHUNK * amb)
            .map(|chunk| e_chunk(m, &prep, chunk, d, stats))
            .collect();
        let mut acc = vec![0.0; if stats { k * stride(d) } else { 0 }];
        let mut ll = 0.0;
        for (l, a) in parts {
            ll += l;
            for (x, y) in acc.iter_mut().zip(&a) {
                *x += y;
            }
        }
        Ok((ll, acc))
    }
}

fn stride(d: usize) -> usize {
    1 + d + d * (d + 1) / 2
}

fn unpack(a: &[f64], d: usize) -> ComponentStats {
    let first = DVector::from_column_slice(&a[1..1 + d]);
    let mut second = DMatrix::zeros(d, d);
    let mut idx = 1 + d;
    for i in 0..d {
        for j in i..d {
            second[(i, j)] = a[idx];
            second[(j, i)] = a[idx];
            idx += 1;
        }
    }
    ComponentStats {
        weight: a[0],
        first,
        second,
    }
}

/// `ln π_k N(x)` of one prepared component; leaves `log_μ(x)` in `u`.
#[inline(always)]
fn log_component<M: Manifold>(m: &M, p: &Prepared, x: &[f64], u: &mut [f64], y: &mut [f64]) -> f64 {
    m.log(&p.mean, x, u);
    p.c - 0.5 * substitute(p, u, y, 0, u.len(), 0.0)
}

/// Rows `from..to` of the forward substitution `L y = u`, adding `y_i²` to `d2`.
#[inline(always)]
fn substitute(p: &Prepared, u: &[f64], y: &mut [f64], from: usize, to: usize, mut d2: f64) -> f64 {
    let d = u.len();
    for i in from..to {
        let row = &p.chol[i * d..i * d + i];
        let mut s = u[i];
        for (l, yj) in row.iter().zip(&y[..i]) {
            s -= l * yj;
        }
        let yi = s * p.inv_diag[i];
        y[i] = yi;
        d2 += yi * yi;
    }
    d2
}

/// As [`log_component`], but gives up (`None`) as soon as the partial Mahalanobis distance
/// of the flat prefix puts the density below `floor` (exact pruning, module doc).
#[inline(always)]
fn log_component_above<M: Manifold>(
    m: &M,
    p: &Prepared,
    x: &[f64],
    u: &mut [f64],
    y: &mut [f64],
    floor: f64,
) -> Option<f64> {
    let d = u.len();
    let f = m.flat_prefix().min(d);
    if f == 0 {
        let v = log_component(m, p, x, u, y);
        return (v >= floor).then_some(v);
    }
    for i in 0..f {
        u[i] = x[i] - p.mean[i];
    }
    // The first coordinate alone, then the whole flat prefix, then the curved rest.
    let mut d2 = substitute(p, u, y, 0, 1, 0.0);
    if p.c - 0.5 * d2 < floor {
        return None;
    }
    d2 = substitute(p, u, y, 1, f, d2);
    if f < d {
        if p.c - 0.5 * d2 < floor {
            return None;
        }
        m.log_tail(&p.mean, x, &mut u[f..]);
        d2 = substitute(p, u, y, f, d, d2);
    }
    let v = p.c - 0.5 * d2;
    (v >= floor).then_some(v)
}

/// E-step over one chunk: log-likelihood sum and (optionally) packed accumulators.
fn e_chunk<M: Manifold>(
    m: &M,
    prep: &[Prepared],
    chunk: &[f64],
    d: usize,
    stats: bool,
) -> (f64, Vec<f64>) {
    // Compile-time tangent dimensions for the common cases (the guides' [x, y, z, s] and
    // R¹×R³×S³): the inner loops unroll; any other width takes the run-time path.
    match d {
        2 => e_chunk_d::<M, 2>(m, prep, chunk, 2, stats),
        3 => e_chunk_d::<M, 3>(m, prep, chunk, 3, stats),
        4 => e_chunk_d::<M, 4>(m, prep, chunk, 4, stats),
        7 => e_chunk_d::<M, 7>(m, prep, chunk, 7, stats),
        _ => e_chunk_d::<M, 0>(m, prep, chunk, d, stats),
    }
}

/// [`e_chunk`] with the tangent dimension `D` fixed at compile time (`D = 0`: `d_rt`).
#[inline(always)]
fn e_chunk_d<M: Manifold, const D: usize>(
    m: &M,
    prep: &[Prepared],
    chunk: &[f64],
    d_rt: usize,
    stats: bool,
) -> (f64, Vec<f64>) {
    let d = if D == 0 { d_rt } else { D };
    let amb = m.ambient_dim();
    let k = prep.len();
    let st = stride(d);
    let mut acc = vec![0.0; if stats { k * st } else { 0 }];
    let mut us = vec![0.0; k * d];
    let mut y = vec![0.0; d];
    let mut l = vec![f64::NEG_INFINITY; k];
    let mut e = vec![0.0; k];
    // Without a flat first coordinate no bound is known: +∞ never prunes.
    let mut bound = vec![f64::INFINITY; k];
    let mut ll = 0.0;
    for x in chunk.chunks_exact(amb) {
        // Visit the component with the best first-coordinate bound first (module doc).
        let mut best_k = 0;
        if m.flat_prefix() > 0 {
            let mut top = f64::NEG_INFINITY;
            for (j, (p, b)) in prep.iter().zip(bound.iter_mut()).enumerate() {
                let u0 = x[0] - p.mean[0];
                *b = p.c - p.half_inv_s00 * u0 * u0;
                if *b > top {
                    top = *b;
                    best_k = j;
                }
            }
        }
        let mut best = log_component(m, &prep[best_k], x, &mut us[best_k * d..][..d], &mut y);
        l[best_k] = best;
        for j in 0..k {
            if j == best_k {
                continue;
            }
            // The first-coordinate bound alone already rules most components out.
            if bound[j] < best - PRUNE_NATS {
                l[j] = f64::NEG_INFINITY;
                continue;
            }
            let u = &mut us[j * d..][..d];
            match log_component_above(m, &prep[j], x, u, &mut y, best - PRUNE_NATS) {
                Some(v) => {
                    l[j] = v;
                    best = best.max(v);
                }
                None => l[j] = f64::NEG_INFINITY,
            }
        }
        // Log-sum-exp; γ_j = e^{l_j − best} / Σ e^{l − best}.
        let mut s = 0.0;
        for (ej, &v) in e.iter_mut().zip(&l) {
            *ej = if v > f64::NEG_INFINITY {
                (v - best).exp()
            } else {
                0.0
            };
            s += *ej;
        }
        ll += best + s.ln();
        if !stats {
            continue;
        }
        let inv_s = 1.0 / s;
        for j in 0..k {
            let g = e[j] * inv_s;
            if g == 0.0 {
                continue;
            }
            let a = &mut acc[j * st..(j + 1) * st];
            let u = &us[j * d..(j + 1) * d];
            a[0] += g;
            let (first, second) = a[1..].split_at_mut(d);
            for (f, ui) in first.iter_mut().zip(u) {
                *f += g * ui;
            }
            let mut idx = 0;
            for i in 0..d {
                let gu = g * u[i];
                for &uj in &u[i..] {
                    second[idx] += gu * uj;
                    idx += 1;
                }
            }
        }
    }
    (ll, acc)
}
