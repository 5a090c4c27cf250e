//! Dynamic time warping to a normalised time (seed 000 §V-A: "t is normalized using dynamic
//! time warping"; seed 001 §4: demonstrations "aligned using Dynamic Time Warping", then
//! `s = (t − t₁)/(t_M − t₁)`).
//!
//! ## What is computed
//! - **Reference**: the demonstration of median length (the lower median; ties broken by
//!   the lower index), so that the normalised time runs at a typical speed.
//! - **Local cost** between reference sample `a` and demonstration sample `b`:
//!   `c(a, b) = |p_a − p_b|² + ρ² · 4 (1 − ⟨q_a, q_b⟩²)` — squared position distance plus
//!   the squared chordal orientation distance (`4 sin²(θ/2) ≈ θ²`, invariant under `q → −q`),
//!   scaled by `ρ` = [`DtwOptions::orientation_weight`] metres per radian (default 0.1: one
//!   radian of orientation error costs as much as 10 cm of position).
//! - **Step pattern**: symmetric, unweighted (Sakoe–Chiba "symmetric1"): from `(i, j)` to
//!   `(i+1, j)`, `(i, j+1)` or `(i+1, j+1)`, each cell's cost added once, both ends anchored
//!   (`(0,0)` and `(n−1, m−1)` are on the path). Ties prefer the diagonal step.
//!   An optional Sakoe–Chiba band keeps `|i/(n−1) − j/(m−1)| ≤ w`; only the band's cells
//!   are computed and stored (`≈ (1 − (1 − w)²)·n·m` of them).
//! - **Warped demonstration**: one sample per reference index `i`, at normalised time
//!   `s_i = i/(n−1)`: the pose matched to `i`, or, when the path matches several demonstration
//!   samples to `i` (the demonstrator was slower there, or paused), their mean — position
//!   average and Fréchet mean of the orientations (`shared`'s `weighted_mean`, seed 000
//!   eq. 5). Every warped demonstration thus has the reference's length.

use rayon::prelude::*;
use shared::Pose;
use shared::gaussian::estimate::{FrechetOptions, weighted_mean};

use super::data::Demo;
use super::error::{LearnError, Result};

/// DTW parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DtwOptions {
    /// `ρ`, metres of position per radian of orientation in the local cost.
    pub orientation_weight: f64,
    /// Sakoe–Chiba band half-width on normalised indices (`None`: unconstrained).
    pub band: Option<f64>,
}

impl Default for DtwOptions {
    /// `ρ = 0.1 m/rad`, no band.
    fn default() -> Self {
        Self {
            orientation_weight: 0.1,
            band: None,
        }
    }
}

