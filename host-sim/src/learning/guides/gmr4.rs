//! One guide: a GMM on `[x, y, z, s]` (seed 001 §4.1, eq. 8–11), its GMR conditioned on the
//! phase `s` (eq. 12–15, 17) and the [`GuideSample`] table the firmware's virtual mechanism
//! interpolates (`x_vm = f(s)`, `J_vm(s) = df/ds`, eq. 1–2).
//!
//! ## Data
//! Samples are rows `[x, y, z, s]` (positions in metres, phase `s ∈ [0, 1]`); the phase is
//! the last column, [`PHASE`]. The GMM is the Euclidean R⁴ case of the project's one EM
//! ([`crate::learning::em::fit`]), started from `K` equal-width bins of `s` (the time-based
//! initialisation of Calinon's toolbox) and stopped by eq. 29 with `C = 0.01` (footnote 9).
//!
//! ## Regularisation
//! [`DEFAULT_REG`] `= 1e-4` is added to every covariance diagonal: a standard-deviation floor
//! of 1 cm on the positions and of 0.01 on the phase. A single demonstration is a curve in
//! R⁴, so without a floor its GMM collapses onto line segments whose width is set only by
//! the curvature inside each component; the floor is what makes the relative likelihood of
//! eq. 36 compare *paths* rather than sub-millimetre detail (see `cluster.rs`): a hand
//! repeats a path to about a centimetre, and a guide's tube need not be thinner.
//!
//! ## Phase of a demonstration
//! Several demonstrations of one path are aligned with DTW ([`align`], the same
//! `symmetric1` DTW as the trajectory fixture, local cost the squared position distance)
//! to the one of median length, and every warped sample gets the reference's normalised
//! time `s_i = i/(n−1)` (seed 001 §4.1.1). A single new demonstration (the incremental
//! workflow of §6) comes with its own normalised time `s(t_m) = (t_m − t_1)/(t_M − t_1)` (or
//! `m/(M−1)` when the file has no `t` column, [`PathDemo::points`]); that is the phase of a
//! guide it creates (`θ_ML`). Against an existing guide it is re-timed by DTW to that guide's
//! phase ([`super::phase`]) before it is scored (eq. 36) or used to refine it (eq. 30–35).

use std::path::Path;

use nalgebra::{DMatrix, Matrix3, Vector3};
use shared::wire::cov::pack3;
use shared::wire::table::{GUIDE_CAPACITY, GUIDE_TABLE_MAX_LEN, GuideSample, GuideTable};

use crate::learning::data::{Numeric, parse_numeric, read_numeric};
use crate::learning::dtw::{dtw, matched_ranges, reference_index};
use crate::learning::em::{EmOptions, EmReport, Gmm, Init, fit};
use crate::learning::error::{LearnError, Result};
use crate::learning::gmr;
use crate::learning::manifold::Euclidean;

/// Column of the phase `s` in a guide sample `[x, y, z, s]`.
pub(crate) const PHASE: usize = 3;
/// Width of a guide sample.
pub(crate) const WIDTH: usize = 4;
/// Gaussians per guide (seed 001 §7: "a fixed number of 10 Gaussians per model").
pub(crate) const DEFAULT_COMPONENTS: usize = 10;
/// Covariance floor (module doc).
pub const DEFAULT_REG: f64 = 1e-4;
/// Stop threshold `C` of eq. 29 (seed 001 footnote 9).
pub const DEFAULT_STOP: f64 = 0.01;

/// How guides are fitted and refined.
#[derive(Debug, Clone, PartialEq)]
pub struct GuideOptions {
    /// `K`.
    pub components: usize,
    /// Added to every covariance diagonal.
    pub reg_covar: f64,
    /// `C` of eq. 29: stop when `|L^{t+1}/L^t − 1| < C`.
    pub stop: f64,
    /// Upper bound on the EM iterations (batch and incremental).
    pub max_iter: usize,
}

impl Default for GuideOptions {
    /// `K = 10`, `reg = 1e-4`, `C = 0.01`, at most 100 iterations.
    fn default() -> Self {
        Self {
            components: DEFAULT_COMPONENTS,
            reg_covar: DEFAULT_REG,
            stop: DEFAULT_STOP,
            max_iter: 100,
        }
    }
}

/// The manifold of a guide's GMM.
pub const R4: Euclidean = Euclidean { dim: WIDTH };

