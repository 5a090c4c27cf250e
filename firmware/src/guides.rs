//! The library of virtual guides of seed 001 (Raiola et al. 2017): each guide is a *virtual
//! mechanism*, a cart on a rail (§3), whose rail is a GMR table computed on the host.
//!
//! Per guide `n` the controller keeps the phase `s_n ∈ [s_first, s_last] ⊂ [0, 1]` across
//! ticks and, each tick `k` (explicit Euler: everything of tick `k` uses the cart state `s_k`):
//!
//! 1. evaluates the rail at `s_k`: `x_vm = f(s)` (eq. (1), the GMR mean eq. (13)),
//!    `J_vm = df/ds` (eq. (2), the analytic GMR derivative the host computed) and the
//!    conditional covariance `Σ_vm(s)` (eq. (17));
//! 2. computes the cart velocity from the phase dynamics eq. (6),
//!    `ṡ = (J_vmᵀ B J_vm)⁻¹ J_vmᵀ (K(x_r − x_vm) + B ẋ_r)`, with `K = kI`, `B = bI` (§7:
//!    k = 10 000 N/m, b = 400 N·s/m), regularised against the singular `J_vmᵀ B J_vm` of
//!    footnote 2 (damped least squares: the scalar becomes `b (|J_vm|² + j_min²)`), and
//!    advances `s_{k+1} = clamp(s_k + ṡ·dt)` to the rail (stable: the phase error decays by
//!    `1 − k·dt/b` = 0.975 per 1 ms tick); against an end stop `ṡ` is the clamped step's;
//! 3. computes the cart force on the end effector, eq. (7):
//!    `F_vm = K(x_vm − x_r) + B(J_vm ṡ − ẋ_r)`. For a hand on a straight rail the component
//!    along the rail vanishes (eq. (4), the ideal mechanism) and across it the force is the
//!    spring `K d` plus the damping of the perpendicular velocity.
//!
//! The forces are then weighted (§5.2) with the responsibilities of eq. (20),
//! `p_n = g(x_r; x_vm,n, Σ_vm,n) / Σ_i g(x_r; x_vm,i, Σ_vm,i)`, either as *hard guides*
//! (eq. (21), `F_res = Σ p_n F_n`) or as *soft guides* (eq. (22)–(23),
//! `F_res = Σ h_n p_n F_n` with `h_n = exp(−½ (x_r − x_vm,n)ᵀ Σ_vm,n⁻¹ (x_r − x_vm,n))`).
//! The densities are compared in the log domain, so a hand far from every guide (every `g`
//! below `f32`'s smallest number) still gets well-defined responsibilities.
//!
//! **Rail interpolation.** The table holds `(s_d, μ_d, μ'_d, Σ_d)` at `D ≤ 64` phases. Between
//! two samples the rail is the cubic Hermite curve through both means with both derivatives,
//! so `x_vm` and `J_vm` come from one C¹ curve (the ideal-mechanism condition eq. (4),
//! `J_vmᵀ F_r = 0`, from which eq. (6) is derived, is posed on the same curve the force of
//! eq. (7) uses) and match the GMR mean and its analytic derivative at every sample; `Σ_vm` is interpolated linearly (a convex combination
//! of SPD matrices stays SPD).
//!
//! **Fading (not in the paper).** Every guide has a presence `a_n ∈ [0, 1]` that ramps up after
//! an upload and down after a removal over `guide_fade` seconds. It enters eq. (20) as a prior
//! (`p_n ∝ a_n g_n`, so the other guides take over continuously) and multiplies the weight
//! (`w_n = a_n p_n` hard, `w_n = a_n h_n p_n` soft, so a lone guide fades too). With every
//! `a_n = 1` the weights are exactly eq. (21) / (23). The whole library's force also fades out
//! while the remote arm's joint state is missing (the phase is then frozen: integrating eq. (6)
//! with a held velocity would drift the cart) and while the fixture is disabled.

use heapless::Vec;
use nalgebra::{Matrix3, Vector3};
use shared::gaussian::LN_2PI;
use shared::wire::cov::unpack3;
use shared::wire::table::{GUIDE_CAPACITY, GuideSample};

use crate::config::{Config, GuideWeighting};

/// Number of guides in the library (the wire's guide indices `0..MAX_GUIDES`).
pub const MAX_GUIDES: usize = shared::wire::messages::MAX_GUIDES as usize;

/// `D ln 2π` of eq. (15) with `D = 3`, computed in `f64` and rounded once.
const LN_2PI_3D: f32 = (3.0 * LN_2PI) as f32;

