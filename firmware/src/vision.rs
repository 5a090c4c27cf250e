//! The probabilistic visual-servoing fixture (seed 000 §IV).
//!
//! - [`ExpertSet`] holds the connector Gaussians received from the camera computer, in fixed
//!   capacity ([`MAX_EXPERTS`]), each stamped with the controller time it arrived.
//! - [`moe`] computes the gates `h_m` (eq. (8)) with the x/y dead zone (eq. (17)), adds the
//!   initialisation expert (eq. (18)), normalises, and moment-matches the mixture (eq. (7),
//!   (9)–(10)) into one attractor `μ_VS` with covariance `Σ_VS`.
//! - [`stiffness`] turns `P_VS = Σ_VS⁻¹` into the element-wise stiffness of eq. (11) and zeroes
//!   the insertion axis (§VI-A-a).
//!
//! Stale experts fade instead of vanishing: past `expert_max_age` an expert's covariance is
//! inflated by `e^{Δt/τ}` and its gate shrunk by `e^{−Δt/τ}`, so its precision — and with
//! eq. (11) its stiffness — goes smoothly to zero before it is dropped.

use heapless::Vec;
use nalgebra::{Matrix6, Vector6};
use shared::gaussian::estimate::{self, FrechetOptions};
use shared::wire::cov::unpack6;
use shared::{Gaussian, Pose, Tangent};

use crate::config::Config;

/// Capacity of the expert set (connector detections tracked at once).
pub const MAX_EXPERTS: usize = 32;

/// Mixture slots: every connector expert plus the initialisation expert.
pub const MAX_COMPONENTS: usize = MAX_EXPERTS + 1;

/// An expert is dropped once it has faded for this many time constants (`e^{−10}` ≈ 4.5e-5).
const DROP_AFTER_TAUS: f32 = 10.0;

/// One connector detection: a Gaussian on R³×S³ over the target end-effector pose.
#[derive(Debug, Clone, Copy)]
pub struct Expert {
    /// Track id assigned by the camera computer.
    pub id: u16,
    /// Controller time (µs) at which this estimate arrived.
    pub received_us: u64,
    /// The detection's distribution `N(μ_m, Σ_m)`.
    pub gaussian: Gaussian<f32>,
}

/// Why an expert update was not applied.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum ExpertError {
    /// The mean or covariance was invalid (non-finite, non-unit quaternion, not SPD).
    Invalid(shared::MathError),
    /// [`MAX_EXPERTS`] experts are tracked already; the new id was not added.
    Full,
}

impl core::fmt::Display for ExpertError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            // The cause is part of the message (not `source`): a target logs one line.
            ExpertError::Invalid(e) => write!(f, "vision expert has an invalid estimate: {e}"),
            ExpertError::Full => write!(
                f,
                "vision expert not added: {MAX_EXPERTS} experts are tracked already"
            ),
        }
    }
}

impl core::error::Error for ExpertError {}

/// The tracked connector experts, in fixed capacity.
///
/// The slots are written in place: a camera frame re-validates and factorises every
/// expert it carries, and on the Cortex-M4F moving a new 328-byte [`Expert`] through
/// `Result` and into a `Vec` cost about as much as the factorisation itself (`memcpy`
/// calls). A slot is created (pushed) the first time the set grows that far and reused from
/// then on, so an empty set is built without writing its storage (a target's node is a
/// static built in place). The order of the experts is that of a `heapless::Vec` with
/// `push`, `swap_remove` and `retain`, so the moment matching sums in the same order.
#[derive(Debug, Clone)]
pub struct ExpertSet {
    /// `slots[..len]` are the experts; the rest are spare storage from earlier experts.
    slots: Vec<Expert, MAX_EXPERTS>,
    len: usize,
}

impl Default for ExpertSet {
    fn default() -> Self {
        Self::new()
    }
}

