//! Ray casting that shades only the rays near a discontinuity of the image.
//!
//! [`Scene::shade`] is piecewise constant over the image: flat albedos, one irradiance per
//! surface (vignetting comes after). Its value can only change across the projection of a
//! finite set of 3D segments ([`Scene::edges`]) or across the horizon. Pinhole projection
//! without distortion maps a segment to a segment, so per frame the caster
//!
//! 1. projects every segment (clipped to the part in front of the camera and inside a widened
//!    frustum) and marks, per row of samples, the samples whose cell (`1/ss` px, widened by
//!    [`MARGIN_PX`]) it touches;
//! 2. shades every marked sample as before;
//! 3. gives each run of unmarked samples in a sample row one value: that of an overlapping run
//!    of the row above (their cells join into one segment-free region, so the value is the
//!    same), else one shaded ray, checked against a second ray at the run's other end.
//!
//! The accumulation per pixel is unchanged (`acc += value`, samples in the same order), so
//! the image is bit-identical to shading every sample. A fast-path sample is at least
//! `1/(2·ss) + MARGIN_PX` px (L∞) from every projected edge, against a rounding error of
//! ~1e-12 px in the projection and in `shade`'s own tests.

use nalgebra::{Vector2, Vector3};

use super::Scene;
use crate::perception::camera::{CameraPose, Intrinsics};

/// Widening of a sample's cell beyond half the sample spacing (px).
pub(super) const MARGIN_PX: f64 = 0.1;
/// Extra widening of the index computations, against their own rounding (px).
const SLACK_PX: f64 = 1e-6;
/// Pixel rows per parallel task: a task links runs between its own rows only.
pub(super) const BLOCK_ROWS: usize = 16;
/// Depth of the near clipping plane (m); the fast path needs every edge farther than
/// [`MIN_CLEARANCE_M`], so that nothing visible lies in front of it.
const NEAR_M: f64 = 1e-9;
/// Minimum height of the camera above the connector tops for the fast path (m).
const MIN_CLEARANCE_M: f64 = 1e-4;

/// Runs whose two ends disagreed (a bug in the edge list or the marking): tests assert none.
#[cfg(test)]
pub(super) static MISSED_EDGES: std::sync::atomic::AtomicUsize =
    std::sync::atomic::AtomicUsize::new(0);

/// Sample `s` (of `ss`) in pixel `i` along one image axis: the first renderer's formula, so
/// every ray is bit-identical.
#[inline]
pub(super) fn sample_pos(i: usize, s: usize, inv: f64) -> f64 {
    i as f64 - 0.5 + (s as f64 + 0.5) * inv
}

/// The marked samples of one frame: per sample row, intervals of sample columns (inclusive,
/// sorted by start, possibly overlapping).
pub(super) struct Marks {
    ss: usize,
    /// Sample columns (`width·ss`).
    cols: usize,
    /// Start of each sample row's intervals in `iv` (`rows + 1` entries).
    start: Vec<usize>,
    iv: Vec<(u32, u32)>,
}

/// The camera's view volume, widened by a pixel: where a projected edge can matter.
struct Frustum {
    x: [f64; 2],
    y: [f64; 2],
}

impl Frustum {
    /// Clips the camera-frame segment `a → b` to `z ≥ NEAR_M` and the frustum, and projects
    /// it to pixels.
    fn project(
        &self,
        k: &Intrinsics,
        a: &Vector3<f64>,
        b: &Vector3<f64>,
    ) -> Option<[Vector2<f64>; 2]> {
        // Half-spaces f(p) ≥ 0, linear in p.
        let f = |p: &Vector3<f64>| {
            [
                p.z - NEAR_M,
                p.x - self.x[0] * p.z,
                self.x[1] * p.z - p.x,
                p.y - self.y[0] * p.z,
                self.y[1] * p.z - p.y,
            ]
        };
        let (fa, fb) = (f(a), f(b));
        let (mut s0, mut s1) = (0.0f64, 1.0f64);
        for (fa, fb) in fa.into_iter().zip(fb) {
            if fa < 0.0 && fb < 0.0 {
                return None;
            }
            if fa < 0.0 {
                s0 = s0.max(fa / (fa - fb));
            } else if fb < 0.0 {
                s1 = s1.min(fa / (fa - fb));
            }
        }
        if s0 > s1 {
            return None;
        }
        let px = |s: f64| {
            let p = a + (b - a) * s;
            (p.z > 0.0).then(|| Vector2::new(k.fx * p.x / p.z + k.cx, k.fy * p.y / p.z + k.cy))
        };
        Some([px(s0)?, px(s1)?])
    }
}

