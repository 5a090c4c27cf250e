//! One line per finished trial (`records.jsonl`): what the summary needs and what lets a
//! reviewer check a trial again (`host-sim run` with the same seed gives the same
//! `torque_hash`).

use std::io::{BufRead, Write};
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::CampaignError;
use super::spec::TrialKey;
use crate::sim::pick_place::PickPlaceTrial;
use crate::sim::report::TrialReport;

/// The figures of one trial.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrialRecord {
    /// Which trial.
    #[serde(flatten)]
    pub key: TrialKey,
    /// Time limit it ran with (s).
    pub max_time_s: f64,
    /// CubeSat: inserted into the intended connector within tolerance. Pick-and-place: all
    /// discs placed.
    pub success: bool,
    /// Simulated time when the trial ended (s): at the success, or at the limit.
    pub end_s: f64,
    /// The task time of a success (s): CubeSat manipulation time (from 10 cm above the
    /// board, seed 000), pick-and-place total time.
    pub time_s: Option<f64>,
    /// CubeSat: attempts (descents) of the operator.
    pub attempts: Option<u32>,
    /// Pick-and-place: collisions with box walls.
    pub collisions: Option<u32>,
    /// Why it failed.
    pub failure: Option<String>,
    /// CubeSat: lateral position error at entry (mm).
    pub position_error_mm: Option<f64>,
    /// CubeSat: angle error at entry (deg).
    pub angle_error_deg: Option<f64>,
    /// Largest fused fixture force the telemetry reported (N).
    pub max_vf_force_n: f64,
    /// CubeSat: the trajectory fixture's share of the fused force within 1 cm of the target
    /// (N, host estimate of eq. (16)).
    pub trajectory_force_near_target_n: Option<f64>,
    /// Hash over every torque command of the trial (reproduction check).
    pub torque_hash: String,
    /// Bus frame errors (simulator and firmware).
    pub frame_errors: u64,
    /// Wall time the trial took (s).
    pub wall_s: f64,
}

impl TrialRecord {
    /// From a CubeSat trial's report.
    #[must_use]
    pub(crate) fn cubesat(key: TrialKey, max_time_s: f64, r: &TrialReport, wall_s: f64) -> Self {
        Self {
            key,
            max_time_s,
            success: r.success,
            end_s: r.link.sim_time_s,
            time_s: r.manipulation_time_s.filter(|_| r.success),
            attempts: Some(r.attempts),
            collisions: None,
            failure: r.failure.clone(),
            position_error_mm: r.position_error_mm,
            angle_error_deg: r.angle_error_deg,
            max_vf_force_n: r.max_vf_force_n,
            trajectory_force_near_target_n: r.trajectory_force_near_target_n,
            torque_hash: r.link.torque_hash.clone(),
            frame_errors: r.link.frame_errors + r.link.firmware_frame_errors.unwrap_or(0),
            wall_s,
        }
    }

    /// From a pick-and-place trial's report.
    #[must_use]
    pub(crate) fn pick_place(
        key: TrialKey,
        max_time_s: f64,
        r: &PickPlaceTrial,
        wall_s: f64,
    ) -> Self {
        Self {
            key,
            max_time_s,
            success: r.completed,
            end_s: r.link.sim_time_s,
            time_s: r.total_time_s.filter(|_| r.completed),
            attempts: None,
            collisions: Some(r.collisions),
            failure: r.failure.clone(),
            position_error_mm: None,
            angle_error_deg: None,
            max_vf_force_n: r.max_guide_force_n,
            trajectory_force_near_target_n: None,
            torque_hash: r.link.torque_hash.clone(),
            frame_errors: r.link.frame_errors + r.link.firmware_frame_errors.unwrap_or(0),
            wall_s,
        }
    }

    /// A success by `limit_s` of simulated time (the trial ran to `max_time_s ≥ limit_s`;
    /// what happened before the limit does not depend on the longer one).
    #[must_use]
    pub fn success_by(&self, limit_s: f64) -> bool {
        self.success && self.end_s <= limit_s + 1e-9
    }

    /// The task time of a success by `limit_s`.
    #[must_use]
    pub fn time_by(&self, limit_s: f64) -> Option<f64> {
        self.time_s.filter(|_| self.success_by(limit_s))
    }
}

