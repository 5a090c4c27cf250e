//! The golden scenario: a recorded input sequence replayed into a [`Controller`], with every
//! output bit folded into one hash.
//!
//! The same function runs on the host (a test) and in the Cortex-M image (printed over
//! semihosting): equal hashes prove that the target computes *bit-identical* outputs — the
//! whole point of building nalgebra with `libm-force` and of keeping the tick free of anything
//! whose rounding depends on the machine.
//!
//! ## Blob format 3 (postcard, little-endian varints; see `firmware/examples/golden.rs`)
//! 1. a [`Header`]: magic, format version, number of segments;
//! 2. per segment, a [`SegmentHeader`] (its [`Config`] and the counts of what follows), then
//!    - that many [`TrajectorySample`] rows of its trajectory table (none: no table),
//!    - that many guide uploads: a [`GuideUpload`] followed by its [`GuideSample`]s,
//!    - that many tick records: a [`TickRecord`], followed by its [`VisionInput`] updates and
//!      its guide uploads (each a [`GuideUpload`] and its samples).
//!
//! Every item is decoded on its own with [`postcard::take_from_bytes`] and goes straight into
//! the controller: table rows through [`Controller::load_table`], guide samples through
//! [`Controller::load_guide`] (both build the table in place from an iterator over the
//! bytes), vision updates into one buffer of [`MAX_VISION_PER_RECORD`]. So the replay holds
//! no table, no guide and no whole record by value, and its stack frame stays small beside
//! the tick's (the Cortex-M image measures both).
//!
//! Each segment starts from the state of a new controller ([`Controller::reset`], no table,
//! no guides: [`Controller::clear_guides`]) with the segment's configuration, trajectory
//! table and guides installed. In each tick, the record's guide uploads are installed, then
//! the guides of its `remove_guides` mask start fading out, then the tick runs.
//!
//! ## What is hashed (FNV-1a, 64 bit, over little-endian bytes)
//! Per tick of every segment, in order: both torque vectors, the fused fixture wrench, the
//! vision and trajectory wrenches, both commanded end-effector wrenches, the TCP pose, the
//! guides' resultant force, every guide's weight and phase and the mask of loaded guides, the
//! ramp, the mode and the status flags. Floats enter as their IEEE bit patterns, so a single
//! flipped bit anywhere changes the hash.

use core::marker::PhantomData;

use heapless::Vec;
use serde::{Deserialize, Serialize, de::DeserializeOwned};

use crate::config::Config;
use crate::controller::{Controller, Inputs, JointState, Mode, Outputs, VisionInput};
use crate::guides::MAX_GUIDES;
use crate::vision::MAX_EXPERTS;
use shared::wire::cov::unpack6;
use shared::wire::table::{GuideSample, TrajectorySample};

/// The blob's magic bytes.
pub const MAGIC: [u8; 4] = *b"VFGS";
/// The blob format version this module reads.
pub const FORMAT: u16 = 3;
/// Vision updates one tick can carry at most: a camera frame of every expert plus removals
/// (the capacity the no-panic image drives the tick with).
pub const MAX_VISION_PER_TICK: usize = MAX_EXPERTS + 8;
/// Vision updates one golden tick record may carry (the replay's buffer; the scenario's
/// largest tick has a clear and a frame of twelve experts).
pub const MAX_VISION_PER_RECORD: usize = 16;

// `TickRecord::remove_guides` has a bit per guide slot.
const _: () = assert!(MAX_GUIDES <= 8);

/// The blob header.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// [`MAGIC`].
    pub magic: [u8; 4],
    /// [`FORMAT`].
    pub format: u16,
    /// Number of segments that follow.
    pub segments: u32,
}

/// The header of one segment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SegmentHeader {
    /// The controller configuration of the segment.
    pub config: Config,
    /// [`TrajectorySample`] rows of its trajectory table that follow (0: no table).
    pub table_rows: u32,
    /// Guide uploads that follow, installed before the first tick.
    pub guides: u32,
    /// Number of [`TickRecord`]s that follow the guides.
    pub ticks: u32,
}

