//! The summary of a campaign's records: per variant, limit and condition the success rate
//! with its Wilson interval and the task times with bootstrap intervals; per pair of
//! conditions the paired comparisons on the seeds both ran. Written as `campaign.json`
//! (everything, machine-readable), `trials.csv` (one row per trial), `summary.md` and plots.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::plots::{self, ConditionSeries, PairedSeries};
use super::record::TrialRecord;
use super::spec::{CampaignSpec, TrialKey};
use super::stats::{self, Interval, Statistic};
use super::{CampaignError, RECORDS};
use crate::sim::operator::OperatorVariant;

/// Bootstrap resamples of every interval.
const BOOT_ITERS: usize = 10_000;
/// Seed of the bootstrap (the summary is reproducible).
const BOOT_SEED: u64 = 0x5EED_B007;
/// Level of every interval.
const LEVEL: f64 = 0.95;

/// How one `host-sim campaign` invocation ran (`runs.jsonl`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunLog {
    /// The command line.
    pub command: Vec<String>,
    /// `git rev-parse HEAD` of the working directory, with `-dirty` when tracked files were
    /// modified; `unknown` outside a checkout.
    pub git_rev: String,
    /// The shard, `i/n`.
    pub shard: String,
    /// Trials at a time.
    pub jobs: usize,
    /// Trials finished by this invocation.
    pub ran: usize,
    /// Wall time of the invocation (s).
    pub wall_s: f64,
    /// Logical CPUs of the machine.
    pub cpus: usize,
}

/// One condition at one limit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConditionSummary {
    /// Condition.
    pub condition: String,
    /// Trials recorded.
    pub n: u64,
    /// Successes by the limit.
    pub successes: u64,
    /// Success rate.
    pub rate: f64,
    /// Wilson 95 % interval of the rate.
    pub rate_ci: Interval,
    /// Task time of the successes: n, mean, sd, median, quartiles.
    pub time: Option<stats::Summary>,
    /// Bootstrap 95 % interval of the mean task time.
    pub time_mean_ci: Option<Interval>,
    /// Bootstrap 95 % interval of the median task time.
    pub time_median_ci: Option<Interval>,
    /// Mean attempts per trial (CubeSat).
    pub attempts_mean: Option<f64>,
    /// Mean collisions per trial (pick-and-place).
    pub collisions_mean: Option<f64>,
    /// Trials with at least one collision (pick-and-place).
    pub trials_with_collision: Option<u64>,
    /// Mean wall time per trial on one worker (s): `60 / wall_s_mean` trials per minute.
    pub wall_s_mean: f64,
}

/// Two conditions on the seeds both ran.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PairedSummary {
    /// First condition.
    pub a: String,
    /// Second condition (differences are `b − a`).
    pub b: String,
    /// Seeds both ran.
    pub pairs: u64,
    /// Seeds where only `a` succeeded.
    pub only_a: u64,
    /// Seeds where only `b` succeeded.
    pub only_b: u64,
    /// Exact McNemar test of the success rates (two-sided binomial test on the discordant
    /// seeds).
    pub success_p: f64,
    /// Task time with a failure counted as the limit (a lower bound of its time): median of
    /// `b − a` over all pairs.
    pub time_median_diff_s: f64,
    /// Its mean, with a paired-bootstrap 95 % interval.
    pub time_mean_diff_s: f64,
    /// The interval (none for a single pair).
    pub time_mean_diff_ci: Option<Interval>,
    /// Wilcoxon signed-rank test of those differences (none when every difference is 0).
    pub time_test: Option<stats::Wilcoxon>,
    /// Seeds where `b` took less time than `a`.
    pub b_faster: u64,
    /// The same on the seeds both succeeded: pairs, median difference, Wilcoxon test.
    pub both_succeeded: u64,
    /// Median `b − a` where both succeeded.
    pub both_median_diff_s: Option<f64>,
    /// Wilcoxon test where both succeeded.
    pub both_test: Option<stats::Wilcoxon>,
    /// Collisions per trial `b − a`, mean (pick-and-place).
    pub collisions_mean_diff: Option<f64>,
    /// Wilcoxon test of the collision differences (pick-and-place).
    pub collisions_test: Option<stats::Wilcoxon>,
}

