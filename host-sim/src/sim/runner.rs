//! `host-sim run` (the CubeSat scenario): the sources of vision experts and of the
//! trajectory table, the seeded trials ([`super::cubesat::trial`] on the trial engine),
//! `report.json`, `bus.log` and the plots of the first trial.

use std::fs::File;
use std::io::BufWriter;

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};

use super::cubesat::{self, SourceNames};
use super::engine::TrialId;
use super::link::Link;
use super::options::RunOptions;
use super::plots;
use super::report::RunReport;
use super::sources::{FileTrajectory, FileVision};

/// Runs all trials and writes `report.json`, `bus.log` (first trial) and the plots into
/// `opts.out`.
///
/// # Errors
/// Setup failures: output directory, bus, firmware binary, rejected uploads.
pub(crate) fn run(opts: &mut RunOptions) -> anyhow::Result<RunReport> {
    std::fs::create_dir_all(&opts.out)
        .with_context(|| format!("creating {}", opts.out.display()))?;
    if opts.vision_source.is_none()
        && let Some(p) = &opts.detections
    {
        opts.vision_source = Some(Box::new(FileVision::open(p)?));
    }
    if opts.trajectory_source.is_none()
        && let Some(p) = &opts.table
    {
        opts.trajectory_source = Some(Box::new(FileTrajectory::new(p)));
    }
    // Without files: the real pipelines (rendered camera + Alg. 1; learned GMR table).
    let wanted = opts.fixtures.enable();
    if wanted.vision && opts.vision_source.is_none() {
        opts.vision_source = Some(Box::new(super::live_sources::PerceptionVision::with_rate(
            opts.camera_hz,
        )));
    }
    if wanted.trajectory && opts.trajectory_source.is_none() {
        opts.trajectory_source = Some(Box::new(super::live_sources::LearnedTrajectory::new(
            shared::wire::table::TRAJECTORY_CAPACITY,
        )));
    }
    let enable = opts.fixtures.enable();
    if !enable.vision {
        opts.vision_source = None;
    } else if opts.vision_source.is_none() {
        eprintln!(
            "host-sim: no vision source (--detections FILE): the visual-servoing fixture gets no experts in this run"
        );
    }
    if enable.trajectory && opts.trajectory_source.is_none() {
        eprintln!(
            "host-sim: no trajectory table (--table FILE): the trajectory fixture is inactive in this run"
        );
    }
    let names = SourceNames {
        vision: opts.vision_source.as_ref().map(|v| v.name()),
        trajectory: opts.trajectory_source.as_ref().map(|t| t.name()),
    };

    let auth = opts.resolve_key()?;
    let mut link = Link::open(&opts.bus, &auth.key)?;
    let bar = if opts.progress && opts.trials > 1 {
        let b = ProgressBar::new(u64::from(opts.trials));
        b.set_style(
            ProgressStyle::with_template("trials [{bar:30}] {pos}/{len} {msg}")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        b
    } else {
        ProgressBar::hidden()
    };
    let mut reports = Vec::new();
    let mut aborted = None;
    let mut successes = 0;
    for i in 0..opts.trials {
        let seed = opts.seed.wrapping_add(u64::from(i));
        let table = match opts.trajectory_source.as_mut() {
            Some(t) if enable.trajectory => Some(t.table(seed)?),
            _ => None,
        };
        let log_this = i == 0 && opts.artifacts;
        if log_this {
            let f = File::create(opts.out.join("bus.log")).context("creating bus.log")?;
            link.set_log(Some(Box::new(BufWriter::new(f))))?;
        }
        let id = TrialId { index: i, seed };
        let t = cubesat::trial(opts, &mut link, id, table.as_deref(), &names);
        if log_this {
            link.set_log(None)?;
        }
        let t = t?;
        if log_this {
            plots::write_all(&opts.out, &t.samples, opts.target, &t.cfg, &t.experts)?;
        }
        successes += usize::from(t.report.success);
        reports.push(t.report);
        bar.inc(1);
        bar.set_message(format!("{successes} inserted"));
        if t.aborted.is_some() {
            aborted = t.aborted;
            break;
        }
    }
    bar.finish_and_clear();
    let report = RunReport::new(reports, aborted).context("no trial ran")?;
    let json = serde_json::to_string_pretty(&report)?;
    std::fs::write(opts.out.join("report.json"), json).context("writing report.json")?;
    Ok(report)
}
