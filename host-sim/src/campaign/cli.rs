//! `host-sim campaign` (run a campaign or a shard of it), `campaign merge` (shards into one
//! folder) and `campaign summary` (the summary files again from the records).

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Instant;

use clap::{Args, Subcommand, ValueEnum};

use super::record::{TrialRecord, append_record, merge_one, read_records};
use super::runner::{self, RunSettings};
use super::spec::{CampaignSpec, Scenario, Shard, parse_seeds};
use super::summary::{self, RunLog};
use super::{CampaignError, RECORDS, RUNS, SPEC};
use crate::sim::operator::OperatorVariant;

/// Arguments of `host-sim campaign`.
#[derive(Debug, Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct CampaignArgs {
    /// `merge` or `summary`; without one, run the campaign.
    #[command(subcommand)]
    pub command: Option<CampaignCommand>,
    /// The campaign to run.
    #[command(flatten)]
    pub run: CampaignRunArgs,
}

/// Subcommands of `host-sim campaign`.
#[derive(Debug, Subcommand)]
pub enum CampaignCommand {
    /// Merge the folders of a campaign's shards into one and summarise it.
    Merge(MergeArgs),
    /// Write the summary files again from a campaign folder's records.
    Summary(SummaryArgs),
}

/// The scenario of a campaign.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ScenarioArg {
    /// Seed 000's CubeSat insertion (conditions none, vision, multimodal).
    Cubesat,
    /// Seed 001's pick-and-place (conditions none, default, personal).
    PickPlace,
}

/// Running a campaign (or one shard of it).
#[derive(Debug, Args)]
pub struct CampaignRunArgs {
    /// Scenario.
    #[arg(long, value_enum, default_value_t = ScenarioArg::Cubesat)]
    pub scenario: ScenarioArg,
    /// Conditions, comma-separated (default: all of the scenario's).
    #[arg(long, value_delimiter = ',')]
    pub conditions: Vec<String>,
    /// Operator variants, comma-separated (CubeSat): baseline, no-trust, noise-half,
    /// noise-double, slow, fast.
    #[arg(long, value_delimiter = ',', default_value = "baseline", value_parser = OperatorVariant::parse)]
    pub variants: Vec<OperatorVariant>,
    /// Seeds: `A..B` with both ends (`2000..2199` is 200 seeds), a comma list, or both.
    #[arg(long, value_parser = seed_list)]
    pub seeds: Option<SeedList>,
    /// Time limit of each trial (s of simulated time; default 90 for CubeSat, 120 for
    /// pick-and-place).
    #[arg(long)]
    pub max_time: Option<f64>,
    /// Shorter limits also reported, comma-separated (default 45 for CubeSat).
    #[arg(long, value_delimiter = ',')]
    pub report_limits: Option<Vec<f64>>,
    /// Trials at a time (each is a simulator thread and a firmware process).
    #[arg(long, default_value_t = 1)]
    pub jobs: usize,
    /// This process's share `i/n` of the trials (Slurm array task, Kubernetes Job index).
    #[arg(long, value_parser = Shard::parse, default_value = "0/1")]
    pub shard: Shard,
    /// Campaign folder (created; a rerun with the same options resumes it).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// The `vf-firmware` binary (default: next to this executable).
    #[arg(long, value_name = "PATH")]
    pub firmware: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// The seeds of `--seeds` (one value to clap, however many seeds).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SeedList(pub Vec<u64>);

fn seed_list(s: &str) -> Result<SeedList, String> {
    parse_seeds(s).map(SeedList)
}

/// `host-sim campaign merge`.
#[derive(Debug, Args)]
pub struct MergeArgs {
    /// The merged campaign's folder.
    #[arg(long)]
    pub out: PathBuf,
    /// The shards' folders.
    #[arg(required = true)]
    pub shards: Vec<PathBuf>,
}

/// `host-sim campaign summary`.
#[derive(Debug, Args)]
pub struct SummaryArgs {
    /// The campaign folder.
    pub dir: PathBuf,
}

impl CampaignRunArgs {
    fn spec(&self) -> anyhow::Result<CampaignSpec> {
        let scenario = match self.scenario {
            ScenarioArg::Cubesat => Scenario::Cubesat,
            ScenarioArg::PickPlace => Scenario::PickPlace,
        };
        let seeds = self
            .seeds
            .clone()
            .map(|s| s.0)
            .ok_or_else(|| anyhow::anyhow!("--seeds is required (e.g. --seeds 2000..2199)"))?;
        let spec = CampaignSpec {
            scenario,
            conditions: if self.conditions.is_empty() {
                scenario
                    .conditions()
                    .iter()
                    .map(|c| (*c).to_string())
                    .collect()
            } else {
                self.conditions.clone()
            },
            variants: self.variants.clone(),
            seeds,
            max_time_s: self.max_time.unwrap_or(match scenario {
                Scenario::Cubesat => 90.0,
                Scenario::PickPlace => 120.0,
            }),
            report_limits_s: self.report_limits.clone().unwrap_or(match scenario {
                Scenario::Cubesat => vec![45.0],
                Scenario::PickPlace => Vec::new(),
            }),
        };
        spec.validate()?;
        Ok(spec)
    }
}

/// `git rev-parse HEAD` of the working directory, `-dirty` with modified tracked files.
fn git_rev() -> String {
    let out = |args: &[&str]| {
        std::process::Command::new("git")
            .args(args)
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
    };
    match out(&["rev-parse", "HEAD"]) {
        Some(rev) => match out(&["status", "--porcelain", "--untracked-files=no"]) {
            Some(s) if !s.is_empty() => format!("{rev}-dirty"),
            _ => rev,
        },
        None => "unknown".into(),
    }
}

fn append_run(dir: &Path, log: &RunLog) -> Result<(), CampaignError> {
    use std::io::Write;
    let p = dir.join(RUNS);
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&p)
        .map_err(|e| CampaignError::io(&p, e))?;
    let line = serde_json::to_string(log).map_err(|e| CampaignError::Spec(e.to_string()))?;
    writeln!(f, "{line}").map_err(|e| CampaignError::io(&p, e))
}