impl ExpertSet {
    /// An empty set.
    #[inline(always)]
    pub fn new() -> Self {
        Self {
            slots: Vec::new(),
            len: 0,
        }
    }

    /// The number of experts, bounded for the optimiser (`len` never exceeds the capacity:
    /// the bound lets it drop the index checks, and with them the panic paths).
    #[inline]
    fn n(&self) -> usize {
        self.len.min(self.slots.len())
    }

    /// The experts currently held.
    pub fn as_slice(&self) -> &[Expert] {
        self.slots.get(..self.n()).unwrap_or(&[])
    }

    /// Number of experts held.
    pub fn len(&self) -> usize {
        self.n()
    }

    /// True when no expert is held.
    pub fn is_empty(&self) -> bool {
        self.n() == 0
    }

    /// Inserts or replaces the expert `id` with a validated Gaussian built from the wire
    /// layout (`mean = [x, y, z, qw, qx, qy, qz]`, row-major upper triangle of Σ).
    ///
    /// # Errors
    /// [`ExpertError::Invalid`] for a bad mean or covariance (the old estimate, if any, is
    /// kept and keeps ageing), [`ExpertError::Full`] when a new id does not fit.
    pub fn upsert(
        &mut self,
        id: u16,
        now_us: u64,
        mean: &[f32; 7],
        cov_upper: &[f32; 21],
    ) -> Result<(), ExpertError> {
        let pose = Pose::from_array(*mean).map_err(ExpertError::Invalid)?;
        let cov = unpack6(cov_upper);
        let n = self.n();
        // A tracked id (the camera re-sends them every frame), else the first spare slot;
        // `Gaussian::set` leaves the slot unchanged on an error.
        let (slot, new) = match self.as_slice().iter().position(|x| x.id == id) {
            Some(i) => (self.slots.get_mut(i), false),
            None => (self.slots.get_mut(n), true),
        };
        let Some(slot) = slot else {
            return self.grow(id, now_us, pose, &cov);
        };
        slot.gaussian
            .set(pose, &cov)
            .map_err(ExpertError::Invalid)?;
        slot.id = id;
        slot.received_us = now_us;
        if new {
            self.len = n + 1;
        }
        Ok(())
    }

    /// [`ExpertSet::upsert`] of a new expert when no spare slot exists: a new slot if the
    /// capacity allows (an invalid update is still reported as invalid). Out of line and
    /// cold: it runs once per slot in the controller's life, and kept inline its by-value
    /// `Gaussian` costs every camera frame's upserts.
    #[cold]
    #[inline(never)]
    fn grow(
        &mut self,
        id: u16,
        now_us: u64,
        pose: Pose<f32>,
        cov: &Matrix6<f32>,
    ) -> Result<(), ExpertError> {
        let gaussian = Gaussian::new(pose, *cov).map_err(ExpertError::Invalid)?;
        self.slots
            .push(Expert {
                id,
                received_us: now_us,
                gaussian,
            })
            .map_err(|_| ExpertError::Full)?;
        self.len = self.slots.len();
        Ok(())
    }

    /// Removes the expert `id` (a track the camera computer dropped). Returns whether it
    /// existed. The last expert takes its place (`swap_remove`).
    pub fn remove(&mut self, id: u16) -> bool {
        let n = self.n();
        match self.as_slice().iter().position(|x| x.id == id) {
            Some(i) => {
                // `get`s, not indexing: no bounds-check panic path in the tick.
                if let Some(&last) = self.slots.get(n.wrapping_sub(1))
                    && let Some(slot) = self.slots.get_mut(i)
                {
                    *slot = last;
                }
                self.len = n - 1;
                true
            }
            None => false,
        }
    }

    /// Removes every expert.
    pub fn clear(&mut self) {
        self.len = 0;
    }

