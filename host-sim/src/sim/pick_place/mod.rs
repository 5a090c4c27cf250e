//! `host-sim run --scenario pick-place`: seed 001's evaluation (§7) in direct co-manipulation,
//! against the real `vf-firmware` process over the bus.
//!
//! ## World
//! The layout of [`crate::scenario::pick_place::PickPlaceLayout`] (§7.2, Fig. 11): six
//! discs at the workstation, two per box, three open boxes of increasing difficulty (blue,
//! brown, black). ONE arm: the remote LWR4 of [`super::arm_node`] (its TCP 0.20 m below the
//! flange stands for the gripper), pushed at its TCP by the simulated operator of
//! [`super::comanip_operator`]. There is no input device: the configuration sets
//! `Config::comanipulation`, so the firmware commands the guides' force alone, `τ = Jᵀ F_res`
//! (seed 001 eq. (21)/(23)), with every saturation and rate limit of the controller.
//!
//! ## Collisions
//! The box walls are volumes ([`crate::scenario::pick_place::PlaceBox::wall_contains`]: the outer box minus its opening,
//! walls 1 cm thick). The detector tests the TCP and 8 points of a circle around it — the
//! carried disc's rim ([`DISC_RADIUS`]) while a disc is held, the gripper's outline
//! ([`GRIPPER_RADIUS`]) otherwise — and counts a collision each time some point enters a
//! box's walls after all were out of them. The walls are *not* physical in this simulator (no
//! contact force): the operator reacts to a detected collision (stops, lifts, re-plans).
//!
//! ## Guides
//! `--guides none` uploads none; `default` uploads the library of
//! [`crate::learning::guides::init_default`] (the expert's guides, one per box, written to
//! `OUT/default-guides/`); `personal` uploads the library the simulated user of each trial
//! built with the incremental workflow (`Library::add_demonstration`: the clustering of
//! eq. (36)–(40) decides refine or create) from their own, noisier demonstrations, written to
//! `OUT/personal-guides/seed-N/`. Each guide goes as `TableKind::Guide(i)`: its GMR table
//! (means, `df/ds`, eq. (17) covariances) of [`TABLE_SAMPLES`] samples.
//!
//! ## Figures (report.json)
//! Seed 001 §7.1: the total task time `T` (first grip to last release), the pick-and-place
//! time `t_i` of each disc (its grip to its release), the collisions (per box), and the weight
//! of each guide over time from `GuideTelemetry` (`guide_weights.csv`, `guide_weights.svg`,
//! first trial).

mod collisions;
mod library;
mod report;
mod trial;

use std::fs::File;
use std::io::BufWriter;

use anyhow::Context;
use shared::config::GuideWeighting;

use super::comanip_operator::ComanipParams;
use super::engine::TrialId;
use super::link::Link;
use super::options::RunOptions;

pub use collisions::{CollisionDetector, CollisionEvent, contact_points, path_collisions};
pub(crate) use library::{default_library, personal_library};
pub use report::{DiscTime, MeanSd, PickPlaceReport, PickPlaceTrial};

/// Radius of a carried disc (m).
pub const DISC_RADIUS: f64 = 0.03;
/// Radius of the gripper's outline without a disc (m).
pub(crate) const GRIPPER_RADIUS: f64 = 0.015;
/// Samples of each uploaded guide table (the firmware's capacity, `GUIDE_CAPACITY`).
pub(crate) const TABLE_SAMPLES: usize = shared::wire::table::GUIDE_CAPACITY;
/// Order the discs are placed in: blue, brown, black, then again (two repetitions per box,
/// seed 001 §7.3 `r1`, `r2`).
pub(crate) const DISC_ORDER: [usize; 6] = [0, 2, 4, 1, 3, 5];

/// `--guides`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum GuideSet {
    /// No guide (seed 001 `pp1`).
    None,
    /// The expert's default guides (`pp2`).
    Default,
    /// The guides the simulated user made with the incremental workflow (`pp3`).
    Personal,
}

impl GuideSet {
    /// The CLI name.
    pub(crate) fn name(self) -> &'static str {
        match self {
            GuideSet::None => "none",
            GuideSet::Default => "default",
            GuideSet::Personal => "personal",
        }
    }
}