/// The optimal warping path between sequences of lengths `n` and `m` under the symmetric1
/// step pattern (module doc) for the local cost `cost(i, j)`; returns the total cost and the
/// path from `(0, 0)` to `(n−1, m−1)`.
///
/// # Errors
/// [`LearnError::NoData`] for an empty sequence, [`LearnError::InvalidParameter`] when the
/// band leaves no path or a cost is NaN.
pub(crate) fn dtw(
    n: usize,
    m: usize,
    band: Option<f64>,
    cost: impl Fn(usize, usize) -> f64,
) -> Result<(f64, Vec<(usize, usize)>)> {
    if n == 0 || m == 0 {
        return Err(LearnError::NoData {
            path: "<dtw input>".into(),
        });
    }
    let inside = |i: usize, j: usize| match band {
        None => true,
        Some(w) => (unit(i, n) - unit(j, m)).abs() <= w,
    };
    // Banded storage: row i holds only its columns inside the band, `lo[i]..hi[i]` (the band
    // is an interval of normalised j, moving right with i), so the work and memory are the
    // band's cells, not n·m.
    let mut lo = vec![0usize; n];
    let mut hi = vec![0usize; n];
    let mut offset = vec![0usize; n + 1];
    for i in 0..n {
        let (a, b) = match band {
            None => (0, m),
            Some(w) => band_columns(i, n, m, w, &inside),
        };
        lo[i] = a;
        hi[i] = b;
        offset[i + 1] = offset[i] + (b - a);
    }
    let grid = Banded {
        lo: &lo,
        hi: &hi,
        offset: &offset,
    };
    let mut acc = vec![f64::INFINITY; offset[n]];
    for i in 0..n {
        // Row by row on slices: the previous row (diagonal and vertical predecessors) and
        // the running left neighbour, without per-cell band lookups.
        let (done, rest) = acc.split_at_mut(offset[i]);
        let row = &mut rest[..hi[i] - lo[i]];
        let prev: &[f64] = if i > 0 { &done[offset[i - 1]..] } else { &[] };
        let prev_lo = if i > 0 { lo[i - 1] } else { 0 };
        let above = |j: usize| {
            j.checked_sub(prev_lo)
                .and_then(|k| prev.get(k))
                .copied()
                .unwrap_or(f64::INFINITY)
        };
        let mut left = f64::INFINITY;
        for (k, j) in (lo[i]..hi[i]).enumerate() {
            let c = cost(i, j);
            if c.is_nan() {
                return Err(LearnError::InvalidParameter(format!(
                    "DTW local cost is NaN at ({i}, {j})"
                )));
            }
            let best = if i == 0 && j == 0 {
                0.0
            } else {
                let diag = j.checked_sub(1).map_or(f64::INFINITY, above);
                diag.min(above(j)).min(left)
            };
            left = c + best;
            row[k] = left;
        }
    }
    let total = grid.at(&acc, Some(n - 1), Some(m - 1));
    if !total.is_finite() {
        return Err(LearnError::InvalidParameter(
            "DTW band too narrow: no warping path".into(),
        ));
    }
    let mut path = vec![(n - 1, m - 1)];
    let (mut i, mut j) = (n - 1, m - 1);
    while i > 0 || j > 0 {
        let (diag, up, left) = grid.predecessors(&acc, i, j);
        if diag <= up && diag <= left {
            i -= 1;
            j -= 1;
        } else if up <= left {
            i -= 1;
        } else {
            j -= 1;
        }
        path.push((i, j));
    }
    path.reverse();
    Ok((total, path))
}

/// `i/(n−1)`, 0 for a single sample.
fn unit(i: usize, n: usize) -> f64 {
    if n > 1 {
        i as f64 / (n - 1) as f64
    } else {
        0.0
    }
}

/// The columns `lo..hi` of row `i` inside the Sakoe–Chiba band `w` (empty when none is):
/// a guess from the band's edges, then corrected with `inside` itself so that the banded
/// grid holds exactly the cells the band test admits.
fn band_columns(
    i: usize,
    n: usize,
    m: usize,
    w: f64,
    inside: &impl Fn(usize, usize) -> bool,
) -> (usize, usize) {
    let a = unit(i, n);
    let scale = (m - 1) as f64;
    let guess = |x: f64| (x * scale).clamp(0.0, scale) as usize;
    let mut lo = guess(a - w);
    while lo > 0 && inside(i, lo - 1) {
        lo -= 1;
    }
    while lo < m && !inside(i, lo) {
        lo += 1;
    }
    if lo == m {
        return (m, m);
    }
    let mut hi = guess(a + w).max(lo);
    while hi + 1 < m && inside(i, hi + 1) {
        hi += 1;
    }
    while hi > lo && !inside(i, hi) {
        hi -= 1;
    }
    (lo, hi + 1)
}

/// The row layout of the banded accumulated-cost grid.
struct Banded<'a> {
    lo: &'a [usize],
    hi: &'a [usize],
    offset: &'a [usize],
}