    /// Drops experts that have faded out completely (see the module docs), keeping the
    /// order of the rest (`retain`).
    pub fn prune(&mut self, now_us: u64, cfg: &Config) {
        let limit = cfg.expert_max_age + DROP_AFTER_TAUS * cfg.expert_fade_tau;
        let n = self.n();
        let mut kept = 0;
        for i in 0..n {
            let young = self
                .slots
                .get(i)
                .is_some_and(|e| age_s(now_us, e.received_us) <= limit);
            if young {
                if kept != i
                    && let Some(&e) = self.slots.get(i)
                    && let Some(slot) = self.slots.get_mut(kept)
                {
                    *slot = e;
                }
                kept += 1;
            }
        }
        self.len = kept;
    }
}

/// Seconds between two controller times (0 if `then` is in the future).
#[inline]
fn age_s(now_us: u64, then_us: u64) -> f32 {
    now_us.saturating_sub(then_us) as f32 * 1e-6
}

/// The fade factor of an expert of age `age` (s): 1 while fresh, `e^{−(age − max_age)/τ}` after.
#[inline]
pub fn fade(age: f32, cfg: &Config) -> f32 {
    if age <= cfg.expert_max_age {
        1.0
    } else {
        libm::expf(-(age - cfg.expert_max_age) / cfg.expert_fade_tau)
    }
}

/// The dead zone of eq. (17): shortens the vector `(x, y)` by `min(|(x, y)|, l_dead)`.
#[inline]
pub fn dead_zone_xy(v: &mut Tangent<f32>, l_dead: f32) {
    let tot = shared::fastmath::sqrtf(v.x * v.x + v.y * v.y);
    if tot > 0.0 {
        let crop = if tot < l_dead { tot } else { l_dead };
        let k = 1.0 - crop / tot;
        v.x *= k;
        v.y *= k;
    }
}

/// The gate of eq. (8): `exp(−½ lᵀ L l) + γ` with `L = diag(l_xyz², l_xyz², l_xyz², l_w², l_w², l_w²)⁻¹`,
/// on the dead-zoned `l = log_xee(μ_m)` (eq. (17)).
pub fn gate(x_ee: &Pose<f32>, mu: &Pose<f32>, cfg: &Config) -> f32 {
    let mut l = x_ee.log(mu);
    dead_zone_xy(&mut l, cfg.l_dead);
    let (ip, iw) = (1.0 / (cfg.l_xyz * cfg.l_xyz), 1.0 / (cfg.l_w * cfg.l_w));
    let [x, y, z, rx, ry, rz]: [f32; 6] = l.into();
    let q = ip * (x * x + y * y + z * z) + iw * (rx * rx + ry * ry + rz * rz);
    libm::expf(-0.5 * q) + cfg.gamma
}

/// The activation of the initialisation expert, eq. (18), with its own dead zone on the whole
/// position difference (§VI-A-c): `1 − exp(−½ λ max(|p_ee − p_targ| − l_dead_init, 0)²)`.
pub fn init_gate(x_ee: &Pose<f32>, x_targ: &Pose<f32>, cfg: &Config) -> f32 {
    let d = shared::fastmath::sqrtf((x_ee.position - x_targ.position).norm_squared());
    let r = if d > cfg.l_dead_init {
        d - cfg.l_dead_init
    } else {
        0.0
    };
    1.0 - libm::expf(-0.5 * cfg.lambda * r * r)
}

/// The outcome of the visual-servoing MoE for one tick.
#[derive(Debug, Clone)]
pub struct MoeResult {
    /// The moment-matched distribution `N(μ_VS, Σ_VS)` (eq. (9)–(10)).
    pub gaussian: Gaussian<f32>,
    /// Normalised gates `ĥ_m`, in the order of [`ExpertSet::as_slice`], initialisation expert last.
    pub weights: Vec<f32, MAX_COMPONENTS>,
}

