//! Runs a campaign's trials: parallel workers in this process, one firmware process and one
//! bus per trial, a record appended as each trial ends, finished trials skipped on a rerun.

use std::collections::{HashSet, VecDeque};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, mpsc};
use std::time::Instant;

use anyhow::Context;
use clap::Parser;
use indicatif::{ProgressBar, ProgressStyle};

use super::record::{TrialRecord, append_record, read_records};
use super::spec::{CampaignSpec, Scenario, Shard, TrialKey};
use super::{CampaignError, RECORDS, SPEC};
use crate::sim::cli::{Ran, RunArgs, run_report};

/// How this process runs its share of a campaign.
#[derive(Debug, Clone)]
pub struct RunSettings {
    /// The campaign.
    pub spec: CampaignSpec,
    /// This process's share.
    pub shard: Shard,
    /// Trials at a time.
    pub jobs: usize,
    /// Output folder (records, summary, plots).
    pub out: PathBuf,
    /// `vf-firmware` to start (default: next to this executable).
    pub firmware: Option<PathBuf>,
    /// Draw a progress bar.
    pub progress: bool,
}

/// What a call of [`run`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Progress {
    /// Trials of this shard.
    pub shard_trials: usize,
    /// Of them, finished before this call (skipped).
    pub skipped: usize,
    /// Finished in this call.
    pub ran: usize,
    /// Stopped (Ctrl-C) before all ran.
    pub stopped: bool,
}

/// `host-sim run` parsed from words, to build a trial's options exactly as the command
/// line would (defaults, checks).
#[derive(Parser)]
struct Words {
    #[command(flatten)]
    run: RunArgs,
}

/// Writes `spec.json` into a new folder, or checks that the folder holds the same campaign.
///
/// # Errors
/// [`CampaignError::Io`]; [`CampaignError::Spec`] when `out` holds another campaign.
pub fn claim_folder(out: &Path, spec: &CampaignSpec) -> Result<(), CampaignError> {
    std::fs::create_dir_all(out).map_err(|e| CampaignError::io(out, e))?;
    let p = out.join(SPEC);
    match std::fs::read_to_string(&p) {
        Ok(text) => {
            let old: CampaignSpec =
                serde_json::from_str(&text).map_err(|e| CampaignError::Record {
                    path: p.clone(),
                    line: e.line(),
                    why: e.to_string(),
                })?;
            if &old != spec {
                return Err(CampaignError::Spec(format!(
                    "{} holds another campaign ({}); use another --out or the same options",
                    out.display(),
                    p.display()
                )));
            }
            Ok(())
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            let text = serde_json::to_string_pretty(spec)
                .map_err(|e| CampaignError::Spec(e.to_string()))?;
            std::fs::write(&p, text).map_err(|e| CampaignError::io(&p, e))
        }
        Err(e) => Err(CampaignError::io(&p, e)),
    }
}

