//! The run's plots: the end-effector path over the backplane and the fixture force over time
//! (SVG, plotters), and the gating weights of eq. (8) over the xy-plane (like seed 000 Fig. 5) as
//! a PNG heat map with a colour bar (14,400 cells are 1.2 MB as SVG rectangles).

use std::path::Path;

use anyhow::Context;
use image::{Rgb, RgbImage};
use imageproc::drawing::{
    draw_filled_circle_mut, draw_filled_rect_mut, draw_hollow_rect_mut, draw_line_segment_mut,
};
use imageproc::rect::Rect;
use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use shared::config::Config;

use super::sources::Expert;
use crate::scenario::cubesat;

/// One recorded sample of a trial.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Sample {
    /// Time (s).
    pub t: f64,
    /// Remote TCP position (m).
    pub p: [f64; 3],
    /// `|f_VF|` from the latest telemetry (N).
    pub f_vf: f64,
    /// Contact normal force (N).
    pub f_contact: f64,
    /// Input handle position, input frame (m).
    pub handle: [f64; 3],
    /// Operator phase.
    pub phase: super::operator::Phase,
}

/// The samples as CSV (`samples.csv`), for plotting elsewhere.
///
/// # Errors
/// File errors.
pub(crate) fn csv(file: &Path, samples: &[Sample]) -> anyhow::Result<()> {
    let mut w = csv::Writer::from_path(file).context("samples.csv")?;
    w.write_record([
        "t_s",
        "x_m",
        "y_m",
        "z_m",
        "handle_x_m",
        "handle_y_m",
        "handle_z_m",
        "f_vf_n",
        "f_contact_n",
        "phase",
    ])?;
    for s in samples {
        w.write_record([
            format!("{:.3}", s.t),
            format!("{:.6}", s.p[0]),
            format!("{:.6}", s.p[1]),
            format!("{:.6}", s.p[2]),
            format!("{:.6}", s.handle[0]),
            format!("{:.6}", s.handle[1]),
            format!("{:.6}", s.handle[2]),
            format!("{:.4}", s.f_vf),
            format!("{:.4}", s.f_contact),
            format!("{:?}", s.phase),
        ])?;
    }
    w.flush()?;
    Ok(())
}

fn err(e: impl std::fmt::Display) -> anyhow::Error {
    anyhow::anyhow!("plot: {e}")
}

type Svg<'a> = DrawingArea<SVGBackend<'a>, Shift>;
type Chart<'a, 'b> = ChartContext<'a, SVGBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// A white SVG canvas of `size` px with one chart on it: caption, axes over `x` × `y`, mesh and
/// axis descriptions.
fn chart<'a, 'b>(
    root: &'a Svg<'b>,
    caption: &str,
    caption_px: u32,
    (x, y): (std::ops::Range<f64>, std::ops::Range<f64>),
    (x_desc, y_desc): (&str, &str),
) -> anyhow::Result<Chart<'a, 'b>> {
    root.fill(&WHITE).map_err(err)?;
    let mut chart = ChartBuilder::on(root)
        .caption(caption, ("sans-serif", caption_px))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(x, y)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc(y_desc)
        .draw()
        .map_err(err)?;
    Ok(chart)
}

/// Draws the legend of the labelled series and writes the file.
fn legend_and_present<'a, 'b: 'a>(chart: &mut Chart<'a, 'b>, root: &Svg<'b>) -> anyhow::Result<()> {
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(err)?;
    root.present().map_err(err)
}

/// A legend entry: a short line in `style`.
fn legend_line<S: Into<ShapeStyle> + Copy>(
    style: S,
) -> impl Fn((i32, i32)) -> PathElement<(i32, i32)> {
    move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style)
}

