//! The simulated world around the firmware (seed 000 §III-A, §VI-C): two emulated LWR4 arms as
//! CAN nodes, the CubeSat backplane contact, the simulated operator, and the scenario runner.
//!
//! | module | what |
//! |---|---|
//! | [`dynamics`] | rigid-body joint dynamics (RNEA, mass matrix, friction, limits, integration) |
//! | [`ik`] | damped-least-squares IK for initial configurations |
//! | [`contact`] | subsystem ↔ backplane contact, insertion criteria and failure reasons |
//! | [`operator`] | the human holding the input device: intent, reaching, tremor, hand impedance |
//! | [`arm_node`] | an arm's drives as a CAN node: joint states out, torque commands in |
//! | [`sources`] | where vision experts and the trajectory table come from (trait + file sources) |
//! | [`streams`] | common random numbers: one seeded stream per subsystem of a trial |
//! | [`report`] | `report.json`: per-trial and aggregate figures, the loop/bus/firmware figures every scenario reports |
//! | [`plots`] | path, force and gating-weight plots |
//! | [`options`] | what a run is told: firmware, bus, condition, limits |
//! | [`frames`] | the firmware's end-effector frames and the pose conversions into them |
//! | `auth` | the run's key: generated per run, or a shared key file, handed to the firmware |
//! | `link` | the simulator's one bus endpoint (the harness peer, log in simulated time) |
//! | `engine` | the lockstep trial engine behind the `Scenario` trait: firmware process, uploads, tick loop, heartbeats, restarts, timing |
//! | `watch` | what the firmware's status and telemetry say: restarts, missed heartbeats, fixtures while unconfigured |
//! | `cubesat` | seed 000's CubeSat insertion as a scenario |
//! | [`runner`] | `host-sim run` of the CubeSat scenario: sources, trials, report, plots |
//! | [`comanip_operator`] | seed 001's co-manipulating operator: hand impedance on the TCP, via-point paths, errors, yielding |
//! | [`pick_place`] | `host-sim run --scenario pick-place`: seed 001 §7, one arm, guides, collisions, report |
//! | [`cli`] | the `run` arguments |

pub mod arm_node;
mod auth;
pub mod cli;
pub mod comanip_operator;
pub mod contact;
mod cubesat;
pub mod dynamics;
mod engine;
pub mod frames;
pub mod ik;
mod link;
pub mod live_sources;
pub mod operator;
pub mod options;
pub mod pick_place;
pub mod plots;
pub mod report;
pub mod runner;
pub mod sources;
pub mod streams;
mod watch;