/// Runs the shard's trials that have no record yet.
///
/// # Errors
/// The folder, the records, or a trial that could not run (no firmware, a rejected upload,
/// an aborted trial): the campaign stops, the records so far stay, a rerun resumes.
pub fn run(s: &RunSettings, stop: &Arc<AtomicBool>) -> anyhow::Result<Progress> {
    s.spec.validate()?;
    claim_folder(&s.out, &s.spec)?;
    let records_path = s.out.join(RECORDS);
    let done: HashSet<TrialKey> = read_records(&records_path)?
        .into_iter()
        .map(|r| r.key)
        .collect();
    let mine = s.shard.select(s.spec.trials());
    let shard_trials = mine.len();
    let todo: VecDeque<TrialKey> = mine.into_iter().filter(|k| !done.contains(k)).collect();
    let skipped = shard_trials - todo.len();
    let bar = if s.progress {
        let b = ProgressBar::new(todo.len() as u64);
        b.set_style(
            ProgressStyle::with_template(
                "{elapsed_precise} [{bar:30}] {pos}/{len} trials, ETA {eta} {msg}",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        b
    } else {
        ProgressBar::hidden()
    };
    let work = s.out.join(".work");
    std::fs::create_dir_all(&work).map_err(|e| CampaignError::io(&work, e))?;
    let queue = Mutex::new(todo);
    let counter = AtomicU64::new(0);
    let (tx, rx) = mpsc::channel::<(TrialKey, anyhow::Result<TrialRecord>)>();
    let mut ran = 0;
    let mut first_error = None;
    std::thread::scope(|scope| {
        for _ in 0..s.jobs.max(1) {
            let tx = tx.clone();
            let (queue, counter, work) = (&queue, &counter, &work);
            scope.spawn(move || {
                loop {
                    if stop.load(Ordering::Relaxed) {
                        break;
                    }
                    let Some(key) = queue.lock().ok().and_then(|mut q| q.pop_front()) else {
                        break;
                    };
                    let n = counter.fetch_add(1, Ordering::Relaxed);
                    let r = run_one(s, &key, &work.join(format!("t{n}")), n, stop.clone());
                    if tx.send((key, r)).is_err() {
                        break;
                    }
                }
            });
        }
        drop(tx);
        let mut ok = std::collections::BTreeMap::<String, (u64, u64)>::new();
        for (key, r) in rx {
            match r {
                Ok(rec) => {
                    if let Err(e) = append_record(&records_path, &rec) {
                        stop.store(true, Ordering::Relaxed);
                        first_error.get_or_insert(anyhow::Error::from(e));
                        continue;
                    }
                    ran += 1;
                    let c = ok.entry(rec.key.condition.clone()).or_default();
                    c.0 += u64::from(rec.success);
                    c.1 += 1;
                    bar.inc(1);
                    bar.set_message(
                        ok.iter()
                            .map(|(k, (a, n))| format!("{k} {a}/{n}"))
                            .collect::<Vec<_>>()
                            .join(", "),
                    );
                }
                Err(e) => {
                    // A trial ended by the campaign's own stop (Ctrl-C) is not a fault.
                    let interrupted =
                        stop.load(Ordering::Relaxed) && format!("{e:#}").contains("interrupted");
                    stop.store(true, Ordering::Relaxed);
                    if !interrupted {
                        first_error.get_or_insert(e.context(format!(
                            "trial {} {} seed {}",
                            key.variant.name(),
                            key.condition,
                            key.seed
                        )));
                    }
                }
            }
        }
    });
    bar.finish_and_clear();
    let _ = std::fs::remove_dir_all(&work);
    if let Some(e) = first_error {
        return Err(e);
    }
    Ok(Progress {
        shard_trials,
        skipped,
        ran,
        stopped: skipped + ran < shard_trials,
    })
}

/// One trial in `dir` (removed afterwards) on its own bus.
fn run_one(
    s: &RunSettings,
    key: &TrialKey,
    dir: &Path,
    n: u64,
    stop: Arc<AtomicBool>,
) -> anyhow::Result<TrialRecord> {
    let mut words: Vec<String> = vec![
        "run".into(),
        "--scenario".into(),
        s.spec.scenario.name().into(),
    ];
    words.push(
        match s.spec.scenario {
            Scenario::Cubesat => "--fixtures",
            Scenario::PickPlace => "--guides",
        }
        .into(),
    );
    words.push(key.condition.clone());
    for (k, v) in [
        ("--seed", key.seed.to_string()),
        ("--max-time", s.spec.max_time_s.to_string()),
        ("--out", dir.display().to_string()),
        ("--operator-variant", key.variant.name().into()),
        ("--bus", format!("vfc-{}-{n}", std::process::id())),
    ] {
        words.push(k.into());
        words.push(v);
    }
    words.push("--quiet".into());
    words.push("--no-artifacts".into());
    if let Some(f) = &s.firmware {
        words.push("--firmware".into());
        words.push(f.display().to_string());
    }
    let args = Words::try_parse_from(&words)
        .with_context(|| format!("trial options {words:?}"))?
        .run;
    let t0 = Instant::now();
    let ran = run_report(args, stop);
    let wall = t0.elapsed().as_secs_f64();
    let _ = std::fs::remove_dir_all(dir);
    let rec = match ran? {
        Ran::Cubesat(r) => {
            if let Some(a) = r.aborted {
                anyhow::bail!("aborted: {a}");
            }
            TrialRecord::cubesat(key.clone(), s.spec.max_time_s, &r.first, wall)
        }
        Ran::PickPlace(r) => {
            if let Some(a) = r.aborted {
                anyhow::bail!("aborted: {a}");
            }
            TrialRecord::pick_place(key.clone(), s.spec.max_time_s, &r.first, wall)
        }
    };
    Ok(rec)
}