/// End-effector path in the xy-plane over the backplane, connectors drawn (mm).
pub(crate) fn path(file: &Path, samples: &[Sample], target: char) -> anyhow::Result<()> {
    let root = SVGBackend::new(file, (800, 700)).into_drawing_area();
    let [cx, cy, _] = cubesat::BOARD_CENTRE;
    let mm = |v: f64| v * 1e3;
    let (x0, x1) = (mm(cx - 0.15), mm(cx + 0.15));
    let (y0, y1) = (mm(cy - 0.13), mm(cy + 0.13));
    let mut chart = chart(
        &root,
        "Remote TCP path over the backplane (top view)",
        20,
        (x0..x1, y0..y1),
        ("x (mm)", "y (mm)"),
    )?;
    let [bw, bh] = cubesat::BOARD_SIZE;
    chart
        .draw_series(std::iter::once(Rectangle::new(
            [
                (mm(cx - bw / 2.0), mm(cy - bh / 2.0)),
                (mm(cx + bw / 2.0), mm(cy + bh / 2.0)),
            ],
            RGBColor(200, 230, 200).filled(),
        )))
        .map_err(err)?;
    for c in cubesat::connectors() {
        let [w, h] = cubesat::CONNECTOR_SIZE;
        let color = if c.damaged {
            RED
        } else if c.name == target {
            BLUE
        } else {
            RGBColor(90, 90, 90)
        };
        chart
            .draw_series(std::iter::once(Rectangle::new(
                [
                    (mm(c.centre[0] - w / 2.0), mm(c.centre[1] - h / 2.0)),
                    (mm(c.centre[0] + w / 2.0), mm(c.centre[1] + h / 2.0)),
                ],
                color.filled(),
            )))
            .map_err(err)?;
        let label = format!("{}{}", c.name, if c.rotated { " (180°)" } else { "" });
        chart
            .draw_series(std::iter::once(Text::new(
                label,
                (
                    mm(c.centre[0] - w / 2.0),
                    mm(c.centre[1] + h / 2.0 + 4.0e-3),
                ),
                ("sans-serif", 14),
            )))
            .map_err(err)?;
    }
    chart
        .draw_series(LineSeries::new(
            samples.iter().map(|s| (mm(s.p[0]), mm(s.p[1]))),
            BLACK.stroke_width(1),
        ))
        .map_err(err)?
        .label("TCP path")
        .legend(legend_line(BLACK));
    if let (Some(a), Some(b)) = (samples.first(), samples.last()) {
        chart
            .draw_series([
                Circle::new((mm(a.p[0]), mm(a.p[1])), 5, GREEN.filled()),
                Circle::new((mm(b.p[0]), mm(b.p[1])), 5, MAGENTA.filled()),
            ])
            .map_err(err)?;
    }
    legend_and_present(&mut chart, &root)
}

/// Fixture force `|f_VF|` and contact normal force over time.
pub(crate) fn force(file: &Path, samples: &[Sample]) -> anyhow::Result<()> {
    let root = SVGBackend::new(file, (900, 500)).into_drawing_area();
    let t1 = samples.last().map_or(1.0, |s| s.t.max(1e-3));
    let fmax = samples
        .iter()
        .map(|s| s.f_vf.max(s.f_contact))
        .fold(1.0, f64::max)
        * 1.1;
    let mut chart = chart(
        &root,
        "Fixture force |f_VF| (telemetry) and contact force",
        20,
        (0.0..t1, 0.0..fmax),
        ("t (s)", "force (N)"),
    )?;
    chart
        .draw_series(LineSeries::new(samples.iter().map(|s| (s.t, s.f_vf)), BLUE))
        .map_err(err)?
        .label("|f_VF|")
        .legend(legend_line(BLUE));
    chart
        .draw_series(LineSeries::new(
            samples.iter().map(|s| (s.t, s.f_contact)),
            RED,
        ))
        .map_err(err)?
        .label("contact normal force")
        .legend(legend_line(RED));
    legend_and_present(&mut chart, &root)
}