/// Checks that `points` are rows `[x, y, z, s]` with finite values and `s ∈ [0, 1]`.
///
/// # Errors
/// [`LearnError::DimensionMismatch`], [`LearnError::InvalidParameter`].
pub(crate) fn check_points(points: &[f64]) -> Result<()> {
    if points.is_empty() || !points.len().is_multiple_of(WIDTH) {
        return Err(LearnError::DimensionMismatch {
            expected: WIDTH,
            found: points.len() % WIDTH,
        });
    }
    for (i, row) in points.chunks_exact(WIDTH).enumerate() {
        if row.iter().any(|v| !v.is_finite()) {
            return Err(LearnError::InvalidParameter(format!(
                "guide sample {i} is not finite"
            )));
        }
        if !(0.0..=1.0).contains(&row[PHASE]) {
            return Err(LearnError::InvalidParameter(format!(
                "guide sample {i}: phase {} outside [0, 1]",
                row[PHASE]
            )));
        }
    }
    Ok(())
}

/// Checks that `gmm` is a guide (a mixture on R⁴).
///
/// # Errors
/// [`LearnError::DimensionMismatch`].
pub fn check_guide(gmm: &Gmm<Euclidean>) -> Result<()> {
    if gmm.manifold().dim != WIDTH {
        return Err(LearnError::DimensionMismatch {
            expected: WIDTH,
            found: gmm.manifold().dim,
        });
    }
    Ok(())
}

/// Batch EM of a guide on `points` (rows `[x, y, z, s]`), seed 001 eq. 24–29 with the
/// stop criterion `C` of `opts`.
///
/// # Errors
/// As [`check_points`] and [`fit`] (e.g. [`LearnError::TooFewSamples`]).
pub fn fit_guide(points: &[f64], opts: &GuideOptions) -> Result<(Gmm<Euclidean>, EmReport)> {
    check_points(points)?;
    let em = EmOptions {
        components: opts.components,
        max_iter: opts.max_iter,
        tol: opts.stop,
        reg_covar: opts.reg_covar,
        init: Init::TimeBins { coordinate: PHASE },
        seed: 0,
    };
    fit(&R4, points, &em, |_, _| {})
}

/// `x_vm = f(s)`, the GMR mean of eq. 13 with the weights `β_k(s)` of eq. 14–15.
///
/// # Errors
/// [`LearnError::DimensionMismatch`] for a non-guide, [`LearnError::InvalidParameter`] for
/// a non-finite `s`, [`LearnError::Degenerate`].
pub fn mean(gmm: &Gmm<Euclidean>, s: f64) -> Result<Vector3<f64>> {
    check_guide(gmm)?;
    let m = gmr::condition(gmm, &[PHASE], &[s])?.mean();
    Ok(Vector3::new(m[0], m[1], m[2]))
}

/// `J_vm(s) = df/ds`, the analytic derivative of eq. 13 (seed 001 §4.2: "implemented with
/// the analytical derivative of (13)"): with `μ_{k|s} = μ_{k,X} + Σ_{k,XS} Σ_{k,S}⁻¹ (s −
/// μ_{k,S})` and `β_k` of eq. 14, `df/ds = Σ_k β_k' μ_{k|s} + β_k Σ_{k,XS} Σ_{k,S}⁻¹`,
/// `β_k' = β_k (a_k − Σ_l β_l a_l)`, `a_k = −(s − μ_{k,S}) / Σ_{k,S}` (the derivative of
/// `ln π_k g(s; μ_{k,S}, Σ_{k,S})`).
///
/// # Errors
/// As [`mean`].
pub fn derivative(gmm: &Gmm<Euclidean>, s: f64) -> Result<Vector3<f64>> {
    check_guide(gmm)?;
    let d = gmr::mean_derivative(gmm, PHASE, s)?;
    Ok(Vector3::new(d[0], d[1], d[2]))
}

/// `Σ_vm(s) = Σ_k β_k(s)² (Σ_{k,X} − Σ_{k,XS} Σ_{k,S}⁻¹ Σ_{k,SX})`, seed 001 eq. 17.
///
/// # Errors
/// As [`mean`].
pub fn covariance(gmm: &Gmm<Euclidean>, s: f64) -> Result<Matrix3<f64>> {
    check_guide(gmm)?;
    let c: DMatrix<f64> = gmr::condition(gmm, &[PHASE], &[s])?.covariance_eq17();
    Ok(Matrix3::from_fn(|i, j| c[(i, j)]))
}