impl Banded<'_> {
    /// The accumulated cost of cell `(i, j)`, ∞ off the grid or outside the band.
    fn at(&self, acc: &[f64], i: Option<usize>, j: Option<usize>) -> f64 {
        match (i, j) {
            (Some(i), Some(j)) if self.lo[i] <= j && j < self.hi[i] => {
                acc[self.offset[i] + j - self.lo[i]]
            }
            _ => f64::INFINITY,
        }
    }

    /// The accumulated costs of the symmetric1 predecessors of cell `(i, j)`:
    /// `(i−1, j−1)`, `(i−1, j)`, `(i, j−1)`.
    fn predecessors(&self, acc: &[f64], i: usize, j: usize) -> (f64, f64, f64) {
        let (pi, pj) = (i.checked_sub(1), j.checked_sub(1));
        (
            self.at(acc, pi, pj),
            self.at(acc, pi, Some(j)),
            self.at(acc, Some(i), pj),
        )
    }
}

/// For every reference index `0..n`, the inclusive range of sequence indices the path
/// matches to it (contiguous and non-decreasing for a symmetric1 path).
pub(crate) fn matched_ranges(path: &[(usize, usize)], n: usize) -> Vec<(usize, usize)> {
    let mut out = vec![(usize::MAX, 0); n];
    for &(i, j) in path {
        let r = &mut out[i];
        r.0 = r.0.min(j);
        r.1 = r.1.max(j);
    }
    out
}

/// Demonstrations warped to a common normalised time.
#[derive(Debug, Clone, PartialEq)]
pub struct Aligned {
    /// Index of the reference demonstration.
    pub reference: usize,
    /// Per demonstration, row-major points `[s, x, y, z, qw, qx, qy, qz]`, `s ∈ [0, 1]`,
    /// as many as the reference has samples.
    pub demos: Vec<Vec<f64>>,
    /// Per demonstration, the total DTW cost against the reference.
    pub costs: Vec<f64>,
}

impl Aligned {
    /// All warped samples, row-major (the EM's input on R¹×R³×S³).
    pub fn points(&self) -> Vec<f64> {
        self.demos.concat()
    }
}

/// The lower-median-length demonstration (ties: lowest index).
pub fn reference_index(lengths: &[usize]) -> usize {
    let mut idx: Vec<usize> = (0..lengths.len()).collect();
    idx.sort_by_key(|&i| (lengths[i], i));
    idx[(idx.len().saturating_sub(1)) / 2]
}

fn chordal_cost(a: &Pose<f64>, b: &Pose<f64>, rho2: f64) -> f64 {
    let dq = a.orientation.coords.dot(&b.orientation.coords);
    (a.position - b.position).norm_squared() + rho2 * 4.0 * (1.0 - dq * dq).max(0.0)
}

