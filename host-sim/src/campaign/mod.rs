//! `host-sim campaign`: paired, resumable, shardable campaigns of seeded trials, and their
//! statistics.
//!
//! | module | what |
//! |---|---|
//! | [`spec`] | what a campaign runs: scenario, conditions × variants × seeds, limits, shards |
//! | [`record`] | `records.jsonl`: one line per finished trial, read back and merged |
//! | [`runner`] | the workers: one trial, one firmware, one bus at a time each |
//! | [`summary`] | the summary: success with Wilson intervals, times, paired tests; CSV, Markdown, plots |
//! | [`stats`] | the statistics (Wilson, bootstrap, Wilcoxon signed-rank, McNemar) |
//! | [`plots`] | the campaign's SVG plots |
//! | [`cli`] | the `campaign` arguments, `campaign merge`, `campaign summary` |
//!
//! A folder holds one campaign: `spec.json` (written by the first run, checked by every
//! later one), `records.jsonl` (appended), and the summary files written at the end of a run
//! or by `campaign summary` / `campaign merge`: `campaign.json`, `trials.csv`, `summary.md`,
//! `*.svg`.

use std::path::{Path, PathBuf};

pub mod cli;
pub mod plots;
pub mod record;
pub mod runner;
pub mod spec;
pub mod stats;
pub mod summary;

/// The campaign's definition in its folder.
pub const SPEC: &str = "spec.json";
/// The per-trial records in a campaign's folder.
pub const RECORDS: &str = "records.jsonl";
/// The log of the invocations that ran a campaign's trials.
pub const RUNS: &str = "runs.jsonl";

/// Why a campaign could not be read, merged or summarised.
#[derive(Debug, thiserror::Error)]
pub enum CampaignError {
    /// The campaign's definition is inconsistent, or not this folder's.
    #[error("campaign: {0}")]
    Spec(String),
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// A line of a records file (or a spec file) is not what it should be.
    #[error("{path}, line {line}: {why}")]
    Record {
        /// The file.
        path: PathBuf,
        /// Line, from 1 (0: while writing).
        line: usize,
        /// What is wrong.
        why: String,
    },
}

impl CampaignError {
    pub(crate) fn io(path: &Path, source: std::io::Error) -> Self {
        Self::Io {
            path: path.to_path_buf(),
            source,
        }
    }
}