/// One variant at one limit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LimitSummary {
    /// Operator variant.
    pub variant: OperatorVariant,
    /// Limit (s of simulated time).
    pub limit_s: f64,
    /// Per condition, in the spec's order.
    pub conditions: Vec<ConditionSummary>,
    /// Per pair of conditions (spec order: `a` before `b`).
    pub paired: Vec<PairedSummary>,
}

/// `campaign.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CampaignSummary {
    /// The campaign.
    pub spec: CampaignSpec,
    /// Trials the spec has.
    pub trials_expected: usize,
    /// Trials recorded.
    pub trials_recorded: usize,
    /// The invocations that produced the records.
    pub runs: Vec<RunLog>,
    /// Results.
    pub results: Vec<LimitSummary>,
    /// Trials per minute of the invocations together (their workers in parallel).
    pub trials_per_minute: Option<f64>,
    /// What the tests are.
    pub method: String,
}

fn ci(r: Result<Interval, stats::StatsError>) -> Option<Interval> {
    r.ok()
}

/// Summarises `records` of `spec`.
///
/// # Errors
/// [`CampaignError::Spec`] when a record is not a trial of the spec, or a statistic fails on
/// input the summary should have excluded.
pub fn summarise(
    spec: &CampaignSpec,
    records: &[TrialRecord],
    runs: Vec<RunLog>,
) -> Result<CampaignSummary, CampaignError> {
    let keys: std::collections::HashSet<TrialKey> = spec.trials().into_iter().collect();
    if let Some(r) = records.iter().find(|r| !keys.contains(&r.key)) {
        return Err(CampaignError::Spec(format!(
            "record {:?} is not a trial of this campaign",
            r.key
        )));
    }
    let st = |e: stats::StatsError| CampaignError::Spec(format!("statistics: {e}"));
    let by: BTreeMap<&TrialKey, &TrialRecord> = records.iter().map(|r| (&r.key, r)).collect();
    let mut results = Vec::new();
    for v in &spec.variants {
        for limit in spec.limits() {
            let of = |c: &str| -> Vec<&TrialRecord> {
                records
                    .iter()
                    .filter(|r| r.key.variant == *v && r.key.condition == c)
                    .collect()
            };
            let mut conditions = Vec::new();
            for c in &spec.conditions {
                let rs = of(c);
                let n = rs.len() as u64;
                let successes = rs.iter().filter(|r| r.success_by(limit)).count() as u64;
                let times: Vec<f64> = rs.iter().filter_map(|r| r.time_by(limit)).collect();
                let mean = |x: &dyn Fn(&TrialRecord) -> Option<f64>| {
                    let xs: Vec<f64> = rs.iter().filter_map(|r| x(r)).collect();
                    (!xs.is_empty()).then(|| xs.iter().sum::<f64>() / xs.len() as f64)
                };
                conditions.push(ConditionSummary {
                    condition: c.clone(),
                    n,
                    successes,
                    rate: if n > 0 {
                        successes as f64 / n as f64
                    } else {
                        0.0
                    },
                    rate_ci: stats::wilson(successes, n.max(1), LEVEL).map_err(st)?,
                    time: stats::describe(&times).ok(),
                    time_mean_ci: ci(stats::bootstrap_ci(
                        &times,
                        Statistic::Mean,
                        BOOT_ITERS,
                        LEVEL,
                        BOOT_SEED,
                    )),
                    time_median_ci: ci(stats::bootstrap_ci(
                        &times,
                        Statistic::Median,
                        BOOT_ITERS,
                        LEVEL,
                        BOOT_SEED,
                    )),
                    attempts_mean: mean(&|r| r.attempts.map(f64::from)),
                    collisions_mean: mean(&|r| r.collisions.map(f64::from)),
                    trials_with_collision: rs.iter().any(|r| r.collisions.is_some()).then(|| {
                        rs.iter().filter(|r| r.collisions.unwrap_or(0) > 0).count() as u64
                    }),
                    wall_s_mean: mean(&|r| Some(r.wall_s)).unwrap_or(0.0),
                });
            }
            let mut paired = Vec::new();
            for (i, a) in spec.conditions.iter().enumerate() {
                for b in &spec.conditions[i + 1..] {
                    let pairs: Vec<(&TrialRecord, &TrialRecord)> = spec
                        .seeds
                        .iter()
                        .filter_map(|s| {
                            let k = |c: &str| TrialKey {
                                variant: *v,
                                condition: c.into(),
                                seed: *s,
                            };
                            Some((*by.get(&k(a))?, *by.get(&k(b))?))
                        })
                        .collect();
                    if pairs.is_empty() {
                        continue;
                    }
                    paired.push(pair(a, b, &pairs, limit).map_err(st)?);
                }
            }
            results.push(LimitSummary {
                variant: *v,
                limit_s: limit,
                conditions,
                paired,
            });
        }
    }
    let wall: f64 = runs.iter().map(|r| r.wall_s).sum();
    let ran: usize = runs.iter().map(|r| r.ran).sum();
    let trials_per_minute = (wall > 0.0 && ran > 0).then(|| 60.0 * ran as f64 / wall);
    Ok(CampaignSummary {
        spec: spec.clone(),
        trials_expected: spec.trials().len(),
        trials_recorded: records.len(),
        runs,
        results,
        trials_per_minute,
        method: format!(
            "success: rate with Wilson {p} % interval, paired conditions by the exact McNemar test; \
             task time of the successes: mean, sd, median with percentile-bootstrap {p} % intervals \
             ({BOOT_ITERS} resamples); paired times: differences b − a per seed with a failure counted \
             as the limit, Wilcoxon signed-rank test (two-sided; exact for n ≤ 50 without ties or zeros, \
             else normal approximation with tie correction) and a paired-bootstrap {p} % interval of the \
             mean difference",
            p = (LEVEL * 100.0).round()
        ),
    })
}

