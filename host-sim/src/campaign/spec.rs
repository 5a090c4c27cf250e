//! What a campaign runs: scenario, conditions × operator variants × seeds, the time limit,
//! and which share of the trials this process runs (`--shard i/n`).

use serde::{Deserialize, Serialize};

use super::CampaignError;
use crate::sim::operator::OperatorVariant;

/// The scenario of a campaign.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Scenario {
    /// Seed 000's CubeSat insertion: conditions `none`, `vision`, `multimodal`.
    Cubesat,
    /// Seed 001's pick-and-place: conditions `none`, `default`, `personal` (guides).
    PickPlace,
}

impl Scenario {
    /// The conditions the scenario knows, in their natural order.
    #[must_use]
    pub fn conditions(self) -> &'static [&'static str] {
        match self {
            Self::Cubesat => &["none", "vision", "multimodal"],
            Self::PickPlace => &["none", "default", "personal"],
        }
    }

    /// The name on the command line (`host-sim run --scenario`).
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Cubesat => "cubesat",
            Self::PickPlace => "pick-place",
        }
    }
}

/// One trial of a campaign: condition, operator variant, seed. Seed `s` is the same operator,
/// scene and noise in every condition (`sim::streams`), so trials with equal
/// `(variant, seed)` are paired.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct TrialKey {
    /// Operator variant.
    pub variant: OperatorVariant,
    /// Condition (one of [`Scenario::conditions`]).
    pub condition: String,
    /// Trial seed.
    pub seed: u64,
}

/// Everything that defines a campaign's trials; two shards of one campaign have equal specs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CampaignSpec {
    /// Scenario.
    pub scenario: Scenario,
    /// Conditions, compared pairwise in the summary.
    pub conditions: Vec<String>,
    /// Operator variants (`baseline` for the calibrated operator).
    pub variants: Vec<OperatorVariant>,
    /// Seeds, in order.
    pub seeds: Vec<u64>,
    /// Time limit of every trial (s of simulated time).
    pub max_time_s: f64,
    /// Shorter limits also reported: a trial that succeeded by then counts as a success at
    /// that limit (the same trial: nothing before the limit depends on the longer one).
    pub report_limits_s: Vec<f64>,
}

impl CampaignSpec {
    /// Checks the spec: known conditions, no duplicates, at least one of each, limits within
    /// the trial's time limit.
    ///
    /// # Errors
    /// [`CampaignError::Spec`] saying what is wrong.
    pub fn validate(&self) -> Result<(), CampaignError> {
        let bad = |m: String| Err(CampaignError::Spec(m));
        let known = self.scenario.conditions();
        if self.conditions.is_empty() || self.variants.is_empty() || self.seeds.is_empty() {
            return bad("a campaign needs at least one condition, variant and seed".into());
        }
        for (i, c) in self.conditions.iter().enumerate() {
            if !known.contains(&c.as_str()) {
                return bad(format!(
                    "no condition {c:?} in {}; one of {}",
                    self.scenario.name(),
                    known.join(", ")
                ));
            }
            if self.conditions[..i].contains(c) {
                return bad(format!("condition {c:?} given twice"));
            }
        }
        for (i, v) in self.variants.iter().enumerate() {
            if self.variants[..i].contains(v) {
                return bad(format!("variant {} given twice", v.name()));
            }
        }
        if self.scenario == Scenario::PickPlace
            && self
                .variants
                .iter()
                .any(|v| *v != OperatorVariant::Baseline)
        {
            return bad("operator variants are defined for the CubeSat operator only".into());
        }
        let mut s = self.seeds.clone();
        s.sort_unstable();
        if s.windows(2).any(|w| w[0] == w[1]) {
            return bad("a seed is given twice".into());
        }
        if !(self.max_time_s.is_finite() && self.max_time_s > 0.0) {
            return bad(format!("time limit {} s is not positive", self.max_time_s));
        }
        if let Some(l) = self
            .report_limits_s
            .iter()
            .find(|l| !(l.is_finite() && **l > 0.0 && **l <= self.max_time_s))
        {
            return bad(format!(
                "reported limit {l} s is not within (0, {}] s, the trials' limit",
                self.max_time_s
            ));
        }
        Ok(())
    }

    /// Every trial of the campaign, variant-major, then seed, then condition: a campaign
    /// stopped early holds whole pairs for the seeds it reached.
    #[must_use]
    pub fn trials(&self) -> Vec<TrialKey> {
        let mut out = Vec::new();
        for v in &self.variants {
            for s in &self.seeds {
                for c in &self.conditions {
                    out.push(TrialKey {
                        variant: *v,
                        condition: c.clone(),
                        seed: *s,
                    });
                }
            }
        }
        out
    }

    /// The limits the summary reports: the given ones and the trials' own, ascending.
    #[must_use]
    pub fn limits(&self) -> Vec<f64> {
        let mut l = self.report_limits_s.clone();
        l.push(self.max_time_s);
        l.sort_by(f64::total_cmp);
        l.dedup();
        l
    }
}