/// Gauss–Newton steps of the projection refinement (quadratic convergence near the rail;
/// three steps bring a straight segment to machine precision after the first).
const PROJECTION_STEPS: usize = 4;

/// Why a guide table was rejected.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum GuideError {
    /// Fewer than two samples (a rail needs a start and an end; zero samples means "remove",
    /// which is not a table).
    TooFewSamples,
    /// More than [`GUIDE_CAPACITY`] samples.
    TooLarge,
    /// Sample `index` holds a NaN or infinite value.
    NonFinite {
        /// Index of the offending sample.
        index: usize,
    },
    /// Sample `index` has a phase outside `[0, 1]`.
    PhaseOutOfRange {
        /// Index of the offending sample.
        index: usize,
    },
    /// Sample `index` has a phase below its predecessor's.
    PhaseDecreasing {
        /// Index of the offending sample.
        index: usize,
    },
    /// All phases are equal: the rail has no length in `s`.
    ZeroLength,
    /// Sample `index` has a covariance that is not symmetric positive definite.
    NotSpd {
        /// Index of the offending sample.
        index: usize,
    },
    /// The rail between samples `index` and `index + 1` cannot be evaluated in `f32`: its
    /// means, derivatives or covariances are so large, or its phase step so small, that
    /// [`GuideTable::eval`] would overflow to ∞ or NaN (a rail the controller could never
    /// use, so it is refused at upload instead of acknowledged).
    Unrepresentable {
        /// Index of the segment's first sample.
        index: usize,
    },
}

impl core::fmt::Display for GuideError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            GuideError::TooFewSamples => f.write_str(
                "guide table has fewer than 2 samples (a rail needs a start and an end)",
            ),
            GuideError::TooLarge => write!(f, "guide table has more than {GUIDE_CAPACITY} samples"),
            GuideError::NonFinite { index } => {
                write!(
                    f,
                    "guide table sample {index} holds a NaN or infinite value"
                )
            }
            GuideError::PhaseOutOfRange { index } => {
                write!(f, "guide table sample {index} has a phase outside [0, 1]")
            }
            GuideError::PhaseDecreasing { index } => write!(
                f,
                "guide table sample {index} has a phase below that of the sample before it"
            ),
            GuideError::ZeroLength => {
                f.write_str("guide table phases are all equal (the rail has no length)")
            }
            GuideError::NotSpd { index } => write!(
                f,
                "guide table sample {index} has a covariance that is not positive definite"
            ),
            GuideError::Unrepresentable { index } => write!(
                f,
                "guide table segment from sample {index} would overflow f32 when evaluated"
            ),
        }
    }
}

impl core::error::Error for GuideError {}

/// Guide slot index out of `0..MAX_GUIDES`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BadGuideIndex(pub usize);

impl core::fmt::Display for BadGuideIndex {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "guide slot {} does not exist (slots are 0 to {})",
            self.0,
            MAX_GUIDES - 1
        )
    }
}

impl core::error::Error for BadGuideIndex {}

/// Why [`GuideLibrary::load`] installed nothing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GuideLoadError {
    /// The slot does not exist.
    Index(BadGuideIndex),
    /// The table was rejected.
    Table(GuideError),
}

impl core::fmt::Display for GuideLoadError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            GuideLoadError::Index(e) => write!(f, "guide not loaded: {e}"),
            GuideLoadError::Table(e) => write!(f, "guide not loaded: {e}"),
        }
    }
}

impl core::error::Error for GuideLoadError {}

#[derive(Debug, Clone, Copy)]
struct Knot {
    s: f32,
    mean: Vector3<f32>,
    dmean: Vector3<f32>,
    cov: Matrix3<f32>,
}

/// The rail at one phase: `x_vm = f(s)`, `J_vm = df/ds` and `Σ_vm(s)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RailPoint {
    /// Cart position `x_vm` (eq. (1), (13) of seed 001), m.
    pub x: Vector3<f32>,
    /// Rail tangent `J_vm` (eq. (2)), m per unit phase.
    pub j: Vector3<f32>,
    /// Conditional covariance `Σ_vm` (eq. (17)), m².
    pub cov: Matrix3<f32>,
}

/// The largest magnitude any term of [`GuideTable::eval`] may reach: a quarter of `f32`'s
/// range, so that its sums of up to four terms (and their rounding) stay finite.
const RAIL_LIMIT: f64 = f32::MAX as f64 / 4.0;