impl Marks {
    /// Marks the samples near every edge of `scene` and near the horizon; `None` when the
    /// fast path does not apply (camera at or below the connector tops, a non-finite pose,
    /// a field of view close to 180°, `ss > 8`): then every sample is shaded.
    pub(super) fn new(scene: &Scene, k: &Intrinsics, cp: &CameraPose, ss: usize) -> Option<Self> {
        let (w, h) = (k.width as usize, k.height as usize);
        let finite = cp
            .position
            .iter()
            .chain(cp.rotation.iter())
            .all(|v| v.is_finite());
        // More than 8×8 samples per pixel: the per-row sample planes (ss²·width values)
        // would outgrow the cost they save.
        if !finite || !(cp.position.z - scene.z_top > MIN_CLEARANCE_M) || w == 0 || h == 0 || ss > 8
        {
            return None;
        }
        let fr = Frustum {
            x: [(-1.5 - k.cx) / k.fx, (w as f64 + 0.5 - k.cx) / k.fx],
            y: [(-1.5 - k.cy) / k.fy, (h as f64 + 0.5 - k.cy) / k.fy],
        };
        // Anything in the frustum nearer than NEAR_M lies within NEAR_M·spread of the camera,
        // and every edge is at least MIN_CLEARANCE_M away.
        let xm = fr.x[0].abs().max(fr.x[1].abs());
        let ym = fr.y[0].abs().max(fr.y[1].abs());
        let spread = (1.0 + xm * xm + ym * ym).sqrt();
        if !(NEAR_M * spread < 1e-2 * MIN_CLEARANCE_M) {
            return None;
        }
        let mut raster = Raster {
            delta: 1.0 / ss as f64,
            cols: w * ss,
            rows: h * ss,
            out: Vec::new(),
        };
        for [a, b] in scene.edges() {
            if let Some([p, q]) = fr.project(k, &cp.to_camera(&a), &cp.to_camera(&b)) {
                raster.segment(p, q);
            }
        }
        if let Some([p, q]) = horizon(k, cp) {
            raster.segment(p, q);
        }
        // Bucket by sample row (counting sort), then sort each row by start.
        let rows = raster.rows;
        let mut start = vec![0usize; rows + 1];
        for &(r, _, _) in &raster.out {
            start[r as usize + 1] += 1;
        }
        for r in 0..rows {
            start[r + 1] += start[r];
        }
        let mut fill = start.clone();
        let mut iv = vec![(0u32, 0u32); raster.out.len()];
        for &(r, a0, a1) in &raster.out {
            iv[fill[r as usize]] = (a0, a1);
            fill[r as usize] += 1;
        }
        for r in 0..rows {
            iv[start[r]..start[r + 1]].sort_unstable();
        }
        Some(Self {
            ss,
            cols: raster.cols,
            start,
            iv,
        })
    }

    /// The sample values of sample row `b` (at image coordinate `v`) into `out`, by phase:
    /// sample `si` of pixel `i` (sample column `a = i·ss + si`) goes to `out[si·w + i]`.
    /// `us` holds the sample columns' u. `prev` holds the previous sample row's runs of
    /// unmarked samples `(first, last, value)` (empty at a block's first row) and is
    /// replaced by this row's.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn sample_row(
        &self,
        scene: &Scene,
        k: &Intrinsics,
        cp: &CameraPose,
        us: &[f64],
        b: usize,
        v: f64,
        prev: &mut Vec<(u32, u32, f64)>,
        cur: &mut Vec<(u32, u32, f64)>,
        out: &mut [f64],
    ) {
        let (ss, w) = (self.ss, self.cols / self.ss);
        let shade = |a: usize| scene.shade(&cp.position, &(cp.rotation * k.ray(us[a], v)));
        let set = |out: &mut [f64], a: usize, val: f64| out[(a % ss) * w + a / ss] = val;
        // Samples r0..=r1 of phase si are pixels ⌈(r0 − si)/ss⌉ ..= ⌊(r1 − si)/ss⌋.
        let fill = |out: &mut [f64], r0: usize, r1: usize, val: f64| {
            for si in 0..ss.min(r1 + 1) {
                let lo = (r0 + ss - 1).saturating_sub(si) / ss;
                let hi = (r1 - si) / ss;
                if lo <= hi {
                    out[si * w + lo..=si * w + hi].fill(val);
                }
            }
        };
        cur.clear();
        let mut p = 0usize; // into prev
        let mut run = |r0: usize, r1: usize, out: &mut [f64], cur: &mut Vec<(u32, u32, f64)>| {
            while p < prev.len() && (prev[p].1 as usize) < r0 {
                p += 1;
            }
            let linked = prev.get(p).filter(|q| q.0 as usize <= r1).map(|q| q.2);
            let value = linked.or_else(|| {
                let v0 = shade(r0);
                (r1 == r0 || shade(r1).to_bits() == v0.to_bits()).then_some(v0)
            });
            match value {
                Some(val) => {
                    fill(out, r0, r1, val);
                    cur.push((r0 as u32, r1 as u32, val));
                }
                // The two ends disagree: an edge was missed. Shade the run sample by sample.
                None => {
                    #[cfg(test)]
                    MISSED_EDGES.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    (r0..=r1).for_each(|a| set(out, a, shade(a)));
                }
            }
        };
        let mut pos = 0usize;
        for &(a0, a1) in &self.iv[self.start[b]..self.start[b + 1]] {
            let (a0, a1) = (a0 as usize, a1 as usize);
            if a1 < pos {
                continue;
            }
            let a0 = a0.max(pos);
            if pos < a0 {
                run(pos, a0 - 1, out, cur);
            }
            for a in a0..=a1 {
                set(out, a, shade(a));
            }
            pos = a1 + 1;
        }
        if pos < self.cols {
            run(pos, self.cols - 1, out, cur);
        }
        std::mem::swap(prev, cur);
    }

    /// Marked samples (for tests and figures).
    #[cfg(test)]
    pub(super) fn marked(&self) -> usize {
        let mut n = 0;
        for b in 0..self.start.len() - 1 {
            let mut pos = 0usize;
            for &(a0, a1) in &self.iv[self.start[b]..self.start[b + 1]] {
                let (a0, a1) = ((a0 as usize).max(pos), a1 as usize + 1);
                if a1 > a0 {
                    n += a1 - a0;
                    pos = a1;
                }
            }
        }
        n
    }
}

