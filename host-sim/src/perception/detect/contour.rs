//! Alg. 1, lines 1–5: the thresholds' blobs, their contours and min-area rectangles, traced
//! only where the lowest threshold has foreground.

use image::GrayImage;
use imageproc::contours::{BorderType, find_contours_with_threshold};
use imageproc::geometry::min_area_rect;
use imageproc::point::Point;
use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

use super::{DetectorConfig, RotatedRect};

/// One rectangle of one threshold.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ThresholdRect {
    /// The threshold `T_i` (`B = I > T_i`).
    pub threshold: u8,
    /// The min-area rectangle of the blob.
    pub rect: RotatedRect,
}

/// The min-area rectangles of the blobs of `I > t` that may be connectors
/// (Alg. 1, lines 3–4, plus plausibility filters from [`DetectorConfig`]), on the whole image.
pub fn min_area_rects(img: &GrayImage, t: u8, cfg: &DetectorConfig) -> Vec<RotatedRect> {
    let mut out = Vec::new();
    for c in find_contours_with_threshold::<i32>(img, t) {
        if c.border_type == BorderType::Outer
            && let Some(r) = plausible_rect(&c.points, img.width(), img.height(), cfg)
        {
            out.push(r);
        }
    }
    out
}

/// The filters of [`min_area_rects`] on one outer contour (full-image coordinates).
fn plausible_rect(
    points: &[Point<i32>],
    w: u32,
    h: u32,
    cfg: &DetectorConfig,
) -> Option<RotatedRect> {
    let (w, h) = (w as f64, h as f64);
    let aspect = cfg.connector_size[0] / cfg.connector_size[1];
    let m = cfg.border_margin_px;
    let min_perimeter = 2.0 * (cfg.min_long_px + cfg.min_long_px / aspect);
    if (points.len() as f64) < min_perimeter * 0.7 {
        return None;
    }
    // Cut by the image border: the rectangle would be a fragment.
    if points.iter().any(|p| {
        (p.x as f64) < m || (p.y as f64) < m || p.x as f64 > w - 1.0 - m || p.y as f64 > h - 1.0 - m
    }) {
        return None;
    }
    let r = rect_of_points(points)?;
    let a = r.size[0] / r.size[1];
    (r.size[0] >= cfg.min_long_px && (a / aspect - 1.0).abs() <= cfg.aspect_tolerance).then_some(r)
}

/// `imageproc`'s min-area rectangle of a point set as a [`RotatedRect`]; `None` when it is
/// degenerate (fewer than three distinct hull points).
///
/// `imageproc`'s rectangle is its Graham-scan hull followed by rotating calipers; the hull is
/// given only the points extreme in both their row and their column ([`hull_candidates`]),
/// which leaves the hull — and so the rectangle — unchanged (a point between two others of
/// its row or column is on their segment) and sorts a few dozen points instead of all
/// contour points (`tests/perception_reference.rs`: `hull_candidates_keep_the_rectangle`, and
/// `min_area_rect_matches_opencv` against OpenCV's `minAreaRect`).
pub fn rect_of_points(points: &[Point<i32>]) -> Option<RotatedRect> {
    if points.len() < 3 {
        return None;
    }
    let c = min_area_rect(&hull_candidates(points));
    let v = c.map(|p| Vector2::new(p.x as f64, p.y as f64));
    RotatedRect::from_corners(&v).ok()
}

