//! `report.json`: what a run measured, per trial and over all trials.

use serde::Serialize;

use super::contact::JamReason;
use super::operator::OperatorEvent;

/// Percentiles of the firmware's tick compute time (µs), from its `--timing-out` JSON.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Percentiles {
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
    /// Largest.
    pub max: f64,
}

impl From<shared_host::timing::Summary> for Percentiles {
    fn from(s: shared_host::timing::Summary) -> Self {
        Self {
            p50: s.p50,
            p99: s.p99,
            max: s.max,
        }
    }
}

/// What every trial of every scenario reports about the loop, the bus and the firmware
/// process (flattened into the scenario's trial report).
#[derive(Debug, Clone, Default, Serialize)]
pub struct LinkFigures {
    /// Simulated time of the trial (s).
    pub sim_time_s: f64,
    /// Control ticks run.
    pub ticks: u64,
    /// Deadline misses (firmware's count, plus the simulator's late cycles in real time).
    pub deadline_misses: u64,
    /// Frames the simulator sent.
    pub frames_tx: u64,
    /// Frames the simulator received.
    pub frames_rx: u64,
    /// Malformed frames: the simulator's decoder plus the firmware's last reported count.
    pub frame_errors: u64,
    /// The firmware's own wire error count (its `Status`; summed over its restarts).
    pub firmware_frame_errors: Option<u64>,
    /// Frames the userspace bus had to drop (queue full).
    pub bus_dropped: u64,
    /// Tick compute time from the firmware's timing report (µs).
    pub tick_compute_us: Option<Percentiles>,
    /// Firmware restarts seen in its `Status` (a new boot, `NOT_CONFIGURED` or
    /// `config_version` 0 after the uploads were acknowledged).
    pub restarts: u32,
    /// Restarts answered by uploading the trial's tables again (acknowledged); fewer than
    /// `restarts` only when the trial ended before the uploads could go.
    pub reuploads: u32,
    /// Lockstep ticks whose `Sync` and joint states were sent again because the firmware had
    /// not answered within `resend_after` (a restarted firmware missed them).
    pub tick_resends: u64,
    /// Torque commands passed over in lockstep because they answered another tick.
    pub commands_other_tick: u64,
    /// FNV-1a (64 bit) over every `TorqueCommand` the arms took, in order (tick, arm, flags,
    /// torque bits): equal for two runs whose arms received the same commands, on any
    /// firmware target (`--firmware-target`).
    pub torque_hash: String,
    /// Torque commands the arms took.
    pub torque_commands: u64,
    /// Controller `Status` messages received.
    pub firmware_statuses: u64,
    /// Ticks whose `Status` and `Telemetry` both arrived (paired by their `tick`).
    pub status_telemetry_pairs: u64,
    /// Of those, ticks whose `Status` said `NOT_CONFIGURED`.
    pub unconfigured_ticks: u64,
    /// Of those, ticks whose `Telemetry` showed a fixture wrench or an active fixture: the
    /// node ran a fixture while unconfigured. Must be 0.
    pub unconfigured_fixture_ticks: u64,
    /// The first such tick.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub first_unconfigured_fixture_tick: Option<u32>,
    /// Heartbeats (`Status`) the simulated nodes sent.
    pub heartbeats_sent: u64,
    /// Union of the `heartbeat_lost` bits of every controller `Status` (bit n: node n,
    /// `NodeRole` index); 0 when the firmware never missed a heartbeat of ours.
    pub heartbeat_lost: u8,
    /// Heartbeat timeouts the firmware counted (its timing report; `None` without one).
    pub heartbeats_lost: Option<u32>,
    /// The firmware node's counters from its timing report (uploads, stale states, stalls…).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub firmware_node: Option<shared_host::timing::NodeFigures>,
    /// How the firmware process ended.
    pub firmware_exit: String,
    /// Why the firmware's timing report could not be read, if it could not.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub timing_error: Option<String>,
}

/// A jam seen during a trial.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub(crate) struct JamRecord {
    /// Time the jam began (s).
    pub t: f64,
    /// Connector letter.
    pub connector: char,
    /// Why.
    pub reason: JamReason,
}

