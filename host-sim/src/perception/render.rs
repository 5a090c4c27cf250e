//! Rendering the in-hand camera image of the CubeSat backplane (seed 000 §IV-A, Fig. 3).
//!
//! The renderer ray-casts the scene of [`crate::scenario::cubesat`] (never a copy of it):
//! the table, the 100 mm board, and the six connector boxes with their top faces, side walls
//! and a dark *polarity mark* near one end of each top face. It produces what makes a single
//! grayscale threshold fail in the paper:
//!
//! - **lighting changes**: a global gain drifting with time (`gain_amplitude`,
//!   `gain_period_s`), per-frame flicker and vignetting;
//! - **connector shadows**: a directional light; board points whose ray to the light passes
//!   through a connector box get ambient light only;
//! - **soft edges**: `supersample²` rays per pixel (area anti-aliasing) followed by a Gaussian
//!   blur of `blur_sigma_px` (optics), so that edges are ramps of intermediate gray values;
//! - **sensor noise**: Gaussian read noise plus signal-dependent shot noise, then 8-bit
//!   quantisation with clipping;
//! - **field of view**: connectors enter and leave the image as the TCP moves; the
//!   [`RenderTruth`] says which are fully visible.
//!
//! The polarity mark is what lets the detector tell a connector from its 180°-rotated
//! neighbour (Fig. 6(d)): a min-area rectangle alone is symmetric under a half turn. The mark
//! sits at `+mark_offset·L` along the connector's own x axis, which is the x axis of its
//! [`crate::scenario::cubesat::Connector::contact`] pose, so a rotated connector shows it at
//! the other end.
//!
//! ## Cost
//!
//! At 30 Hz the camera dominated a simulated trial, so the renderer does only the work whose
//! result it cannot know in advance, and its image stays **bit-identical** to shading every
//! sample (the first renderer, `render_reference` in the tests, compared byte for byte on
//! many poses). Detections, the accuracy tables and every trial outcome are unchanged.
//!
//! - The shade is piecewise constant (flat albedos, one irradiance per surface; vignetting
//!   is applied after), and the camera is a pinhole without distortion, so regions of equal
//!   shade are bounded by the projections of a few hundred 3D segments and the horizon.
//!   [`cast`] shades only the samples near one of them (about 1–2 % at 8–35 cm) and gives
//!   every other run of samples one value; the sums per pixel are formed in the same order
//!   as before. A camera at or below the connector tops falls back to shading every sample.
//! - [`sensor`] re-does imageproc's Gaussian blur and the per-pixel noise loop with the same
//!   float operations in the same order, in loops that vectorise; the normals are drawn in
//!   the same order from the caller's rng, on the calling thread while the pool ray-casts
//!   when there is more than one rayon thread.

mod cast;
mod sensor;

use image::GrayImage;
use nalgebra::{Point3, Vector2, Vector3};
use rand::Rng;
use rand_distr::StandardNormal;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use shared::Pose;

use super::camera::{Camera, CameraPose, Intrinsics};
use crate::scenario::cubesat::{self, BOARD_CENTRE, BOARD_SIZE, CONNECTOR_SIZE, Connector};
use cast::sample_pos;

/// The dark mark on each connector's top face that breaks the rectangle's 180° symmetry.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PolarityMark {
    /// Centre of the mark along the connector's x axis, as a fraction of its length
    /// (0.32: 6.4 mm from the centre of a 20 mm connector). 3 mm × 2 mm, so 2 mm of light
    /// rim stay on each long side: a thinner rim breaks at high thresholds when blurred and
    /// splits the blob.
    pub offset: f64,
    /// Side lengths of the mark (m), along x and y of the connector.
    pub size: [f64; 2],
}

impl Default for PolarityMark {
    fn default() -> Self {
        Self {
            offset: 0.32,
            size: [0.003, 0.002],
        }
    }
}

/// Surface reflectances (0–1) of the scene.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Albedo {
    /// Connector top face (light plastic).
    pub connector: f64,
    /// Polarity mark (black print).
    pub mark: f64,
    /// Connector side walls. Kept dark enough that a lit wall stays below the lowest
    /// default threshold, so the blob is the top face as the detector assumes.
    pub wall: f64,
    /// Board (green solder mask, seen in gray).
    pub board: f64,
    /// Table around the board.
    pub table: f64,
}

impl Default for Albedo {
    fn default() -> Self {
        Self {
            connector: 0.90,
            mark: 0.12,
            wall: 0.38,
            board: 0.28,
            table: 0.12,
        }
    }
}

/// Everything the renderer can vary (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RenderSettings {
    /// Rays per pixel side (anti-aliasing); 2 → 4 rays per pixel.
    pub supersample: u32,
    /// Gray value of a surface of albedo 1 under irradiance 1 at gain 1 (DN).
    pub exposure: f64,
    /// Ambient irradiance (what a shadowed surface receives).
    pub ambient: f64,
    /// Directional light: azimuth in the board plane from world x (deg).
    pub light_azimuth_deg: f64,
    /// Directional light: elevation above the board (deg).
    pub light_elevation_deg: f64,
    /// Reflectances.
    pub albedo: Albedo,
    /// The polarity mark on the connectors.
    pub mark: PolarityMark,
    /// Amplitude of the slow lighting drift: gain = 1 + a·sin(2π t / period).
    pub gain_amplitude: f64,
    /// Period of the lighting drift (s).
    pub gain_period_s: f64,
    /// Standard deviation of the per-frame gain flicker.
    pub flicker_sigma: f64,
    /// Relative darkening at the image corners (vignetting), 0 = none.
    pub vignetting: f64,
    /// Optical blur (Gaussian sigma, px); 0 disables it.
    pub blur_sigma_px: f64,
    /// Read noise (DN, standard deviation).
    pub read_noise_dn: f64,
    /// Shot noise: variance added per DN of signal (DN² per DN).
    pub shot_noise_per_dn: f64,
}