/// Runs `host-sim campaign`.
///
/// # Errors
/// Bad options, an unusable folder, a trial that could not run.
pub fn campaign(args: CampaignArgs) -> anyhow::Result<()> {
    match args.command {
        Some(CampaignCommand::Merge(m)) => return merge(&m),
        Some(CampaignCommand::Summary(s)) => return summary_cmd(&s.dir),
        None => {}
    }
    let a = args.run;
    let spec = a.spec()?;
    let out = a
        .out
        .clone()
        .ok_or_else(|| anyhow::anyhow!("--out DIR is required"))?;
    if a.jobs == 0 {
        anyhow::bail!("--jobs must be at least 1");
    }
    let stop = Arc::new(AtomicBool::new(false));
    signal_hook::flag::register(signal_hook::consts::SIGINT, stop.clone())?;
    signal_hook::flag::register(signal_hook::consts::SIGTERM, stop.clone())?;
    let settings = RunSettings {
        spec: spec.clone(),
        shard: a.shard,
        jobs: a.jobs,
        out: out.clone(),
        firmware: a.firmware.clone(),
        progress: !a.quiet,
    };
    // The revision the trials run from: taken before they start, so that edits made while a
    // long campaign runs do not change it.
    let rev = git_rev();
    let t0 = Instant::now();
    let ran = runner::run(&settings, &stop);
    let (n, result) = match ran {
        Ok(p) => (p.ran, Ok(p)),
        Err(e) => (0, Err(e)),
    };
    append_run(
        &out,
        &RunLog {
            command: std::env::args().collect(),
            git_rev: rev,
            shard: format!("{}/{}", a.shard.index, a.shard.count),
            jobs: a.jobs,
            ran: n,
            wall_s: t0.elapsed().as_secs_f64(),
            cpus: std::thread::available_parallelism().map_or(1, usize::from),
        },
    )?;
    let p = result?;
    let s = summary::summarise_folder(&out, &spec)?;
    crate::outln!("{}", summary::markdown(&s))?;
    crate::outln!(
        "{} of this shard's {} trials ran now, {} were recorded before; records in {}",
        p.ran,
        p.shard_trials,
        p.skipped,
        out.join(RECORDS).display()
    )?;
    if p.stopped {
        anyhow::bail!("stopped before every trial ran: rerun the same command to resume");
    }
    Ok(())
}

fn read_spec(dir: &Path) -> Result<CampaignSpec, CampaignError> {
    let p = dir.join(SPEC);
    let text = std::fs::read_to_string(&p).map_err(|e| CampaignError::io(&p, e))?;
    serde_json::from_str(&text).map_err(|e| CampaignError::Record {
        path: p.clone(),
        line: e.line(),
        why: e.to_string(),
    })
}

fn summary_cmd(dir: &Path) -> anyhow::Result<()> {
    let spec = read_spec(dir)?;
    let s = summary::summarise_folder(dir, &spec)?;
    crate::outln!("{}", summary::markdown(&s))?;
    Ok(())
}

/// Merges shard folders: equal specs, records unioned (a trial in two shards must agree),
/// run logs concatenated.
fn merge(m: &MergeArgs) -> anyhow::Result<()> {
    let mut spec: Option<CampaignSpec> = None;
    let mut records: Vec<TrialRecord> = Vec::new();
    let mut runs = Vec::new();
    for d in &m.shards {
        let s = read_spec(d)?;
        if let Some(first) = &spec
            && first != &s
        {
            anyhow::bail!(
                "{} is another campaign than {} (spec.json differs)",
                d.display(),
                m.shards[0].display()
            );
        }
        spec = Some(s);
        let path = d.join(RECORDS);
        for (i, r) in read_records(&path)?.into_iter().enumerate() {
            merge_one(&mut records, r, &path, i + 1)?;
        }
        runs.extend(summary::read_runs(&d.join(RUNS))?);
    }
    let spec = spec.ok_or_else(|| anyhow::anyhow!("no shard folder given"))?;
    runner::claim_folder(&m.out, &spec)?;
    let rp = m.out.join(RECORDS);
    let mut have = read_records(&rp)?;
    records.sort_by(|a, b| a.key.cmp(&b.key));
    for r in records {
        if !have.iter().any(|h| h.key == r.key) {
            append_record(&rp, &r)?;
        }
        merge_one(&mut have, r, &rp, 0)?;
    }
    let old_runs = summary::read_runs(&m.out.join(RUNS))?;
    for r in runs {
        if !old_runs.contains(&r) {
            append_run(&m.out, &r)?;
        }
    }
    let s = summary::summarise_folder(&m.out, &spec)?;
    crate::outln!("{}", summary::markdown(&s))?;
    Ok(())
}
