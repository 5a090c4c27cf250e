//! The CubeSat trajectory fixture of seed 000 (§V-A, §VI), built on the learning library:
//! simulated demonstrations towards the damaged connector E, DTW, the R¹×R³×S³ GMM and its
//! GMR table, in one call ([`trajectory_table`]).
//!
//! - [`demos`]: the simulated demonstrator;
//! - [`plot`]: the picture of Fig. 4;
//! - [`cli`]: `host-sim demos | train | table | plot`.

pub mod cli;
pub mod demos;
pub mod plot;

use shared::wire::table::TrajectorySample;

use crate::learning::data::Demo;
use crate::learning::dtw::{Aligned, DtwOptions, align_poses};
use crate::learning::em::{DEFAULT_REG_POSE, EmOptions, EmReport, Gmm, Init, fit};
use crate::learning::error::Result;
use crate::learning::gmr;
use crate::learning::manifold::TimePose;
use demos::{DemoConfig, generate};

/// Demonstrations of the fast path (the paper's dataset size).
pub(crate) const DEMOS: usize = 100;
/// Sampling rate of the fast path's demonstrations, Hz: 20 Hz gives 150–300 samples per
/// demonstration (about 20,000 training poses), plenty for K = 10 and ~0.3 s in release.
pub const FAST_RATE_HZ: f64 = 20.0;
/// Components of the trajectory GMM (`M_PB`; the paper does not state its value).
pub const COMPONENTS: usize = 10;

/// The EM options used for trajectory fixtures: K components, time-based initialisation,
/// `tol = 1e-6` (eq. 29), at most 200 iterations, [`DEFAULT_REG_POSE`].
pub fn pose_em_options(components: usize, seed: u64) -> EmOptions {
    EmOptions {
        max_iter: 200,
        tol: 1e-6,
        init: Init::TimeBins { coordinate: 0 },
        seed,
        ..EmOptions::new(components, DEFAULT_REG_POSE)
    }
}

/// DTW-aligns pose demonstrations and fits the R¹×R³×S³ GMM (seed 000 §V-A).
///
/// # Errors
/// Those of [`align_poses`] and [`fit`].
pub fn train_poses(
    demos: &[Demo],
    opts: &EmOptions,
    dtw: &DtwOptions,
    on_iteration: impl FnMut(usize, f64),
) -> Result<(Gmm<TimePose>, EmReport, Aligned)> {
    let aligned = align_poses(demos, dtw)?;
    let points = aligned.points();
    let (gmm, report) = fit(&TimePose, &points, opts, on_iteration)?;
    Ok((gmm, report, aligned))
}

/// The demonstrations of the fast path: [`DEMOS`] at [`FAST_RATE_HZ`], drawn from `seed`.
///
/// # Errors
/// Those of [`generate`].
pub fn fast_demos(seed: u64) -> Result<Vec<Demo>> {
    generate(&DemoConfig {
        count: DEMOS,
        rate_hz: FAST_RATE_HZ,
        samples: None,
        seed,
    })
}

/// The CubeSat trajectory table: generates [`DEMOS`] seeded demonstrations at
/// [`FAST_RATE_HZ`], aligns them by DTW, fits a [`COMPONENTS`]-component GMM on R¹×R³×S³
/// ([`pose_em_options`]) and evaluates GMR (eq. 13–14) at `samples` equally spaced
/// normalised times in `[0, 1]`. Deterministic in `seed`.
///
/// # Errors
/// `samples` > 64 ([`crate::learning::LearnError::TableTooLarge`]) or < 2, and any failure of the
/// pipeline.
pub fn trajectory_table(seed: u64, samples: usize) -> anyhow::Result<Vec<TrajectorySample>> {
    // Check the size first: no point learning a table that cannot be sent.
    gmr::check_table_size(samples)?;
    let demos = fast_demos(seed)?;
    let (gmm, _, _) = train_poses(
        &demos,
        &pose_em_options(COMPONENTS, seed),
        &DtwOptions::default(),
        |_, _| {},
    )?;
    Ok(gmr::trajectory_table(&gmm, samples)?)
}