impl Default for RenderSettings {
    /// A workshop lamp at 55° elevation, 15 % slow lighting drift, 1 px blur, 2 DN read noise.
    fn default() -> Self {
        Self {
            supersample: 2,
            exposure: 200.0,
            ambient: 0.35,
            light_azimuth_deg: 30.0,
            light_elevation_deg: 55.0,
            albedo: Albedo::default(),
            mark: PolarityMark::default(),
            gain_amplitude: 0.15,
            gain_period_s: 7.0,
            flicker_sigma: 0.02,
            vignetting: 0.2,
            blur_sigma_px: 1.0,
            read_noise_dn: 2.0,
            shot_noise_per_dn: 0.05,
        }
    }
}

/// Ground truth of one connector in a rendered image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthConnector {
    /// Letter of the connector.
    pub name: char,
    /// The expert mean a perfect detection gives: the connector's `contact()` pose.
    pub contact: Pose<f64>,
    /// The top face's corners in pixels.
    pub corners_px: [Vector2<f64>; 4],
    /// All four corners inside the image (at least one pixel from the border).
    pub fully_visible: bool,
    /// Distance from the optical centre to the top face centre along the optical axis (m).
    pub depth: f64,
}

/// What a render shows, for tests and evaluation.
#[derive(Debug, Clone, PartialEq)]
pub struct RenderTruth {
    /// Every connector in front of the camera, visible or not (see `fully_visible`).
    pub connectors: Vec<TruthConnector>,
    /// The lighting gain used for this frame.
    pub gain: f64,
}

/// One connector's geometry, precomputed for the ray caster.
#[derive(Debug, Clone, Copy)]
struct Box2 {
    c: Vector2<f64>,
    /// Unit x axis of the connector in the board plane (towards the mark).
    ax: Vector2<f64>,
    half: [f64; 2],
    /// World-axis bounding box of the footprint `[x_min, y_min, x_max, y_max]`, widened by
    /// 1 nm against rounding: a conservative reject before the exact tests.
    aabb: [f64; 4],
}

impl Box2 {
    fn from(c: &Connector) -> Self {
        let x = c.contact().orientation * Vector3::x();
        let ax = Vector2::new(x.x, x.y).normalize();
        let half = [CONNECTOR_SIZE[0] / 2.0, CONNECTOR_SIZE[1] / 2.0];
        let ex = ax.x.abs() * half[0] + ax.y.abs() * half[1] + 1e-9;
        let ey = ax.y.abs() * half[0] + ax.x.abs() * half[1] + 1e-9;
        Self {
            c: Vector2::new(c.centre[0], c.centre[1]),
            ax,
            half,
            aabb: [
                c.centre[0] - ex,
                c.centre[1] - ey,
                c.centre[0] + ex,
                c.centre[1] + ey,
            ],
        }
    }

    /// Whether the world segment `a → b` (or the point, `a = b`) can touch the footprint: its
    /// bounding box overlaps the footprint's. `false` means [`Box2::contains`] and
    /// [`Box2::clip`] would both say no; the renderer skips them (the image is bit-identical,
    /// about 4× faster: most rays pass far from most connectors).
    #[inline]
    fn may_touch(&self, a: &Vector2<f64>, b: &Vector2<f64>) -> bool {
        a.x.min(b.x) <= self.aabb[2]
            && a.x.max(b.x) >= self.aabb[0]
            && a.y.min(b.y) <= self.aabb[3]
            && a.y.max(b.y) >= self.aabb[1]
    }

    /// World xy → connector frame.
    #[inline]
    fn local(&self, p: &Vector2<f64>) -> Vector2<f64> {
        let d = p - self.c;
        Vector2::new(
            d.x * self.ax.x + d.y * self.ax.y,
            -d.x * self.ax.y + d.y * self.ax.x,
        )
    }

    #[inline]
    fn contains(&self, l: &Vector2<f64>) -> bool {
        l.x.abs() <= self.half[0] && l.y.abs() <= self.half[1]
    }

    /// Liang–Barsky: the entry parameter `s ∈ [0, 1]` and entry side of the local segment
    /// `a → b` into the footprint, if it crosses it.
    fn clip(&self, a: &Vector2<f64>, b: &Vector2<f64>) -> Option<(f64, usize)> {
        let d = b - a;
        let (mut s0, mut s1, mut side) = (0.0f64, 1.0f64, usize::MAX);
        // sides: 0 = −x, 1 = +x, 2 = −y, 3 = +y
        let tests = [
            (-d.x, a.x + self.half[0], 0),
            (d.x, self.half[0] - a.x, 1),
            (-d.y, a.y + self.half[1], 2),
            (d.y, self.half[1] - a.y, 3),
        ];
        for (p, q, s) in tests {
            if p.abs() < 1e-15 {
                if q < 0.0 {
                    return None;
                }
            } else {
                let r = q / p;
                if p < 0.0 {
                    if r > s0 {
                        s0 = r;
                        side = s;
                    }
                } else if r < s1 {
                    s1 = r;
                }
            }
            if s0 > s1 {
                return None;
            }
        }
        Some((s0, side))
    }

