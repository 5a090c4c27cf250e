//! Optics and sensor of the renderer: Gaussian blur, read + shot noise, 8-bit quantisation.
//!
//! Each step gives the same bits as the first renderer's (`imageproc::filter::
//! gaussian_blur_f32` and a per-pixel `GrayImage::from_fn`; tests below), written so that it
//! vectorises and runs on rayon: imageproc's generic filter cost as much as the whole image
//! after the ray caster's speed-up. Bit-identical means the same float operations in the
//! same order for every output value, only the loop structure differs.

use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;

/// imageproc 0.27's `gaussian_kernel_f32`: radius ⌈2σ⌉, normalised to sum 1. `None` when
/// the kernel length does not fit in memory (σ not finite or absurd).
fn gaussian_kernel(sigma: f32) -> Option<Vec<f32>> {
    if !sigma.is_finite() {
        return None;
    }
    let radius = (2.0 * sigma).ceil() as usize;
    let len = radius.checked_mul(2)?.checked_add(1)?;
    let pdf = |x: f32| {
        (sigma * (2.0 * core::f32::consts::PI).sqrt()).recip()
            * (-x.powi(2) / (2.0 * sigma.powi(2))).exp()
    };
    let mut k = vec![0.0f32; len];
    for i in 0..=radius {
        let v = pdf(i as f32);
        k[radius + i] = v;
        k[radius - i] = v;
    }
    let sum: f32 = k.iter().sum();
    k.iter_mut().for_each(|x| *x /= sum);
    Some(k)
}

/// `out[x] = Σ_t src(t)[x]·k[t]`, accumulated from 0 in tap order (imageproc's `acc + p·k`),
/// where `src(t)` is the input row of tap `t` (at least `out.len()` values). Kernels of up
/// to 13 taps are unrolled (σ ≤ 3): then the loop over `x` vectorises.
fn filter_row<'a>(out: &mut [f32], k: &[f32], src: impl Fn(usize) -> &'a [f32]) {
    match k.len() {
        3 => unrolled::<3>(out, k, src),
        5 => unrolled::<5>(out, k, src),
        7 => unrolled::<7>(out, k, src),
        9 => unrolled::<9>(out, k, src),
        11 => unrolled::<11>(out, k, src),
        13 => unrolled::<13>(out, k, src),
        _ => {
            let w = out.len();
            for (t, &kt) in k.iter().enumerate() {
                let s = &src(t)[..w];
                for (o, &p) in out.iter_mut().zip(s) {
                    *o = if t == 0 { 0.0 } else { *o } + p * kt;
                }
            }
        }
    }
}

/// [`filter_row`] for a kernel of `K` taps (`k.len() == K`).
#[inline]
fn unrolled<'a, const K: usize>(out: &mut [f32], k: &[f32], src: impl Fn(usize) -> &'a [f32]) {
    let w = out.len();
    let k: [f32; K] = core::array::from_fn(|t| k[t]);
    let rows: [&[f32]; K] = core::array::from_fn(|t| &src(t)[..w]);
    for (x, o) in out.iter_mut().enumerate() {
        let mut acc = 0.0f32;
        for t in 0..K {
            acc += rows[t][x] * k[t];
        }
        *o = acc;
    }
}

/// The Gaussian blur of `imageproc::filter::gaussian_blur_f32(img, sigma)`, bit for bit:
/// a horizontal pass, then a vertical one, f32 throughout, edges replicated. Split into the
/// two passes so that the renderer can run each right where its input is made (the
/// horizontal one on a freshly cast row, the vertical one before the noise).
pub(super) struct Blur {
    k: Vec<f32>,
}

impl Blur {
    /// `None` for σ ≤ 0 or not usable (imageproc panics there; the renderer then does not
    /// blur).
    pub(super) fn new(sigma: f32) -> Option<Self> {
        if !(sigma > 0.0) {
            return None;
        }
        gaussian_kernel(sigma).map(|k| Self { k })
    }

    /// The horizontal pass on one row, in place (`pad` is scratch).
    pub(super) fn horizontal(&self, row: &mut [f32], pad: &mut Vec<f32>) {
        let (w, r) = (row.len(), self.k.len() / 2);
        let (Some(&first), Some(&last)) = (row.first(), row.last()) else {
            return;
        };
        pad.clear();
        pad.resize(r, first);
        pad.extend_from_slice(row);
        pad.resize(w + 2 * r, last);
        filter_row(row, &self.k, |t| &pad[t..t + w]);
    }

    /// Row `y` of the vertical pass over the `w`-wide image `src` (tap `t` reads row
    /// `clamp(y + t − r)`).
    pub(super) fn vertical(&self, src: &[f32], w: usize, y: usize, out: &mut [f32]) {
        let h = src.len() / w.max(1);
        let r = self.k.len() / 2;
        filter_row(out, &self.k, |t| {
            let row = (y + t).saturating_sub(r).min(h.saturating_sub(1));
            &src[row * w..(row + 1) * w]
        });
    }
}

