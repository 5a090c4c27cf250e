//! The golden scenario: a recorded input sequence replayed into a [`Controller`], with every
//! output bit folded into one hash.
//!
//! The same function runs on the host (a test) and in the Cortex-M image (printed over
//! semihosting): equal hashes prove that the target computes *bit-identical* outputs — the
//! whole point of building nalgebra with `libm-force` and of keeping the tick free of anything
//! whose rounding depends on the machine.
//!
//! ## Blob format (postcard, little-endian varints; see `firmware/examples/golden.rs`)
//! 1. a [`Header`]: magic, format version, the [`Config`], the trajectory table rows and the
//!    number of tick records;
//! 2. that many [`TickRecord`]s, one per tick, decoded one at a time
//!    ([`postcard::take_from_bytes`]) so the replay needs no buffer for the whole sequence.
//!
//! ## What is hashed (FNV-1a, 64 bit, over little-endian bytes)
//! Per tick: both torque vectors, the fused fixture wrench, the vision and trajectory
//! wrenches, both commanded end-effector wrenches, the TCP pose, the ramp, the mode and the
//! status flags. Floats enter as their IEEE bit patterns, so a single flipped bit anywhere
//! changes the hash.

use heapless::Vec;
use serde::{Deserialize, Serialize};

use crate::config::Config;
use crate::controller::{Controller, Inputs, JointState, Mode, Outputs, VisionInput};
use crate::trajectory::MAX_TABLE;
use crate::vision::MAX_EXPERTS;
use shared::wire::cov::unpack6;
use shared::wire::table::TrajectorySample;

/// The blob's magic bytes.
pub const MAGIC: [u8; 4] = *b"VFGS";
/// The blob format version this module reads.
pub const FORMAT: u16 = 2;
/// Vision updates one tick record can hold (a camera frame of every expert plus removals).
pub const MAX_VISION_PER_TICK: usize = MAX_EXPERTS + 8;

/// The blob header.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// [`MAGIC`].
    pub magic: [u8; 4],
    /// [`FORMAT`].
    pub format: u16,
    /// The controller configuration.
    pub config: Config,
    /// The trajectory table (empty: none installed).
    pub table: Vec<TrajectorySample, MAX_TABLE>,
    /// Number of [`TickRecord`]s that follow.
    pub ticks: u32,
}

/// The inputs of one tick.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TickRecord {
    /// Controller time (µs).
    pub now_us: u64,
    /// Remote arm joint state, if one arrived.
    pub remote: Option<JointState>,
    /// Input device joint state, if one arrived.
    pub input: Option<JointState>,
    /// Vision updates of this tick, in order.
    pub vision: Vec<VisionInput, MAX_VISION_PER_TICK>,
}

/// Why a blob could not be replayed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GoldenError {
    /// postcard could not decode the header or a record.
    Decode,
    /// Wrong magic or format version.
    BadHeader,
    /// The configuration was rejected by [`Config::validate`].
    BadConfig,
    /// The trajectory table was rejected.
    BadTable,
    /// Bytes left after the last record.
    TrailingBytes,
}

impl core::fmt::Display for GoldenError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            GoldenError::Decode => {
                "golden scenario: postcard could not decode the header or a record"
            }
            GoldenError::BadHeader => "golden scenario: wrong magic or format version",
            GoldenError::BadConfig => "golden scenario: the controller rejected its configuration",
            GoldenError::BadTable => {
                "golden scenario: the controller rejected its trajectory table"
            }
            GoldenError::TrailingBytes => "golden scenario: bytes left after the last record",
        })
    }
}

impl core::error::Error for GoldenError {}

/// What a replay produced.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Summary {
    /// FNV-1a 64 over every tick's outputs (see the module docs).
    pub hash: u64,
    /// Ticks replayed.
    pub ticks: u32,
    /// OR of all status flags seen (which paths the scenario exercised).
    pub flags_seen: u32,
    /// Ticks spent in [`Mode::Running`].
    pub running_ticks: u32,
}

/// FNV-1a, 64 bit.
#[derive(Debug, Clone, Copy)]
pub struct Fnv1a(u64);

impl Default for Fnv1a {
    fn default() -> Self {
        Self(0xcbf2_9ce4_8422_2325)
    }
}

