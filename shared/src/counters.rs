//! The firmware's event counters, defined in the contract so that the firmware counts in them
//! and every host reader (`vf-firmware`'s timing report, the simulator, the tests) reads the
//! same type.

use serde::{Deserialize, Serialize};

/// Counters of the firmware's CAN node itself (`firmware::node::Node`; the wire decoder's own
/// are [`crate::wire::WireCounters`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct NodeCounters {
    /// Frames received (all, valid or not).
    pub frames_rx: u32,
    /// Frames sent.
    pub frames_tx: u32,
    /// Camera frames applied.
    pub vision_frames: u32,
    /// Camera frames discarded as incomplete.
    pub vision_frames_dropped: u32,
    /// Uploads accepted.
    pub uploads_ok: u32,
    /// Uploads rejected.
    pub uploads_rejected: u32,
    /// Messages that decoded but were not for this node (e.g. another node's status).
    pub ignored: u32,
    /// Ticks the loop reported as overrun.
    pub overruns: u32,
    /// Joint states dropped as not fresh: a duplicate or older tick than the last one used
    /// (reordered, replayed), or one too old or from the future for the node's tick.
    pub states_stale: u32,
    /// Joint states dropped because the drive reported `FAULT` or did not set `VALID`.
    pub states_faulty: u32,
    /// Camera frames dropped as not fresh: a stamp not newer than the last frame applied
    /// (replayed, reordered) or older than `expert_max_age` on the controller clock.
    pub vision_frames_stale: u32,
    /// Configuration uploads rejected (invalid, or outside the compiled envelope).
    pub configs_rejected: u32,
    /// Unfinished uploads abandoned after the upload timeout.
    pub uploads_timed_out: u32,
    /// Uploads refused with `Busy` (another upload in progress).
    pub uploads_busy: u32,
    /// Ticks that came later than the stall bound after the previous one.
    pub stalls: u32,
    /// Bus faults reported by the target (transmit errors, error-passive, bus-off).
    pub bus_faults: u32,
    /// Heartbeat timeouts of other nodes.
    pub heartbeats_lost: u32,
    /// SYNC frames dropped as stale (duplicated, reordered or delayed: not newer than the
    /// node's tick, and less than `NEW_RUN_TICKS` behind it).
    pub syncs_stale: u32,
}

/// Event counters of the controller (`firmware::Controller`) since start (saturating).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct ControllerCounters {
    /// Ticks run.
    pub ticks: u32,
    /// Vision updates rejected as invalid.
    pub experts_invalid: u32,
    /// Vision updates rejected for capacity.
    pub experts_full: u32,
    /// Joint states rejected as non-finite.
    pub joints_invalid: u32,
    /// Non-finite intermediates replaced by zero.
    pub nonfinite: u32,
    /// Entries into the safe state.
    pub safe_entries: u32,
    /// Joint states rejected as implausible (outside the arm's position or velocity limits).
    pub joints_implausible: u32,
    /// Ticks in which the fixture wrench's rate limit (blending) acted.
    pub slew_limited: u32,
    /// Ticks in which a low energy tank scaled the fixture wrench down.
    pub tank_limited: u32,
    /// Ticks with fixtures held off by the node (not configured, faults, shutdown).
    pub held_safe: u32,
}