/// The report of one trial.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct TrialReport {
    /// Scenario name.
    pub scenario: String,
    /// Seed.
    pub seed: u64,
    /// Bus (`userspace:NAME` or `socketcan:IFACE`).
    pub bus: String,
    /// `lockstep` or `realtime`.
    pub mode: String,
    /// Fixture condition (`none`, `vision`, `multimodal`).
    pub fixtures: String,
    /// Which fixtures were enabled in the uploaded configuration.
    pub fixtures_enabled: FixturesEnabled,
    /// The vision source, if any.
    pub vision_source: Option<String>,
    /// The trajectory table source, if any.
    pub trajectory_source: Option<String>,
    /// The connector the operator intended.
    pub target_connector: String,
    /// The TCP reached full mating depth in some connector.
    pub inserted: bool,
    /// Which connector.
    pub inserted_connector: Option<String>,
    /// Inserted into the target, within tolerance.
    pub success: bool,
    /// The errors at full depth were within seed 000's tolerance.
    pub within_tolerance: Option<bool>,
    /// Why the trial failed, if it did.
    pub failure: Option<String>,
    /// Lateral error when the subsystem entered the connector (mm): the alignment seed 000's
    /// 0.7 mm tolerance is about.
    pub position_error_mm: Option<f64>,
    /// Larger of yaw and tilt error at entry (deg).
    pub angle_error_deg: Option<f64>,
    /// Yaw error at entry (deg), tolerance 4°.
    pub yaw_error_deg: Option<f64>,
    /// Tilt error at entry (deg), tolerance 2°.
    pub tilt_error_deg: Option<f64>,
    /// Lateral error at full depth (mm), inside the housing's clearance up to wall deflection.
    pub final_position_error_mm: Option<f64>,
    /// Angle error at full depth (deg).
    pub final_angle_error_deg: Option<f64>,
    /// From 10 cm above the PCB to insertion (s), seed 000 §VI-C.
    pub manipulation_time_s: Option<f64>,
    /// Largest fixture force `|w_VF|` reported in telemetry (N).
    pub max_vf_force_n: f64,
    /// The trajectory fixture's share of the fused force near the target (N); see
    /// `trajectory_force_source`.
    pub trajectory_force_near_target_n: Option<f64>,
    /// How `trajectory_force_near_target_n` was obtained.
    pub trajectory_force_source: String,
    /// Largest contact force `|f|` of the backplane on the TCP (N), over every physics
    /// substep; `force.svg` plots the same quantity.
    pub max_contact_force_n: f64,
    /// Insertion attempts the operator began.
    pub attempts: u32,
    /// Jams, in order.
    pub jams: Vec<JamRecord>,
    /// What the operator did.
    pub operator_events: Vec<OperatorEvent>,
    /// Loop, bus and firmware figures.
    #[serde(flatten)]
    pub link: LinkFigures,
}

/// Which fixtures the uploaded configuration enabled.
#[derive(Debug, Clone, Copy, Serialize)]
pub(crate) struct FixturesEnabled {
    /// Visual servoing.
    pub vision: bool,
    /// Trajectory.
    pub trajectory: bool,
}

/// The whole run: every trial, and the aggregates when there is more than one.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct RunReport {
    /// The first trial's fields (for a single trial, the whole story).
    #[serde(flatten)]
    pub first: TrialReport,
    /// Trials run.
    pub trials: u32,
    /// Fraction of trials with `success`.
    pub success_rate: f64,
    /// Mean manipulation time of the successful trials (s).
    pub mean_manipulation_time_s: Option<f64>,
    /// Standard deviation of it (s).
    pub sd_manipulation_time_s: Option<f64>,
    /// Failure reasons and their counts.
    pub failures: std::collections::BTreeMap<String, u32>,
    /// Why the run stopped early (Ctrl-C, crashed firmware), if it did.
    pub aborted: Option<String>,
    /// Every trial (also when there is one).
    pub per_trial: Vec<TrialReport>,
}

impl RunReport {
    /// Aggregates `trials` (at least one).
    pub fn new(trials: Vec<TrialReport>, aborted: Option<String>) -> Option<Self> {
        let first = trials.first()?.clone();
        let n = trials.len();
        let ok: Vec<f64> = trials
            .iter()
            .filter(|t| t.success)
            .filter_map(|t| t.manipulation_time_s)
            .collect();
        let mean = (!ok.is_empty()).then(|| ok.iter().sum::<f64>() / ok.len() as f64);
        let sd = mean.filter(|_| ok.len() > 1).map(|m| {
            (ok.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (ok.len() - 1) as f64).sqrt()
        });
        let mut failures = std::collections::BTreeMap::new();
        for t in &trials {
            if let Some(f) = &t.failure {
                let key = f.split(':').next().unwrap_or(f).to_string();
                *failures.entry(key).or_insert(0) += 1;
            }
        }
        Some(Self {
            first,
            trials: n as u32,
            success_rate: trials.iter().filter(|t| t.success).count() as f64 / n as f64,
            mean_manipulation_time_s: mean,
            sd_manipulation_time_s: sd,
            failures,
            aborted,
            per_trial: trials,
        })
    }

