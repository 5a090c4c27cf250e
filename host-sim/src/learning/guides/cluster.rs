//! Incremental clustering by relative likelihood (seed 001 §6.2, eq. 36–40): does a new
//! demonstration refine an existing guide or become a new one?
//!
//! 1. Fit `θ_ML`, a fresh guide, on the new data `ζ̃` alone (batch EM, eq. 24–29), with the
//!    demonstration's own normalised time as its phase.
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
//! ## Phase (seed 001 §7, [`super::phase`])
//! Every model is scored on the demonstration at *its own* phase: the positions DTW-aligned
//! to the model's mean path ([`super::phase::align_to_guide`], the `matched` rows). For
//! `θ_n` that phase is what makes the same path at another speed the same path. `θ_ML` is
//! fitted once on the demonstration with its own time and then scored like every candidate,
//! on the positions aligned to its own mean path (≈ its own time). Why not score `θ_ML` on
//! the data as aligned for each candidate: that data's phase is `θ_n`'s, not the one `θ_ML`
//! was fitted on, so `θ_ML` would lose likelihood exactly when a candidate's alignment is
//! unusual — for a different path, whose alignment is the most contorted — and `L̂` of that
//! wrong candidate would rise. Refitting `θ_ML` on each candidate's alignment would be exact
//! but costs one EM per guide. With one procedure for all models, the phase is a latent
//! alignment chosen for each model and the data are the same positions `ζ̃`; `L̂` is a ratio of
//! (DTW-approximated) profile likelihoods, and DTW cannot move a position: a different
//! route or end point stays far from `f(s)` at every phase and stays implausible.
//!
//! Eq. 37 writes `1 ≥ L̂`, true when `θ_ML` is the global maximum of the likelihood. EM
//! finds a local one, so an existing guide can score slightly above 1; such a guide is the
//! most plausible of all and is refined (the value is reported as computed, not clipped).

use rayon::prelude::*;

use super::gmr4::{GuideOptions, check_guide, check_points, fit_guide};
use super::phase::{DEFAULT_BAND, GuidePhase, align_to_guide, positions};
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
    /// `𝓛(θ_n | ζ̃)`, mean log-likelihood (eq. 11) of the demonstration at `θ_n`'s phase.
    pub log_likelihood: f64,
    /// RMS distance of the DTW-matched samples to `θ_n`'s mean path, m.
    pub rms_distance: f64,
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
    /// `𝓛(θ_ML | ζ̃)`, at `θ_ML`'s own phase (module doc).
    pub ml_log_likelihood: f64,
    /// Every existing guide, in the order given.
    pub candidates: Vec<Candidate>,
    /// The decision.
    pub choice: Choice,
    /// For [`Choice::Refine`], the demonstration resampled at the chosen guide's phase (rows
    /// `[x, y, z, s]`), the data for its incremental EM.
    pub refine_points: Option<Vec<f64>>,
}

impl Decision {
    /// The best and second-best relative likelihoods' ratio `L̂₁/L̂₂` (∞ with one guide, `None`
    /// without): how clearly the best guide won.
    pub fn margin(&self) -> Option<f64> {
        let mut r: Vec<f64> = self.candidates.iter().map(|c| c.relative).collect();
        r.sort_by(|a, b| b.total_cmp(a));
        match r.as_slice() {
            [] => None,
            [_] => Some(f64::INFINITY),
            [a, b, ..] => Some(a / b),
        }
    }
}

/// The relative likelihood of every guide for `new` (rows `[x, y, z, s]`, `s` the
/// demonstration's own normalised time, which only `θ_ML` uses) and the refine-or-create
/// decision with threshold `c` (module doc).
///
/// # Errors
/// [`LearnError::InvalidParameter`] for `c ∉ [0, 1)` (with `c ≥ 1` not even `θ_ML` would
/// qualify), and the errors of [`fit_guide`], of the alignment and of the likelihood.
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
    let pos = positions(new);
    let (ml, ml_report) = fit_guide(new, opts)?;
    let ml_ll = ml.log_likelihood(&align_to_guide(&ml, &pos, DEFAULT_BAND)?.matched)?;
    // One DTW per guide, on both cores.
    let phases: Vec<Result<GuidePhase>> = guides
        .par_iter()
        .map(|g| {
            check_guide(g)?;
            align_to_guide(g, &pos, DEFAULT_BAND)
        })
        .collect();
    let mut candidates = Vec::with_capacity(guides.len());
    let mut resampled = Vec::with_capacity(guides.len());
    for (index, (g, ph)) in guides.iter().zip(phases).enumerate() {
        let ph = ph?;
        let ll = g.log_likelihood(&ph.matched)?;
        let relative = (ll - ml_ll).exp();
        candidates.push(Candidate {
            index,
            log_likelihood: ll,
            rms_distance: ph.rms_distance,
            relative,
            plausibility: Plausibility::of(relative),
        });
        resampled.push(ph.resampled);
    }
    let best = candidates
        .iter()
        .filter(|c2| c2.relative > c)
        .max_by(|a, b| a.relative.total_cmp(&b.relative));
    let choice = match best {
        Some(b) => Choice::Refine { index: b.index },
        None => Choice::Create,
    };
    let refine_points = match choice {
        Choice::Refine { index } => Some(resampled.swap_remove(index)),
        Choice::Create => None,
    };
    Ok(Decision {
        ml,
        ml_report,
        ml_log_likelihood: ml_ll,
        candidates,
        choice,
        refine_points,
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