/// One standard normal per pixel, in row-major order: the first renderer's draws, so the
/// caller's rng ends in the same state. Independent of the image, hence drawn while the
/// pool ray-casts.
pub(super) fn draw_normals<R: Rng>(rng: &mut R, n: usize) -> Vec<f64> {
    (0..n)
        .map(|_| Distribution::<f64>::sample(&StandardNormal, rng))
        .collect()
}

/// `y.round().clamp(0.0, 255.0) as u8` without the libm calls (`round` is one on baseline
/// x86-64). Exact: for 0.5 ≤ y < 254.5, `y + 0.5` is either exact or rounds up to the next
/// power of two, which is `round(y)` there too, and the cast truncates; from 254.5 on the
/// cast saturates at 255; below 0.5 (NaN too) `round` gives at most 0.
#[inline]
fn quantise(y: f64) -> u8 {
    let q = (y + 0.5) as u8;
    if y < 0.5 { 0 } else { q }
}

/// The sensor on `h` rows of the `w`-wide radiance image (DN, horizontally blurred when
/// `blur` is given: the vertical pass is done here): read noise plus signal-dependent shot
/// noise, `s + √(read² + shot·max(s, 0))·n` with the pixel's normal `n`, quantised to 8 bits.
pub(super) fn develop(
    radiance: &[f32],
    normals: &[f64],
    w: usize,
    blur: Option<&Blur>,
    read_noise_dn: f64,
    shot: f64,
) -> Vec<u8> {
    const ROWS: usize = 8;
    let read2 = read_noise_dn.powi(2);
    let mut out = vec![0u8; radiance.len()];
    if w == 0 {
        return out;
    }
    out.par_chunks_mut(w * ROWS)
        .zip(normals.par_chunks(w * ROWS))
        .enumerate()
        .for_each_init(
            || vec![0.0f32; w],
            |tmp, (blk, (o, n))| {
                for (jj, (o, n)) in o.chunks_mut(w).zip(n.chunks(w)).enumerate() {
                    let y = blk * ROWS + jj;
                    let r = match blur {
                        Some(b) => {
                            b.vertical(radiance, w, y, tmp);
                            &tmp[..]
                        }
                        None => &radiance[y * w..(y + 1) * w],
                    };
                    expose_row(o, r, n, read2, shot);
                }
            },
        );
    out
}

/// The noise and quantisation of one row (a function of its own: the arguments do not alias,
/// which keeps the loop tight).
#[inline(never)]
fn expose_row(out: &mut [u8], radiance: &[f32], normals: &[f64], read2: f64, shot: f64) {
    for ((o, &r), &n) in out.iter_mut().zip(radiance).zip(normals) {
        let s = r as f64;
        let sigma = (read2 + shot * s.max(0.0)).max(0.0).sqrt();
        *o = quantise(s + sigma * n);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::{ImageBuffer, Luma};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn blur_is_bit_identical_to_imageproc() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        // Sizes below, at and above the kernel length (imageproc's three code paths), odd
        // ones too.
        for (w, h) in [(1, 1), (2, 3), (5, 4), (7, 9), (13, 6), (37, 21), (640, 12)] {
            for sigma in [0.3f32, 0.5, 1.0, 1.7, 2.5, 3.0, 3.2, 4.0] {
                let data: Vec<f32> = (0..w * h)
                    .map(|_| {
                        // Mixed magnitudes, exact zeros and flat runs as in a render.
                        match rng.gen_range(0..4) {
                            0 => 0.0,
                            1 => 56.7,
                            _ => rng.gen_range(0.0f32..255.0),
                        }
                    })
                    .collect();
                let img =
                    ImageBuffer::<Luma<f32>, Vec<f32>>::from_raw(w as u32, h as u32, data.clone())
                        .unwrap();
                let want = imageproc::filter::gaussian_blur_f32(&img, sigma).into_raw();
                let b = Blur::new(sigma).unwrap();
                let mut rows = data;
                let mut pad = Vec::new();
                rows.chunks_mut(w).for_each(|r| b.horizontal(r, &mut pad));
                let mut got = vec![0.0f32; w * h];
                for (y, o) in got.chunks_mut(w).enumerate() {
                    b.vertical(&rows, w, y, o);
                }
                let same = want
                    .iter()
                    .zip(&got)
                    .all(|(a, b)| a.to_bits() == b.to_bits());
                assert!(same && want.len() == got.len(), "{w}x{h} sigma {sigma}");
            }
        }
    }

    #[test]
    fn quantise_equals_round_clamp_cast() {
        let old = |y: f64| y.round().clamp(0.0, 255.0) as u8;
        let mut ys = vec![
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            0.0,
            -0.0,
            f64::MIN_POSITIVE,
            -f64::MIN_POSITIVE,
            1e300,
            -1e300,
        ];
        for k in -3..=260 {
            let half = k as f64 + 0.5;
            let mut up = half;
            let mut down = half;
            for _ in 0..4 {
                ys.extend([up, down, k as f64]);
                up = up.next_up();
                down = down.next_down();
            }
        }
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        ys.extend((0..200_000).map(|_| rng.gen_range(-20.0..280.0)));
        for y in ys {
            assert_eq!(quantise(y), old(y), "y = {y:e}");
        }
    }
}
