//! The picture of seed 000 Fig. 4: demonstrations (grey), the GMM's Gaussians (light
//! green), the GMR mean trajectory (red, dots at the table samples) with its covariance
//! (yellow). Written as SVG (plotters' SVG backend needs no font files).
//!
//! Three panels: top view `x–y` and side view `x–z` of the raw demonstrations, and height
//! over normalised time `t–z` of the DTW-aligned ones, where the GMM lives. Ellipses are
//! 2σ contours of the 2-D marginals of the position (or time–height) blocks.

use std::path::Path;

use anyhow::{Result, anyhow};
use nalgebra::{Matrix2, SymmetricEigen};
use plotters::prelude::*;
use shared::wire::cov::unpack6;
use shared::wire::table::TrajectorySample;

use crate::learning::data::Demo;
use crate::learning::dtw::Aligned;
use crate::learning::em::Gmm;
use crate::learning::manifold::TimePose;

/// A 2σ ellipse of the 2×2 covariance `c` centred at `(cx, cy)`, as a polygon.
pub(crate) fn ellipse(cx: f64, cy: f64, c: &Matrix2<f64>, sigmas: f64) -> Vec<(f64, f64)> {
    let e = SymmetricEigen::new(*c);
    let (a, b) = (
        e.eigenvalues[0].max(0.0).sqrt() * sigmas,
        e.eigenvalues[1].max(0.0).sqrt() * sigmas,
    );
    let (v0, v1) = (e.eigenvectors.column(0), e.eigenvectors.column(1));
    (0..=48)
        .map(|i| {
            let th = std::f64::consts::TAU * i as f64 / 48.0;
            let (s, co) = th.sin_cos();
            (
                cx + a * co * v0[0] + b * s * v1[0],
                cy + a * co * v0[1] + b * s * v1[1],
            )
        })
        .collect()
}

fn range(vals: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = vals.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
        (a.min(v), b.max(v))
    });
    let pad = ((hi - lo) * 0.05).max(1e-3);
    (lo - pad, hi + pad)
}

/// Widens the smaller of two ranges so both have the same span (equal aspect).
fn equalise(a: (f64, f64), b: (f64, f64)) -> ((f64, f64), (f64, f64)) {
    let span = (a.1 - a.0).max(b.1 - b.0);
    let grow = |r: (f64, f64)| {
        let c = 0.5 * (r.0 + r.1);
        (c - span / 2.0, c + span / 2.0)
    };
    (grow(a), grow(b))
}

/// One panel: coordinates `(i, j)` of the points.
struct Panel<'a> {
    title: &'a str,
    xlabel: &'a str,
    ylabel: &'a str,
    /// Polylines of the demonstrations.
    demos: Vec<Vec<(f64, f64)>>,
    /// GMM ellipses.
    gmm: Vec<Vec<(f64, f64)>>,
    /// Table means and ellipses.
    mean: Vec<(f64, f64)>,
    cov: Vec<Vec<(f64, f64)>>,
    equal: bool,
}