/// Whether `eval` stays finite on the segment `[a.s, b.s]` for every phase: bounds, in
/// `f64`, of each coordinate of the Hermite position (basis functions at most 1 in magnitude),
/// of the tangent (`|d00| ≤ 1.5`, divided by the phase step `h`; `|d10|, |d11| ≤ 1`) and of
/// the interpolated covariance, all within [`RAIL_LIMIT`]; also `1.5 / h` itself, which
/// `eval` computes (a subnormal `h` would give ∞, and `0 · ∞` NaN, even for equal means). A
/// zero-length segment is never evaluated between its ends.
fn representable(a: &Knot, b: &Knot) -> bool {
    let h = f64::from(b.s - a.s);
    if h <= 0.0 {
        return true;
    }
    let slope = 1.5 / h;
    let coords = a
        .mean
        .iter()
        .zip(b.mean.iter())
        .zip(a.dmean.iter().zip(b.dmean.iter()));
    slope <= RAIL_LIMIT
        && coords.into_iter().all(|((&ma, &mb), (&da, &db))| {
            let (ma, mb, da, db) = (f64::from(ma), f64::from(mb), f64::from(da), f64::from(db));
            let x = ma.abs() + mb.abs() + h * (da.abs() + db.abs());
            let j = (ma - mb).abs() * slope + da.abs() + db.abs();
            x <= RAIL_LIMIT && j <= RAIL_LIMIT
        })
        && a.cov
            .iter()
            .chain(b.cov.iter())
            .all(|&c| f64::from(c).abs() <= RAIL_LIMIT)
}

/// A validated guide table (one rail).
#[derive(Debug, Clone)]
pub struct GuideTable {
    knots: Vec<Knot, GUIDE_CAPACITY>,
    version: u16,
}

impl GuideTable {
    /// Validates the decoded samples of a guide upload and builds the rail.
    ///
    /// # Errors
    /// [`GuideError`] naming the first problem; nothing is kept from a rejected table.
    pub fn from_samples(version: u16, samples: &[GuideSample]) -> Result<Self, GuideError> {
        if samples.len() < 2 {
            return Err(GuideError::TooFewSamples);
        }
        let mut t = Self::empty();
        t.refill(version, samples.iter().copied())?;
        Ok(t)
    }

    /// A table with no samples: only a placeholder for [`GuideTable::refill`] (the library
    /// never holds one; [`GuideLibrary::load`] frees the slot when a refill fails).
    fn empty() -> Self {
        Self {
            knots: Vec::new(),
            version: 0,
        }
    }

    /// [`GuideTable::from_samples`] in place, from samples produced one at a time (no 4 KB
    /// table passed by value: a target decodes an upload straight into the slot it fills).
    /// On error the table is left empty. The checks and their order are those of
    /// `from_samples`, except that too few samples are only noticed at the end (a slice
    /// knows its length before the first sample).
    ///
    /// # Errors
    /// As [`GuideTable::from_samples`].
    pub fn refill<I>(&mut self, version: u16, samples: I) -> Result<(), GuideError>
    where
        I: IntoIterator<Item = GuideSample>,
    {
        self.knots.clear();
        self.version = version;
        let r = Self::fill(&mut self.knots, samples);
        if r.is_err() {
            self.knots.clear();
        }
        r
    }

    fn fill<I>(knots: &mut Vec<Knot, GUIDE_CAPACITY>, samples: I) -> Result<(), GuideError>
    where
        I: IntoIterator<Item = GuideSample>,
    {
        for (index, g) in samples.into_iter().enumerate() {
            let finite = g.s.is_finite()
                && g.mean
                    .iter()
                    .chain(&g.dmean)
                    .chain(&g.cov_upper)
                    .all(|x| x.is_finite());
            if !finite {
                return Err(GuideError::NonFinite { index });
            }
            if !(0.0..=1.0).contains(&g.s) {
                return Err(GuideError::PhaseOutOfRange { index });
            }
            if knots.last().is_some_and(|k| g.s < k.s) {
                return Err(GuideError::PhaseDecreasing { index });
            }
            let cov = unpack3::<f32>(&g.cov_upper);
            if cov.cholesky().is_none() {
                return Err(GuideError::NotSpd { index });
            }
            knots
                .push(Knot {
                    s: g.s,
                    mean: Vector3::from(g.mean),
                    dmean: Vector3::from(g.dmean),
                    cov,
                })
                .map_err(|_| GuideError::TooLarge)?;
        }
        if knots.len() < 2 {
            return Err(GuideError::TooFewSamples);
        }
        match (knots.first(), knots.last()) {
            (Some(a), Some(b)) if b.s > a.s => {}
            _ => return Err(GuideError::ZeroLength),
        }
        for (index, w) in knots.windows(2).enumerate() {
            if let [a, b] = w
                && !representable(a, b)
            {
                return Err(GuideError::Unrepresentable { index });
            }
        }
        Ok(())
    }