/// The points of `points` that are the leftmost or rightmost of their row **and** the lowest
/// or highest of their column, without repeats, in row-major order: a superset of the
/// vertices of the convex hull (a vertex with another point on each side of it in its row,
/// or in its column, would lie on the segment between them).
pub fn hull_candidates(points: &[Point<i32>]) -> Vec<Point<i32>> {
    let Some(first) = points.first() else {
        return Vec::new();
    };
    let (mut x0, mut x1, mut y0, mut y1) = (first.x, first.x, first.y, first.y);
    for p in points {
        x0 = x0.min(p.x);
        x1 = x1.max(p.x);
        y0 = y0.min(p.y);
        y1 = y1.max(p.y);
    }
    let (cols, rows) = ((x1 - x0 + 1) as usize, (y1 - y0 + 1) as usize);
    // Per row the x range, per column the y range.
    let mut row = vec![(i32::MAX, i32::MIN); rows];
    let mut col = vec![(i32::MAX, i32::MIN); cols];
    for p in points {
        let r = &mut row[(p.y - y0) as usize];
        *r = (r.0.min(p.x), r.1.max(p.x));
        let c = &mut col[(p.x - x0) as usize];
        *c = (c.0.min(p.y), c.1.max(p.y));
    }
    let mut out = Vec::with_capacity(2 * rows);
    for (r, &(a, b)) in row.iter().enumerate() {
        if a > b {
            continue; // no point on this row
        }
        let y = y0 + r as i32;
        let pair = [a, b];
        for &x in if a == b { &pair[..1] } else { &pair[..] } {
            let (c0, c1) = col[(x - x0) as usize];
            if y == c0 || y == c1 {
                out.push(Point::new(x, y));
            }
        }
    }
    out
}

/// Rectangles of all thresholds (Alg. 1, lines 1–5), each threshold on the whole image.
/// The reference for [`extract_all`].
pub fn extract_all_full(
    img: &GrayImage,
    thresholds: &[u8],
    cfg: &DetectorConfig,
) -> Vec<ThresholdRect> {
    let mut out = Vec::new();
    for &t in thresholds {
        out.extend(
            min_area_rects(img, t, cfg)
                .into_iter()
                .map(|rect| ThresholdRect { threshold: t, rect }),
        );
    }
    out
}

/// Rectangles of all thresholds (Alg. 1, lines 1–5), with the same result as
/// [`extract_all_full`] but no threshold traced on the whole frame.
///
/// Why it is exact: `I > T` implies `I > T_min`, so every blob of any threshold lies inside one
/// blob of the lowest. [`foreground_regions`] finds the 8-connected groups of 16×16 tiles that hold
/// foreground of `T_min` (one vectorised max per tile row, no per-pixel labels); a blob, being
/// 8-connected, lies in one group's bounding box, so `T_min` is traced only in those boxes (shrunk
/// to the foreground they hold), and every higher threshold only in the bounding boxes of `T_min`'s
/// blobs. Each box is traced with a one-pixel margin (so the blob's 8-neighbourhood is there and
/// its border is the same as on the whole image); contours touching the margin belong to other
/// blobs (found in their own boxes) and are skipped; a blob inside two boxes is kept once. The
/// rectangles of each threshold are ordered by their contour's first pixel in raster order, the
/// order of a full-frame trace. Most of the frame is board, below every threshold: not tracing it
/// is what keeps Alg. 1 within the 2 ms budget.
pub fn extract_all(img: &GrayImage, thresholds: &[u8], cfg: &DetectorConfig) -> Vec<ThresholdRect> {
    let mut sorted = thresholds.to_vec();
    sorted.sort_unstable();
    sorted.dedup();
    let Some((&t_min, rest)) = sorted.split_first() else {
        return Vec::new();
    };
    let (w, h) = (img.width(), img.height());
    let aspect = cfg.connector_size[0] / cfg.connector_size[1];
    let min_short = cfg.min_long_px / aspect * (1.0 - cfg.aspect_tolerance);
    // A box too small for a connector holds no connector at any threshold.
    let big_enough = |b: &[u32; 4]| {
        let (bw, bh) = ((b[2] - b[0] + 1) as f64, (b[3] - b[1] + 1) as f64);
        bw.max(bh) * core::f64::consts::SQRT_2 >= cfg.min_long_px && bw.min(bh) * 1.5 >= min_short
    };
    let mut out = Vec::new();
    let mut found: Vec<((i32, i32), RotatedRect)> = Vec::new();
    // T_min in the tile regions; the bounding boxes of its blobs for the other thresholds.
    let mut boxes: Vec<[u32; 4]> = Vec::new();
    for region in foreground_regions(img, t_min)
        .iter()
        .filter_map(|b| tight_box(img, b, t_min))
        .filter(|b| big_enough(b))
    {
        let Some(crop) = Crop::new(img, &region) else {
            continue;
        };
        for pts in crop.outer_contours(t_min) {
            let (mut x0, mut y0, mut x1, mut y1) = (i32::MAX, i32::MAX, i32::MIN, i32::MIN);
            for p in &pts {
                x0 = x0.min(p.x);
                y0 = y0.min(p.y);
                x1 = x1.max(p.x);
                y1 = y1.max(p.y);
            }
            let b = [x0 as u32, y0 as u32, x1 as u32, y1 as u32];
            if big_enough(&b) && !boxes.contains(&b) {
                boxes.push(b);
            }
            if let (Some(start), Some(r)) = (pts.first(), plausible_rect(&pts, w, h, cfg))
                && !found.iter().any(|(_, o)| *o == r)
            {
                found.push(((start.y, start.x), r));
            }
        }
    }
    let mut flush = |found: &mut Vec<((i32, i32), RotatedRect)>, t: u8| {
        found.sort_by_key(|(start, _)| *start);
        out.extend(
            found
                .drain(..)
                .map(|(_, rect)| ThresholdRect { threshold: t, rect }),
        );
    };
    flush(&mut found, t_min);
    let crops: Vec<Crop> = boxes.iter().filter_map(|b| Crop::new(img, b)).collect();
    for &t in rest {
        for crop in &crops {
            for pts in crop.outer_contours(t) {
                if let (Some(start), Some(r)) = (pts.first(), plausible_rect(&pts, w, h, cfg))
                    && !found.iter().any(|(_, o)| *o == r)
                {
                    found.push(((start.y, start.x), r));
                }
            }
        }
        flush(&mut found, t);
    }
    out
}