/// The visual-servoing MoE (eq. (7)–(10), (17), (18)): `None` when no expert has any weight
/// (no detections and the end effector inside the initialisation dead zone) or the
/// matching fails numerically — the fixture is then inactive for this tick.
pub fn moe(
    x_ee: &Pose<f32>,
    experts: &ExpertSet,
    x_targ: &Pose<f32>,
    now_us: u64,
    cfg: &Config,
) -> Option<MoeResult> {
    let mut comps: Vec<(Pose<f32>, Matrix6<f32>), MAX_COMPONENTS> = Vec::new();
    let mut weights: Vec<f32, MAX_COMPONENTS> = Vec::new();
    for e in experts.as_slice() {
        let f = fade(age_s(now_us, e.received_us), cfg);
        let mu = e.gaussian.mean();
        let h = if f > 0.0 {
            gate(x_ee, mu, cfg) * f
        } else {
            0.0
        };
        // A fresh expert (f = 1) keeps its covariance: Σ/1 = Σ exactly, 36 divisions saved.
        let c = if f > 0.0 && f != 1.0 {
            e.gaussian.cov() / f
        } else {
            *e.gaussian.cov()
        };
        // Capacity: MAX_COMPONENTS = MAX_EXPERTS + 1, so these pushes cannot fail.
        let _ = comps.push((*mu, c));
        let _ = weights.push(if h.is_finite() { h } else { 0.0 });
    }
    let (vp, vr) = (cfg.init_var_pos, cfg.init_var_rot);
    let init_cov = Matrix6::from_diagonal(&Vector6::new(vp, vp, vp, vr, vr, vr));
    let _ = comps.push((*x_ee, init_cov));
    let _ = weights.push(init_gate(x_ee, x_targ, cfg));

    let sum: f32 = weights.iter().sum();
    if !(sum > 0.0 && sum.is_finite()) {
        return None;
    }
    let gaussian = estimate::moment_match(&weights, &comps, FrechetOptions::default()).ok()?;
    for w in weights.iter_mut() {
        *w /= sum;
    }
    Some(MoeResult { gaussian, weights })
}

/// The variable stiffness of eq. (11): `K_VS,ij = K_ij · clamp(η (P_ij − κ), 0, 1)` with
/// `P = Σ_VS⁻¹` and a diagonal base stiffness `K = diag(k_vs)`; row 3 (the z / insertion axis)
/// set to zero when `free_insertion_axis` (§VI-A-a).
pub fn stiffness(precision: &Matrix6<f32>, cfg: &Config) -> Matrix6<f32> {
    let mut diag = Vector6::zeros();
    for ((d, &p), &k) in diag
        .iter_mut()
        .zip(precision.diagonal().iter())
        .zip(&cfg.k_vs)
    {
        let s = cfg.eta * (p - cfg.kappa);
        let s = if s.is_nan() { 0.0 } else { s.clamp(0.0, 1.0) };
        *d = k * s;
    }
    let mut k = Matrix6::from_diagonal(&diag);
    if cfg.free_insertion_axis {
        k.row_mut(2).fill(0.0);
    }
    k
}

/// The visual-servoing fixture wrench `K_VS log_xee(μ_VS)` (eq. (3)) and the stiffness used.
pub fn wrench(x_ee: &Pose<f32>, m: &MoeResult, cfg: &Config) -> (Vector6<f32>, Matrix6<f32>) {
    let k = stiffness(&m.gaussian.precision(), cfg);
    (k * x_ee.log(m.gaussian.mean()), k)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn expert_errors_have_distinct_messages() {
        let all = [
            ExpertError::Invalid(shared::MathError::NonUnitQuaternion),
            ExpertError::Full,
        ];
        // Exhaustive: a new variant does not compile until it is listed above.
        for e in &all {
            match e {
                ExpertError::Invalid(_) | ExpertError::Full => {}
            }
        }
        let dyns = all.each_ref().map(|e| e as &dyn core::error::Error);
        crate::testing::assert_distinct_messages(&dyns);
        let m = crate::testing::message(&all[0]);
        assert!(m.contains("quaternion"), "{m}");
    }
}