/// The firmware table of a guide: `samples` evenly spaced phases `s_i = i/(samples−1)`, each
/// with `f(s_i)` (eq. 13), `df/ds(s_i)` and the eq. 17 covariance as the row-major upper
/// triangle `[c00, c01, c02, c11, c12, c22]`.
///
/// # Errors
/// [`LearnError::TableTooLarge`] above [`GUIDE_CAPACITY`], [`LearnError::TableTooSmall`]
/// below 2, and those of [`mean`].
pub fn guide_table(gmm: &Gmm<Euclidean>, samples: usize) -> Result<Vec<GuideSample>> {
    gmr::check_samples(samples, GUIDE_CAPACITY)?;
    check_guide(gmm)?;
    (0..samples)
        .map(|i| {
            let s = i as f64 / (samples - 1) as f64;
            let cond = gmr::condition(gmm, &[PHASE], &[s])?;
            let m = cond.mean();
            let c = cond.covariance_eq17();
            let d = derivative(gmm, s)?;
            let f = |v: f64| v as f32;
            Ok(GuideSample {
                s: s as f32,
                mean: [f(m[0]), f(m[1]), f(m[2])],
                dmean: [f(d[0]), f(d[1]), f(d[2])],
                cov_upper: pack3(&Matrix3::from_fn(|i, j| c[(i, j)])),
            })
        })
        .collect()
}

/// The bytes uploaded as `TableKind::Guide(i)`: `shared::wire::table::encode_table` of the
/// samples (a varint count, then 13 little-endian `f32` per sample: 1 + 52·n bytes).
///
/// # Errors
/// [`LearnError::TableTooLarge`], [`LearnError::Wire`] (non-finite values, decreasing `s`).
pub fn encode_table(samples: &[GuideSample]) -> Result<Vec<u8>> {
    if samples.len() > GUIDE_CAPACITY {
        return Err(LearnError::TableTooLarge {
            requested: samples.len(),
            capacity: GUIDE_CAPACITY,
        });
    }
    let mut buf = vec![0u8; GUIDE_TABLE_MAX_LEN];
    let n = shared::wire::table::encode_table(samples, &mut buf).map_err(LearnError::Wire)?;
    buf.truncate(n);
    Ok(buf)
}

/// Inverse of [`encode_table`], with the firmware's capacity.
///
/// # Errors
/// [`LearnError::Wire`].
pub fn decode_table(bytes: &[u8]) -> Result<Vec<GuideSample>> {
    let mut t: GuideTable = heapless::Vec::new();
    shared::wire::table::decode_table(bytes, &mut t).map_err(LearnError::Wire)?;
    Ok(t.to_vec())
}

/// A demonstrated path: positions and, when the file had them, time stamps.
#[derive(Debug, Clone, PartialEq)]
pub struct PathDemo {
    /// Name (file stem) for messages and version notes.
    pub name: String,
    /// Positions, m.
    pub positions: Vec<[f64; 3]>,
    /// Strictly increasing time stamps, s (`None`: evenly sampled).
    pub times: Option<Vec<f64>>,
}

impl PathDemo {
    /// Rows `[x, y, z, s]` with the demonstration's own normalised time (module doc).
    pub fn points(&self) -> Vec<f64> {
        let n = self.positions.len();
        let s_of = |i: usize| -> f64 {
            match &self.times {
                Some(t) if n > 1 => (t[i] - t[0]) / (t[n - 1] - t[0]),
                _ if n > 1 => i as f64 / (n - 1) as f64,
                _ => 0.0,
            }
        };
        let mut out = Vec::with_capacity(n * WIDTH);
        for (i, p) in self.positions.iter().enumerate() {
            out.extend_from_slice(p);
            // Clamp the round-off of (t_i − t_0)/(t_M − t_0) at the ends.
            out.push(s_of(i).clamp(0.0, 1.0));
        }
        out
    }
}

/// Reads a demonstrated path: a CSV with a header holding the columns `x`, `y`, `z` and
/// optionally `t` (strictly increasing), in any order; other columns (e.g. a quaternion of
/// a pose demonstration) are ignored. Rows are checked by
/// [`crate::learning::data::read_numeric`] (field count, numbers, finite).
///
/// # Errors
/// [`LearnError::Io`], [`LearnError::Csv`], [`LearnError::NonFinite`], [`LearnError::NoData`],
/// [`LearnError::BadHeader`] (no `x`, `y` or `z`), [`LearnError::TimeNotIncreasing`],
/// [`LearnError::TooFewSamples`] (fewer than 2 rows).
pub fn read_path_demo(path: &Path) -> Result<PathDemo> {
    path_demo_from(read_numeric(path)?, path)
}

