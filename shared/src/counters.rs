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
}