/// The raw gate `h_m` of eq. (8) at TCP position `(x, y)` for expert `e`: the end effector at
/// the expert's height and orientation ("distances in all other DoFs equal to 0", Fig. 5), the
/// dead zone of eq. (17) applied to the x/y entries of `log_xee(μ_m)`.
pub(crate) fn gate(cfg: &Config, e: &Expert, x: f64, y: f64) -> f64 {
    let mut dx = e.mean.position.x - x;
    let mut dy = e.mean.position.y - y;
    let l_tot = (dx * dx + dy * dy).sqrt();
    let l_crop = l_tot.min(f64::from(cfg.l_dead));
    if l_tot > 0.0 {
        dx -= l_crop * dx / l_tot;
        dy -= l_crop * dy / l_tot;
    }
    let l = f64::from(cfg.l_xyz);
    (-0.5 * (dx * dx + dy * dy) / (l * l)).exp() + f64::from(cfg.gamma)
}

fn colormap(v: f64) -> Rgb<u8> {
    // Dark blue → teal → yellow (a viridis-like ramp).
    let v = v.clamp(0.0, 1.0);
    let lerp = |a: f64, b: f64, t: f64| (a + (b - a) * t) as u8;
    if v < 0.5 {
        let t = v * 2.0;
        Rgb([
            lerp(68.0, 33.0, t),
            lerp(1.0, 145.0, t),
            lerp(84.0, 140.0, t),
        ])
    } else {
        let t = (v - 0.5) * 2.0;
        Rgb([
            lerp(33.0, 253.0, t),
            lerp(145.0, 231.0, t),
            lerp(140.0, 37.0, t),
        ])
    }
}

/// Layout of the gating heat map (px): `CELLS`² cells of `CELL` px, margins for the axes, the
/// colour bar right of the map.
mod layout {
    pub(crate) const CELLS: u32 = 120;
    pub(crate) const CELL: u32 = 5;
    pub(crate) const MAP: u32 = CELLS * CELL;
    pub(crate) const LEFT: u32 = 100;
    pub(crate) const TOP: u32 = 80;
    pub(crate) const BAR_X: u32 = LEFT + MAP + 40;
    pub(crate) const BAR_W: u32 = 24;
    pub(crate) const WIDTH: u32 = BAR_X + BAR_W + 90;
    pub(crate) const HEIGHT: u32 = TOP + MAP + 70;
    /// Scale of the 8×8 font: 16 px glyphs.
    pub(crate) const FONT: u32 = 2;
}

const INK: Rgb<u8> = Rgb([0, 0, 0]);
const PAPER: Rgb<u8> = Rgb([255, 255, 255]);

/// Width of `s` in the heat map's font (px).
fn text_width(s: &str) -> i32 {
    (s.chars().count() as u32 * 8 * layout::FONT) as i32
}

/// Writes `s` in the 8×8 font at [`layout::FONT`]× from the top-left corner `(x, y)`, or with
/// `up` turned a quarter turn counter-clockwise from the bottom-left corner (read bottom to
/// top). Characters outside ASCII are drawn as `?`; pixels off the image are left out.
fn text(img: &mut RgbImage, s: &str, (x, y): (i32, i32), up: bool) {
    let font = &font8x8::legacy::BASIC_LEGACY;
    let g = layout::FONT as i32;
    for (k, ch) in s.chars().enumerate() {
        let glyph = font.get(ch as usize).unwrap_or(&font[usize::from(b'?')]);
        for (row, bits) in glyph.iter().enumerate() {
            for col in (0..8).filter(|c| bits >> c & 1 == 1) {
                // Along and across the line of text, in pixels.
                let (along, across) = ((k as i32 * 8 + col) * g, row as i32 * g);
                for (da, dc) in (0..g).flat_map(|a| (0..g).map(move |c| (a, c))) {
                    let (px, py) = if up {
                        (x + across + dc, y - along - da)
                    } else {
                        (x + along + da, y + across + dc)
                    };
                    if let (Ok(px), Ok(py)) = (u32::try_from(px), u32::try_from(py))
                        && px < img.width()
                        && py < img.height()
                    {
                        img.put_pixel(px, py, INK);
                    }
                }
            }
        }
    }
}