/// [`read_path_demo`] on the bytes of a file (`path` names it in errors and in
/// [`PathDemo::name`]).
///
/// # Errors
/// As [`read_path_demo`], without [`LearnError::Io`] for opening the file.
pub fn parse_path_demo(bytes: &[u8], path: &Path) -> Result<PathDemo> {
    path_demo_from(parse_numeric(bytes, path)?, path)
}

fn path_demo_from(table: Numeric, path: &Path) -> Result<PathDemo> {
    let col = |name: &str| table.columns.iter().position(|c| c == name);
    let (Some(x), Some(y), Some(z)) = (col("x"), col("y"), col("z")) else {
        return Err(LearnError::BadHeader {
            path: path.into(),
            expected: "x,y,z (and optionally t)".into(),
            found: table.columns.join(","),
        });
    };
    let w = table.columns.len();
    let rows: Vec<&[f64]> = table.values.chunks_exact(w).collect();
    if rows.len() < 2 {
        return Err(LearnError::TooFewSamples {
            samples: rows.len(),
            components: 1,
            dim: 1,
            needed: 2,
        });
    }
    let times = match col("t") {
        None => None,
        Some(t) => {
            let ts: Vec<f64> = rows.iter().map(|r| r[t]).collect();
            if let Some(i) = (1..ts.len()).find(|&i| ts[i] <= ts[i - 1]) {
                return Err(LearnError::TimeNotIncreasing {
                    path: path.into(),
                    // Data row i is line i + 2 (the header is line 1).
                    line: i as u64 + 2,
                    t: ts[i],
                    previous: ts[i - 1],
                });
            }
            Some(ts)
        }
    };
    Ok(PathDemo {
        name: path.file_stem().map_or_else(
            || path.display().to_string(),
            |s| s.to_string_lossy().into(),
        ),
        positions: rows.iter().map(|r| [r[x], r[y], r[z]]).collect(),
        times,
    })
}

/// DTW alignment of several demonstrations of one path (module doc): every demonstration is
/// warped onto the one of median length with the `symmetric1` DTW of
/// [`crate::learning::dtw::dtw`] on the squared position distance; a reference index
/// matched to several samples gets their mean position. Returns rows `[x, y, z, s]`, the
/// reference's length per demonstration.
///
/// # Errors
/// [`LearnError::NoData`] for no or empty demonstrations.
pub fn align(demos: &[PathDemo]) -> Result<Vec<f64>> {
    if demos.is_empty() {
        return Err(LearnError::NoData {
            path: "<demonstrations>".into(),
        });
    }
    if let Some(d) = demos.iter().find(|d| d.positions.is_empty()) {
        return Err(LearnError::NoData {
            path: d.name.clone().into(),
        });
    }
    let lengths: Vec<usize> = demos.iter().map(|d| d.positions.len()).collect();
    let reference = &demos[reference_index(&lengths)].positions;
    let mut out = Vec::with_capacity(demos.len() * reference.len() * WIDTH);
    for d in demos {
        out.extend(warp_onto(reference, &d.positions, None)?.rows);
    }
    Ok(out)
}

/// `p` warped onto `reference` by the `symmetric1` DTW on the squared position distance.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Warp {
    /// One row `[x, y, z, s_i]` per reference index `i`, `s_i = i/(n−1)`: the mean of the
    /// samples of `p` matched to `i`.
    pub rows: Vec<f64>,
    /// The warping path `(i, j)` from `(0, 0)` to `(n−1, m−1)`.
    pub path: Vec<(usize, usize)>,
    /// The total DTW cost (sum of squared distances along the path), m².
    pub cost: f64,
}