    /// World-frame outward normal (xy) of a side.
    fn normal(&self, side: usize) -> Vector2<f64> {
        let ay = Vector2::new(-self.ax.y, self.ax.x);
        match side {
            0 => -self.ax,
            1 => self.ax,
            2 => -ay,
            _ => ay,
        }
    }
}

/// The lighting gain at time `t_s` (without flicker): the slow drift of [`RenderSettings`].
pub(crate) fn lighting_gain(s: &RenderSettings, t_s: f64) -> f64 {
    let period = if s.gain_period_s > 0.0 {
        s.gain_period_s
    } else {
        1.0
    };
    1.0 + s.gain_amplitude * (core::f64::consts::TAU * t_s / period).sin()
}

/// The scene as the ray caster sees it: connector footprints, the two planes, the light.
struct Scene {
    boxes: Vec<Box2>,
    z_top: f64,
    z_board: f64,
    light: Vector3<f64>,
    diffuse_top: f64,
    ambient: f64,
    albedo: Albedo,
    mark: PolarityMark,
    /// Centre of the mark along the connector's x axis (m).
    mark_c: f64,
    /// Length in the board plane, per unit of `light.xy`, of the ray from a board point to
    /// the top plane towards the light.
    rise: f64,
}

impl Scene {
    fn new(settings: &RenderSettings) -> Self {
        let z_top = BOARD_CENTRE[2] + cubesat::CONNECTOR_HEIGHT;
        let z_board = BOARD_CENTRE[2];
        let el = settings.light_elevation_deg.to_radians();
        let az = settings.light_azimuth_deg.to_radians();
        let light = Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
        Self {
            boxes: cubesat::connectors().iter().map(Box2::from).collect(),
            z_top,
            z_board,
            light,
            diffuse_top: light.z.max(0.0),
            ambient: settings.ambient,
            albedo: settings.albedo,
            mark: settings.mark,
            mark_c: settings.mark.offset * CONNECTOR_SIZE[0],
            rise: (z_top - z_board) / light.z.max(1e-3),
        }
    }

    /// Irradiance-weighted albedo seen along the world ray `o + t·d`. Piecewise constant:
    /// one value per surface (top face, mark, each wall side, lit or shadowed board, table,
    /// nothing), changing only across [`Scene::edges`] and the horizon.
    fn shade(&self, o: &Vector3<f64>, d: &Vector3<f64>) -> f64 {
        let (a, mark, light) = (&self.albedo, &self.mark, &self.light);
        if d.z > -1e-9 {
            return 0.0; // looking up: nothing lit
        }
        let t_top = (self.z_top - o.z) / d.z;
        let t_b = (self.z_board - o.z) / d.z;
        if t_b <= 0.0 {
            return 0.0;
        }
        let pb = Vector2::new(o.x + t_b * d.x, o.y + t_b * d.y);
        if t_top > 0.0 {
            let pt = Vector2::new(o.x + t_top * d.x, o.y + t_top * d.y);
            for b in self.boxes.iter().filter(|b| b.may_touch(&pt, &pt)) {
                let l = b.local(&pt);
                if b.contains(&l) {
                    let in_mark = (l.x - self.mark_c).abs() <= mark.size[0] / 2.0
                        && l.y.abs() <= mark.size[1] / 2.0;
                    let alb = if in_mark { a.mark } else { a.connector };
                    return alb * (self.ambient + self.diffuse_top);
                }
            }
            // Side walls: the ray between the two planes enters a footprint.
            let mut best: Option<(f64, Vector2<f64>)> = None;
            for b in self.boxes.iter().filter(|b| b.may_touch(&pt, &pb)) {
                if let Some((s, side)) = b.clip(&b.local(&pt), &b.local(&pb))
                    && side != usize::MAX
                    && best.is_none_or(|(bs, _)| s < bs)
                {
                    best = Some((s, b.normal(side)));
                }
            }
            if let Some((_, n)) = best {
                let ndl = (n.x * light.x + n.y * light.y).max(0.0);
                return a.wall * (self.ambient + ndl);
            }
        }
        let on_board = (pb.x - BOARD_CENTRE[0]).abs() <= BOARD_SIZE[0] / 2.0
            && (pb.y - BOARD_CENTRE[1]).abs() <= BOARD_SIZE[1] / 2.0;
        if !on_board {
            return a.table * (self.ambient + self.diffuse_top);
        }
        // Shadow: the ray from the board point to the light, up to the top plane.
        let ps = Vector2::new(pb.x + self.rise * light.x, pb.y + self.rise * light.y);
        let shadowed = self
            .boxes
            .iter()
            .any(|b| b.may_touch(&pb, &ps) && b.clip(&b.local(&pb), &b.local(&ps)).is_some());
        a.board * (self.ambient + if shadowed { 0.0 } else { self.diffuse_top })
    }

