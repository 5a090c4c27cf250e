//! Output guards applied inside every tick: non-finite guards, wrench and torque saturation,
//! and the torque-rate limit. Each returns whether it had to act, so the status word can say so.

use nalgebra::Vector6;

/// Replaces a vector with zeros if any entry is NaN/∞. Returns true if it did.
#[inline]
pub fn zero_if_nonfinite<const N: usize>(v: &mut nalgebra::SVector<f32, N>) -> bool {
    if v.iter().all(|x| x.is_finite()) {
        false
    } else {
        v.fill(0.0);
        true
    }
}

/// Scales the force part and the moment part of a wrench `[f; m]` down to the given norms
/// (direction kept). Returns true if it scaled.
pub fn saturate_wrench(w: &mut Vector6<f32>, max_force: f32, max_moment: f32) -> bool {
    let [kf, km] = saturate_wrench_factors(w, max_force, max_moment);
    kf < 1.0 || km < 1.0
}

/// [`saturate_wrench`], returning the factors applied to the force and the moment part (1
/// where a part was within its limit).
pub fn saturate_wrench_factors(w: &mut Vector6<f32>, max_force: f32, max_moment: f32) -> [f32; 2] {
    let mut factors = [1.0; 2];
    // The contiguous 6-vector as its two 3-vectors: the force part and the moment part.
    let (parts, _) = w.as_mut_slice().as_chunks_mut::<3>();
    for ((part, factor), max) in parts
        .iter_mut()
        .zip(factors.iter_mut())
        .zip([max_force, max_moment])
    {
        let [a, b, c] = *part;
        let n2 = a * a + b * b + c * c;
        // The square root only when the part is over its limit: the common case costs a
        // comparison (a NaN part compares false either way, as before).
        if n2 > max * max {
            let k = max / shared::fastmath::sqrtf(n2);
            for x in part.iter_mut() {
                *x *= k;
            }
            *factor = k;
        }
    }
    factors
}

/// Moves the force part and the moment part of `w` from `prev` towards their values in `w`
/// by at most `max_force` and `max_moment` (norms of the change, direction kept). Returns
/// true if it limited either.
pub fn slew_wrench(
    w: &mut Vector6<f32>,
    prev: &Vector6<f32>,
    max_force: f32,
    max_moment: f32,
) -> bool {
    let mut d = *w - *prev;
    if saturate_wrench(&mut d, max_force, max_moment) {
        *w = *prev + d;
        true
    } else {
        false
    }
}

/// `x` limited to `[lo, hi]` without a panic path: `f32::clamp` asserts `lo <= hi` (and
/// neither NaN), which the optimiser cannot prove for run-time bounds, and that assertion is a
/// panic reachable from the tick (the `vf-nopanic` link check finds it). Same results as
/// `f32::clamp` whenever that does not panic; a NaN `x` stays NaN, and for `lo > hi` the
/// result is `lo` when `x < lo`, else at most `hi`.
#[inline]
pub fn clampf(x: f32, lo: f32, hi: f32) -> f32 {
    if x < lo {
        lo
    } else if x > hi {
        hi
    } else {
        x
    }
}

/// Clamps each torque to `±limit[i]`. Returns true if any was clamped.
pub fn clamp_torques(tau: &mut [f32; 7], limit: &[f32; 7]) -> bool {
    let mut hit = false;
    for (t, &l) in tau.iter_mut().zip(limit) {
        if *t > l {
            *t = l;
            hit = true;
        } else if *t < -l {
            *t = -l;
            hit = true;
        }
    }
    hit
}

/// Moves `tau` towards `target` by at most `max_step` per joint from `prev`. Returns true if
/// any joint was limited.
pub fn rate_limit(target: &[f32; 7], prev: &[f32; 7], max_step: f32, out: &mut [f32; 7]) -> bool {
    let mut hit = false;
    for ((o, &t), &p) in out.iter_mut().zip(target).zip(prev) {
        let d = t - p;
        *o = if d > max_step {
            hit = true;
            p + max_step
        } else if d < -max_step {
            hit = true;
            p - max_step
        } else {
            t
        };
    }
    hit
}