fn pair(
    a: &str,
    b: &str,
    pairs: &[(&TrialRecord, &TrialRecord)],
    limit: f64,
) -> Result<PairedSummary, stats::StatsError> {
    let only_a = pairs
        .iter()
        .filter(|(x, y)| x.success_by(limit) && !y.success_by(limit))
        .count() as u64;
    let only_b = pairs
        .iter()
        .filter(|(x, y)| !x.success_by(limit) && y.success_by(limit))
        .count() as u64;
    let censored = |r: &TrialRecord| r.time_by(limit).unwrap_or(limit);
    let d: Vec<f64> = pairs
        .iter()
        .map(|(x, y)| censored(y) - censored(x))
        .collect();
    let both: Vec<f64> = pairs
        .iter()
        .filter_map(|(x, y)| Some(y.time_by(limit)? - x.time_by(limit)?))
        .collect();
    let coll: Vec<f64> = pairs
        .iter()
        .filter_map(|(x, y)| Some(f64::from(y.collisions?) - f64::from(x.collisions?)))
        .collect();
    let median = |v: &[f64]| stats::describe(v).map(|s| s.median);
    Ok(PairedSummary {
        a: a.into(),
        b: b.into(),
        pairs: pairs.len() as u64,
        only_a,
        only_b,
        success_p: if only_a + only_b == 0 {
            1.0
        } else {
            stats::mcnemar_exact(only_a, only_b)?
        },
        time_median_diff_s: median(&d)?,
        time_mean_diff_s: d.iter().sum::<f64>() / d.len() as f64,
        time_mean_diff_ci: stats::paired_bootstrap(&d, BOOT_ITERS, LEVEL, BOOT_SEED).ok(),
        time_test: stats::wilcoxon_signed_rank(&d).ok(),
        b_faster: d.iter().filter(|x| **x < 0.0).count() as u64,
        both_succeeded: both.len() as u64,
        both_median_diff_s: median(&both).ok(),
        both_test: stats::wilcoxon_signed_rank(&both).ok(),
        collisions_mean_diff: (!coll.is_empty())
            .then(|| coll.iter().sum::<f64>() / coll.len() as f64),
        collisions_test: stats::wilcoxon_signed_rank(&coll).ok(),
    })
}

