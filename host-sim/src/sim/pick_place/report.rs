//! `report.json` of a pick-and-place run: per trial (seed 001 §7.1's figures) and over all
//! trials.

use serde::Serialize;
use shared::config::FixtureEnable;

use super::collisions::CollisionEvent;
use crate::scenario::pick_place::PickPlaceLayout;
use crate::sim::comanip_operator::TaskEvent;
use crate::sim::report::LinkFigures;

/// Pick-and-place time of one disc (seed 001 §7.1 `t_i`).
#[derive(Debug, Clone, Serialize)]
pub struct DiscTime {
    /// Disc index in the layout.
    pub disc: usize,
    /// Its box.
    pub box_name: String,
    /// Grip to release (s).
    pub time_s: f64,
}

/// One pick-and-place trial.
#[derive(Debug, Clone, Serialize)]
pub struct PickPlaceTrial {
    /// `pick-place`.
    pub scenario: String,
    /// Seed (operator, noise, personal library).
    pub seed: u64,
    /// Bus.
    pub bus: String,
    /// `lockstep`.
    pub mode: String,
    /// `none`, `default`, `personal`.
    pub guides: String,
    /// `hard` or `soft`.
    pub guide_weighting: String,
    /// Which fixtures the uploaded configuration enabled (`guides` only, or none).
    pub fixtures_enabled: FixtureEnable,
    /// The uploaded guides, slot order.
    pub guide_names: Vec<String>,
    /// Library folder.
    pub guide_library: Option<String>,
    /// The incremental workflow's decisions (personal).
    pub guide_decisions: Vec<String>,
    /// All six discs placed.
    pub completed: bool,
    /// Why not, if not.
    pub failure: Option<String>,
    /// First grip to last release (s), seed 001 `T_j`.
    pub total_time_s: Option<f64>,
    /// Per disc.
    pub disc_times_s: Vec<DiscTime>,
    /// Collisions with box walls.
    pub collisions: u32,
    /// Per box (blue, brown, black).
    pub collisions_per_box: Vec<u32>,
    /// Every collision.
    pub collision_events: Vec<CollisionEvent>,
    /// Movements the operator re-planned after a collision.
    pub replans: u32,
    /// The operator's speed factor.
    pub operator_speed: f64,
    /// Largest `|w_VF|` (telemetry), i.e. the guide force (N).
    pub max_guide_force_n: f64,
    /// Mean weight of each guide over the trial (GuideTelemetry).
    pub mean_guide_weight: Vec<f64>,
    /// `GuideTelemetry` messages received.
    pub guide_telemetry_messages: u64,
    /// Task events (reach, grip, lift, transport, release, return per disc).
    pub events: Vec<TaskEvent>,
    /// Loop, bus and firmware figures.
    #[serde(flatten)]
    pub link: LinkFigures,
}

/// Mean and sample standard deviation.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct MeanSd {
    /// Mean.
    pub mean: f64,
    /// Sample standard deviation (0 for one value).
    pub sd: f64,
    /// Values.
    pub n: usize,
}