    /// The upload version this table came with.
    pub fn version(&self) -> u16 {
        self.version
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.knots.len()
    }

    /// Always false for a validated table (kept for clippy's `len_without_is_empty`).
    pub fn is_empty(&self) -> bool {
        self.knots.is_empty()
    }

    /// The phase range `[s_first, s_last]` of the rail.
    pub fn range(&self) -> (f32, f32) {
        match (self.knots.first(), self.knots.last()) {
            (Some(a), Some(b)) => (a.s, b.s),
            _ => (0.0, 0.0),
        }
    }

    /// Index `i` of the segment `[s_i, s_{i+1}]` (of non-zero length) that holds `s`.
    fn segment(&self, s: f32) -> usize {
        let n = self.knots.len();
        let mut i = self
            .knots
            .partition_point(|k| k.s <= s)
            .saturating_sub(1)
            .min(n.saturating_sub(2));
        // Repeated phases give zero-length segments; step back to one with length (one
        // exists: validation requires s_last > s_first).
        while i > 0 && self.h(i) <= 0.0 {
            i -= 1;
        }
        i
    }

    fn h(&self, i: usize) -> f32 {
        match (self.knots.get(i), self.knots.get(i + 1)) {
            (Some(a), Some(b)) => b.s - a.s,
            _ => 0.0,
        }
    }

    /// The rail at phase `s` (clamped to the table's range): cubic Hermite interpolation of the
    /// GMR means (eq. (13)) with their analytic derivatives (`J_vm` of eq. (2)), linear
    /// interpolation of the conditional covariances (eq. (17)).
    pub fn eval(&self, s: f32) -> RailPoint {
        let (lo, hi) = self.range();
        let s = crate::safety::clampf(s, lo, hi);
        let i = self.segment(s);
        let (Some(a), Some(b)) = (self.knots.get(i), self.knots.get(i + 1)) else {
            // Unreachable for a validated table (≥ 2 knots); a defined answer anyway.
            return RailPoint {
                x: Vector3::zeros(),
                j: Vector3::zeros(),
                cov: Matrix3::identity(),
            };
        };
        let h = b.s - a.s;
        if h <= 0.0 {
            return RailPoint {
                x: a.mean,
                j: a.dmean,
                cov: a.cov,
            };
        }
        let t = crate::safety::clampf((s - a.s) / h, 0.0, 1.0);
        let (t2, t3) = (t * t, t * t * t);
        let h00 = 2.0 * t3 - 3.0 * t2 + 1.0;
        let h10 = t3 - 2.0 * t2 + t;
        let h01 = -2.0 * t3 + 3.0 * t2;
        let h11 = t3 - t2;
        let x = a.mean * h00 + a.dmean * (h * h10) + b.mean * h01 + b.dmean * (h * h11);
        // d/ds = (1/h) d/dt of the Hermite basis.
        let d00 = 6.0 * t2 - 6.0 * t;
        let d10 = 3.0 * t2 - 4.0 * t + 1.0;
        let d11 = 3.0 * t2 - 2.0 * t;
        let j = (a.mean - b.mean) * (d00 / h) + a.dmean * d10 + b.dmean * d11;
        let cov = a.cov * (1.0 - t) + b.cov * t;
        RailPoint { x, j, cov }
    }

    /// The phase of the point of the rail closest to `x`: the closest sample mean, then
    /// Gauss–Newton steps `s ← s + J_vmᵀ(x − f(s)) / (|J_vm|² + j_min²)` kept within the two
    /// segments adjacent to that sample (local refinement, so a rail passing close to itself
    /// never jumps to the other pass).
    pub fn project(&self, x: &Vector3<f32>, j_min: f32) -> f32 {
        let mut best = 0;
        let mut best_d = f32::INFINITY;
        for (i, k) in self.knots.iter().enumerate() {
            let d = (k.mean - x).norm_squared();
            if d < best_d {
                best_d = d;
                best = i;
            }
        }
        let s0 = self.knots.get(best).map_or(0.0, |k| k.s);
        // The neighbouring phases (skipping repeats of s0, which bound no segment).
        let lo = self
            .knots
            .iter()
            .rev()
            .map(|k| k.s)
            .find(|&s| s < s0)
            .unwrap_or(s0);
        let hi = self
            .knots
            .iter()
            .map(|k| k.s)
            .find(|&s| s > s0)
            .unwrap_or(s0);
        let reg = j_min * j_min;
        let mut s = s0;
        for _ in 0..PROJECTION_STEPS {
            let p = self.eval(s);
            let step = p.j.dot(&(x - p.x)) / (p.j.norm_squared() + reg);
            if !step.is_finite() {
                break;
            }
            s = crate::safety::clampf(s + step, lo, hi);
        }
        s
    }
}

