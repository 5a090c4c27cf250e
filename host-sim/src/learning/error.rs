//! The one error type of the learning pipeline.
//!
//! Every way demonstrations, models or tables can be unusable has its own variant, so a test
//! (or a caller such as the scenario runner) can tell *why* an input was refused, and the CLI
//! prints a message that names the file and line to fix.

use std::path::PathBuf;

use shared::MathError;

/// Why demonstrations, a model or a table were refused.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LearnError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's reason.
        source: std::io::Error,
    },
    /// A CSV row is malformed (wrong number of fields, not a number, unreadable record).
    #[error("{path}:{line}: {reason}")]
    Csv {
        /// The file.
        path: PathBuf,
        /// 1-based line number (the header is line 1).
        line: u64,
        /// What is wrong with the row.
        reason: String,
    },
    /// The header of a CSV file is not the one the format requires.
    #[error("{path}:1: header is `{found}`, expected `{expected}`")]
    BadHeader {
        /// The file.
        path: PathBuf,
        /// The required header.
        expected: String,
        /// The header found.
        found: String,
    },
    /// A value is NaN or infinite.
    #[error("{path}:{line}: column `{column}` is not finite")]
    NonFinite {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: u64,
        /// The column's name.
        column: String,
    },
    /// A quaternion's norm is further from 1 than [`shared::manifold::UNIT_TOLERANCE`]
    /// (closer ones are renormalised).
    #[error("{path}:{line}: quaternion norm {norm} is not 1 (tolerance {tolerance})")]
    NonUnitQuaternion {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: u64,
        /// The norm found.
        norm: f64,
        /// The accepted deviation from 1.
        tolerance: f64,
    },
    /// Time stamps must increase strictly within a demonstration.
    #[error("{path}:{line}: time {t} does not increase (previous {previous})")]
    TimeNotIncreasing {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: u64,
        /// The time on this line.
        t: f64,
        /// The time on the previous line.
        previous: f64,
    },
    /// Files of one training set disagree on their columns.
    #[error("{path}: {found} columns, but the first file has {expected}")]
    WidthMismatch {
        /// The file.
        path: PathBuf,
        /// Columns of the first file.
        expected: usize,
        /// Columns of this file.
        found: usize,
    },
    /// A demonstration file or folder holds no data.
    #[error("{path}: no data")]
    NoData {
        /// The file or folder.
        path: PathBuf,
    },
    /// Too few samples to fit the requested number of components.
    #[error(
        "too few samples for {components} components of dimension {dim}: \
         got {samples}, need at least {needed}"
    )]
    TooFewSamples {
        /// Samples given.
        samples: usize,
        /// Components requested.
        components: usize,
        /// Tangent dimension of the data.
        dim: usize,
        /// Samples needed (`K·(d+1)`).
        needed: usize,
    },
    /// An initialisation left a component without any sample.
    #[error("initialisation left component {component} without samples")]
    EmptyComponent {
        /// Index of the component.
        component: usize,
    },
    /// A parameter of the EM, DTW or generator is out of range.
    #[error("invalid parameter: {0}")]
    InvalidParameter(String),
    /// Data or parameters of the wrong width for the manifold.
    #[error("dimension mismatch: expected {expected}, got {found}")]
    DimensionMismatch {
        /// Expected width.
        expected: usize,
        /// Width found.
        found: usize,
    },
    /// A component covariance stopped being positive definite (or went non-finite).
    #[error("component {component}: {source}")]
    Degenerate {
        /// Index of the component.
        component: usize,
        /// The numeric reason.
        source: MathError,
    },
    /// The requested table does not fit the firmware's table.
    #[error("table of {requested} samples does not fit the firmware's capacity of {capacity}")]
    TableTooLarge {
        /// Samples requested.
        requested: usize,
        /// [`shared::wire::table::TRAJECTORY_CAPACITY`].
        capacity: usize,
    },
    /// A table needs at least two samples (the firmware interpolates between neighbours).
    #[error("a table needs at least 2 samples, got {0}")]
    TableTooSmall(usize),
    /// The model file cannot be used for the operation (wrong manifold, malformed).
    #[error("model: {0}")]
    InvalidModel(String),
    /// A numeric routine of `shared` refused its input.
    #[error(transparent)]
    Math(#[from] MathError),
    /// Encoding a table for the wire failed.
    #[error("table encoding: {0:?}")]
    Wire(shared::wire::WireError),
    /// A guide file or the library index exists but cannot be used (not JSON of the
    /// expected format, inconsistent parameters). Nothing was overwritten.
    #[error("{path}: corrupt guide library file: {reason}")]
    CorruptLibrary {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
    /// No guide of that name in the library.
    #[error("no guide named `{0}` in the library")]
    UnknownGuide(String),
    /// A guide has no such version.
    #[error("guide `{name}` has no version {version} (versions 0..={last})")]
    UnknownVersion {
        /// The guide.
        name: String,
        /// The version asked for.
        version: u32,
        /// Its newest version.
        last: u32,
    },
    /// A guide name that cannot be a file name (allowed: ASCII letters, digits, `-`, `_`,
    /// 1–64 characters), or one already taken.
    #[error("invalid guide name `{0}`")]
    InvalidGuideName(String),
    /// The library already holds as many guides as the firmware can take.
    #[error("the library is full ({0} guides, the firmware's MAX_GUIDES)")]
    LibraryFull(usize),
}

/// `Result` with [`LearnError`].
pub type Result<T, E = LearnError> = std::result::Result<T, E>;

impl LearnError {
    /// An [`LearnError::Io`] for `path`.
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io {
            path: path.into(),
            source,
        }
    }
}