impl MeanSd {
    /// Of `v`; `None` when empty.
    pub(crate) fn of(v: &[f64]) -> Option<Self> {
        if v.is_empty() {
            return None;
        }
        let n = v.len();
        let mean = v.iter().sum::<f64>() / n as f64;
        let sd = if n > 1 {
            (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt()
        } else {
            0.0
        };
        Some(Self { mean, sd, n })
    }
}

/// The run: the first trial flattened (like the CubeSat report), the summary, every trial.
#[derive(Debug, Clone, Serialize)]
pub struct PickPlaceReport {
    /// First trial.
    #[serde(flatten)]
    pub first: PickPlaceTrial,
    /// Trials.
    pub trials: u32,
    /// Fraction with all discs placed.
    pub completed_rate: f64,
    /// Total task time of the completed trials (s).
    pub total_time: Option<MeanSd>,
    /// Disc time, all discs of all trials (s).
    pub disc_time: Option<MeanSd>,
    /// Disc time per box (blue, brown, black) (s).
    pub disc_time_per_box: Vec<Option<MeanSd>>,
    /// Collisions per trial.
    pub collisions: Option<MeanSd>,
    /// Trials with at least one collision.
    pub trials_with_collision: u32,
    /// Collisions per box, summed over trials.
    pub collisions_per_box: Vec<u32>,
    /// Why the run stopped early, if it did.
    pub aborted: Option<String>,
    /// Every trial.
    pub per_trial: Vec<PickPlaceTrial>,
}

impl PickPlaceReport {
    pub fn new(trials: Vec<PickPlaceTrial>, aborted: Option<String>) -> Option<Self> {
        let first = trials.first()?.clone();
        let n = trials.len();
        let totals: Vec<f64> = trials.iter().filter_map(|t| t.total_time_s).collect();
        let discs: Vec<f64> = trials
            .iter()
            .flat_map(|t| t.disc_times_s.iter().map(|d| d.time_s))
            .collect();
        let layout = PickPlaceLayout::default();
        let per_box = layout
            .boxes
            .iter()
            .map(|b| {
                let v: Vec<f64> = trials
                    .iter()
                    .flat_map(|t| t.disc_times_s.iter())
                    .filter(|d| d.box_name == b.name)
                    .map(|d| d.time_s)
                    .collect();
                MeanSd::of(&v)
            })
            .collect();
        let coll: Vec<f64> = trials.iter().map(|t| f64::from(t.collisions)).collect();
        let mut cpb = vec![0u32; layout.boxes.len()];
        for t in &trials {
            for (c, x) in cpb.iter_mut().zip(&t.collisions_per_box) {
                *c += x;
            }
        }
        Some(Self {
            first,
            trials: n as u32,
            completed_rate: trials.iter().filter(|t| t.completed).count() as f64 / n as f64,
            total_time: MeanSd::of(&totals),
            disc_time: MeanSd::of(&discs),
            disc_time_per_box: per_box,
            collisions: MeanSd::of(&coll),
            trials_with_collision: trials.iter().filter(|t| t.collisions > 0).count() as u32,
            collisions_per_box: cpb,
            aborted,
            per_trial: trials,
        })
    }

    /// A few human-readable lines.
    pub(crate) fn summary(&self) -> String {
        let f = &self.first;
        let ms = |m: &Option<MeanSd>| {
            m.map_or_else(|| "-".into(), |m| format!("{:.2} (sd {:.2})", m.mean, m.sd))
        };
        let mut s = format!(
            "scenario pick-place | guides {} ({}) | bus {} | {} trials (seeds {}…)\n",
            f.guides, f.guide_weighting, f.bus, self.trials, f.seed
        );
        s += &format!(
            "completed {:.0} % | total time {} s | disc time {} s | collisions/trial {} | trials with a collision {}/{} | per box {:?}\n",
            self.completed_rate * 100.0,
            ms(&self.total_time),
            ms(&self.disc_time),
            ms(&self.collisions),
            self.trials_with_collision,
            self.trials,
            self.collisions_per_box,
        );
        let ticks: u64 = self.per_trial.iter().map(|t| t.link.ticks).sum();
        let err: u64 = self.per_trial.iter().map(|t| t.link.frame_errors).sum();
        let gt: u64 = self
            .per_trial
            .iter()
            .map(|t| t.guide_telemetry_messages)
            .sum();
        s += &format!(
            "ticks {ticks} | frame errors {err} | GuideTelemetry {gt} | max guide force {:.1} N",
            self.per_trial
                .iter()
                .map(|t| t.max_guide_force_n)
                .fold(0.0, f64::max)
        );
        s += "\n";
        s += &LinkFigures::health_line(self.per_trial.iter().map(|t| &t.link));
        if let Some(a) = &self.aborted {
            s += &format!("\naborted: {a}");
        }
        s
    }
}