    /// Every world segment across which [`Scene::shade`] can change (besides the horizon):
    /// per connector its 12 box edges, the mark's outline, and the shadow's outline on the
    /// board (the footprint, the footprint moved by `−rise·light.xy`, and the four corner
    /// sweeps between them); the board's outline.
    fn edges(&self) -> Vec<[Vector3<f64>; 2]> {
        let (zt, zb) = (self.z_top, self.z_board);
        let at = |p: Vector2<f64>, z: f64| Vector3::new(p.x, p.y, z);
        let shift = Vector2::new(-self.rise * self.light.x, -self.rise * self.light.y);
        let mut e = Vec::with_capacity(self.boxes.len() * 24 + 4);
        for b in &self.boxes {
            let ay = Vector2::new(-b.ax.y, b.ax.x);
            let rect = |cx: f64, hx: f64, hy: f64| {
                [(1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0)]
                    .map(|(sx, sy): (f64, f64)| b.c + b.ax * (cx + sx * hx) + ay * (sy * hy))
            };
            let q = rect(0.0, b.half[0], b.half[1]);
            let m = rect(
                self.mark_c,
                self.mark.size[0] / 2.0,
                self.mark.size[1] / 2.0,
            );
            for n in 0..4 {
                let (p0, p1) = (q[n], q[(n + 1) % 4]);
                e.push([at(p0, zt), at(p1, zt)]);
                e.push([at(p0, zb), at(p1, zb)]);
                e.push([at(p0, zb), at(p0, zt)]);
                e.push([at(m[n], zt), at(m[(n + 1) % 4], zt)]);
                e.push([at(p0 + shift, zb), at(p1 + shift, zb)]);
                e.push([at(p0, zb), at(p0 + shift, zb)]);
            }
        }
        let (hx, hy) = (BOARD_SIZE[0] / 2.0, BOARD_SIZE[1] / 2.0);
        let c = Vector2::new(BOARD_CENTRE[0], BOARD_CENTRE[1]);
        let q = [(hx, hy), (-hx, hy), (-hx, -hy), (hx, -hy)].map(|(x, y)| c + Vector2::new(x, y));
        for n in 0..4 {
            e.push([at(q[n], zb), at(q[(n + 1) % 4], zb)]);
        }
        e
    }
}

/// Sum of the `ss²` samples of pixel `(i, j)`, each shaded: the first renderer's loop.
fn trace_pixel(
    scene: &Scene,
    k: &Intrinsics,
    cp: &CameraPose,
    (i, j): (usize, usize),
    ss: usize,
    inv: f64,
) -> f64 {
    let mut acc = 0.0;
    for sj in 0..ss {
        for si in 0..ss {
            let u = sample_pos(i, si, inv);
            let v = sample_pos(j, sj, inv);
            let d = cp.rotation * k.ray(u, v);
            acc += scene.shade(&cp.position, &d);
        }
    }
    acc
}

/// Radiance per pixel before the optics (DN): `supersample²` shaded samples averaged, times
/// exposure, gain and vignetting; then `blur`'s horizontal pass on each row. Shades only the
/// samples near an edge when it can ([`cast`]), every sample otherwise; both give the same
/// bits.
fn radiance(
    scene: &Scene,
    k: &Intrinsics,
    cp: &CameraPose,
    settings: &RenderSettings,
    scale: f64,
    blur: Option<&sensor::Blur>,
) -> Vec<f32> {
    let (w, h) = (k.width as usize, k.height as usize);
    let ss = settings.supersample.max(1) as usize;
    let inv = 1.0 / ss as f64;
    let r_max2 = (k.cx.max(w as f64 - k.cx)).powi(2) + (k.cy.max(h as f64 - k.cy)).powi(2);
    let dx2: Vec<f64> = (0..w).map(|i| (i as f64 - k.cx).powi(2)).collect();
    let vignetting = settings.vignetting;
    // Pixel value from its sample sum `acc` (a copy of the constants: keeps the loops below
    // free of loads that might alias the row, so that they vectorise).
    let finish = move |acc: f64, dx2: f64, dy2: f64| {
        let r2 = dx2 + dy2;
        let vig = 1.0 - vignetting * r2 / r_max2;
        (acc * inv * inv * scale * vig) as f32
    };
    let mut buf = vec![0.0f32; w * h];
    if w == 0 {
        return buf;
    }
    let marks = cast::Marks::new(scene, k, cp, ss);
    // Sample columns and their u, and per task the sample values of a pixel row: only for
    // the fast path.
    let ws = if marks.is_some() { w * ss } else { 0 };
    let us: Vec<f64> = (0..ws).map(|a| sample_pos(a / ss, a % ss, inv)).collect();
    // Blocks of rows in parallel (no randomness here: the image does not depend on the
    // thread count). Scratch: the sample values of one pixel row, the previous sample row's
    // runs, this row's, the blur's padded row.
    let scratch = || {
        let planes = vec![0.0f64; ss * ws];
        (planes, vec![0.0f64; w], Vec::new(), Vec::new(), Vec::new())
    };
    buf.par_chunks_mut(w * cast::BLOCK_ROWS)
        .enumerate()
        .for_each_init(scratch, |(planes, acc, prev, cur, pad), (blk, rows)| {
            prev.clear();
            for (jj, row) in rows.chunks_mut(w).enumerate() {
                let j = blk * cast::BLOCK_ROWS + jj;
                let dy2 = (j as f64 - k.cy).powi(2);
                match &marks {
                    Some(m) => {
                        // One plane of w values per sample (sj, si), in the first renderer's
                        // accumulation order: rows of samples, then columns.
                        for (sj, out) in planes.chunks_mut(ws).enumerate() {
                            let v = sample_pos(j, sj, inv);
                            m.sample_row(scene, k, cp, &us, j * ss + sj, v, prev, cur, out);
                        }
                        if ss == 2 {
                            // Indexed over equal-length slices: this vectorises.
                            let (p0, rest) = planes.split_at(w);
                            let (p1, rest) = rest.split_at(w);
                            let (p2, p3) = rest.split_at(w);
                            let (p1, p2, p3, dx2) = (&p1[..w], &p2[..w], &p3[..w], &dx2[..w]);
                            let row = &mut row[..w];
                            for i in 0..w {
                                let acc = 0.0 + p0[i] + p1[i] + p2[i] + p3[i];
                                row[i] = finish(acc, dx2[i], dy2);
                            }
                        } else {
                            acc.fill(0.0);
                            for p in planes.chunks_exact(w) {
                                for (a, &v) in acc.iter_mut().zip(p) {
                                    *a += v;
                                }
                            }
                            for ((px, &a), &dx2) in row.iter_mut().zip(&*acc).zip(&dx2) {
                                *px = finish(a, dx2, dy2);
                            }
                        }
                    }
                    None => {
                        for (i, (px, &dx2)) in row.iter_mut().zip(&dx2).enumerate() {
                            *px = finish(trace_pixel(scene, k, cp, (i, j), ss, inv), dx2, dy2);
                        }
                    }
                }
                if let Some(b) = blur {
                    b.horizontal(row, pad);
                }
            }
        });
    buf
}