/// A box of the image with a one-pixel margin, copied row by row, for [`extract_all`].
struct Crop {
    img: GrayImage,
    /// Top-left corner of the copy in the image.
    at: (u32, u32),
    /// The box itself (image coordinates, inclusive); the margin lies outside it.
    inner: [u32; 4],
    /// The copy is the whole frame (there is no margin to check).
    whole: bool,
}

impl Crop {
    fn new(img: &GrayImage, b: &[u32; 4]) -> Option<Self> {
        let (w, h) = (img.width(), img.height());
        if w == 0 || h == 0 || b[0] > b[2] || b[1] > b[3] || b[2] >= w || b[3] >= h {
            return None;
        }
        let (x0, y0) = (b[0].saturating_sub(1), b[1].saturating_sub(1));
        let (x1, y1) = ((b[2] + 1).min(w - 1), (b[3] + 1).min(h - 1));
        let (cw, ch) = ((x1 - x0 + 1) as usize, (y1 - y0 + 1) as usize);
        let raw = img.as_raw();
        let mut buf = Vec::with_capacity(cw * ch);
        for y in y0..=y1 {
            let s = y as usize * w as usize + x0 as usize;
            buf.extend_from_slice(raw.get(s..s + cw)?);
        }
        Some(Self {
            img: GrayImage::from_raw(cw as u32, ch as u32, buf)?,
            at: (x0, y0),
            inner: *b,
            whole: x0 == 0 && y0 == 0 && x1 == w - 1 && y1 == h - 1,
        })
    }