/// The multiples of `step` in `[lo, hi]`.
fn ticks(lo: f64, hi: f64, step: f64) -> Vec<f64> {
    let k0 = (lo / step - 1e-9).ceil() as i64;
    let k1 = (hi / step + 1e-9).floor() as i64;
    (k0..=k1).map(|k| k as f64 * step).collect()
}

/// A tick mark from `a` to `b` with `label` centred on `at`.
fn tick(img: &mut RgbImage, (a, b): ((f32, f32), (f32, f32)), label: &str, at: (i32, i32)) {
    draw_line_segment_mut(img, a, b, INK);
    text(img, label, at, false);
}

/// Heat map of `max_m h_m(x, y)` (eq. (8) with the dead zone of eq. (17)) for the experts of
/// the last camera frame sent, over the backplane: PNG, with axes in mm and a colour bar.
/// Connector outlines (the damaged E in red) and the experts' means (white dots) for
/// orientation.
///
/// # Errors
/// File or encoding errors.
pub(crate) fn gating(file: &Path, cfg: &Config, experts: &[Expert]) -> anyhow::Result<()> {
    use layout::*;
    let [cx, cy, _] = cubesat::BOARD_CENTRE;
    let half = 0.07;
    let mut img = RgbImage::from_pixel(WIDTH, HEIGHT, PAPER);
    let step = 2.0 * half / CELLS as f64;
    for i in 0..CELLS {
        for j in 0..CELLS {
            let x = cx - half + (i as f64 + 0.5) * step;
            let y = cy - half + (j as f64 + 0.5) * step;
            let h = experts
                .iter()
                .map(|e| gate(cfg, e, x, y))
                .fold(0.0, f64::max);
            let (u, v) = (LEFT + i * CELL, TOP + (CELLS - 1 - j) * CELL);
            let cell = Rect::at(u as i32, v as i32).of_size(CELL, CELL);
            draw_filled_rect_mut(&mut img, cell, colormap(h));
        }
    }
    // World (m) to pixel, y up.
    let (x0, y1) = (cx - half, cy + half);
    let scale = MAP as f64 / (2.0 * half);
    let to_px = |x: f64, y: f64| {
        (
            LEFT as f64 + (x - x0) * scale,
            TOP as f64 + (y1 - y) * scale,
        )
    };
    let [w, h] = cubesat::CONNECTOR_SIZE;
    for c in cubesat::connectors() {
        let (l, t) = to_px(c.centre[0] - w / 2.0, c.centre[1] + h / 2.0);
        let (r, b) = to_px(c.centre[0] + w / 2.0, c.centre[1] - h / 2.0);
        let (l, t) = (l.round() as i32, t.round() as i32);
        let size = ((r.round() as i32 - l).max(1), (b.round() as i32 - t).max(1));
        let outline = Rect::at(l, t).of_size(size.0 as u32, size.1 as u32);
        let colour = if c.damaged { Rgb([255, 0, 0]) } else { PAPER };
        draw_hollow_rect_mut(&mut img, outline, colour);
    }
    for e in experts {
        let (u, v) = to_px(e.mean.position.x, e.mean.position.y);
        let inside = |p: f64, lo: u32| (lo as f64..(lo + MAP) as f64).contains(&p);
        if inside(u, LEFT) && inside(v, TOP) {
            draw_filled_circle_mut(&mut img, (u.round() as i32, v.round() as i32), 3, PAPER);
        }
    }
    let frame = Rect::at(LEFT as i32 - 1, TOP as i32 - 1).of_size(MAP + 2, MAP + 2);
    draw_hollow_rect_mut(&mut img, frame, INK);
    // Axes in mm, ticks every 20 mm.
    let glyph = (8 * FONT) as i32;
    let (map_bottom, map_left) = ((TOP + MAP) as f32, LEFT as f32);
    for mm in ticks((cx - half) * 1e3, (cx + half) * 1e3, 20.0) {
        let u = to_px(mm / 1e3, 0.0).0 as f32;
        let label = format!("{mm:.0}");
        let at = (u as i32 - text_width(&label) / 2, map_bottom as i32 + 10);
        tick(
            &mut img,
            ((u, map_bottom), (u, map_bottom + 6.0)),
            &label,
            at,
        );
    }
    for mm in ticks((cy - half) * 1e3, (cy + half) * 1e3, 20.0) {
        let v = to_px(0.0, mm / 1e3).1 as f32;
        let label = format!("{mm:.0}");
        let at = (LEFT as i32 - 10 - text_width(&label), v as i32 - glyph / 2);
        tick(
            &mut img,
            ((map_left - 7.0, v), (map_left - 1.0, v)),
            &label,
            at,
        );
    }
    let x_desc = "x (mm)";
    let centre = (LEFT + MAP / 2) as i32;
    text(
        &mut img,
        x_desc,
        (centre - text_width(x_desc) / 2, (TOP + MAP) as i32 + 36),
        false,
    );
    let y_desc = "y (mm)";
    let middle = (TOP + MAP / 2) as i32 + text_width(y_desc) / 2;
    text(&mut img, y_desc, (LEFT as i32 - 90, middle), true);
    // Colour bar: 0 at the bottom, 1 at the top (h = 1 inside the dead zone).
    for row in 0..MAP {
        let v = 1.0 - (row as f64 + 0.5) / MAP as f64;
        let line = Rect::at(BAR_X as i32, (TOP + row) as i32).of_size(BAR_W, 1);
        draw_filled_rect_mut(&mut img, line, colormap(v));
    }
    let bar = Rect::at(BAR_X as i32 - 1, TOP as i32 - 1).of_size(BAR_W + 2, MAP + 2);
    draw_hollow_rect_mut(&mut img, bar, INK);
    let bar_right = (BAR_X + BAR_W) as f32;
    for k in 0..=5 {
        let value = f64::from(k) * 0.2;
        let v = TOP as f32 + ((1.0 - value) * MAP as f64) as f32;
        let at = (bar_right as i32 + 10, v as i32 - glyph / 2);
        tick(
            &mut img,
            ((bar_right, v), (bar_right + 6.0, v)),
            &format!("{value:.1}"),
            at,
        );
    }
    let bar_title = "h";
    let title_at = (BAR_X + BAR_W / 2) as i32 - text_width(bar_title) / 2;
    text(
        &mut img,
        bar_title,
        (title_at, TOP as i32 - glyph - 8),
        false,
    );
    let caption = [
        "Gating weights max_m h_m (eq. 8)".to_string(),
        if experts.is_empty() {
            "no vision experts in this run".to_string()
        } else {
            format!("dead zone eq. 17, {} experts (dots)", experts.len())
        },
    ];
    for (line, s) in caption.iter().enumerate() {
        let at = (centre - text_width(s) / 2, 12 + line as i32 * (glyph + 8));
        text(&mut img, s, at, false);
    }
    img.save_with_format(file, image::ImageFormat::Png)
        .map_err(err)
}

