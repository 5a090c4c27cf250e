//! # `firmware` — the fixture controller core
//!
//! `#![no_std]`, no allocator: the controller is a pure
//! [`Controller::step`]`(now, inputs) -> outputs` with all state in fixed-capacity containers
//! (heapless), the math from [`shared`], and no clock read anywhere (time is an argument).
//!
//! | module | what | seed 000 |
//! |---|---|---|
//! | [`config`] | all hyperparameters and limits, paper defaults | §VI, §VI-A |
//! | [`vision`] | expert set, gates, dead zones, init expert, moment matching, stiffness | eq. (7)–(11), (17)–(18) |
//! | [`trajectory`] | GMR table and its on-manifold interpolation | §V-A, eq. (13)–(14) |
//! | [`teleop`] | coupling and reflection between the arms | eq. (1)–(2) |
//! | [`guides`] | library of virtual guides: virtual mechanisms from GMR tables, hard/soft weighting | seed 001 eq. (1)–(7), (13)–(23) |
//! | [`controller`] | the tick: PoE at wrench level, `τ = Jᵀw`, safety | eq. (3), (15)–(16) |
//! | [`safety`] | non-finite guards, saturation, rate limits | — |
//! | [`envelope`] | the compiled safety ceilings no configuration can lift | — |
//! | [`tank`] | the fixtures' energy tank (passivity) | — |
//! | [`node`] | the controller as a CAN node: wire messages ⇄ ticks, uploads, status | — |
//! | [`lockstep`] | the lockstep gate: which SYNC and joint states release a tick | — |
//! | [`hal`] | the seams to hardware: CAN bus and clock | — |
//!
//! Behind the feature `workloads` (off by default; the Cortex-M image, the tests, examples and
//! benches enable it), two workloads that drive the controller but are not part of it:
//! `golden` (the recorded golden scenario: replay and a hash of every output bit) and `sweep`
//! (the worst-case timing workloads of the host callgrind count and the Cortex-M images).
#![no_std]
#![deny(missing_docs)]
#![forbid(unsafe_code)]
#![cfg_attr(
    not(test),
    deny(
        clippy::indexing_slicing,
        clippy::unwrap_used,
        clippy::expect_used,
        clippy::panic,
        clippy::unreachable,
        clippy::todo
    )
)]

/// The controller configuration (defined once, in [`shared::config`]).
pub mod config {
    pub use shared::config::*;
}
pub mod controller;
pub mod envelope;
#[cfg(feature = "workloads")]
pub mod golden;
pub mod guides;
pub mod hal;
pub mod lockstep;
pub mod node;
pub mod safety;
#[cfg(feature = "workloads")]
pub mod sweep;
pub mod tank;
pub mod teleop;
pub mod trajectory;
pub mod vision;

pub use config::{Config, FixtureEnable, GuideWeighting};

pub use controller::{Controller, Inputs, JointState, Mode, Outputs, VisionInput};

/// What the error types' unit tests share.
#[cfg(test)]
mod testing {
    extern crate std;
    use std::string::{String, ToString};
    use std::vec::Vec;

    /// The message of `e` (its `Display`).
    pub(crate) fn message(e: &dyn core::error::Error) -> String {
        e.to_string()
    }

    /// Asserts that every error in `errors` (one per variant) has a non-empty message and
    /// that no two messages are the same: a log line must tell the variants apart.
    pub(crate) fn assert_distinct_messages(errors: &[&dyn core::error::Error]) {
        let messages: Vec<String> = errors.iter().map(|e| e.to_string()).collect();
        for (i, m) in messages.iter().enumerate() {
            assert!(
                !m.trim().is_empty(),
                "empty message for {:?}",
                errors.get(i)
            );
            assert!(
                messages.iter().take(i).all(|other| other != m),
                "two variants print {m:?}"
            );
        }
    }
}
