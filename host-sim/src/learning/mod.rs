//! Learning from demonstrations: a general library and the two papers' tasks built on it.
//!
//! **The library** (no task knowledge; every space, every data set):
//! - [`manifold`]: the spaces R^n and R¹×R³×S³ the EM runs on;
//! - [`em`]: expectation–maximisation for Gaussian mixtures on a manifold, with the eq. 29
//!   stop criterion of seed 001 (also the driver of the incremental EM);
//! - [`gmr`]: Gaussian mixture regression and the firmware's trajectory table;
//! - [`dtw`]: dynamic time warping of pose demonstrations to a normalised time;
//! - [`data`]: demonstration and numeric CSV files;
//! - [`model`]: the `model.json` file of a trained mixture;
//! - [`error`]: the typed errors of all of it.
//!
//! **The tasks**, using the library:
//! - [`cubesat`]: the trajectory fixture of seed 000 §V-A (simulated demonstrations, Fig. 4,
//!   `host-sim demos | train | table | plot`);
//! - [`guides`]: the library of virtual guides of seed 001 (4-D guides, incremental EM and
//!   clustering, the folder store, the pick-and-place demonstrations, `host-sim guides`);
//! - [`cli`]: the subcommands of both, for `main`.

pub mod cli;
pub mod cubesat;
pub mod data;
pub mod dtw;
pub mod em;
pub mod error;
pub mod gmr;
pub mod guides;
pub mod manifold;
pub mod model;

pub use error::{LearnError, Result};