/// This process's share of a campaign: trial `k` (in [`CampaignSpec::trials`] order) belongs
/// to shard `k mod n`. A Slurm array task or a Kubernetes indexed Job passes its index.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// Index, `0 ≤ index < count`.
    pub index: u32,
    /// Number of shards.
    pub count: u32,
}

impl Shard {
    /// The whole campaign.
    pub const ALL: Self = Self { index: 0, count: 1 };

    /// Parses `i/n`.
    ///
    /// # Errors
    /// What is wrong with the text.
    pub fn parse(s: &str) -> Result<Self, String> {
        let (i, n) = s
            .split_once('/')
            .ok_or_else(|| format!("shard {s:?} is not i/n (e.g. 0/4)"))?;
        let index: u32 = i
            .trim()
            .parse()
            .map_err(|_| format!("shard index {i:?} is not a number"))?;
        let count: u32 = n
            .trim()
            .parse()
            .map_err(|_| format!("shard count {n:?} is not a number"))?;
        if count == 0 || index >= count {
            return Err(format!("shard {index}/{count}: need 0 ≤ i < n"));
        }
        Ok(Self { index, count })
    }

    /// The trials of this shard.
    #[must_use]
    pub fn select(self, trials: Vec<TrialKey>) -> Vec<TrialKey> {
        trials
            .into_iter()
            .enumerate()
            .filter(|(k, _)| *k as u64 % u64::from(self.count) == u64::from(self.index))
            .map(|(_, t)| t)
            .collect()
    }
}

/// Parses seeds: `A..B` (both ends included: `2000..2199` is 200 seeds), a comma list, or a
/// mix (`1,5,10..12`).
///
/// # Errors
/// What is wrong with the text.
pub fn parse_seeds(s: &str) -> Result<Vec<u64>, String> {
    let num = |t: &str| {
        t.trim()
            .parse::<u64>()
            .map_err(|_| format!("seed {t:?} is not a non-negative integer"))
    };
    let mut out = Vec::new();
    for part in s.split(',').filter(|p| !p.trim().is_empty()) {
        if let Some((a, b)) = part.split_once("..") {
            let (a, b) = (num(a)?, num(b.trim_start_matches('='))?);
            if b < a {
                return Err(format!("seed range {part:?} is empty (end before start)"));
            }
            if b - a >= 1_000_000 {
                return Err(format!("seed range {part:?} has more than a million seeds"));
            }
            out.extend(a..=b);
        } else {
            out.push(num(part)?);
        }
    }
    if out.is_empty() {
        return Err("no seeds".into());
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec() -> CampaignSpec {
        CampaignSpec {
            scenario: Scenario::Cubesat,
            conditions: vec!["none".into(), "multimodal".into()],
            variants: vec![OperatorVariant::Baseline],
            seeds: vec![1, 2, 3],
            max_time_s: 90.0,
            report_limits_s: vec![45.0],
        }
    }

    #[test]
    fn seeds_parse_ranges_inclusively_and_refuse_nonsense() {
        assert_eq!(parse_seeds("2000..2003").unwrap(), [2000, 2001, 2002, 2003]);
        assert_eq!(parse_seeds("1,5,10..=11").unwrap(), [1, 5, 10, 11]);
        assert_eq!(parse_seeds("2000..2199").unwrap().len(), 200);
        for bad in ["", "x", "5..2", "-1", "0..99999999"] {
            assert!(parse_seeds(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn shards_partition_the_trials() {
        let all = spec().trials();
        assert_eq!(all.len(), 6);
        let mut seen = Vec::new();
        for i in 0..4 {
            seen.extend(Shard { index: i, count: 4 }.select(all.clone()));
        }
        seen.sort();
        let mut want = all.clone();
        want.sort();
        assert_eq!(seen, want);
        assert_eq!(Shard::parse("3/4"), Ok(Shard { index: 3, count: 4 }));
        for bad in ["4/4", "1", "a/2", "0/0"] {
            assert!(Shard::parse(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn a_bad_spec_says_what_is_wrong() {
        assert!(spec().validate().is_ok());
        let e = |s: CampaignSpec| s.validate().unwrap_err().to_string();
        assert!(
            e(CampaignSpec {
                conditions: vec!["guided".into()],
                ..spec()
            })
            .contains("multimodal")
        );
        assert!(
            e(CampaignSpec {
                seeds: vec![1, 1],
                ..spec()
            })
            .contains("twice")
        );
        assert!(
            e(CampaignSpec {
                report_limits_s: vec![120.0],
                ..spec()
            })
            .contains("120")
        );
        assert!(
            e(CampaignSpec {
                max_time_s: f64::NAN,
                ..spec()
            })
            .contains("positive")
        );
        assert_eq!(spec().limits(), [45.0, 90.0]);
    }
}