/// Warps `p` onto `reference` (module doc) within the Sakoe–Chiba `band`, if any.
///
/// # Errors
/// Those of [`dtw`] (empty sequences, a band without a path).
pub(crate) fn warp_onto(reference: &[[f64; 3]], p: &[[f64; 3]], band: Option<f64>) -> Result<Warp> {
    let n = reference.len();
    let (cost, path) = dtw(n, p.len(), band, |i, j| {
        let (a, b) = (reference[i], p[j]);
        (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)
    })?;
    let mut rows = Vec::with_capacity(n * WIDTH);
    for (i, (lo, hi)) in matched_ranges(&path, n).into_iter().enumerate() {
        let mut m = Vector3::zeros();
        for q in &p[lo..=hi] {
            m += Vector3::from(*q);
        }
        m /= (hi - lo + 1) as f64;
        rows.extend_from_slice(m.as_slice());
        rows.push(if n > 1 {
            i as f64 / (n - 1) as f64
        } else {
            0.0
        });
    }
    Ok(Warp { rows, path, cost })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A helix-like path sampled with its phase, and a 10-component guide on it.
    fn helix_guide() -> Gmm<Euclidean> {
        let mut pts = Vec::new();
        for r in 0..3 {
            for i in 0..300 {
                let s = i as f64 / 299.0;
                let a = 3.0 * s;
                let off = 0.004 * (r as f64 - 1.0);
                pts.extend_from_slice(&[0.3 * a.cos() + off, 0.3 * a.sin(), 0.2 * s + off, s]);
            }
        }
        fit_guide(&pts, &GuideOptions::default()).unwrap().0
    }

    #[test]
    fn derivative_matches_central_differences() {
        let g = helix_guide();
        let h = 1e-6;
        for i in 1..20 {
            let s = i as f64 / 20.0;
            let fd = (mean(&g, s + h).unwrap() - mean(&g, s - h).unwrap()) / (2.0 * h);
            let an = derivative(&g, s).unwrap();
            // Central differences are O(h²) ≈ 1e-12 × f''' plus round-off ≈ 1e-16/h·|f|.
            assert!(
                (fd - an).norm() < 1e-6 * (1.0 + an.norm()),
                "s {s}: {fd} vs {an}"
            );
        }
    }

    #[test]
    fn table_is_gmr_in_f32_and_round_trips() {
        let g = helix_guide();
        let t = guide_table(&g, GUIDE_CAPACITY).unwrap();
        assert_eq!(t.len(), 64);
        assert_eq!(t[0].s, 0.0);
        assert_eq!(t[63].s, 1.0);
        let s = 21.0 / 63.0;
        let m = mean(&g, s).unwrap();
        let c = covariance(&g, s).unwrap();
        for k in 0..3 {
            assert_eq!(t[21].mean[k], m[k] as f32);
        }
        assert_eq!(t[21].cov_upper[1], c[(0, 1)] as f32);
        assert_eq!(t[21].cov_upper[4], c[(1, 2)] as f32);
        let bytes = encode_table(&t).unwrap();
        assert_eq!(bytes.len(), 1 + 52 * 64);
        assert_eq!(decode_table(&bytes).unwrap(), t);
        assert!(matches!(
            guide_table(&g, 65),
            Err(LearnError::TableTooLarge { .. })
        ));
        assert!(matches!(
            guide_table(&g, 1),
            Err(LearnError::TableTooSmall(1))
        ));
    }

    #[test]
    fn points_reject_bad_phase_and_width() {
        assert!(matches!(
            check_points(&[0.0, 0.0, 0.0]),
            Err(LearnError::DimensionMismatch { .. })
        ));
        assert!(matches!(
            check_points(&[0.0, 0.0, 0.0, 1.5]),
            Err(LearnError::InvalidParameter(_))
        ));
        assert!(matches!(
            check_points(&[f64::NAN, 0.0, 0.0, 0.5]),
            Err(LearnError::InvalidParameter(_))
        ));
    }

    #[test]
    fn alignment_undoes_a_time_warp() {
        // The same path, once evenly and once with a slow start: after DTW both give the
        // reference's samples at (nearly) the same positions.
        let path = |u: f64| [u, (2.0 * u).sin() * 0.1, 0.0];
        let even: Vec<[f64; 3]> = (0..200).map(|i| path(i as f64 / 199.0)).collect();
        let warped: Vec<[f64; 3]> = (0..200).map(|i| path((i as f64 / 199.0).powi(2))).collect();
        let d = |positions| PathDemo {
            name: "d".into(),
            positions,
            times: None,
        };
        let out = align(&[d(even), d(warped)]).unwrap();
        assert_eq!(out.len(), 2 * 200 * WIDTH);
        let (a, b) = out.split_at(200 * WIDTH);
        let worst = a
            .chunks_exact(4)
            .zip(b.chunks_exact(4))
            .map(|(p, q)| (p[0] - q[0]).abs())
            .fold(0.0, f64::max);
        // The warped demo is sparse at its end (steps of 2/199): DTW error ≤ one step.
        assert!(worst < 0.011, "{worst}");
    }
}
