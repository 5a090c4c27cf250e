//! The timing report `vf-firmware` writes on exit (`--timing-out FILE`, JSON): one typed
//! struct, serialised by the firmware and parsed by its readers (the simulator's report,
//! the tests), so neither side guesses keys.

use std::fmt;
use std::io;
use std::path::Path;

use serde::{Deserialize, Serialize};
use shared::counters::{ControllerCounters, NodeCounters};
use shared::wire::WireCounters;

/// Summary of a duration histogram, in microseconds.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Summary {
    /// Samples recorded.
    pub count: u64,
    /// Mean.
    pub mean: f64,
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
    /// 99.9th percentile.
    pub p999: f64,
    /// Largest sample (exact).
    pub max: f64,
}

/// What the real-time setup of the loop was granted.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct RtReport {
    /// SCHED_FIFO granted (priority in `fifo_priority`).
    pub sched_fifo: bool,
    /// The SCHED_FIFO priority asked for.
    pub fifo_priority: i32,
    /// All current and future memory locked (no page faults in the loop).
    pub mlockall: bool,
    /// The CPU the loop is pinned to, if pinning succeeded.
    pub cpu: Option<usize>,
    /// Human-readable notes for what was refused.
    pub notes: Vec<String>,
}

/// The CAN node's figures: its counters and the configuration it runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct NodeFigures {
    /// The node's counters.
    #[serde(flatten)]
    pub counters: NodeCounters,
    /// Version of the configuration in use (0: none uploaded).
    pub config_version: u16,
    /// The node's boot counter, as its last `Status` announced it (a restart shows as a
    /// different value).
    pub boot: u32,
    /// Why the node was in its safe state at exit (`shared::wire::messages::safe_reasons`
    /// bits), as its last `Status` announced them: after the shutdown, `SHUTDOWN` among them.
    pub safe_reasons: u16,
    /// The authentication counters (accepted, rejected by reason and data id).
    #[serde(default)]
    pub auth: shared::wire::secoc::AuthCounters,
    /// The freshness epoch at exit.
    #[serde(default)]
    pub epoch: u32,
}

/// The whole report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TimingReport {
    /// `lockstep` or `realtime`.
    pub mode: String,
    /// The bus (`userspace:NAME` or `socketcan:IFACE`).
    pub bus: String,
    /// Control rate (Hz).
    pub rate_hz: f64,
    /// Ticks run.
    pub ticks: u64,
    /// Wall time of the loop (s).
    pub duration_s: f64,
    /// Why the loop ended.
    pub exit_reason: String,
    /// The real-time setup (realtime mode).
    pub realtime: Option<RtReport>,
    /// Compute time of a tick.
    pub compute_us: Summary,
    /// Wake-up latency against the deadline (realtime mode).
    pub wake_latency_us: Option<Summary>,
    /// Ticks that finished after their period.
    pub deadline_misses: u64,
    /// Frames received.
    pub frames_rx: u32,
    /// Frames sent.
    pub frames_tx: u32,
    /// Sends the bus refused.
    pub tx_errors: u64,
    /// Frames the decoder rejected (sum of `wire`'s error kinds).
    pub frame_errors: u32,
    /// The decoder's counters.
    pub wire: WireCounters,
    /// The node's counters.
    pub node: NodeFigures,
    /// The controller's counters.
    pub controller: ControllerCounters,
    /// What the test fault injector did to the received frames (`--fault-*`; absent without
    /// faults), so that every injected fault can be matched against the node's counters.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub injected: Option<InjectedFaults>,
}

/// The fault injector's figures for the frames the firmware received
/// (`shared::bus::fault::DirectionStats`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct InjectedFaults {
    /// Frames that arrived from the bus.
    pub seen: u64,
    /// Frames handed to the node (duplicates twice).
    pub passed: u64,
    /// Frames dropped.
    pub dropped: u64,
    /// Frames bit-flipped.
    pub corrupted: u64,
    /// Frames delayed.
    pub delayed: u64,
    /// Frames swapped with the next one.
    pub reordered: u64,
    /// Frames delivered twice.
    pub duplicated: u64,
    /// Frames that should have been delayed but found the hold queue full.
    pub hold_overflow: u64,
}

impl From<shared::bus::fault::DirectionStats> for InjectedFaults {
    fn from(s: shared::bus::fault::DirectionStats) -> Self {
        Self {
            seen: s.seen,
            passed: s.passed,
            dropped: s.dropped,
            corrupted: s.corrupted,
            delayed: s.delayed,
            reordered: s.reordered,
            duplicated: s.duplicated,
            hold_overflow: s.hold_overflow,
        }
    }
}

/// Why a timing report could not be read.
#[derive(Debug)]
pub enum TimingError {
    /// The file could not be read.
    Io(io::Error),
    /// It is not a timing report.
    Parse(serde_json::Error),
}

impl fmt::Display for TimingError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            TimingError::Io(e) => write!(f, "reading the timing report: {e}"),
            TimingError::Parse(e) => write!(f, "parsing the timing report: {e}"),
        }
    }
}

impl std::error::Error for TimingError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            TimingError::Io(e) => Some(e),
            TimingError::Parse(e) => Some(e),
        }
    }
}

impl TimingReport {
    /// Parses a report.
    ///
    /// # Errors
    /// [`TimingError::Parse`] for anything but a whole report.
    pub fn parse(text: &str) -> Result<Self, TimingError> {
        serde_json::from_str(text).map_err(TimingError::Parse)
    }

    /// Reads a report file.
    ///
    /// # Errors
    /// See [`TimingError`].
    pub fn read(path: &Path) -> Result<Self, TimingError> {
        Self::parse(&std::fs::read_to_string(path).map_err(TimingError::Io)?)
    }

    /// Writes it as pretty JSON.
    ///
    /// # Errors
    /// The file cannot be created or written.
    pub fn write(&self, path: &Path) -> io::Result<()> {
        let f = std::fs::File::create(path)?;
        serde_json::to_writer_pretty(io::BufWriter::new(f), self).map_err(io::Error::other)
    }
}
