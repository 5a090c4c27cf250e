//! `model.json`: a trained mixture and how it was trained.
//!
//! ```json
//! {
//!   "format": "host-sim-gmm/1",
//!   "manifold": { "kind": "R1xR3xS3", "point": ["t","x",…,"qz"], "tangent": ["t",…,"wz"], … },
//!   "components": 10,
//!   "priors": [π_1, …],
//!   "means": [[…point…], …],            // ambient coordinates, one row per component
//!   "covariances": [[[…], …], …],       // dim × dim per component, tangent space of its mean
//!   "log_likelihood": [L_0, …, L_T],    // mean log-likelihood per EM iteration (eq. 11)
//!   "iterations": T, "converged": true, "samples": N,
//!   "training": { "reg_covar": …, "tol": …, "max_iter": …, "init": "kmeans", "seed": 0, … }
//! }
//! ```
//!
//! For `"kind": "euclidean"` the layout carries the CSV column names instead. Numbers are
//! written with shortest round-trip formatting, so reading a model back gives the exact
//! `f64`s.

use std::path::Path;

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

use super::em::{EmReport, Gmm};
use super::error::{LearnError, Result};
use super::manifold::{Euclidean, Layout, Manifold, TimePose};

/// The `format` tag of this version.
pub(crate) const FORMAT: &str = "host-sim-gmm/1";

/// How the model was trained (informational; not needed to use it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Training {
    /// `reg_covar` added to every covariance diagonal.
    pub reg_covar: f64,
    /// Relative log-likelihood stop tolerance (seed 001 eq. 29).
    pub tol: f64,
    /// Iteration cap.
    pub max_iter: usize,
    /// `"kmeans"`, `"time"` or `"means:FILE"`.
    pub init: String,
    /// Seed.
    pub seed: u64,
    /// Demonstration files used.
    pub demos: usize,
    /// DTW parameters, for pose models.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dtw: Option<String>,
    /// Wall time of the EM, seconds.
    pub seconds: f64,
}

/// The JSON document.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelFile {
    /// [`FORMAT`].
    pub format: String,
    /// Coordinate layout.
    pub manifold: Layout,
    /// `K`.
    pub components: usize,
    /// Priors.
    pub priors: Vec<f64>,
    /// Means, ambient coordinates.
    pub means: Vec<Vec<f64>>,
    /// Covariances, tangent space of each mean.
    pub covariances: Vec<Vec<Vec<f64>>>,
    /// Mean log-likelihood per iteration.
    pub log_likelihood: Vec<f64>,
    /// M-steps run.
    pub iterations: usize,
    /// Whether eq. 29 stopped the EM.
    pub converged: bool,
    /// Training samples.
    pub samples: usize,
    /// Training parameters.
    pub training: Training,
}

/// A mixture on either supported manifold.
#[derive(Debug, Clone, PartialEq)]
pub enum AnyGmm {
    /// R^n, with column names.
    Euclidean(Gmm<Euclidean>, Vec<String>),
    /// R¹×R³×S³.
    TimePose(Gmm<TimePose>),
}

impl ModelFile {
    /// The document of `gmm` trained as `report` says.
    pub fn new<M: Manifold>(
        gmm: &Gmm<M>,
        layout: Layout,
        report: &EmReport,
        samples: usize,
        training: Training,
    ) -> Self {
        Self {
            format: FORMAT.into(),
            manifold: layout,
            components: gmm.len(),
            priors: gmm.priors().to_vec(),
            means: gmm.means().to_vec(),
            covariances: gmm
                .covariances()
                .iter()
                .map(|c| c.row_iter().map(|r| r.iter().copied().collect()).collect())
                .collect(),
            log_likelihood: report.log_likelihood.clone(),
            iterations: report.iterations,
            converged: report.converged,
            samples,
            training,
        }
    }

    fn covs(&self, d: usize) -> Result<Vec<DMatrix<f64>>> {
        self.covariances
            .iter()
            .map(|c| {
                if c.len() != d || c.iter().any(|r| r.len() != d) {
                    return Err(LearnError::InvalidModel(format!(
                        "covariance is not {d}×{d}"
                    )));
                }
                Ok(DMatrix::from_row_iterator(
                    d,
                    d,
                    c.iter().flatten().copied(),
                ))
            })
            .collect()
    }

    /// The validated mixture.
    ///
    /// # Errors
    /// [`LearnError::InvalidModel`] (unknown format, inconsistent sizes) and the errors of
    /// [`Gmm::new`].
    pub fn to_gmm(&self) -> Result<AnyGmm> {
        if self.format != FORMAT {
            return Err(LearnError::InvalidModel(format!(
                "format `{}`, expected `{FORMAT}`",
                self.format
            )));
        }
        if self.components != self.priors.len() {
            return Err(LearnError::InvalidModel(format!(
                "components = {} but {} priors",
                self.components,
                self.priors.len()
            )));
        }
        let check_means = |w: usize| {
            if self.means.iter().any(|m| m.len() != w) {
                Err(LearnError::InvalidModel(format!(
                    "means must have {w} coordinates"
                )))
            } else {
                Ok(())
            }
        };
        match &self.manifold {
            Layout::Euclidean { columns } => {
                let m = Euclidean { dim: columns.len() };
                check_means(m.dim)?;
                let g = Gmm::new(
                    m,
                    self.priors.clone(),
                    self.means.clone(),
                    self.covs(m.dim)?,
                )?;
                Ok(AnyGmm::Euclidean(g, columns.clone()))
            }
            Layout::TimePose { .. } => {
                check_means(8)?;
                let g = Gmm::new(
                    TimePose,
                    self.priors.clone(),
                    self.means.clone(),
                    self.covs(7)?,
                )?;
                Ok(AnyGmm::TimePose(g))
            }
        }
    }

    /// Reads and parses a model file.
    ///
    /// # Errors
    /// [`LearnError::Io`], [`LearnError::InvalidModel`] for malformed JSON.
    pub fn read(path: &Path) -> Result<Self> {
        let s = std::fs::read_to_string(path).map_err(|e| LearnError::io(path, e))?;
        Self::parse(&s, path)
    }

    /// Parses the text of a model file (`path` only names it in errors).
    ///
    /// # Errors
    /// [`LearnError::InvalidModel`] for malformed JSON.
    pub fn parse(text: &str, path: &Path) -> Result<Self> {
        serde_json::from_str(text)
            .map_err(|e| LearnError::InvalidModel(format!("{}: {e}", path.display())))
    }

    /// Writes the model (pretty-printed), atomically (temporary file, then rename).
    ///
    /// # Errors
    /// [`LearnError::Io`].
    pub(crate) fn write(&self, path: &Path) -> Result<()> {
        write_atomic(path, self.to_json()?.as_bytes())
    }

    /// The text [`ModelFile::write`] writes (pretty-printed JSON).
    ///
    /// # Errors
    /// [`LearnError::InvalidModel`] when serde_json refuses a value.
    pub fn to_json(&self) -> Result<String> {
        serde_json::to_string_pretty(self).map_err(|e| LearnError::InvalidModel(e.to_string()))
    }
}

/// Writes `bytes` to `path` through a temporary file in the same folder and a rename, so a
/// reader never sees half a file.
///
/// # Errors
/// [`LearnError::Io`].
pub(crate) fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = path.with_extension(format!(
        "{}.tmp",
        path.extension().and_then(|e| e.to_str()).unwrap_or("")
    ));
    std::fs::write(&tmp, bytes).map_err(|e| LearnError::io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| LearnError::io(path, e))
}