/// Renders the 8-bit grayscale image the camera `cam` on the TCP pose `x_ee` sees at time
/// `t_s` (drives the lighting drift), with noise from `rng`, and the ground truth.
///
/// Never fails: a camera looking away from the board sees the table (or darkness).
///
/// Cost: the ray caster shades only the samples near a projected edge ([`cast`]), the blur
/// and the sensor model vectorise ([`sensor`]); the image is bit-identical to shading every
/// sample, blurring with imageproc and adding noise pixel by pixel (`render_reference`, tests).
/// With more than one rayon thread the noise is drawn on the calling thread while the pool
/// ray-casts (the draws do not depend on the image).
pub fn render<R: Rng>(
    cam: &Camera,
    settings: &RenderSettings,
    x_ee: &Pose<f64>,
    t_s: f64,
    rng: &mut R,
) -> (GrayImage, RenderTruth) {
    let k = &cam.intrinsics;
    let cp = cam.world_pose(x_ee);
    let (w, h) = (k.width, k.height);
    let flicker: f64 = rng.sample::<f64, _>(StandardNormal) * settings.flicker_sigma;
    let gain = (lighting_gain(settings, t_s) + flicker).max(0.0);
    let scene = Scene::new(settings);
    let scale = settings.exposure * gain;
    let blur = if settings.blur_sigma_px > 0.0 {
        sensor::Blur::new(settings.blur_sigma_px as f32)
    } else {
        None
    };
    let optics = || radiance(&scene, k, &cp, settings, scale, blur.as_ref());
    let n = w as usize * h as usize;
    let (radiance, normals) = if rayon::current_num_threads() > 1 {
        let mut radiance = Vec::new();
        let normals = rayon::in_place_scope(|s| {
            s.spawn(|_| radiance = optics());
            sensor::draw_normals(rng, n)
        });
        (radiance, normals)
    } else {
        (optics(), sensor::draw_normals(rng, n))
    };
    let px = sensor::develop(
        &radiance,
        &normals,
        w as usize,
        blur.as_ref(),
        settings.read_noise_dn,
        settings.shot_noise_per_dn,
    );
    // The buffer has exactly w·h pixels; the fallback is unreachable.
    let img = GrayImage::from_raw(w, h, px).unwrap_or_else(|| GrayImage::new(w, h));
    (img, truth(cam, &cp, gain))
}

/// The first renderer, kept as the reference of the tests: every sample shaded, imageproc's
/// blur, noise pixel by pixel.
#[cfg(test)]
pub(crate) fn render_reference<R: Rng>(
    cam: &Camera,
    settings: &RenderSettings,
    x_ee: &Pose<f64>,
    t_s: f64,
    rng: &mut R,
) -> (GrayImage, RenderTruth) {
    use image::{ImageBuffer, Luma};
    let k = &cam.intrinsics;
    let cp = cam.world_pose(x_ee);
    let (w, h) = (k.width, k.height);
    let flicker: f64 = rng.sample::<f64, _>(StandardNormal) * settings.flicker_sigma;
    let gain = (lighting_gain(settings, t_s) + flicker).max(0.0);
    let scene = Scene::new(settings);
    let ss = settings.supersample.max(1) as usize;
    let inv = 1.0 / ss as f64;
    let r_max2 = (k.cx.max(w as f64 - k.cx)).powi(2) + (k.cy.max(h as f64 - k.cy)).powi(2);
    let scale = settings.exposure * gain;
    let mut buf = vec![0.0f32; w as usize * h as usize];
    buf.par_chunks_mut(w.max(1) as usize)
        .enumerate()
        .for_each(|(j, row)| {
            for (i, px) in row.iter_mut().enumerate() {
                let acc = trace_pixel(&scene, k, &cp, (i, j), ss, inv);
                let r2 = (i as f64 - k.cx).powi(2) + (j as f64 - k.cy).powi(2);
                let vig = 1.0 - settings.vignetting * r2 / r_max2;
                *px = (acc * inv * inv * scale * vig) as f32;
            }
        });
    let mut radiance = ImageBuffer::<Luma<f32>, Vec<f32>>::from_raw(w, h, buf).unwrap();
    if settings.blur_sigma_px > 0.0 {
        radiance = imageproc::filter::gaussian_blur_f32(&radiance, settings.blur_sigma_px as f32);
    }
    let img = GrayImage::from_fn(w, h, |i, j| {
        let s = radiance.get_pixel(i, j).0[0] as f64;
        let sigma = (settings.read_noise_dn.powi(2) + settings.shot_noise_per_dn * s.max(0.0))
            .max(0.0)
            .sqrt();
        let n: f64 = rng.sample(StandardNormal);
        Luma([(s + sigma * n).round().clamp(0.0, 255.0) as u8])
    });
    (img, truth(cam, &cp, gain))
}