/// Where `Scene::shade` switches between looking up (`d.z > −1e-9`) and down, as a segment
/// long enough to cross the image; `None` when that line misses the image.
fn horizon(k: &Intrinsics, cp: &CameraPose) -> Option<[Vector2<f64>; 2]> {
    // d.z = r0·(u − cx)/fx + r1·(v − cy)/fy + r2 = −1e-9 ⇔ a·u + b·v + c = 0.
    let r = cp.rotation;
    let (a, b) = (r[(2, 0)] / k.fx, r[(2, 1)] / k.fy);
    let c = r[(2, 2)] - a * k.cx - b * k.cy + 1e-9;
    let n = (a * a + b * b).sqrt();
    let (uc, vc) = (k.width as f64 / 2.0, k.height as f64 / 2.0);
    let diag = (uc * uc + vc * vc).sqrt() + 4.0;
    if !(n > 0.0) {
        return None;
    }
    let dist = (a * uc + b * vc + c) / n;
    if !(dist.abs() <= diag) {
        return None;
    }
    let p0 = Vector2::new(uc - dist * a / n, vc - dist * b / n);
    let dir = Vector2::new(-b / n, a / n) * diag;
    Some([p0 - dir, p0 + dir])
}

/// Marks, per sample row, the sample columns whose widened cell a segment touches.
struct Raster {
    /// Sample spacing (px).
    delta: f64,
    cols: usize,
    rows: usize,
    /// `(sample row, first column, last column)`.
    out: Vec<(u32, u32, u32)>,
}

impl Raster {
    /// Index range of the samples (centres at `(n + ½)·δ − ½`) whose widened cell meets
    /// `[lo, hi]`, clamped to `0..len`.
    fn range(&self, lo: f64, hi: f64, len: usize) -> Option<(usize, usize)> {
        let reach = self.delta / 2.0 + MARGIN_PX + SLACK_PX;
        let first = ((lo - reach + 0.5) / self.delta - 0.5).ceil().max(0.0);
        let last = ((hi + reach + 0.5) / self.delta - 0.5).floor();
        if !(first <= last) || !(last >= 0.0) || !(first < len as f64) {
            return None;
        }
        Some((first as usize, (last as usize).min(len - 1)))
    }

    fn segment(&mut self, p: Vector2<f64>, q: Vector2<f64>) {
        let d = q - p;
        let Some((b0, b1)) = self.range(p.y.min(q.y), p.y.max(q.y), self.rows) else {
            return;
        };
        let reach = self.delta / 2.0 + MARGIN_PX + SLACK_PX;
        for b in b0..=b1 {
            let yc = (b as f64 + 0.5) * self.delta - 0.5;
            // The part of the segment inside this row's band of cells.
            let (s0, s1) = if d.y.abs() < 1e-12 {
                (0.0, 1.0)
            } else {
                let sa = (yc - reach - p.y) / d.y;
                let sb = (yc + reach - p.y) / d.y;
                (sa.min(sb).max(0.0), sa.max(sb).min(1.0))
            };
            if !(s0 <= s1) {
                continue;
            }
            let (x0, x1) = (p.x + s0 * d.x, p.x + s1 * d.x);
            if let Some((a0, a1)) = self.range(x0.min(x1), x0.max(x1), self.cols) {
                self.out.push((b as u32, a0 as u32, a1 as u32));
            }
        }
    }
}