/// The weight each guide had over time (seed 001 eq. (21) `p_n` or eq. (23) `h_n p_n`, from
/// the firmware's `GuideTelemetry`), one line per guide: which guide the end effector
/// belonged to while the operator carried each disc (`pick-place` scenario).
///
/// # Errors
/// Drawing or file errors, or rows whose width differs from `names`.
pub(crate) fn guide_weights(
    file: &Path,
    t: &[f64],
    weights: &[Vec<f64>],
    names: &[String],
) -> anyhow::Result<()> {
    if t.len() != weights.len() || weights.iter().any(|w| w.len() != names.len()) {
        anyhow::bail!(
            "guide_weights: {} times, {} rows, {} guides",
            t.len(),
            weights.len(),
            names.len()
        );
    }
    let root = SVGBackend::new(file, (900, 400)).into_drawing_area();
    let t1 = t.last().map_or(1.0, |x| x.max(1e-3));
    let mut chart = chart(
        &root,
        "Guide weights (GuideTelemetry)",
        20,
        (0.0..t1, 0.0..1.05),
        ("t (s)", "weight"),
    )?;
    for (g, name) in names.iter().enumerate() {
        let colour = Palette99::pick(g).to_rgba();
        chart
            .draw_series(LineSeries::new(
                t.iter().zip(weights).map(|(&x, w)| (x, w[g])),
                colour,
            ))
            .map_err(err)?
            .label(name.as_str())
            .legend(legend_line(colour));
    }
    legend_and_present(&mut chart, &root)
}