/// Warps every demonstration to the reference (module doc).
///
/// # Errors
/// [`LearnError::NoData`] for no demonstration or an empty one, the errors of [`dtw`], and
/// [`LearnError::Math`] if a Fréchet mean fails.
pub fn align_poses(demos: &[Demo], opts: &DtwOptions) -> Result<Aligned> {
    if demos.is_empty() {
        return Err(LearnError::NoData {
            path: "<demonstrations>".into(),
        });
    }
    if let Some(d) = demos.iter().find(|d| d.is_empty()) {
        return Err(LearnError::NoData {
            path: d.name.clone().into(),
        });
    }
    if !(opts.orientation_weight >= 0.0) {
        return Err(LearnError::InvalidParameter(
            "orientation weight must be ≥ 0".into(),
        ));
    }
    let lengths: Vec<usize> = demos.iter().map(Demo::len).collect();
    let r = reference_index(&lengths);
    let reference = &demos[r];
    let n = reference.len();
    let rho2 = opts.orientation_weight * opts.orientation_weight;
    let results: Vec<Result<(Vec<f64>, f64)>> = demos
        .par_iter()
        .map(|d| {
            let (cost, path) = dtw(n, d.len(), opts.band, |i, j| {
                chordal_cost(&reference.poses[i], &d.poses[j], rho2)
            })?;
            let mut out = Vec::with_capacity(n * 8);
            for (i, (lo, hi)) in matched_ranges(&path, n).into_iter().enumerate() {
                let pose = if lo == hi {
                    d.poses[lo]
                } else {
                    let pts = &d.poses[lo..=hi];
                    let w = vec![1.0; pts.len()];
                    weighted_mean(pts, &w, pts[(pts.len() - 1) / 2], FrechetOptions::default())?.0
                };
                let s = if n > 1 {
                    i as f64 / (n - 1) as f64
                } else {
                    0.0
                };
                out.push(s);
                out.extend_from_slice(&pose.to_array());
            }
            Ok((out, cost))
        })
        .collect();
    let mut aligned = Vec::with_capacity(demos.len());
    let mut costs = Vec::with_capacity(demos.len());
    for res in results {
        let (a, c) = res?;
        aligned.push(a);
        costs.push(c);
    }
    Ok(Aligned {
        reference: r,
        demos: aligned,
        costs,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dtw_recovers_a_known_warp() {
        // b is a with its middle sample repeated three times.
        let a: [f64; 5] = [0.0, 1.0, 2.0, 3.0, 4.0];
        let b: [f64; 7] = [0.0, 1.0, 2.0, 2.0, 2.0, 3.0, 4.0];
        let (cost, path) = dtw(a.len(), b.len(), None, |i, j| (a[i] - b[j]).powi(2)).unwrap();
        assert_eq!(cost, 0.0);
        let r = matched_ranges(&path, a.len());
        assert_eq!(r, vec![(0, 0), (1, 1), (2, 4), (5, 5), (6, 6)]);
    }

    /// The banded grid gives the cost and path of a full grid whose out-of-band cells are
    /// infinite (the definition of the band).
    #[test]
    fn banded_dtw_equals_the_masked_full_grid() {
        let (n, m) = (37, 53);
        let c =
            |i: usize, j: usize| ((i * 7 + j * 13) % 17) as f64 + 0.1 * (i as f64 - j as f64).abs();
        for w in [0.05, 0.2, 0.5, 2.0] {
            let inside = |i: usize, j: usize| (unit(i, n) - unit(j, m)).abs() <= w;
            let mut acc = vec![f64::INFINITY; n * m];
            for i in 0..n {
                for j in 0..m {
                    if !inside(i, j) {
                        continue;
                    }
                    let at = |a: Option<usize>, b: Option<usize>| match (a, b) {
                        (Some(a), Some(b)) => acc[a * m + b],
                        _ => f64::INFINITY,
                    };
                    let prev = if i == 0 && j == 0 {
                        0.0
                    } else {
                        let (pi, pj) = (i.checked_sub(1), j.checked_sub(1));
                        at(pi, pj).min(at(pi, Some(j))).min(at(Some(i), pj))
                    };
                    acc[i * m + j] = c(i, j) + prev;
                }
            }
            let (total, path) = dtw(n, m, Some(w), c).unwrap();
            assert_eq!(total, acc[n * m - 1], "w {w}");
            assert!(path.iter().all(|&(i, j)| inside(i, j)));
            let sum: f64 = path.iter().map(|&(i, j)| c(i, j)).sum();
            assert!((sum - total).abs() < 1e-9);
        }
        assert_eq!(
            dtw(n, m, Some(2.0), c).unwrap(),
            dtw(n, m, None, c).unwrap()
        );
    }

    #[test]
    fn narrow_band_without_path_is_an_error() {
        assert!(dtw(3, 3, Some(-1.0), |_, _| 0.0).is_err());
        assert!(dtw(0, 3, None, |_, _| 0.0).is_err());
    }

    #[test]
    fn reference_is_the_lower_median() {
        assert_eq!(reference_index(&[5, 1, 9, 7]), 0);
        assert_eq!(reference_index(&[3]), 0);
    }
}