/// Writes `campaign.json`, `trials.csv`, `summary.md` and the plots into `dir`.
///
/// # Errors
/// [`CampaignError::Io`]; plotting errors as [`CampaignError::Spec`].
pub fn write(
    dir: &Path,
    s: &CampaignSummary,
    records: &[TrialRecord],
) -> Result<(), CampaignError> {
    let io = |p: &Path| {
        let p = p.to_path_buf();
        move |e: std::io::Error| CampaignError::io(&p, e)
    };
    let p = dir.join("campaign.json");
    let json = serde_json::to_string_pretty(s).map_err(|e| CampaignError::Spec(e.to_string()))?;
    std::fs::write(&p, json).map_err(io(&p))?;
    write_csv(&dir.join("trials.csv"), records)?;
    let p = dir.join("summary.md");
    std::fs::write(&p, markdown(s)).map_err(io(&p))?;
    let plot = |e: plots::PlotError| CampaignError::Spec(format!("plot: {e}"));
    for r in &s.results {
        let tag = format!("{}-{}s", r.variant.name(), r.limit_s);
        // A shard may hold no trial of a condition: it is left out of the shard's plots.
        let series: Vec<ConditionSeries> = r
            .conditions
            .iter()
            .filter(|c| c.n > 0)
            .map(|c| ConditionSeries {
                name: c.condition.clone(),
                times: records
                    .iter()
                    .filter(|x| x.key.variant == r.variant && x.key.condition == c.condition)
                    .filter_map(|x| x.time_by(r.limit_s))
                    .collect(),
                successes: c.successes,
                n: c.n,
                ci: c.rate_ci,
            })
            .collect();
        let title = format!("{} operator, {} s limit", r.variant.name(), r.limit_s);
        if series.is_empty() {
            continue;
        }
        plots::time_box_strip(&dir.join(format!("time-{tag}.svg")), &title, &series)
            .map_err(plot)?;
        plots::success_bars(&dir.join(format!("success-{tag}.svg")), &title, &series)
            .map_err(plot)?;
        let paired: Vec<PairedSeries> = r
            .paired
            .iter()
            // The plot labels `a − b`: the later condition first, as in the table.
            .map(|p| PairedSeries {
                a: p.b.clone(),
                b: p.a.clone(),
                diffs: paired_diffs(records, r.variant, &p.a, &p.b, r.limit_s),
            })
            .collect();
        if !paired.is_empty() {
            plots::paired_differences(&dir.join(format!("paired-{tag}.svg")), &title, &paired)
                .map_err(plot)?;
        }
    }
    Ok(())
}

/// Per seed `b − a` of the task time, a failure counted as the limit.
fn paired_diffs(
    records: &[TrialRecord],
    v: OperatorVariant,
    a: &str,
    b: &str,
    limit: f64,
) -> Vec<f64> {
    let t = |c: &str, seed: u64| {
        records
            .iter()
            .find(|r| r.key.variant == v && r.key.condition == c && r.key.seed == seed)
            .map(|r| r.time_by(limit).unwrap_or(limit))
    };
    let mut seeds: Vec<u64> = records.iter().map(|r| r.key.seed).collect();
    seeds.sort_unstable();
    seeds.dedup();
    seeds
        .into_iter()
        .filter_map(|s| Some(t(b, s)? - t(a, s)?))
        .collect()
}

