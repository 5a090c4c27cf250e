//! The real fixture inputs of a run: the rendered in-hand camera with Algorithm 1 and tracking
//! ([`crate::perception`]), and the trajectory table learned from simulated demonstrations
//! ([`crate::learning::cubesat`]). `host-sim run` uses these unless files are given.

use std::sync::Mutex;

use rand_chacha::ChaCha8Rng;
use shared::Pose;
use shared::wire::table::TrajectorySample;

use super::sources::{Expert, TrajectorySource, VisionSource};
use crate::perception::{PerceptionConfig, Pipeline};

/// The perception pipeline as a vision source (seed 000 §IV-A).
pub(crate) struct PerceptionVision(pub Pipeline);

impl PerceptionVision {
    /// The default camera, detector and tracker, with the prior that the backplane lies level
    /// (its connectors' TCP z pointing straight down, as `scenario::cubesat::x_targ` says):
    /// a rectangle detector cannot see tilt, and without the prior every detection inherits
    /// the in-hand camera's tilt (`DetectorConfig::board_normal`).
    pub fn new() -> Self {
        Self::with_rate(PerceptionConfig::default().rate_hz)
    }

    /// As [`PerceptionVision::new`], with the camera at `rate_hz` frames per second (the
    /// runner asks for experts at the same cadence).
    pub(crate) fn with_rate(rate_hz: f64) -> Self {
        let mut cfg = PerceptionConfig {
            rate_hz,
            ..PerceptionConfig::default()
        };
        let n = crate::scenario::cubesat::x_targ().orientation * nalgebra::Vector3::z();
        cfg.detector.board_normal = Some([n.x, n.y, n.z]);
        Self(Pipeline::new(cfg))
    }
}

impl Default for PerceptionVision {
    fn default() -> Self {
        Self::new()
    }
}

impl VisionSource for PerceptionVision {
    fn name(&self) -> String {
        "perception: rendered in-hand camera, Alg. 1, R3xS3 Kalman tracking".into()
    }

    fn step(
        &mut self,
        x_ee: &Pose<f64>,
        t_s: f64,
        rng: &mut ChaCha8Rng,
    ) -> anyhow::Result<Vec<Expert>> {
        Ok(self.0.step(x_ee, t_s, rng))
    }
}

/// Seed of the demonstration set the trajectory fixture is learned from. The demonstrations
/// are one fixed dataset recorded before the trials (as the paper's 100 trajectories from an
/// earlier study), not redrawn per trial.
pub(crate) const DEMO_SEED: u64 = 2024;

/// The learned trajectory table (seed 000 §V-A), computed once and reused for every trial.
pub(crate) struct LearnedTrajectory {
    samples: usize,
    cache: Option<Vec<TrajectorySample>>,
}

impl LearnedTrajectory {
    /// A table of `samples` GMR samples (≤ 64, the firmware's capacity).
    pub fn new(samples: usize) -> Self {
        Self {
            samples,
            cache: None,
        }
    }
}

impl TrajectorySource for LearnedTrajectory {
    fn name(&self) -> String {
        format!(
            "learned: CubeSat demonstrations (seed {DEMO_SEED}) → DTW → GMM on R1xR3xS3 → GMR, {} samples",
            self.samples
        )
    }

    fn table(&mut self, _seed: u64) -> anyhow::Result<Vec<TrajectorySample>> {
        if self.cache.is_none() {
            self.cache = Some(learned_table(self.samples)?);
        }
        Ok(self.cache.clone().unwrap_or_default())
    }
}

/// The learned table of `samples` samples, learned once per process: a campaign runs many
/// trials in one process, and the table does not depend on the trial.
fn learned_table(samples: usize) -> anyhow::Result<Vec<TrajectorySample>> {
    static TABLES: Mutex<Vec<(usize, Vec<TrajectorySample>)>> = Mutex::new(Vec::new());
    let mut tables = TABLES
        .lock()
        .map_err(|_| anyhow::anyhow!("the table cache was poisoned by a panic"))?;
    if let Some((_, t)) = tables.iter().find(|(n, _)| *n == samples) {
        return Ok(t.clone());
    }
    let t = crate::learning::cubesat::trajectory_table(DEMO_SEED, samples)?;
    tables.push((samples, t.clone()));
    Ok(t)
}