/// Reads `records.jsonl` (none yet: empty). A line that is not a record is an error naming
/// the file and line, not skipped: nothing is lost silently. A record given twice (a merged
/// shard rerun) must be identical; it is kept once.
///
/// # Errors
/// [`CampaignError::Io`], [`CampaignError::Record`].
pub fn read_records(path: &Path) -> Result<Vec<TrialRecord>, CampaignError> {
    let f = match std::fs::File::open(path) {
        Ok(f) => f,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(CampaignError::io(path, e)),
    };
    let mut out: Vec<TrialRecord> = Vec::new();
    for (i, line) in std::io::BufReader::new(f).lines().enumerate() {
        let line = line.map_err(|e| CampaignError::io(path, e))?;
        if line.trim().is_empty() {
            continue;
        }
        let r: TrialRecord = serde_json::from_str(&line).map_err(|e| CampaignError::Record {
            path: path.to_path_buf(),
            line: i + 1,
            why: e.to_string(),
        })?;
        merge_one(&mut out, r, path, i + 1)?;
    }
    Ok(out)
}

/// Adds `r` to `records` unless an identical record of the same trial is there.
///
/// # Errors
/// [`CampaignError::Record`] when the same trial is there with other figures (two runs of
/// one trial that disagree: not the same code or not the same campaign).
pub fn merge_one(
    records: &mut Vec<TrialRecord>,
    r: TrialRecord,
    path: &Path,
    line: usize,
) -> Result<(), CampaignError> {
    match records.iter().find(|o| o.key == r.key) {
        Some(o) if o.torque_hash == r.torque_hash && o.success == r.success => Ok(()),
        Some(o) => Err(CampaignError::Record {
            path: path.to_path_buf(),
            line,
            why: format!(
                "trial {:?} recorded twice with different results ({} vs {})",
                r.key, o.torque_hash, r.torque_hash
            ),
        }),
        None => {
            records.push(r);
            Ok(())
        }
    }
}

/// Appends one record as a line and flushes it: a campaign killed at any point keeps every
/// trial that ended.
///
/// # Errors
/// [`CampaignError::Io`].
pub fn append_record(path: &Path, r: &TrialRecord) -> Result<(), CampaignError> {
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .map_err(|e| CampaignError::io(path, e))?;
    let mut line = serde_json::to_string(r).map_err(|e| CampaignError::Record {
        path: path.to_path_buf(),
        line: 0,
        why: e.to_string(),
    })?;
    line.push('\n');
    f.write_all(line.as_bytes())
        .and_then(|()| f.sync_data())
        .map_err(|e| CampaignError::io(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::operator::OperatorVariant;

    pub(crate) fn record(condition: &str, seed: u64, success: bool, end_s: f64) -> TrialRecord {
        TrialRecord {
            key: TrialKey {
                variant: OperatorVariant::Baseline,
                condition: condition.into(),
                seed,
            },
            max_time_s: 90.0,
            success,
            end_s,
            time_s: success.then_some(end_s - 2.0),
            attempts: Some(1),
            collisions: None,
            failure: (!success).then(|| "timeout".into()),
            position_error_mm: None,
            angle_error_deg: None,
            max_vf_force_n: 1.0,
            trajectory_force_near_target_n: None,
            torque_hash: format!("0x{seed:016x}"),
            frame_errors: 0,
            wall_s: 1.0,
        }
    }

    #[test]
    fn records_round_trip_resume_and_refuse_bad_lines() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("records.jsonl");
        assert!(read_records(&p).unwrap().is_empty());
        let a = record("none", 1, true, 30.0);
        let b = record("vision", 1, false, 90.0);
        append_record(&p, &a).unwrap();
        append_record(&p, &b).unwrap();
        append_record(&p, &a).unwrap();
        assert_eq!(read_records(&p).unwrap(), [a.clone(), b]);
        let mut c = a.clone();
        c.torque_hash = "0x1".into();
        append_record(&p, &c).unwrap();
        let e = read_records(&p).unwrap_err().to_string();
        assert!(e.contains("line 4") && e.contains("different"), "{e}");
        std::fs::write(&p, "{\"seed\": 1}\n").unwrap();
        let e = read_records(&p).unwrap_err().to_string();
        assert!(e.contains("line 1"), "{e}");
    }

    #[test]
    fn a_success_after_a_shorter_limit_is_a_failure_there() {
        let r = record("none", 1, true, 60.0);
        assert!(r.success_by(90.0) && !r.success_by(45.0));
        assert_eq!(r.time_by(45.0), None);
        assert_eq!(r.time_by(90.0), Some(58.0));
    }
}