fn write_csv(path: &Path, records: &[TrialRecord]) -> Result<(), CampaignError> {
    let e = |why: String| CampaignError::Record {
        path: path.to_path_buf(),
        line: 0,
        why,
    };
    let mut w = csv::Writer::from_path(path).map_err(|x| e(x.to_string()))?;
    w.write_record([
        "variant",
        "condition",
        "seed",
        "max_time_s",
        "success",
        "end_s",
        "time_s",
        "attempts",
        "collisions",
        "failure",
        "position_error_mm",
        "angle_error_deg",
        "max_vf_force_n",
        "torque_hash",
        "wall_s",
    ])
    .map_err(|x| e(x.to_string()))?;
    let o = |x: Option<f64>| x.map_or_else(String::new, |v| format!("{v}"));
    let mut rs: Vec<&TrialRecord> = records.iter().collect();
    rs.sort_by(|a, b| a.key.cmp(&b.key));
    for r in rs {
        w.write_record([
            r.key.variant.name().to_string(),
            r.key.condition.clone(),
            r.key.seed.to_string(),
            r.max_time_s.to_string(),
            r.success.to_string(),
            r.end_s.to_string(),
            o(r.time_s),
            r.attempts.map_or_else(String::new, |a| a.to_string()),
            r.collisions.map_or_else(String::new, |a| a.to_string()),
            r.failure.clone().unwrap_or_default(),
            o(r.position_error_mm),
            o(r.angle_error_deg),
            r.max_vf_force_n.to_string(),
            r.torque_hash.clone(),
            format!("{:.2}", r.wall_s),
        ])
        .map_err(|x| e(x.to_string()))?;
    }
    w.flush().map_err(|x| CampaignError::io(path, x))
}

fn method_name(m: stats::WilcoxonMethod) -> &'static str {
    match m {
        stats::WilcoxonMethod::Exact => "exact",
        stats::WilcoxonMethod::Permutation => "exact over sign flips",
        stats::WilcoxonMethod::Normal => "normal approx.",
    }
}

fn p_text(p: f64) -> String {
    if p < 1e-4 {
        format!("{p:.1e}")
    } else {
        format!("{p:.4}")
    }
}