impl Fnv1a {
    /// Folds bytes into the hash.
    #[inline]
    pub fn bytes(&mut self, b: &[u8]) {
        for &x in b {
            self.0 ^= u64::from(x);
            self.0 = self.0.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }

    /// Folds a `u32` (little endian).
    #[inline]
    pub fn u32(&mut self, x: u32) {
        self.bytes(&x.to_le_bytes());
    }

    /// Folds the IEEE bit patterns of floats.
    #[inline]
    pub fn f32s(&mut self, xs: &[f32]) {
        for x in xs {
            self.u32(x.to_bits());
        }
    }

    /// The hash value.
    pub fn finish(&self) -> u64 {
        self.0
    }
}

/// Folds every output bit of one tick into `h` (the list in the module docs).
pub fn hash_outputs(h: &mut Fnv1a, out: &Outputs) {
    h.f32s(&out.tau_remote);
    h.f32s(&out.tau_input);
    let t = &out.telemetry;
    h.f32s(&t.w_vf);
    h.f32s(&t.w_vs);
    h.f32s(&t.w_pb);
    h.f32s(&t.w_remote);
    h.f32s(&t.w_input);
    h.f32s(&t.x_ee);
    h.f32s(&[out.status.ramp]);
    h.u32(match out.status.mode {
        Mode::Safe => 0,
        Mode::Running => 1,
    });
    h.u32(out.status.flags);
}

/// Configures `c` as a header says: its configuration and its trajectory table (two LWR4
/// models are the caller's; [`replay`] uses [`Controller::lwr4_default`]). In place, so a
/// target can keep its one controller in static memory instead of moving 30 KB by value.
///
/// # Errors
/// [`GoldenError::BadHeader`], [`GoldenError::BadConfig`], [`GoldenError::BadTable`].
pub fn configure(c: &mut Controller, h: &Header) -> Result<(), GoldenError> {
    if h.magic != MAGIC || h.format != FORMAT {
        return Err(GoldenError::BadHeader);
    }
    c.set_config(h.config).map_err(|_| GoldenError::BadConfig)?;
    c.reset();
    c.clear_table();
    if !h.table.is_empty() {
        let rows = h.table.iter().map(|r| (r.t, r.mean, unpack6(&r.cov_upper)));
        c.load_table(1, rows).map_err(|_| GoldenError::BadTable)?;
    }
    Ok(())
}

/// The [`Inputs`] of a record.
pub fn inputs_of(rec: &TickRecord) -> Inputs<'_> {
    Inputs {
        remote: rec.remote,
        input: rec.input,
        vision: rec.vision.as_slice(),
        hold: 0,
    }
}

/// Replays a blob into `c` (built with two LWR4 models; [`configure`] resets it to the state
/// of a new controller); `step` runs each tick (so a target
/// can time it) and must return the controller's outputs — normally `|c, now, i| c.step(now, i)`.
///
/// # Errors
/// [`GoldenError`] for a malformed blob.
pub fn replay_with(
    blob: &[u8],
    c: &mut Controller,
    mut step: impl FnMut(&mut Controller, u64, &Inputs<'_>) -> Outputs,
) -> Result<Summary, GoldenError> {
    let (header, mut rest) =
        postcard::take_from_bytes::<Header>(blob).map_err(|_| GoldenError::Decode)?;
    configure(c, &header)?;
    let mut h = Fnv1a::default();
    let mut s = Summary {
        hash: 0,
        ticks: 0,
        flags_seen: 0,
        running_ticks: 0,
    };
    for _ in 0..header.ticks {
        let (rec, r) =
            postcard::take_from_bytes::<TickRecord>(rest).map_err(|_| GoldenError::Decode)?;
        rest = r;
        let inputs = inputs_of(&rec);
        let out = step(c, rec.now_us, &inputs);
        hash_outputs(&mut h, &out);
        s.ticks += 1;
        s.flags_seen |= out.status.flags;
        if out.status.mode == Mode::Running {
            s.running_ticks += 1;
        }
    }
    if !rest.is_empty() {
        return Err(GoldenError::TrailingBytes);
    }
    s.hash = h.finish();
    Ok(s)
}

/// [`replay_with`] with a plain `step`.
///
/// # Errors
/// As [`replay_with`].
pub fn replay(blob: &[u8]) -> Result<Summary, GoldenError> {
    let mut c = Controller::lwr4_default().map_err(|_| GoldenError::BadConfig)?;
    replay_with(blob, &mut c, |c, now, i| c.step(now, i))
}

/// Parses the expected-result file `firmware/golden/expected.txt`
/// (`ticks=N hash=0x…`, whitespace separated, `#` comments): `(ticks, hash)`.
pub fn parse_expected(text: &str) -> Option<(u32, u64)> {
    let (mut ticks, mut hash) = (None, None);
    for line in text.lines() {
        let line = line.split('#').next().unwrap_or("");
        for tok in line.split_whitespace() {
            if let Some(v) = tok.strip_prefix("ticks=") {
                ticks = v.parse().ok();
            } else if let Some(v) = tok.strip_prefix("hash=0x") {
                hash = u64::from_str_radix(v, 16).ok();
            }
        }
    }
    Some((ticks?, hash?))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn golden_errors_have_distinct_messages() {
        let all = [
            GoldenError::Decode,
            GoldenError::BadHeader,
            GoldenError::BadConfig,
            GoldenError::BadTable,
            GoldenError::TrailingBytes,
        ];
        // Exhaustive: a new variant does not compile until it is listed above.
        for e in &all {
            match e {
                GoldenError::Decode
                | GoldenError::BadHeader
                | GoldenError::BadConfig
                | GoldenError::BadTable
                | GoldenError::TrailingBytes => {}
            }
        }
        let dyns = all.each_ref().map(|e| e as &dyn core::error::Error);
        crate::testing::assert_distinct_messages(&dyns);
    }
}