#[derive(Debug, Clone)]
struct Slot {
    table: GuideTable,
    s: f32,
    /// Cart velocity `ṡ` of the last integrated tick (held, with the phase, on stale data).
    sdot: f32,
    presence: f32,
    removing: bool,
    project: bool,
}

/// One guide's contribution of a tick (for telemetry and tests).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct GuideReport {
    /// Phase `s_vm` of this tick (the cart state the force and weight use; eq. (6) then
    /// advances it for the next tick).
    pub s: f32,
    /// Weight of this guide's force in `F_res` (eq. (21): `p_n`; eq. (23): `h_n p_n`), times
    /// its presence and the library's fade factor.
    pub weight: f32,
    /// Responsibility `p_n` of eq. (20).
    pub p: f32,
    /// Unnormalised Gaussian `h_n` of eq. (22).
    pub h: f32,
    /// Cart force `F_vm` of eq. (7) (before weighting), N.
    pub force: [f32; 3],
}

/// The result of [`GuideLibrary::force`].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct GuideOutput {
    /// Weighted resultant force `F_res` (eq. (21) or (23)), N, world frame.
    pub force: Vector3<f32>,
    /// Per-slot reports (`None`: empty slot).
    pub guides: [Option<GuideReport>; MAX_GUIDES],
    /// A guide was skipped because an intermediate was not finite (or its covariance lost
    /// definiteness in `f32`).
    pub nonfinite: bool,
}

/// The fixed-capacity library of guides with their phases and fades.
#[derive(Debug, Clone, Default)]
pub struct GuideLibrary {
    slots: [Option<Slot>; MAX_GUIDES],
    /// Fade factor of the whole library (stale joint state, fixture disabled).
    gain: f32,
}

/// Moves `x` towards `target` by at most `dt / fade` (instantly when `fade` is zero).
fn ramp(x: f32, target: f32, dt: f32, fade: f32) -> f32 {
    if fade <= 0.0 {
        return target;
    }
    let step = dt / fade;
    if x < target {
        (x + step).min(target)
    } else {
        (x - step).max(target)
    }
}

impl GuideLibrary {
    /// An empty library.
    #[inline(always)]
    pub fn new() -> Self {
        Self::default()
    }

    /// Installs `table` in slot `index`, replacing what is there (atomic for the tick). The
    /// guide's phase is reset to the projection of the end effector at the next tick. A guide
    /// in an empty (or fully faded) slot fades in; a replacement keeps the old guide's presence.
    ///
    /// # Errors
    /// [`BadGuideIndex`] for `index ≥ MAX_GUIDES`.
    pub fn set(&mut self, index: usize, table: GuideTable) -> Result<(), BadGuideIndex> {
        let slot = self.slots.get_mut(index).ok_or(BadGuideIndex(index))?;
        let presence = slot.as_ref().map_or(0.0, |s| s.presence);
        *slot = Some(Slot {
            s: table.range().0,
            sdot: 0.0,
            table,
            presence,
            removing: false,
            project: true,
        });
        Ok(())
    }

    /// [`GuideLibrary::set`] with the table built in place ([`GuideTable::refill`]): the
    /// same result as `set(index, GuideTable::from_samples(..)?)` without moving a 4 KB table
    /// through the stack. On a rejected table the slot is left empty (its guide, if any, is
    /// gone at once, without a fade: the fixture's slew limit still blends the change).
    ///
    /// # Errors
    /// [`GuideLoadError::Index`] for `index ≥ MAX_GUIDES` (nothing changes),
    /// [`GuideLoadError::Table`] for a rejected table.
    pub fn load<I>(&mut self, index: usize, version: u16, samples: I) -> Result<(), GuideLoadError>
    where
        I: IntoIterator<Item = GuideSample>,
    {
        let slot = self
            .slots
            .get_mut(index)
            .ok_or(GuideLoadError::Index(BadGuideIndex(index)))?;
        let presence = slot.as_ref().map_or(0.0, |s| s.presence);
        let sl = slot.get_or_insert_with(|| Slot {
            table: GuideTable::empty(),
            s: 0.0,
            sdot: 0.0,
            presence: 0.0,
            removing: false,
            project: true,
        });
        match sl.table.refill(version, samples) {
            Ok(()) => {
                sl.s = sl.table.range().0;
                sl.sdot = 0.0;
                sl.presence = presence;
                sl.removing = false;
                sl.project = true;
                Ok(())
            }
            Err(e) => {
                *slot = None;
                Err(GuideLoadError::Table(e))
            }
        }
    }