/// Ground truth: every connector in front of the camera with its projected top face.
fn truth(cam: &Camera, cp: &CameraPose, gain: f64) -> RenderTruth {
    let k = &cam.intrinsics;
    let mut out = Vec::new();
    for c in cubesat::connectors() {
        let b = Box2::from(&c);
        let ay = Vector2::new(-b.ax.y, b.ax.x);
        let mut corners = [Vector2::zeros(); 4];
        let mut ok = true;
        for (n, (sx, sy)) in [(1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0)]
            .into_iter()
            .enumerate()
        {
            let p = b.c + b.ax * (sx * b.half[0]) + ay * (sy * b.half[1]);
            match cp.project(k, &Point3::new(p.x, p.y, c.centre[2])) {
                Some(uv) => corners[n] = uv,
                None => ok = false,
            }
        }
        if !ok {
            continue;
        }
        let inside = |uv: &Vector2<f64>| {
            uv.x >= 1.0
                && uv.y >= 1.0
                && uv.x <= k.width as f64 - 2.0
                && uv.y <= k.height as f64 - 2.0
        };
        let depth = cp.to_camera(&Vector3::from(c.centre)).z;
        out.push(TruthConnector {
            name: c.name,
            contact: c.contact(),
            corners_px: corners,
            fully_visible: corners.iter().all(inside),
            depth,
        });
    }
    RenderTruth {
        connectors: out,
        gain,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use cast::MISSED_EDGES;
    use core::f64::consts::FRAC_PI_2;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// TCP pose with the camera's optical centre `h` above the connector tops, centred over
    /// the board point `(x, y)`.
    fn over(x: f64, y: f64, h: f64) -> Pose<f64> {
        let cam = Camera::default();
        let top = BOARD_CENTRE[2] + cubesat::CONNECTOR_HEIGHT;
        // mount is (0.03, 0, -0.10) in a TCP frame whose x is world x and z is world −z.
        let p = Vector3::new(x - cam.mount.position.x, y, top + h + cam.mount.position.z);
        Pose::new(p, cubesat::tcp_down())
    }

    /// TCP pose with the camera centre at `p`, yaw `yaw` about the vertical and a
    /// world-frame tilt rotation vector `(tx, ty, 0)` (as `eval::tcp_for_camera`).
    fn camera_at(cam: &Camera, p: [f64; 3], yaw: f64, tilt: [f64; 2]) -> Pose<f64> {
        use nalgebra::UnitQuaternion;
        let r_tilt = UnitQuaternion::from_scaled_axis(Vector3::new(tilt[0], tilt[1], 0.0));
        let r_cam =
            r_tilt * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw) * cubesat::tcp_down();
        let r_ee = r_cam * cam.mount.orientation.inverse();
        Pose::new(Vector3::from(p) - r_ee * cam.mount.position, r_ee)
    }

    /// The fast renderer against the first one (every sample shaded, imageproc's blur, noise
    /// pixel by pixel): byte-equal images, equal truth and rng state, over poses near and far,
    /// tilted up to beyond the horizon, over board edges and corners, off the board, below
    /// the connector tops (fallback), and other lights, settings and cameras.
    #[test]
    fn fast_render_is_bit_identical_to_full_ray_casting() {
        let top = BOARD_CENTRE[2] + cubesat::CONNECTOR_HEIGHT;
        let [bx, by, _] = BOARD_CENTRE;
        let a = cubesat::connectors()[0].centre;
        let small = Camera {
            intrinsics: Intrinsics {
                width: 203,
                height: 151,
                fx: 260.0,
                fy: 250.0,
                cx: 90.3,
                cy: 80.0,
            },
            ..Camera::default()
        };
        let wide = Camera {
            intrinsics: Intrinsics {
                width: 160,
                height: 120,
                fx: 40.0,
                fy: 40.0,
                cx: 79.5,
                cy: 59.5,
            },
            ..Camera::default()
        };
        let tiny = Camera {
            intrinsics: Intrinsics {
                width: 40,
                height: 30,
                fx: 40.0,
                fy: 40.0,
                cx: 19.5,
                cy: 14.5,
            },
            ..Camera::default()
        };
        let d = RenderSettings::default();
        let light = |az: f64, el: f64| RenderSettings {
            light_azimuth_deg: az,
            light_elevation_deg: el,
            ..d
        };
        // (name, camera, settings, camera centre, yaw, tilt, fast path expected)
        type Case = (
            &'static str,
            Camera,
            RenderSettings,
            [f64; 3],
            f64,
            [f64; 2],
            bool,
        );
        let full = Camera::default();
        let cases: Vec<Case> = vec![
            (
                "bench 20 cm",
                full,
                d,
                [bx, by, top + 0.2],
                0.3,
                [0.0, 0.0],
                true,
            ),
            (
                "straight down",
                full,
                d,
                [bx, by, top + 0.15],
                0.0,
                [0.0, 0.0],
                true,
            ),
            (
                "quarter turn",
                full,
                d,
                [bx + 0.01, by, top + 0.12],
                FRAC_PI_2,
                [0.0, 0.0],
                true,
            ),
            (
                "near 8 cm",
                full,
                d,
                [bx - 0.02, by + 0.01, top + 0.08],
                -0.4,
                [0.02, -0.03],
                true,
            ),
            (
                "near 3 cm",
                full,
                d,
                [a[0], a[1], top + 0.03],
                1.1,
                [0.05, 0.0],
                true,
            ),
            (
                "over a corner 1 cm",
                full,
                d,
                [a[0] - 0.01, a[1] + 0.003, top + 0.01],
                0.0,
                [0.0, 0.0],
                true,
            ),
            (
                "0.3 mm above a top",
                full,
                d,
                [a[0] + 0.002, a[1], top + 3e-4],
                0.2,
                [0.0, 0.0],
                true,
            ),
            (
                "far 35 cm",
                full,
                d,
                [bx, by - 0.01, top + 0.35],
                2.0,
                [0.03, 0.01],
                true,
            ),
            (
                "far 1.5 m",
                full,
                d,
                [bx, by, top + 1.5],
                -2.5,
                [0.0, 0.0],
                true,
            ),
            (
                "tilted 0.4",
                full,
                d,
                [bx - 0.05, by, top + 0.15],
                0.7,
                [0.4, -0.1],
                true,
            ),
            (
                "horizon in view",
                full,
                d,
                [bx, by - 0.1, top + 0.05],
                0.0,
                [1.2, 0.0],
                true,
            ),
            (
                "horizontal",
                full,
                d,
                [bx - 0.12, by, top + 0.02],
                0.5,
                [0.0, FRAC_PI_2],
                true,
            ),
            (
                "looking up",
                full,
                d,
                [bx, by, top + 0.1],
                0.0,
                [2.4, 0.3],
                true,
            ),
            (
                "board edge cut",
                full,
                d,
                [bx + 0.045, by - 0.04, top + 0.1],
                0.9,
                [0.0, 0.0],
                true,
            ),
            (
                "board corner",
                full,
                d,
                [bx - 0.05, by + 0.05, top + 0.06],
                -1.3,
                [0.1, 0.1],
                true,
            ),
            (
                "board partly out",
                full,
                d,
                [bx + 0.09, by, top + 0.2],
                0.0,
                [0.0, 0.0],
                true,
            ),
            (
                "off the board",
                full,
                d,
                [bx + 0.3, by + 0.2, top + 0.1],
                0.4,
                [0.0, 0.0],
                true,
            ),
            (
                "between the planes",
                full,
                d,
                [a[0] + 0.015, a[1], top - 0.002],
                0.0,
                [0.0, 0.0],
                false,
            ),
            (
                "5 µm above a top",
                full,
                d,
                [a[0], a[1], top + 5e-6],
                0.0,
                [0.0, 0.0],
                false,
            ),
            (
                "light from +y",
                full,
                light(90.0, 40.0),
                [bx, by, top + 0.1],
                0.2,
                [0.0, 0.0],
                true,
            ),
            (
                "low light",
                full,
                light(200.0, 8.0),
                [bx, by, top + 0.18],
                -0.2,
                [0.05, 0.0],
                true,
            ),
            (
                "light overhead",
                full,
                light(0.0, 90.0),
                [bx, by, top + 0.1],
                0.0,
                [0.0, 0.0],
                true,
            ),
            (
                "light below",
                full,
                light(45.0, -5.0),
                [bx, by, top + 0.1],
                0.0,
                [0.0, 0.0],
                true,
            ),
            (
                "light along x",
                full,
                light(0.0, 30.0),
                [bx, by, top + 0.1],
                0.0,
                [0.0, 0.0],
                true,
            ),
            (
                "ss 1, no blur",
                full,
                RenderSettings {
                    supersample: 1,
                    blur_sigma_px: 0.0,
                    ..d
                },
                [bx, by, top + 0.1],
                0.3,
                [0.0, 0.0],
                true,
            ),
            (
                "ss 3, blur 2, no vignetting",
                small,
                RenderSettings {
                    supersample: 3,
                    blur_sigma_px: 2.0,
                    vignetting: 0.0,
                    ..d
                },
                [bx, by, top + 0.12],
                -0.8,
                [0.1, 0.0],
                true,
            ),
            (
                "ss 9 (fallback)",
                tiny,
                RenderSettings {
                    supersample: 9,
                    ..d
                },
                [bx, by, top + 0.1],
                0.3,
                [0.0, 0.0],
                false,
            ),
            (
                "small camera",
                small,
                d,
                [bx + 0.02, by, top + 0.07],
                0.1,
                [0.0, 0.05],
                true,
            ),
            (
                "wide angle",
                wide,
                d,
                [bx, by, top + 0.03],
                0.6,
                [0.3, 0.0],
                true,
            ),
            (
                "wide angle, horizon",
                wide,
                d,
                [bx, by, top + 0.05],
                0.0,
                [1.0, 0.0],
                true,
            ),
        ];
        MISSED_EDGES.store(0, std::sync::atomic::Ordering::Relaxed);
        for (n, (name, cam, s, p, yaw, tilt, fast)) in cases.into_iter().enumerate() {
            let x_ee = camera_at(&cam, p, yaw, tilt);
            let cp = cam.world_pose(&x_ee);
            let ss = s.supersample.max(1) as usize;
            let marks = cast::Marks::new(&Scene::new(&s), &cam.intrinsics, &cp, ss);
            assert_eq!(marks.is_some(), fast, "{name}: fast path");
            let samples = (cam.intrinsics.width * cam.intrinsics.height) as usize * ss * ss;
            let marked = marks.map_or(samples, |m| m.marked());
            let mut r1 = ChaCha8Rng::seed_from_u64(100 + n as u64);
            let mut r2 = r1.clone();
            let (img, truth) = render(&cam, &s, &x_ee, 0.4 * n as f64, &mut r1);
            let (want, want_truth) = render_reference(&cam, &s, &x_ee, 0.4 * n as f64, &mut r2);
            let diff = img
                .pixels()
                .zip(want.pixels())
                .filter(|(a, b)| a != b)
                .count();
            println!(
                "{name}: {:.2} % of the samples near an edge, {diff} pixels differ",
                100.0 * marked as f64 / samples as f64
            );
            assert_eq!(diff, 0, "{name}");
            assert_eq!(truth, want_truth, "{name}");
            assert_eq!(r1.get_word_pos(), r2.get_word_pos(), "{name}: rng state");
        }
        assert_eq!(MISSED_EDGES.load(std::sync::atomic::Ordering::Relaxed), 0);
    }

    /// Random poses over the board (heights 5–40 cm, any yaw, tilts up to ~0.5 rad).
    #[test]
    fn fast_render_is_bit_identical_on_random_poses() {
        let cam = Camera {
            intrinsics: Intrinsics {
                width: 320,
                height: 240,
                fx: 300.0,
                fy: 300.0,
                cx: 159.5,
                cy: 119.5,
            },
            ..Camera::default()
        };
        let top = BOARD_CENTRE[2] + cubesat::CONNECTOR_HEIGHT;
        let mut rng = ChaCha8Rng::seed_from_u64(42);
        for n in 0..24 {
            let p = [
                BOARD_CENTRE[0] + rng.gen_range(-0.07..0.07),
                BOARD_CENTRE[1] + rng.gen_range(-0.07..0.07),
                top + rng.gen_range(0.05..0.4),
            ];
            let yaw = rng.gen_range(-3.2..3.2);
            let tilt = [rng.gen_range(-0.5..0.5), rng.gen_range(-0.5..0.5)];
            let s = RenderSettings {
                light_azimuth_deg: rng.gen_range(0.0..360.0),
                light_elevation_deg: rng.gen_range(20.0..85.0),
                ..Default::default()
            };
            let x_ee = camera_at(&cam, p, yaw, tilt);
            let mut r1 = ChaCha8Rng::seed_from_u64(n);
            let mut r2 = r1.clone();
            let (img, _) = render(&cam, &s, &x_ee, 0.0, &mut r1);
            let (want, _) = render_reference(&cam, &s, &x_ee, 0.0, &mut r2);
            assert!(img == want, "pose {n}: {p:?} yaw {yaw} tilt {tilt:?}");
        }
    }

    #[test]
    fn connectors_are_bright_board_is_dark_and_marks_show_polarity() {
        let cam = Camera::default();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let s = RenderSettings {
            gain_amplitude: 0.0,
            ..Default::default()
        };
        let (img, truth) = render(
            &cam,
            &s,
            &over(BOARD_CENTRE[0], BOARD_CENTRE[1], 0.2),
            0.0,
            &mut rng,
        );
        assert_eq!(
            truth.connectors.iter().filter(|c| c.fully_visible).count(),
            6
        );
        for t in &truth.connectors {
            let c: Vector2<f64> = t.corners_px.iter().sum::<Vector2<f64>>() / 4.0;
            let v = img.get_pixel(c.x.round() as u32, c.y.round() as u32).0[0];
            assert!(v > 170, "{} centre {v}", t.name);
            // The mark end is dark: +x end of the connector's own frame.
            let axis = (t.corners_px[0] + t.corners_px[3]) / 2.0 - c;
            let m = c + axis * (2.0 * 0.32);
            let vm = img.get_pixel(m.x.round() as u32, m.y.round() as u32).0[0];
            let o = c - axis * (2.0 * 0.32);
            let vo = img.get_pixel(o.x.round() as u32, o.y.round() as u32).0[0];
            assert!(vm + 80 < vo, "{}: mark {vm} other end {vo}", t.name);
        }
        // Board between the connectors is dark.
        let b = cam
            .world_pose(&over(BOARD_CENTRE[0], BOARD_CENTRE[1], 0.2))
            .project(
                &cam.intrinsics,
                &Point3::new(BOARD_CENTRE[0], BOARD_CENTRE[1], BOARD_CENTRE[2]),
            )
            .unwrap();
        assert!(img.get_pixel(b.x as u32, b.y as u32).0[0] < 90);
    }
}