fn draw(area: &DrawingArea<SVGBackend<'_>, plotters::coord::Shift>, p: &Panel) -> Result<()> {
    let all = p
        .demos
        .iter()
        .flatten()
        .chain(p.gmm.iter().flatten())
        .chain(&p.mean);
    let mut xr = range(all.clone().map(|q| q.0));
    let mut yr = range(all.map(|q| q.1));
    if p.equal {
        (xr, yr) = equalise(xr, yr);
    }
    let e = |e: DrawingAreaErrorKind<_>| anyhow!("plot: {e:?}");
    let mut chart = ChartBuilder::on(area)
        .caption(p.title, ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(56)
        .build_cartesian_2d(xr.0..xr.1, yr.0..yr.1)
        .map_err(e)?;
    chart
        .configure_mesh()
        .x_desc(p.xlabel)
        .y_desc(p.ylabel)
        .light_line_style(WHITE)
        .draw()
        .map_err(e)?;
    // Back to front: table covariance (yellow), GMM (green), demonstrations (grey), mean.
    let yellow = RGBColor(240, 200, 0);
    for c in &p.cov {
        chart
            .draw_series(std::iter::once(Polygon::new(
                c.clone(),
                yellow.mix(0.22).filled(),
            )))
            .map_err(e)?;
        // The outline keeps zero-width ellipses (the t–z panel) visible as bars.
        chart
            .draw_series(LineSeries::new(
                c.iter().copied(),
                yellow.mix(0.8).stroke_width(1),
            ))
            .map_err(e)?;
    }
    let green = RGBColor(120, 200, 120);
    for g in &p.gmm {
        chart
            .draw_series(std::iter::once(Polygon::new(
                g.clone(),
                green.mix(0.3).filled(),
            )))
            .map_err(e)?;
        chart
            .draw_series(LineSeries::new(g.iter().copied(), green.stroke_width(1)))
            .map_err(e)?;
    }
    let grey = RGBColor(120, 120, 120).mix(0.35);
    for d in &p.demos {
        chart
            .draw_series(LineSeries::new(d.iter().copied(), grey.stroke_width(1)))
            .map_err(e)?;
    }
    chart
        .draw_series(LineSeries::new(p.mean.iter().copied(), RED.stroke_width(2)))
        .map_err(e)?;
    chart
        .draw_series(p.mean.iter().map(|&q| Circle::new(q, 3, RED.filled())))
        .map_err(e)?;
    Ok(())
}

/// Writes the Fig. 4 plot of `gmm` and `table` over the raw `demos` and their DTW
/// alignment `aligned` to `out` (SVG).
///
/// # Errors
/// Drawing or file errors.
pub(crate) fn fig4(
    out: &Path,
    demos: &[Demo],
    aligned: &Aligned,
    gmm: &Gmm<TimePose>,
    table: &[TrajectorySample],
) -> Result<()> {
    // Tangent/ambient indices: position x, y, z are ambient 1..4, tangent 1..4; time is 0.
    // At most ~200 vertices per demonstration line keep the SVG small.
    let step = |n: usize| n.div_ceil(200).max(1);
    let proj = |a: usize, b: usize| -> Vec<Vec<(f64, f64)>> {
        demos
            .iter()
            .map(|d| {
                d.poses
                    .iter()
                    .step_by(step(d.len()))
                    .chain(d.poses.last())
                    .map(|p| (p.position[a], p.position[b]))
                    .collect()
            })
            .collect()
    };
    let gmm_ell = |a: usize, b: usize| -> Vec<Vec<(f64, f64)>> {
        gmm.means()
            .iter()
            .zip(gmm.covariances())
            .map(|(m, c)| {
                let c2 = Matrix2::new(c[(a, a)], c[(a, b)], c[(b, a)], c[(b, b)]);
                ellipse(m[a], m[b], &c2, 2.0)
            })
            .collect()
    };
    // Table covariances are 6×6 over [x, y, z, wx, wy, wz]; the time panel uses only z.
    let tab_mean = |a: usize, b: usize| -> Vec<(f64, f64)> {
        table
            .iter()
            .map(|s| {
                let v = |i: usize| {
                    if i == 0 {
                        f64::from(s.t)
                    } else {
                        f64::from(s.mean[i - 1])
                    }
                };
                (v(a), v(b))
            })
            .collect()
    };
    let tab_cov = |a: usize, b: usize| -> Vec<Vec<(f64, f64)>> {
        table
            .iter()
            .map(|s| {
                let c = unpack6::<f64>(&s.cov_upper);
                let v = |i: usize| {
                    if i == 0 {
                        f64::from(s.t)
                    } else {
                        f64::from(s.mean[i - 1])
                    }
                };
                let e = |i: usize, j: usize| {
                    // The table has no time covariance: a zero-width ellipse in t.
                    if i == 0 || j == 0 {
                        0.0
                    } else {
                        c[(i - 1, j - 1)]
                    }
                };
                let c2 = Matrix2::new(e(a, a), e(a, b), e(b, a), e(b, b));
                ellipse(v(a), v(b), &c2, 2.0)
            })
            .collect()
    };
    let aligned_tz: Vec<Vec<(f64, f64)>> = aligned
        .demos
        .iter()
        .map(|d| {
            d.chunks_exact(8)
                .step_by(step(d.len() / 8))
                .chain(d.chunks_exact(8).last())
                .map(|x| (x[0], x[3]))
                .collect()
        })
        .collect();
    let panels = [
        Panel {
            title: "top view (demonstrations, GMM, GMR table)",
            xlabel: "x (m)",
            ylabel: "y (m)",
            demos: proj(0, 1),
            gmm: gmm_ell(1, 2),
            mean: tab_mean(1, 2),
            cov: tab_cov(1, 2),
            equal: true,
        },
        Panel {
            title: "side view",
            xlabel: "x (m)",
            ylabel: "z (m)",
            demos: proj(0, 2),
            gmm: gmm_ell(1, 3),
            mean: tab_mean(1, 3),
            cov: tab_cov(1, 3),
            equal: true,
        },
        Panel {
            title: "height over DTW-normalised time",
            xlabel: "t (normalised)",
            ylabel: "z (m)",
            demos: aligned_tz,
            gmm: gmm_ell(0, 3),
            mean: tab_mean(0, 3),
            cov: tab_cov(0, 3),
            equal: false,
        },
    ];
    let root = SVGBackend::new(out, (1500, 520)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("plot: {e:?}"))?;
    let areas = root.split_evenly((1, 3));
    for (a, p) in areas.iter().zip(&panels) {
        draw(a, p)?;
    }
    root.present().map_err(|e| anyhow!("plot: {e:?}"))?;
    Ok(())
}