    /// Empties every slot at once (no fade) and zeroes the library's fade factor: the library
    /// of a new controller, in place.
    pub fn clear(&mut self) {
        for slot in self.slots.iter_mut() {
            *slot = None;
        }
        self.gain = 0.0;
    }

    /// Starts removing the guide in slot `index`: its force fades out over `guide_fade`, then
    /// the slot is freed. Returns whether there was a guide.
    ///
    /// # Errors
    /// [`BadGuideIndex`] for `index ≥ MAX_GUIDES`.
    pub fn remove(&mut self, index: usize) -> Result<bool, BadGuideIndex> {
        let slot = self.slots.get_mut(index).ok_or(BadGuideIndex(index))?;
        Ok(match slot {
            Some(s) => {
                s.removing = true;
                true
            }
            None => false,
        })
    }

    /// The table in slot `index` (also while it fades out after a removal).
    pub fn table(&self, index: usize) -> Option<&GuideTable> {
        self.slots.get(index)?.as_ref().map(|s| &s.table)
    }

    /// True when slot `index` holds a guide that is not being removed.
    pub fn is_loaded(&self, index: usize) -> bool {
        matches!(self.slots.get(index), Some(Some(s)) if !s.removing)
    }

    /// Bit `n` set when slot `n` holds a guide that is not being removed.
    pub fn loaded_mask(&self) -> u8 {
        (0..MAX_GUIDES)
            .filter(|&i| self.is_loaded(i))
            .fold(0u8, |m, i| m | (1 << i))
    }

    /// The phase `s` of slot `index`.
    pub fn phase(&self, index: usize) -> Option<f32> {
        self.slots.get(index)?.as_ref().map(|s| s.s)
    }

    /// Re-projects every guide's phase at the next tick (after the safe state, when the arm
    /// may have moved far along a rail while the phase was frozen).
    pub fn reproject_all(&mut self) {
        for s in self.slots.iter_mut().flatten() {
            s.project = true;
        }
    }

    /// Advances the fades by `dt`: each guide's presence towards 1 (0 when being removed), the
    /// library's gain towards 1 when `active` (fixture enabled and fresh remote joint state)
    /// and 0 otherwise. Frees the slots whose removal has completed. Runs every tick, also in
    /// the safe state, so a removal always completes.
    pub fn advance_fades(&mut self, dt: f32, active: bool, cfg: &Config) {
        let fade = cfg.guide_fade;
        self.gain = ramp(self.gain, if active { 1.0 } else { 0.0 }, dt, fade);
        for slot in self.slots.iter_mut() {
            if let Some(s) = slot {
                s.presence = ramp(s.presence, if s.removing { 0.0 } else { 1.0 }, dt, fade);
                if s.removing && s.presence <= 0.0 {
                    *slot = None;
                }
            }
        }
    }

    /// The library's fade factor in [0, 1].
    pub fn gain(&self) -> f32 {
        self.gain
    }

