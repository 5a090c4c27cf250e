//! The starting mixture of the EM: k-means++ and Lloyd iterations with the manifold
//! distance, equal-width time bins, and the mixture of hard labels.

use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::{CHUNK, Gmm, check_ragged, sandwich};
use crate::learning::error::{LearnError, Result};
use crate::learning::manifold::Manifold;

/// Squared manifold distance `|log_c(x)|²`.
fn dist2<M: Manifold>(m: &M, c: &[f64], x: &[f64], u: &mut [f64]) -> f64 {
    m.log(c, x, u);
    u.iter().map(|v| v * v).sum()
}

/// Index of the nearest centre of every point (ties: lowest index).
pub(super) fn nearest<M: Manifold>(m: &M, points: &[f64], centres: &[Vec<f64>]) -> Vec<usize> {
    let amb = m.ambient_dim();
    points
        .par_chunks(CHUNK * amb)
        .flat_map_iter(|chunk| {
            let mut u = vec![0.0; m.dim()];
            chunk
                .chunks_exact(amb)
                .map(|x| {
                    let mut best = (0, f64::INFINITY);
                    for (j, c) in centres.iter().enumerate() {
                        let d = dist2(m, c, x, &mut u);
                        if d < best.1 {
                            best = (j, d);
                        }
                    }
                    best.0
                })
                .collect::<Vec<_>>()
        })
        .collect()
}

/// The (unweighted) Fréchet mean of the points `idx` (seed 000 eq. 5), started at `init`.
/// One step is exact on a flat manifold; otherwise it iterates until the step is below
/// 1e-12 (at most 100 steps).
pub(crate) fn frechet_mean<M: Manifold>(
    m: &M,
    points: &[f64],
    idx: &[usize],
    init: &[f64],
) -> Vec<f64> {
    let amb = m.ambient_dim();
    let d = m.dim();
    let mut mu = init.to_vec();
    let mut u = vec![0.0; d];
    let mut next = vec![0.0; amb];
    for _ in 0..100 {
        let mut delta = vec![0.0; d];
        for &i in idx {
            m.log(&mu, &points[i * amb..(i + 1) * amb], &mut u);
            for (a, b) in delta.iter_mut().zip(&u) {
                *a += b;
            }
        }
        for a in &mut delta {
            *a /= idx.len().max(1) as f64;
        }
        m.exp(&mu, &delta, &mut next);
        std::mem::swap(&mut mu, &mut next);
        if m.is_flat() || delta.iter().map(|v| v * v).sum::<f64>().sqrt() < 1e-12 {
            break;
        }
    }
    mu
}

/// k-means++ seeding (ChaCha8, `seed`) and Lloyd iterations (at most 100) with the manifold
/// distance; returns every point's cluster label.
///
/// # Errors
/// [`LearnError::TooFewSamples`] for fewer points than clusters.
pub(crate) fn kmeans<M: Manifold>(
    m: &M,
    points: &[f64],
    k: usize,
    seed: u64,
) -> Result<Vec<usize>> {
    let amb = m.ambient_dim();
    check_ragged(points, amb)?;
    let n = points.len() / amb;
    if n < k || k == 0 {
        return Err(LearnError::TooFewSamples {
            samples: n,
            components: k,
            dim: m.dim(),
            needed: k.max(1),
        });
    }
    let pt = |i: usize| &points[i * amb..(i + 1) * amb];
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut centres = vec![pt(rng.gen_range(0..n)).to_vec()];
    let mut d2: Vec<f64> = {
        let c = &centres[0];
        points
            .par_chunks_exact(amb)
            .map_init(|| vec![0.0; m.dim()], |u, x| dist2(m, c, x, u))
            .collect()
    };
    while centres.len() < k {
        let total: f64 = d2.iter().sum();
        let pick = if total > 0.0 {
            let r = rng.gen_range(0.0..total);
            let mut acc = 0.0;
            d2.iter()
                .position(|&v| {
                    acc += v;
                    acc > r
                })
                .unwrap_or(n - 1)
        } else {
            rng.gen_range(0..n)
        };
        let c = pt(pick).to_vec();
        d2.par_iter_mut()
            .zip(points.par_chunks_exact(amb))
            .for_each_init(
                || vec![0.0; m.dim()],
                |u, (v, x)| *v = v.min(dist2(m, &c, x, u)),
            );
        centres.push(c);
    }
    let mut labels = nearest(m, points, &centres);
    for _ in 0..100 {
        let mut members = vec![Vec::new(); k];
        for (i, &l) in labels.iter().enumerate() {
            members[l].push(i);
        }
        for (c, idx) in centres.iter_mut().zip(&members) {
            if !idx.is_empty() {
                *c = frechet_mean(m, points, idx, c);
            }
        }
        let next = nearest(m, points, &centres);
        if next == labels {
            break;
        }
        labels = next;
    }
    Ok(labels)
}

/// Labels from `K` equal-width bins of ambient coordinate `c`.
pub(super) fn time_bins(points: &[f64], amb: usize, c: usize, k: usize) -> Result<Vec<usize>> {
    if c >= amb {
        return Err(LearnError::InvalidParameter(format!(
            "time-bin coordinate {c} out of 0..{amb}"
        )));
    }
    let vals = points.chunks_exact(amb).map(|x| x[c]);
    let (lo, hi) = vals
        .clone()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    let w = hi - lo;
    Ok(vals
        .map(|v| {
            if w > 0.0 {
                (((v - lo) / w * k as f64) as usize).min(k - 1)
            } else {
                0
            }
        })
        .collect())
}

/// A mixture from hard labels: `π_k = n_k/N`, the class Fréchet mean (or `means[k]` when
/// given), and the scatter about the class mean plus `reg_covar · I`.
///
/// # Errors
/// [`LearnError::EmptyComponent`], [`LearnError::Degenerate`].
pub(crate) fn from_labels<M: Manifold>(
    m: &M,
    points: &[f64],
    labels: &[usize],
    k: usize,
    reg_covar: f64,
    means: Option<&[Vec<f64>]>,
) -> Result<Gmm<M>> {
    let amb = m.ambient_dim();
    let d = m.dim();
    let n = labels.len();
    let mut members = vec![Vec::new(); k];
    for (i, &l) in labels.iter().enumerate() {
        members[l].push(i);
    }
    let mut priors = Vec::with_capacity(k);
    let mut mus = Vec::with_capacity(k);
    let mut covs = Vec::with_capacity(k);
    let mut u = vec![0.0; d];
    for (j, idx) in members.iter().enumerate() {
        let Some(&first) = idx.first() else {
            return Err(LearnError::EmptyComponent { component: j });
        };
        let centre = frechet_mean(m, points, idx, &points[first * amb..(first + 1) * amb]);
        let mut cov = DMatrix::zeros(d, d);
        for &i in idx {
            m.log(&centre, &points[i * amb..(i + 1) * amb], &mut u);
            let v = DVector::from_column_slice(&u);
            cov += &v * v.transpose();
        }
        let nk = idx.len() as f64 + 10.0 * f64::EPSILON;
        cov /= nk;
        for i in 0..d {
            cov[(i, i)] += reg_covar;
        }
        let mean = match means {
            Some(given) => {
                let g = given[j].clone();
                if let Some(a) = m.transport(&centre, &g) {
                    cov = sandwich(&a, &cov);
                }
                g
            }
            None => centre,
        };
        priors.push(nk / n as f64);
        mus.push(mean);
        covs.push(cov);
    }
    let sum: f64 = priors.iter().sum();
    for p in &mut priors {
        *p /= sum;
    }
    Gmm::new(m.clone(), priors, mus, covs)
}