    /// The outer contours of `I > t` inside the box (image coordinates), in raster order of
    /// their first pixel; contours that reach into the margin are left out.
    fn outer_contours(&self, t: u8) -> Vec<Vec<Point<i32>>> {
        let (ox, oy) = (self.at.0 as i32, self.at.1 as i32);
        let b = self.inner.map(|v| v as i32);
        find_contours_with_threshold::<i32>(&self.img, t)
            .into_iter()
            .filter(|c| c.border_type == BorderType::Outer)
            .map(|c| {
                c.points
                    .iter()
                    .map(|p| Point::new(p.x + ox, p.y + oy))
                    .collect::<Vec<_>>()
            })
            .filter(|pts| {
                self.whole
                    || !pts
                        .iter()
                        .any(|p| p.x < b[0] || p.y < b[1] || p.x > b[2] || p.y > b[3])
            })
            .collect()
    }
}

/// The bounding box of the pixels `> t` inside the box `b` (inclusive), `None` when there is
/// none: [`foreground_regions`]' tile-aligned boxes shrunk to their foreground, so that
/// `imageproc` scans fewer pixels for the same contours.
fn tight_box(img: &GrayImage, b: &[u32; 4], t: u8) -> Option<[u32; 4]> {
    let w = img.width() as usize;
    let raw = img.as_raw();
    let (mut x0, mut y0, mut x1, mut y1) = (u32::MAX, u32::MAX, 0, 0);
    for y in b[1]..=b[3] {
        let row = raw.get(y as usize * w + b[0] as usize..=y as usize * w + b[2] as usize)?;
        let Some(first) = row.iter().position(|&v| v > t) else {
            continue;
        };
        let last = row.iter().rposition(|&v| v > t).unwrap_or(first);
        x0 = x0.min(b[0] + first as u32);
        x1 = x1.max(b[0] + last as u32);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    (x0 <= x1).then_some([x0, y0, x1, y1])
}

/// Side of the tiles of [`foreground_regions`] (px).
const TILE: u32 = 16;

/// Bounding boxes `[x0, y0, x1, y1]` (px, inclusive) of the 8-connected groups of 16×16 tiles
/// that hold a pixel `> t`, in raster order of their first tile. Every 8-connected blob of
/// `I > t` (and of `I > t'` for any `t' ≥ t`) lies inside one box.
pub fn foreground_regions(img: &GrayImage, t: u8) -> Vec<[u32; 4]> {
    let (w, h) = (img.width() as usize, img.height() as usize);
    if w == 0 || h == 0 {
        return Vec::new();
    }
    let tile = TILE as usize;
    let (tw, th) = (w.div_ceil(tile), h.div_ceil(tile));
    // Per tile the maximum gray value (the rows of a tile folded chunk by chunk).
    let mut tmax = vec![0u8; tw * th];
    for (y, row) in img.as_raw().chunks_exact(w).enumerate() {
        let trow = &mut tmax[(y / tile) * tw..][..tw];
        for (m, chunk) in trow.iter_mut().zip(row.chunks(tile)) {
            *m = chunk.iter().fold(*m, |a, &b| a.max(b));
        }
    }
    let mut seen = vec![false; tw * th];
    let mut stack = Vec::new();
    let mut out = Vec::new();
    for start in 0..tw * th {
        if seen[start] || tmax[start] <= t {
            continue;
        }
        seen[start] = true;
        stack.push(start);
        let (mut x0, mut y0, mut x1, mut y1) = (tw, th, 0, 0);
        while let Some(i) = stack.pop() {
            let (tx, ty) = (i % tw, i / tw);
            x0 = x0.min(tx);
            y0 = y0.min(ty);
            x1 = x1.max(tx);
            y1 = y1.max(ty);
            for ny in ty.saturating_sub(1)..=(ty + 1).min(th - 1) {
                for nx in tx.saturating_sub(1)..=(tx + 1).min(tw - 1) {
                    let j = ny * tw + nx;
                    if !seen[j] && tmax[j] > t {
                        seen[j] = true;
                        stack.push(j);
                    }
                }
            }
        }
        out.push([
            (x0 * tile) as u32,
            (y0 * tile) as u32,
            (((x1 + 1) * tile).min(w) - 1) as u32,
            (((y1 + 1) * tile).min(h) - 1) as u32,
        ]);
    }
    out
}
