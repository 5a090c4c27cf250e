//! # `host-sim` — the world around the firmware
//!
//! Everything that is not the controller: the scenarios, the emulated arms and the operator,
//! the in-hand camera and the perception pipeline, learning from demonstrations, and the CLI.
//! It never links the firmware: the two meet only on the CAN bus.
//!
//! | module | what | paper |
//! |---|---|---|
//! | [`scenario`] | task geometry (CubeSat backplane) shared by camera, demos and physics | seed 000 §VI-C |
//! | [`perception`] | synthetic camera, probabilistic connector detection, tracking | seed 000 §IV-A, Alg. 1 |
//! | [`learning`] | demonstrations, DTW, GMM/GMR on manifolds, tables | seed 000 §V-A, seed 001 |
//! | [`sim`] | emulated arms over CAN, operator, scenario runner, reports | seed 000 §III-A, §VI |
//! | [`campaign`] | paired, resumable, sharded campaigns of trials and their statistics | seed 000 Table I, seed 001 §7 |

// `!(x >= 0.0)` is the deliberate form that also rejects NaN; numeric code indexes by axis on
// purpose; a few tuple-returning readers are clearer than one-off types.
#![allow(
    clippy::neg_cmp_op_on_partial_ord,
    clippy::needless_range_loop,
    clippy::type_complexity
)]

pub mod campaign;
#[cfg(feature = "fuzzing")]
pub mod fuzzing;
pub mod learning;
pub mod perception;
pub mod scenario;
pub mod sim;
pub mod stdout;