    /// A few human-readable lines.
    pub(crate) fn summary(&self) -> String {
        let f = &self.first;
        let mut s = format!(
            "scenario {} | fixtures {} | bus {} | mode {} | target {}\n",
            f.scenario, f.fixtures, f.bus, f.mode, f.target_connector
        );
        if self.trials == 1 {
            s += &format!(
                "seed {}: {} | inserted {} ({}) | position error {} mm | angle error {} deg | manipulation time {} s\n",
                f.seed,
                if f.success { "SUCCESS" } else { "FAILED" },
                f.inserted,
                f.inserted_connector.as_deref().unwrap_or("-"),
                opt(f.position_error_mm, 3),
                opt(f.angle_error_deg, 2),
                opt(f.manipulation_time_s, 2),
            );
            if let Some(r) = &f.failure {
                s += &format!("failure: {r}\n");
            }
        } else {
            s += &format!(
                "{} trials (seeds {}…): success rate {:.1} % | mean manipulation time {} s (sd {})\n",
                self.trials,
                f.seed,
                self.success_rate * 100.0,
                opt(self.mean_manipulation_time_s, 2),
                opt(self.sd_manipulation_time_s, 2),
            );
            for (k, v) in &self.failures {
                s += &format!("  {v} × {k}\n");
            }
        }
        let ticks: u64 = self.per_trial.iter().map(|t| t.link.ticks).sum();
        let rx: u64 = self.per_trial.iter().map(|t| t.link.frames_rx).sum();
        let tx: u64 = self.per_trial.iter().map(|t| t.link.frames_tx).sum();
        let err: u64 = self.per_trial.iter().map(|t| t.link.frame_errors).sum();
        let miss: u64 = self.per_trial.iter().map(|t| t.link.deadline_misses).sum();
        s += &format!(
            "ticks {ticks} | frames tx {tx} rx {rx} | frame errors {err} | deadline misses {miss} | max |w_VF| {:.2} N",
            self.per_trial
                .iter()
                .map(|t| t.max_vf_force_n)
                .fold(0.0, f64::max)
        );
        if let Some(p) = f.link.tick_compute_us {
            s += &format!(
                " | tick compute p50 {:.1} µs p99 {:.1} µs max {:.1} µs",
                p.p50, p.p99, p.max
            );
        }
        s += "\n";
        s += &LinkFigures::health_line(self.per_trial.iter().map(|t| &t.link));
        if let Some(a) = &self.aborted {
            s += &format!("\naborted: {a}");
        }
        s
    }
}

impl LinkFigures {
    /// One summary line over `trials`: firmware restarts and re-uploads, the heartbeats the
    /// firmware missed, the unconfigured ticks and those with a fixture on.
    pub(crate) fn health_line<'a>(trials: impl IntoIterator<Item = &'a LinkFigures>) -> String {
        let (mut restarts, mut reuploads, mut resends, mut lost_bits) = (0u32, 0u32, 0u64, 0u8);
        let (mut lost, mut lost_known) = (0u32, false);
        let (mut unconfigured, mut bad) = (0u64, 0u64);
        for t in trials {
            restarts += t.restarts;
            reuploads += t.reuploads;
            resends += t.tick_resends;
            lost_bits |= t.heartbeat_lost;
            if let Some(n) = t.heartbeats_lost {
                lost += n;
                lost_known = true;
            }
            unconfigured += t.unconfigured_ticks;
            bad += t.unconfigured_fixture_ticks;
        }
        format!(
            "firmware restarts {restarts} (re-uploaded {reuploads}) | tick resends {resends} | heartbeat_lost 0x{lost_bits:02x} | heartbeats lost {} | unconfigured ticks {unconfigured}, with fixtures on {bad}",
            if lost_known {
                lost.to_string()
            } else {
                "-".into()
            }
        )
    }
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "-".into(), |x| format!("{x:.digits$}"))
}
