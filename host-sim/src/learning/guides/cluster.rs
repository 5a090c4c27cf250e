//! Incremental clustering by relative likelihood (seed 001 §6.2, eq. 36–40): does a new
//! demonstration refine an existing guide or become a new one?
//!
//! 1. Fit `θ_ML`, a fresh guide, on the new data `ζ̃` alone (batch EM, eq. 24–29).
//! 2. For every guide `θ_n`, the relative likelihood (eq. 36)
//!    `L̂(θ_n) = L(θ_n | ζ̃) / L(θ_ML | ζ̃)`, computed as the paper says through the
//!    log-likelihood of eq. 11 (the *mean* log-likelihood per sample):
//!    `ln L̂(θ_n) = 𝓛(θ_n) − 𝓛(θ_ML)`. (The likelihood of all `M̃` samples would be the
//!    `M̃`-th power of this, which underflows to 0 for any path but `θ_ML` itself; eq. 11's
//!    normalisation by `M` is what makes the thresholds 1/3 and 1/10 usable.)
//! 3. Categories (eq. 38–40): `L̂ > 1/3` very plausible, `1/10 < L̂ ≤ 1/3` plausible, `L̂ ≤
//!    1/10` not plausible. Among the guides with `L̂ > c` (eq. 37, `c = 1/3` by default, i.e.
//!    the very plausible ones) the one with the largest `L̂` is refined with the incremental
//!    EM; when there is none, `θ_ML` becomes a new guide.
//!
//! Eq. 37 writes `1 ≥ L̂`, true when `θ_ML` is the global maximum of the likelihood. EM
//! finds a local one, so an existing guide can score slightly above 1; such a guide is the
//! most plausible of all and is refined (the value is reported as computed, not clipped).

use super::gmr4::{GuideOptions, check_guide, check_points, fit_guide};
use crate::learning::em::{EmReport, Gmm};
use crate::learning::error::{LearnError, Result};
use crate::learning::manifold::Euclidean;

/// Threshold `c` of eq. 37 that the paper uses (eq. 38: "very plausible").
pub(crate) const DEFAULT_THRESHOLD: f64 = 1.0 / 3.0;
/// Lower bound of "plausible", eq. 39–40.
pub const PLAUSIBLE: f64 = 1.0 / 10.0;

/// Held & Bové's categories of a relative likelihood (eq. 38–40).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Plausibility {
    /// `L̂ > 1/3` (eq. 38).
    VeryPlausible,
    /// `1/10 < L̂ ≤ 1/3` (eq. 39).
    Plausible,
    /// `L̂ ≤ 1/10` (eq. 40).
    NotPlausible,
}

impl Plausibility {
    /// The category of `relative` (eq. 38–40).
    pub(crate) fn of(relative: f64) -> Self {
        if relative > DEFAULT_THRESHOLD {
            Self::VeryPlausible
        } else if relative > PLAUSIBLE {
            Self::Plausible
        } else {
            Self::NotPlausible
        }
    }
}

/// One existing guide scored against the new data.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Candidate {
    /// Index of the guide in the slice given to [`decide`].
    pub index: usize,
    /// `𝓛(θ_n | ζ̃)`, mean log-likelihood (eq. 11).
    pub log_likelihood: f64,
    /// `L̂(θ_n) = exp(𝓛(θ_n) − 𝓛(θ_ML))` (eq. 36).
    pub relative: f64,
    /// Its category (eq. 38–40).
    pub plausibility: Plausibility,
}

/// What to do with the new demonstration.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Choice {
    /// Refine guide `index` with the incremental EM (largest `L̂` above `c`).
    Refine {
        /// Index into the guides given to [`decide`].
        index: usize,
    },
    /// No guide is above `c`: `θ_ML` is the new guide.
    Create,
}

/// The outcome of [`decide`].
#[derive(Debug, Clone)]
pub struct Decision {
    /// `θ_ML`, the guide fitted on the new data alone.
    pub ml: Gmm<Euclidean>,
    /// Its EM history.
    pub ml_report: EmReport,
    /// `𝓛(θ_ML | ζ̃)`.
    pub ml_log_likelihood: f64,
    /// Every existing guide, in the order given.
    pub candidates: Vec<Candidate>,
    /// The decision.
    pub choice: Choice,
}

/// The relative likelihood of every guide for `new` (rows `[x, y, z, s]`) and the
/// refine-or-create decision with threshold `c` (module doc).
///
/// # Errors
/// [`LearnError::InvalidParameter`] for `c ∉ [0, 1)` (with `c ≥ 1` not even `θ_ML` would
/// qualify), and the errors of [`fit_guide`] and of the likelihood.
pub fn decide(
    guides: &[&Gmm<Euclidean>],
    new: &[f64],
    opts: &GuideOptions,
    c: f64,
) -> Result<Decision> {
    if !(0.0..1.0).contains(&c) {
        return Err(LearnError::InvalidParameter(format!(
            "relative-likelihood threshold c = {c} outside [0, 1)"
        )));
    }
    check_points(new)?;
    let (ml, ml_report) = fit_guide(new, opts)?;
    let ml_ll = ml.log_likelihood(new)?;
    let mut candidates = Vec::with_capacity(guides.len());
    for (index, g) in guides.iter().enumerate() {
        check_guide(g)?;
        let ll = g.log_likelihood(new)?;
        let relative = (ll - ml_ll).exp();
        candidates.push(Candidate {
            index,
            log_likelihood: ll,
            relative,
            plausibility: Plausibility::of(relative),
        });
    }
    let best = candidates
        .iter()
        .filter(|c2| c2.relative > c)
        .max_by(|a, b| a.relative.total_cmp(&b.relative));
    let choice = match best {
        Some(b) => Choice::Refine { index: b.index },
        None => Choice::Create,
    };
    Ok(Decision {
        ml,
        ml_report,
        ml_log_likelihood: ml_ll,
        candidates,
        choice,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn categories_follow_eq_38_to_40() {
        assert_eq!(Plausibility::of(1.0), Plausibility::VeryPlausible);
        assert_eq!(Plausibility::of(0.34), Plausibility::VeryPlausible);
        assert_eq!(Plausibility::of(1.0 / 3.0), Plausibility::Plausible);
        assert_eq!(Plausibility::of(0.11), Plausibility::Plausible);
        assert_eq!(Plausibility::of(0.1), Plausibility::NotPlausible);
        assert_eq!(Plausibility::of(0.0), Plausibility::NotPlausible);
    }

    #[test]
    fn threshold_out_of_range_is_refused() {
        let pts: Vec<f64> = (0..100)
            .flat_map(|i| {
                let s = i as f64 / 99.0;
                [s, 0.0, 0.0, s]
            })
            .collect();
        for c in [-0.1, 1.0, f64::NAN] {
            assert!(matches!(
                decide(&[], &pts, &GuideOptions::default(), c),
                Err(LearnError::InvalidParameter(_))
            ));
        }
        let d = decide(&[], &pts, &GuideOptions::default(), DEFAULT_THRESHOLD).unwrap();
        assert_eq!(d.choice, Choice::Create);
    }
}