    /// One tick of every guide at end-effector position `x_r` and velocity `v_r`: phase
    /// dynamics eq. (6) (only when `integrate`, i.e. the joint state is fresh), cart forces
    /// eq. (7), weights eq. (20)–(23) and the resultant `F_res`, scaled by the library's
    /// fade factor.
    pub fn force(
        &mut self,
        x_r: &Vector3<f32>,
        v_r: &Vector3<f32>,
        dt: f32,
        integrate: bool,
        cfg: &Config,
    ) -> GuideOutput {
        let mut out = GuideOutput::default();
        let (k, b) = (cfg.guide_k, cfg.guide_b);
        let reg = cfg.guide_j_min * cfg.guide_j_min;
        // Per slot: log(a_n g_n), h_n, F_vm,n (None: empty or skipped).
        let mut terms: [Option<(f32, f32, Vector3<f32>)>; MAX_GUIDES] = [None; MAX_GUIDES];
        let mut max_log = f32::NEG_INFINITY;
        for (i, slot) in self.slots.iter_mut().enumerate() {
            let Some(sl) = slot else { continue };
            if sl.project {
                sl.s = sl.table.project(x_r, cfg.guide_j_min);
                sl.sdot = 0.0;
                sl.project = false;
            }
            let (lo, hi) = sl.table.range();
            let s_k = sl.s;
            let p = sl.table.eval(s_k);
            // Eq. (6), regularised (footnote 2): ṡ = Jᵀ(K(x_r − x_vm) + B ẋ_r) / (B(JᵀJ + j²)),
            // explicit Euler: the force of tick k uses the cart state of tick k.
            // On held (stale) data the phase stays and the cart keeps its last velocity, so the
            // force continues from the last fresh tick's while the library gain fades it out.
            let mut sdot = sl.sdot;
            if integrate && dt > 0.0 {
                let raw = p.j.dot(&((x_r - p.x) * k + v_r * b)) / (b * (p.j.norm_squared() + reg));
                if raw.is_finite() {
                    let s_new = crate::safety::clampf(s_k + raw * dt, lo, hi);
                    // The cart's actual velocity: zero against an end stop.
                    sdot = (s_new - s_k) / dt;
                    sl.s = s_new;
                } else {
                    sdot = 0.0;
                    out.nonfinite = true;
                }
                sl.sdot = sdot;
            }
            // Eq. (7): F_vm = K(x_vm − x_r) + B(ẋ_vm − ẋ_r), ẋ_vm = J_vm ṡ (eq. (2)).
            let f = (p.x - x_r) * k + (p.j * sdot - v_r) * b;
            let d = x_r - p.x;
            let mut report = GuideReport {
                s: s_k,
                force: [f.x, f.y, f.z],
                ..GuideReport::default()
            };
            // Mahalanobis distance and log-determinant through the Cholesky factor of Σ_vm(s).
            let like = p.cov.cholesky().and_then(|c| {
                let l = c.l();
                let y = l.solve_lower_triangular(&d)?;
                let log_det = 2.0 * l.diagonal().iter().map(|&d| libm::logf(d)).sum::<f32>();
                Some((y.norm_squared(), log_det))
            });
            match like {
                Some((m2, log_det))
                    if m2.is_finite() && log_det.is_finite() && f.iter().all(|x| x.is_finite()) =>
                {
                    report.h = libm::expf(-0.5 * m2);
                    if sl.presence > 0.0 {
                        // ln(a_n g_n), g of eq. (15) with D = 3.
                        let lg = libm::logf(sl.presence) - 0.5 * (m2 + log_det + LN_2PI_3D);
                        max_log = max_log.max(lg);
                        if let Some(t) = terms.get_mut(i) {
                            *t = Some((lg, report.h, f));
                        }
                    }
                }
                _ => out.nonfinite = true,
            }
            if let Some(g) = out.guides.get_mut(i) {
                *g = Some(report);
            }
        }
        if max_log == f32::NEG_INFINITY {
            return out;
        }
        // Eq. (20) in the log domain: p_n = e^{l_n − max} / Σ_i e^{l_i − max} (the maximum
        // term is 1, so the denominator is ≥ 1).
        let denom: f32 = terms
            .iter()
            .flatten()
            .map(|(lg, _, _)| libm::expf(lg - max_log))
            .sum();
        let mut total = Vector3::zeros();
        for ((term, report), slot) in terms.iter().zip(out.guides.iter_mut()).zip(&self.slots) {
            let (Some((lg, h, f)), Some(r), Some(sl)) = (term, report, slot) else {
                continue;
            };
            let p = libm::expf(lg - max_log) / denom;
            let w = sl.presence
                * match cfg.guide_weighting {
                    GuideWeighting::Hard => p,     // eq. (21)
                    GuideWeighting::Soft => h * p, // eq. (23)
                }
                * self.gain;
            r.p = p;
            r.weight = w;
            total += f * w;
        }
        out.force = total;
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn guide_errors_have_distinct_messages() {
        let all = [
            GuideError::TooFewSamples,
            GuideError::TooLarge,
            GuideError::NonFinite { index: 3 },
            GuideError::PhaseOutOfRange { index: 3 },
            GuideError::PhaseDecreasing { index: 3 },
            GuideError::ZeroLength,
            GuideError::NotSpd { index: 3 },
            GuideError::Unrepresentable { index: 3 },
        ];
        // Exhaustive: a new variant does not compile until it is listed above.
        for e in &all {
            match e {
                GuideError::TooFewSamples
                | GuideError::TooLarge
                | GuideError::NonFinite { .. }
                | GuideError::PhaseOutOfRange { .. }
                | GuideError::PhaseDecreasing { .. }
                | GuideError::ZeroLength
                | GuideError::NotSpd { .. }
                | GuideError::Unrepresentable { .. } => {}
            }
        }
        let dyns = all.each_ref().map(|e| e as &dyn core::error::Error);
        crate::testing::assert_distinct_messages(&dyns);
        for e in &all {
            if let GuideError::NonFinite { .. }
            | GuideError::PhaseOutOfRange { .. }
            | GuideError::PhaseDecreasing { .. }
            | GuideError::NotSpd { .. } = e
            {
                let m = crate::testing::message(e);
                assert!(m.contains("sample 3"), "{m}");
            }
        }
    }

    fn rail(n: usize, y: f32) -> Vec<GuideSample, 80> {
        (0..n)
            .map(|i| {
                let s = i as f32 / (n - 1) as f32;
                GuideSample {
                    s,
                    mean: [0.4 + 0.1 * s, y + 0.01 * s * s, 0.3],
                    dmean: [0.1, 0.02 * s, 0.0],
                    cov_upper: [1e-4, 0.0, 0.0, 2e-4, 0.0, 1e-4 * (1.0 + s)],
                }
            })
            .collect()
    }

    /// `load` (in place, from an iterator) gives bit for bit what `set(from_samples(..))`
    /// gives, keeps a replaced guide's presence like `set`, rejects what `from_samples`
    /// rejects with the same error and then leaves the slot empty.
    #[test]
    fn load_in_place_matches_set() {
        let cfg = Config {
            guide_fade: 0.01,
            ..Config::default()
        };
        let (mut a, mut b) = (GuideLibrary::new(), GuideLibrary::new());
        for (slot, y) in [(0, 0.0f32), (3, 0.004), (7, -0.003)] {
            let r = rail(17, y);
            a.set(slot, GuideTable::from_samples(2, &r).unwrap())
                .unwrap();
            b.load(slot, 2, r.iter().copied()).unwrap();
        }
        let x = Vector3::new(0.43, 0.001, 0.301);
        let v = Vector3::new(0.05, 0.0, 0.0);
        for k in 0..30 {
            if k == 10 {
                // A replacement keeps the presence.
                let r = rail(9, 0.002);
                a.set(3, GuideTable::from_samples(3, &r).unwrap()).unwrap();
                b.load(3, 3, r.iter().copied()).unwrap();
            }
            a.advance_fades(1e-3, true, &cfg);
            b.advance_fades(1e-3, true, &cfg);
            let (fa, fb) = (
                a.force(&x, &v, 1e-3, true, &cfg),
                b.force(&x, &v, 1e-3, true, &cfg),
            );
            assert_eq!(fa, fb);
            let bits = |o: &GuideOutput| o.force.map(f32::to_bits);
            assert_eq!(bits(&fa), bits(&fb));
        }
        assert_eq!(b.table(3).map(GuideTable::version), Some(3));
        for bad in [
            {
                let mut r = rail(2, 0.0);
                r.truncate(1);
                r
            },
            {
                let mut r = rail(5, 0.0);
                r[2].mean[1] = f32::NAN;
                r
            },
            {
                let mut r = rail(5, 0.0);
                r[3].cov_upper[0] = -1.0;
                r
            },
            rail(GUIDE_CAPACITY + 1, 0.0),
        ] {
            let want = GuideTable::from_samples(1, &bad).unwrap_err();
            assert_eq!(
                b.load(0, 1, bad.iter().copied()),
                Err(GuideLoadError::Table(want))
            );
            assert!(b.table(0).is_none());
        }
        assert_eq!(
            b.load(MAX_GUIDES, 1, rail(3, 0.0)),
            Err(GuideLoadError::Index(BadGuideIndex(MAX_GUIDES)))
        );
        b.clear();
        assert_eq!(b.loaded_mask(), 0);
        assert_eq!(b.gain(), 0.0);
    }

    #[test]
    fn bad_guide_index_names_the_index() {
        crate::testing::assert_distinct_messages(&[&BadGuideIndex(9), &BadGuideIndex(12)]);
        let m = crate::testing::message(&BadGuideIndex(9));
        assert!(m.contains("slot 9"), "{m}");
    }
}