/// Options of a pick-and-place run.
pub(crate) struct PickPlaceOptions {
    /// Firmware, bus, seeds, trials, output, rate, time limit, progress.
    pub run: RunOptions,
    /// Which guides.
    pub guides: GuideSet,
    /// Hard (eq. (20)–(21)) or soft (eq. (22)–(23)) weighting.
    pub weighting: GuideWeighting,
    /// The operator model.
    pub operator: ComanipParams,
    /// Expert demonstrations per box for the default library.
    pub default_demos_per_box: usize,
    /// The user's demonstrations per box for the personal library.
    pub personal_demos_per_box: usize,
    /// The user's via-point scatter (m): novices demonstrate less precisely than the expert.
    pub personal_via_sd: f64,
    /// Samples per demonstration (seed 001 §7: M = 2000).
    pub demo_samples: usize,
}

impl Default for PickPlaceOptions {
    fn default() -> Self {
        Self {
            run: RunOptions {
                max_time_s: 120.0,
                ..RunOptions::default()
            },
            guides: GuideSet::Default,
            weighting: GuideWeighting::Soft,
            operator: ComanipParams::default(),
            default_demos_per_box: 3,
            personal_demos_per_box: 2,
            personal_via_sd: 0.012,
            demo_samples: 2000,
        }
    }
}

/// Runs all trials and writes `report.json`, `bus.log` (first trial), `guide_weights.csv`
/// and `guide_weights.svg` (first trial) and the guide libraries into `opts.run.out`.
///
/// # Errors
/// Setup failures: output directory, bus, firmware, rejected uploads, guide learning.
pub(crate) fn run(opts: &mut PickPlaceOptions) -> anyhow::Result<PickPlaceReport> {
    let out = opts.run.out.clone();
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let default = match opts.guides {
        GuideSet::Default => Some(default_library(&out.join("default-guides"), opts)?),
        _ => None,
    };
    let auth = opts.run.resolve_key()?;
    let mut link = Link::open(&opts.run.bus, &auth.key)?;
    let mut trials = Vec::new();
    let mut aborted = None;
    for i in 0..opts.run.trials {
        let seed = opts.run.seed.wrapping_add(u64::from(i));
        let personal = match opts.guides {
            GuideSet::Personal => Some(personal_library(
                &out.join("personal-guides").join(format!("seed-{seed}")),
                seed,
                opts,
            )?),
            _ => None,
        };
        let guides = default.as_ref().or(personal.as_ref());
        let log_this = i == 0 && opts.run.artifacts;
        if log_this {
            let f = File::create(out.join("bus.log")).context("creating bus.log")?;
            link.set_log(Some(Box::new(BufWriter::new(f))))?;
        }
        let t = trial::trial(opts, &mut link, TrialId { index: i, seed }, guides);
        if log_this {
            link.set_log(None)?;
        }
        let t = t?;
        if log_this {
            trial::write_weights(&out, &t.rows, &t.report.guide_names)?;
        }
        if opts.run.progress {
            eprintln!(
                "seed {seed}: {} total {} s, collisions {}",
                if t.report.completed {
                    "completed"
                } else {
                    "NOT completed"
                },
                t.report
                    .total_time_s
                    .map_or_else(|| "-".into(), |x| format!("{x:.2}")),
                t.report.collisions
            );
        }
        trials.push(t.report);
        if t.aborted.is_some() {
            aborted = t.aborted;
            break;
        }
    }
    let report = PickPlaceReport::new(trials, aborted).context("no trial ran")?;
    std::fs::write(
        out.join("report.json"),
        serde_json::to_string_pretty(&report)?,
    )
    .context("writing report.json")?;
    Ok(report)
}

#[cfg(test)]
mod tests {
    use nalgebra::Vector3;

    use super::*;

    #[test]
    fn mean_sd_matches_the_textbook() {
        let m = MeanSd::of(&[1.0, 2.0, 3.0, 4.0]).unwrap();
        assert!((m.mean - 2.5).abs() < 1e-12);
        assert!((m.sd - (5.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert!(MeanSd::of(&[]).is_none());
    }

    #[test]
    fn contact_points_lie_on_the_circle() {
        let c = Vector3::new(0.1, 0.2, 0.3);
        let p = contact_points(c, 0.03);
        assert_eq!(p[0], c);
        for q in &p[1..] {
            assert!(((q - c).norm() - 0.03).abs() < 1e-12);
            assert!((q.z - c.z).abs() < 1e-15);
        }
    }
}