/// One guide upload: a [`GuideUpload`] followed by `samples` [`GuideSample`]s.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GuideUpload {
    /// Slot index (`0..MAX_GUIDES`).
    pub slot: u8,
    /// Upload version.
    pub version: u16,
    /// [`GuideSample`]s that follow.
    pub samples: u32,
}

/// The inputs of one tick (its vision updates and guide uploads follow it in the blob).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TickRecord {
    /// Controller time (µs).
    pub now_us: u64,
    /// Remote arm joint state, if one arrived.
    pub remote: Option<JointState>,
    /// Input device joint state, if one arrived.
    pub input: Option<JointState>,
    /// [`VisionInput`] updates of this tick that follow, in order (at most
    /// [`MAX_VISION_PER_RECORD`]).
    pub vision: u32,
    /// Guide uploads that follow the vision updates, installed before the tick.
    pub guides: u32,
    /// Bit `n`: start removing guide `n` before the tick (after the uploads).
    pub remove_guides: u8,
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
    /// A guide upload was rejected (bad slot or table).
    BadGuide,
    /// A tick record carries more than [`MAX_VISION_PER_RECORD`] vision updates.
    TooManyUpdates,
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
            GoldenError::BadGuide => "golden scenario: the controller rejected a guide upload",
            GoldenError::TooManyUpdates => {
                "golden scenario: a tick record has more vision updates than the replay holds"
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
    /// Ticks replayed, all segments.
    pub ticks: u32,
    /// Segments replayed.
    pub segments: u32,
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
    h.f32s(&t.w_guides);
    h.f32s(&t.guide_weights);
    h.f32s(&t.guide_phase);
    h.u32(u32::from(t.guides_loaded));
    h.f32s(&[out.status.ramp]);
    h.u32(match out.status.mode {
        Mode::Safe => 0,
        Mode::Running => 1,
    });
    h.u32(out.status.flags);
}

/// Decodes one `T` from the front of `rest` and advances it.
fn take<T: DeserializeOwned>(rest: &mut &[u8]) -> Result<T, GoldenError> {
    let (v, r) = postcard::take_from_bytes::<T>(rest).map_err(|_| GoldenError::Decode)?;
    *rest = r;
    Ok(v)
}

/// `left` items decoded one at a time from the front of `rest` (for the in-place loaders);
/// a decoding error ends the iteration and sets `failed`.
struct Items<'a, 'b, T> {
    rest: &'b mut &'a [u8],
    left: u32,
    failed: bool,
    _t: PhantomData<T>,
}

impl<'a, 'b, T> Items<'a, 'b, T> {
    fn new(rest: &'b mut &'a [u8], left: u32) -> Self {
        Self {
            rest,
            left,
            failed: false,
            _t: PhantomData,
        }
    }

    /// Everything was decoded (nothing failed, nothing left).
    fn complete(&self) -> bool {
        !self.failed && self.left == 0
    }
}

impl<T: DeserializeOwned> Iterator for Items<'_, '_, T> {
    type Item = T;

    fn next(&mut self) -> Option<T> {
        if self.left == 0 {
            return None;
        }
        match take::<T>(self.rest) {
            Ok(v) => {
                self.left -= 1;
                Some(v)
            }
            Err(_) => {
                self.failed = true;
                self.left = 0;
                None
            }
        }
    }
}

/// Decodes one guide upload from the front of `rest` into its slot of `c`, in place.
#[inline(never)]
fn load_guide(c: &mut Controller, rest: &mut &[u8]) -> Result<(), GoldenError> {
    let g: GuideUpload = take(rest)?;
    let mut items = Items::<GuideSample>::new(rest, g.samples);
    let r = c.load_guide(usize::from(g.slot), g.version, &mut items);
    if !items.complete() {
        return Err(GoldenError::Decode);
    }
    r.map_err(|_| GoldenError::BadGuide)
}