/// The Markdown tables of `summary.md` (and of the README, `scripts/readme-results.py`).
#[must_use]
pub fn markdown(s: &CampaignSummary) -> String {
    let mut o = String::new();
    let seeds = &s.spec.seeds;
    let (lo, hi) = (
        seeds.iter().min().copied().unwrap_or(0),
        seeds.iter().max().copied().unwrap_or(0),
    );
    o.push_str(&format!(
        "{} campaign: {} trials of {} recorded; seeds {lo}–{hi} ({} seeds), conditions {}, time limit {} s.\n\n",
        s.spec.scenario.name(),
        s.trials_recorded,
        s.trials_expected,
        seeds.len(),
        s.spec.conditions.join(", "),
        s.spec.max_time_s,
    ));
    for r in &s.results {
        o.push_str(&format!(
            "### {} operator, {} s limit\n\n| condition | n | success (Wilson 95 %) | task time of successes: mean (sd), median [bootstrap 95 % of the median] | {} |\n|---|---|---|---|---|\n",
            r.variant.name(),
            r.limit_s,
            if s.spec.scenario == super::spec::Scenario::Cubesat {
                "attempts / trial"
            } else {
                "collisions / trial (trials with ≥ 1)"
            }
        ));
        for c in &r.conditions {
            let time = c.time.as_ref().map_or_else(
                || "–".to_string(),
                |t| {
                    format!(
                        "{:.1} s ({}), {:.1} s{}",
                        t.mean,
                        t.sd.map_or_else(|| "–".into(), |sd| format!("{sd:.1}")),
                        t.median,
                        c.time_median_ci
                            .map_or_else(String::new, |i| format!(" [{:.1}, {:.1}]", i.lo, i.hi))
                    )
                },
            );
            let extra = match (c.attempts_mean, c.collisions_mean) {
                (Some(a), _) => format!("{a:.2}"),
                (None, Some(k)) => format!("{k:.2} ({})", c.trials_with_collision.unwrap_or(0)),
                _ => "–".into(),
            };
            o.push_str(&format!(
                "| {} | {} | {}/{} = {:.1} % [{:.1}, {:.1}] | {time} | {extra} |\n",
                c.condition,
                c.n,
                c.successes,
                c.n,
                100.0 * c.rate,
                100.0 * c.rate_ci.lo,
                100.0 * c.rate_ci.hi
            ));
        }
        if !r.paired.is_empty() {
            let pp = s.spec.scenario == super::spec::Scenario::PickPlace;
            o.push_str(&format!(
                "\n| paired (b − a) | seeds | success: only a / only b, McNemar p | time (failure = limit): median Δ, mean Δ [paired bootstrap 95 %], b faster | Wilcoxon signed-rank | both succeeded: n, median Δ, p |{}\n|---|---|---|---|---|---|{}\n",
                if pp { " collisions: mean Δ, Wilcoxon p |" } else { "" },
                if pp { "---|" } else { "" }
            ));
            for p in &r.paired {
                o.push_str(&format!(
                    "| {} − {} | {} | {} / {}, p = {} | {:+.1} s, {:+.1} s [{:+.1}, {:+.1}], {}/{} | {} | {}, {}, {} |\n",
                    p.b,
                    p.a,
                    p.pairs,
                    p.only_a,
                    p.only_b,
                    p_text(p.success_p),
                    p.time_median_diff_s,
                    p.time_mean_diff_s,
                    p.time_mean_diff_ci.map_or(f64::NAN, |i| i.lo),
                    p.time_mean_diff_ci.map_or(f64::NAN, |i| i.hi),
                    p.b_faster,
                    p.pairs,
                    p.time_test.map_or_else(
                        || "no test (all differences 0)".into(),
                        |t| format!(
                            "W = {}, p = {} ({})",
                            t.statistic,
                            p_text(t.p_two_sided),
                            method_name(t.method)
                        )
                    ),
                    p.both_succeeded,
                    p.both_median_diff_s
                        .map_or_else(|| "–".into(), |x| format!("{x:+.1} s")),
                    p.both_test
                        .as_ref()
                        .map_or_else(|| "–".into(), |t| format!("p = {}", p_text(t.p_two_sided))),
                ));
                if pp {
                    o.pop();
                    o.push_str(&format!(
                        " {}, {} |\n",
                        p.collisions_mean_diff
                            .map_or_else(|| "–".into(), |d| format!("{d:+.2}")),
                        p.collisions_test.as_ref().map_or_else(
                            || "–".into(),
                            |t| format!("p = {}", p_text(t.p_two_sided))
                        )
                    ));
                }
            }
        }
        o.push('\n');
    }
    if let Some(t) = s.trials_per_minute {
        let jobs = s.runs.iter().map(|r| r.jobs).max().unwrap_or(1);
        let cpus = s.runs.iter().map(|r| r.cpus).max().unwrap_or(1);
        o.push_str(&format!(
            "Throughput: {t:.1} trials per minute ({jobs} worker{}, {cpus} CPUs)",
            if jobs == 1 { "" } else { "s" }
        ));
        if let Some(r) = s.results.first() {
            let per: Vec<String> = r
                .conditions
                .iter()
                .filter(|c| c.wall_s_mean > 0.0)
                .map(|c| format!("{} {:.1}", c.condition, 60.0 / c.wall_s_mean))
                .collect();
            o.push_str(&format!(
                "; per worker and condition: {} trials per minute",
                per.join(", ")
            ));
        }
        o.push_str(".\n\n");
    }
    o.push_str(&format!("Method: {}.\n", s.method));
    o
}

/// Reads the folder's records and runs, and writes the summary files.
///
/// # Errors
/// As [`summarise`] and [`write`], and unreadable files.
pub fn summarise_folder(dir: &Path, spec: &CampaignSpec) -> Result<CampaignSummary, CampaignError> {
    let records = super::record::read_records(&dir.join(RECORDS))?;
    let runs = read_runs(&dir.join(super::RUNS))?;
    let s = summarise(spec, &records, runs)?;
    write(dir, &s, &records)?;
    Ok(s)
}

/// Reads `runs.jsonl`.
///
/// # Errors
/// [`CampaignError::Io`], [`CampaignError::Record`].
pub fn read_runs(path: &Path) -> Result<Vec<RunLog>, CampaignError> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(CampaignError::io(path, e)),
    };
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            serde_json::from_str(l).map_err(|e| CampaignError::Record {
                path: path.to_path_buf(),
                line: i + 1,
                why: e.to_string(),
            })
        })
        .collect()
}
