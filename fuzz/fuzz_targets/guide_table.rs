//! Builds `firmware::guides::GuideTable` (the rail of a seed 001 guide) from arbitrary
//! samples and probes the accepted rails.
//!
//! Input (`arbitrary`): up to 70 samples (phase, mean, derivative, covariance; each float a
//! [`common::F`], the covariance either a diagonal or six free entries) and probe points
//! (a phase, a position, a `j_min`).
//!
//! Oracles:
//! - `from_samples` refuses every table that breaks the protocol's rules (2 to 64 samples,
//!   every float finite, phases in [0, 1] and non-decreasing with `s_last > s_first`, every
//!   covariance positive definite: its Cholesky factor exists) and accepts every valid table
//!   of realistic magnitudes (within 10³, phase steps ≥ 10⁻⁶); `Unrepresentable` (a rail
//!   `f32` cannot evaluate) only for valid tables beyond those magnitudes;
//! - Ok ⇒ `len()` is the sample count, `range()` is `(s_first, s_last)`;
//! - at every sample's phase the rail passes through the sample's mean (cubic Hermite
//!   interpolation, exact at the knots), where that phase is not repeated;
//! - evaluating the rail at any finite phase gives a finite position, tangent and
//!   covariance; the phase is clamped to the range, so outside it the ends are returned;
//! - projecting any finite point (positive `j_min`) gives a finite phase inside the range.
#![no_main]

use firmware::guides::{GuideError, GuideTable};
use libfuzzer_sys::fuzz_target;
use nalgebra::Vector3;
use shared::wire::cov::unpack3;
use shared::wire::table::{GUIDE_CAPACITY, GuideSample};
use shared_fuzz::common::floats;
use shared_fuzz::inputs::guide_table::{Input, Sample};

fn valid(samples: &[GuideSample]) -> bool {
    (2..=GUIDE_CAPACITY).contains(&samples.len())
        && samples.iter().all(|g| {
            g.s.is_finite()
                && g.mean
                    .iter()
                    .chain(&g.dmean)
                    .chain(&g.cov_upper)
                    .all(|x| x.is_finite())
                && (0.0..=1.0).contains(&g.s)
                && unpack3::<f32>(&g.cov_upper).cholesky().is_some()
        })
        && samples.windows(2).all(|w| w[0].s <= w[1].s)
        && samples[samples.len() - 1].s > samples[0].s
}

fn finite3(v: &Vector3<f32>) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// A table of a real workspace: every mean, derivative and covariance entry within 10³,
/// phase steps of at least 10⁻⁶ (or repeated phases).
fn realistic(samples: &[GuideSample]) -> bool {
    samples.iter().all(|g| {
        g.mean
            .iter()
            .chain(&g.dmean)
            .chain(&g.cov_upper)
            .all(|x| x.abs() <= 1e3)
    }) && samples
        .windows(2)
        .all(|w| w[1].s == w[0].s || w[1].s - w[0].s >= 1e-6)
}

fuzz_target!(|input: Input| {
    let samples: Vec<GuideSample> = input.samples.iter().take(70).map(Sample::get).collect();
    let r = GuideTable::from_samples(input.version, &samples);
    if !valid(&samples) {
        assert!(r.is_err(), "accepted an invalid table {samples:?}");
    }
    if valid(&samples) && realistic(&samples) {
        assert!(r.is_ok(), "refused a valid table: {r:?} for {samples:?}");
    }
    if let Err(GuideError::Unrepresentable { index }) = r {
        assert!(valid(&samples) && !realistic(&samples), "{samples:?}");
        assert!(index + 1 < samples.len());
    }
    let Ok(t) = r else { return };
    assert_eq!(t.len(), samples.len());
    assert_eq!(t.version(), input.version);
    let (lo, hi) = t.range();
    assert_eq!((lo, hi), (samples[0].s, samples[samples.len() - 1].s));
    assert!(0.0 <= lo && lo < hi && hi <= 1.0);
    for (i, g) in samples.iter().enumerate() {
        let repeated = samples
            .iter()
            .enumerate()
            .any(|(j, o)| j != i && o.s == g.s);
        if !repeated {
            let p = t.eval(g.s);
            assert_eq!(p.x, Vector3::from(g.mean), "the rail misses sample {i}");
        }
    }
    for probe in input.probes.iter().take(32) {
        let s = probe.s.get();
        if s.is_finite() {
            let p = t.eval(s);
            assert!(
                finite3(&p.x) && finite3(&p.j) && p.cov.iter().all(|x| x.is_finite()),
                "rail at s = {s}: {p:?}"
            );
            if s <= lo {
                assert_eq!(p.x, t.eval(lo).x);
            }
            if s >= hi {
                assert_eq!(p.x, t.eval(hi).x);
            }
        }
        let x = Vector3::from(floats(&probe.x));
        let j_min = probe.j_min.get();
        if finite3(&x) && j_min.is_finite() && j_min > 0.0 {
            let s = t.project(&x, j_min);
            assert!(
                s.is_finite() && lo <= s && s <= hi,
                "projection {s} outside [{lo}, {hi}]"
            );
        }
    }
});