/// Decodes a segment header from the front of `rest` and configures `c` as it says: its
/// configuration, the state of a new controller, its trajectory table and its guides, all
/// decoded from `rest` straight into `c` (two LWR4 models are the caller's; [`replay`] uses
/// [`Controller::lwr4_default`]). In place, so a target can keep its one controller in static
/// memory instead of moving it by value. Returns the segment's number of ticks.
///
/// # Errors
/// [`GoldenError::Decode`], [`GoldenError::BadConfig`], [`GoldenError::BadTable`],
/// [`GoldenError::BadGuide`].
#[inline(never)]
pub fn configure(c: &mut Controller, rest: &mut &[u8]) -> Result<u32, GoldenError> {
    let seg: SegmentHeader = take(rest)?;
    c.set_config(seg.config)
        .map_err(|_| GoldenError::BadConfig)?;
    c.reset();
    c.clear_table();
    c.clear_guides();
    if seg.table_rows > 0 {
        let mut items = Items::<TrajectorySample>::new(rest, seg.table_rows);
        let r = c.load_table(
            1,
            (&mut items).map(|r| (r.t, r.mean, unpack6(&r.cov_upper))),
        );
        if !items.complete() {
            return Err(GoldenError::Decode);
        }
        r.map_err(|_| GoldenError::BadTable)?;
    }
    for _ in 0..seg.guides {
        load_guide(c, rest)?;
    }
    Ok(seg.ticks)
}

/// Decodes one tick record from the front of `rest`: its vision updates into `vision`, its
/// guide uploads and removals into `c`. Returns the record (its counts already consumed).
#[inline(never)]
fn prepare_tick(
    c: &mut Controller,
    rest: &mut &[u8],
    vision: &mut Vec<VisionInput, MAX_VISION_PER_RECORD>,
) -> Result<TickRecord, GoldenError> {
    let rec: TickRecord = take(rest)?;
    vision.clear();
    for _ in 0..rec.vision {
        vision
            .push(take(rest)?)
            .map_err(|_| GoldenError::TooManyUpdates)?;
    }
    for _ in 0..rec.guides {
        load_guide(c, rest)?;
    }
    for slot in 0..MAX_GUIDES {
        if rec.remove_guides & (1 << slot) != 0 {
            c.remove_guide(slot).map_err(|_| GoldenError::BadGuide)?;
        }
    }
    Ok(rec)
}

/// Replays a blob into `c` (built with two LWR4 models; [`configure`] resets it to the state
/// of a new controller at every segment); `step` runs each tick (so a target can time it) and
/// must return the controller's outputs — normally `|c, now, i| c.step(now, i)`.
///
/// # Errors
/// [`GoldenError`] for a malformed blob.
pub fn replay_with(
    blob: &[u8],
    c: &mut Controller,
    mut step: impl FnMut(&mut Controller, u64, &Inputs<'_>) -> Outputs,
) -> Result<Summary, GoldenError> {
    let mut rest = blob;
    let header: Header = take(&mut rest)?;
    if header.magic != MAGIC || header.format != FORMAT {
        return Err(GoldenError::BadHeader);
    }
    let mut h = Fnv1a::default();
    let mut s = Summary {
        hash: 0,
        ticks: 0,
        segments: 0,
        flags_seen: 0,
        running_ticks: 0,
    };
    let mut vision = Vec::new();
    for _ in 0..header.segments {
        let ticks = configure(c, &mut rest)?;
        for _ in 0..ticks {
            let rec = prepare_tick(c, &mut rest, &mut vision)?;
            let inputs = Inputs {
                remote: rec.remote,
                input: rec.input,
                vision: vision.as_slice(),
                hold: 0,
            };
            let out = step(c, rec.now_us, &inputs);
            hash_outputs(&mut h, &out);
            s.ticks += 1;
            s.flags_seen |= out.status.flags;
            if out.status.mode == Mode::Running {
                s.running_ticks += 1;
            }
        }
        s.segments += 1;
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
            GoldenError::BadGuide,
            GoldenError::TooManyUpdates,
            GoldenError::TrailingBytes,
        ];
        // Exhaustive: a new variant does not compile until it is listed above.
        for e in &all {
            match e {
                GoldenError::Decode
                | GoldenError::BadHeader
                | GoldenError::BadConfig
                | GoldenError::BadTable
                | GoldenError::BadGuide
                | GoldenError::TooManyUpdates
                | GoldenError::TrailingBytes => {}
            }
        }
        let dyns = all.each_ref().map(|e| e as &dyn core::error::Error);
        crate::testing::assert_distinct_messages(&dyns);
    }
}