/// The samples and the three plots into `dir`.
///
/// # Errors
/// Drawing or file errors.
pub(crate) fn write_all(
    dir: &Path,
    samples: &[Sample],
    target: char,
    cfg: &Config,
    experts: &[Expert],
) -> anyhow::Result<()> {
    csv(&dir.join("samples.csv"), samples)?;
    path(&dir.join("path.svg"), samples, target).context("path.svg")?;
    force(&dir.join("force.svg"), samples).context("force.svg")?;
    gating(&dir.join("gating.png"), cfg, experts).context("gating.png")?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Matrix6;

    /// Connector F and one expert at its contact pose.
    fn expert_at_f() -> (cubesat::Connector, Expert) {
        let f = cubesat::connector('F').unwrap();
        let e = Expert {
            id: 1,
            mean: f.contact(),
            cov: Matrix6::identity(),
        };
        (f, e)
    }

    #[test]
    fn gate_has_a_dead_zone_plateau() {
        let cfg = Config::default();
        let (f, e) = expert_at_f();
        let [x, y, _] = f.centre;
        assert!((gate(&cfg, &e, x, y) - 1.0).abs() < 1e-12);
        assert!(
            (gate(&cfg, &e, x + 4e-3, y) - 1.0).abs() < 1e-12,
            "inside l_dead"
        );
        let d = 0.06 + 5e-3;
        assert!(
            (gate(&cfg, &e, x + d, y) - (-0.5f64).exp()).abs() < 1e-6,
            "one l past the dead zone"
        );
    }

    #[test]
    fn gating_png_has_the_map_and_a_colour_bar() {
        use layout::*;
        let cfg = Config::default();
        let (_, e) = expert_at_f();
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("gating.png");
        gating(&file, &cfg, &[e]).unwrap();
        let img = image::open(&file).unwrap().to_rgb8();
        assert_eq!((img.width(), img.height()), (WIDTH, HEIGHT));
        // Colour bar: 1 at the top, 0 at the bottom.
        let bar = BAR_X + BAR_W / 2;
        let half_row = 0.5 / MAP as f64;
        assert_eq!(img.get_pixel(bar, TOP), &colormap(1.0 - half_row));
        assert_eq!(img.get_pixel(bar, TOP + MAP - 1), &colormap(half_row));
        // The bottom-left cell: h at its centre.
        let [cx, cy, _] = cubesat::BOARD_CENTRE;
        let c = 0.07 / CELLS as f64;
        let corner = img.get_pixel(LEFT + CELL / 2, TOP + MAP - CELL / 2 - 1);
        assert_eq!(
            corner,
            &colormap(gate(&cfg, &e, cx - 0.07 + c, cy - 0.07 + c))
        );
        // Text was written (the caption's first line).
        assert!((0..TOP / 2).any(|y| (0..WIDTH).any(|x| img.get_pixel(x, y) == &INK)));
    }
}
