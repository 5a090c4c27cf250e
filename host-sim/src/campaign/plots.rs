//! The plots of a campaign (SVG, plotters): completion times per condition as box plots over
//! jittered points, success rates with Wilson intervals, and per-seed paired differences.
//!
//! Every observation is drawn, not only a summary: a campaign has tens of seeds, few enough to
//! show each, and a box alone hides bimodal times (Weissgerber et al. 2015, "Beyond bar and
//! line graphs"). The jitter is a fixed low-discrepancy sequence, so the same campaign gives
//! the same file.

use std::ops::Range;
use std::path::{Path, PathBuf};

use plotters::coord::ranged1d::{DefaultFormatting, KeyPointHint, Ranged};
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

use super::stats::{self, Interval};

/// One condition of a campaign.
#[derive(Debug, Clone, PartialEq)]
pub struct ConditionSeries {
    /// The condition's name (axis label).
    pub name: String,
    /// Completion times (s) of the successful trials only.
    pub times: Vec<f64>,
    /// Successful trials.
    pub successes: u64,
    /// All trials.
    pub n: u64,
    /// Confidence interval of the success rate (e.g. [`stats::wilson`]).
    pub ci: Interval,
}

/// Per-seed differences between two conditions.
#[derive(Debug, Clone, PartialEq)]
pub struct PairedSeries {
    /// The first condition.
    pub a: String,
    /// The second condition.
    pub b: String,
    /// `a − b` on each seed on which both have a value (e.g. both succeeded).
    pub diffs: Vec<f64>,
}

/// Why a plot was not written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PlotError {
    /// No series given.
    #[error("nothing to plot")]
    Empty,
    /// A time or difference is NaN or infinite.
    #[error("{series}: value {index} is {value}, not a finite number")]
    NonFinite {
        /// The series' label.
        series: String,
        /// Position of the value.
        index: usize,
        /// The value.
        value: f64,
    },
    /// A success count that is no proportion (`n = 0` or more successes than trials).
    #[error("{series}: {successes} successes of {n} trials")]
    BadCount {
        /// The condition.
        series: String,
        /// Successes given.
        successes: u64,
        /// Trials given.
        n: u64,
    },
    /// A success-rate interval that is not `0 ≤ lo ≤ hi ≤ 1`.
    #[error("{series}: interval [{lo}, {hi}] is not within [0, 1]")]
    BadInterval {
        /// The condition.
        series: String,
        /// Lower bound given.
        lo: f64,
        /// Upper bound given.
        hi: f64,
    },
    /// plotters failed to draw or write the file.
    #[error("{path}: {reason}")]
    Draw {
        /// The file.
        path: PathBuf,
        /// plotters' message.
        reason: String,
    },
}

/// Result of this module.
pub type Result<T> = std::result::Result<T, PlotError>;

type Svg<'a> = DrawingArea<SVGBackend<'a>, plotters::coord::Shift>;
type Chart<'a, 'b> = ChartContext<'a, SVGBackend<'b>, Cartesian2d<Categories, RangedCoordf64>>;

/// An x axis of `k` categories at 0, 1, …, k − 1 over [−½, k − ½]: continuous, so boxes and
/// jitter take fractional positions, with one tick (and label) per category.
struct Categories {
    axis: RangedCoordf64,
    k: usize,
}

impl Categories {
    fn new(k: usize) -> Self {
        Self {
            axis: (-0.5..k as f64 - 0.5).into(),
            k,
        }
    }
}

impl Ranged for Categories {
    type FormatOption = DefaultFormatting;
    type ValueType = f64;

    fn map(&self, value: &f64, limit: (i32, i32)) -> i32 {
        self.axis.map(value, limit)
    }

    fn key_points<H: KeyPointHint>(&self, hint: H) -> Vec<f64> {
        if hint.weight().allow_light_points() {
            Vec::new()
        } else {
            (0..self.k).map(|i| i as f64).collect()
        }
    }

    fn range(&self) -> Range<f64> {
        self.axis.range()
    }
}

/// Maps a plotters result to [`PlotError::Draw`] for `path`.
trait OrDraw<T> {
    fn or_draw(self, path: &Path) -> Result<T>;
}

impl<T, E: std::fmt::Display> OrDraw<T> for std::result::Result<T, E> {
    fn or_draw(self, path: &Path) -> Result<T> {
        self.map_err(|e| PlotError::Draw {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })
    }
}

fn check_values(series: &str, xs: &[f64]) -> Result<()> {
    match xs.iter().position(|x| !x.is_finite()) {
        Some(index) => Err(PlotError::NonFinite {
            series: series.to_owned(),
            index,
            value: xs[index],
        }),
        None => Ok(()),
    }
}

/// Horizontal offset of the `j`-th point of a category, in (−width/2, width/2): the additive
/// recurrence `frac(½ + j/φ)` (a Weyl sequence) spreads any number of points evenly and
/// deterministically, without a random generator.
fn jitter(j: usize, width: f64) -> f64 {
    const INV_PHI: f64 = 0.618_033_988_749_894_8;
    ((0.5 + j as f64 * INV_PHI).fract() - 0.5) * width
}

/// `[lo, hi]` widened by 8 % of its span on each side (by 1 if it is a point).
fn padded(lo: f64, hi: f64) -> Range<f64> {
    let span = hi - lo;
    if span > 0.0 {
        (lo - 0.08 * span)..(hi + 0.08 * span)
    } else {
        (lo - 1.0)..(hi + 1.0)
    }
}

/// A white canvas with one chart: one category per label at x = 0, 1, …, labelled on the x
/// axis, and the value axis `y`.
fn category_chart<'a, 'b>(
    root: &'a Svg<'b>,
    path: &Path,
    title: &str,
    labels: &[String],
    y: Range<f64>,
    y_desc: &str,
) -> Result<Chart<'a, 'b>> {
    root.fill(&WHITE).or_draw(path)?;
    let x = Categories::new(labels.len());
    let mut chart = ChartBuilder::on(root)
        .caption(title, ("sans-serif", 20))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(x, y)
        .or_draw(path)?;
    let label = |v: &f64| {
        let i = v.round();
        if i >= 0.0 && (v - i).abs() < 1e-6 {
            labels.get(i as usize).cloned().unwrap_or_default()
        } else {
            String::new()
        }
    };
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_label_formatter(&label)
        .x_label_style(("sans-serif", 14))
        .y_desc(y_desc)
        .draw()
        .or_draw(path)?;
    Ok(chart)
}

/// Text centred above `at` (data coordinates).
fn centred_text(
    chart: &mut Chart<'_, '_>,
    path: &Path,
    text: String,
    at: (f64, f64),
    colour: RGBColor,
) -> Result<()> {
    use plotters::style::text_anchor::{HPos, Pos, VPos};
    let style = TextStyle::from(("sans-serif", 14).into_font())
        .color(&colour)
        .pos(Pos::new(HPos::Center, VPos::Bottom));
    chart
        .draw_series(std::iter::once(Text::new(text, at, style)))
        .or_draw(path)?;
    Ok(())
}

const GREY: RGBColor = RGBColor(120, 120, 120);

/// A canvas wide enough for `k` categories.
fn canvas(path: &Path, k: usize) -> Svg<'_> {
    let width = (160 * k.min(15) as u32 + 160).max(560);
    SVGBackend::new(path, (width, 520)).into_drawing_area()
}

/// Completion times per condition: a Tukey box plot (quartiles, median, whiskers to the
/// furthest time within 1.5 IQR of the box; Tukey 1977) over every successful trial's time as
/// a jittered point. A condition without successes keeps its place on the axis, empty.
///
/// # Errors
/// [`PlotError::Empty`] without conditions, [`PlotError::NonFinite`] for a NaN or infinite
/// time, [`PlotError::Draw`].
pub fn time_box_strip(path: &Path, title: &str, series: &[ConditionSeries]) -> Result<()> {
    if series.is_empty() {
        return Err(PlotError::Empty);
    }
    for s in series {
        check_values(&s.name, &s.times)?;
    }
    let all = series.iter().flat_map(|s| s.times.iter().copied());
    let (lo, hi) = all.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), t| {
        (a.min(t), b.max(t))
    });
    let y = if lo.is_finite() {
        padded(lo, hi)
    } else {
        0.0..1.0
    };
    let labels: Vec<String> = series.iter().map(|s| s.name.clone()).collect();
    let root = canvas(path, series.len());
    let y_mid = 0.5 * (y.start + y.end);
    let mut chart = category_chart(&root, path, title, &labels, y, "completion time (s)")?;
    for (i, s) in series.iter().enumerate() {
        let x = i as f64;
        let colour = Palette99::pick(i).to_rgba();
        if s.times.is_empty() {
            centred_text(&mut chart, path, "no successes".into(), (x, y_mid), GREY)?;
        }
        if let Ok(d) = stats::describe(&s.times) {
            let iqr = d.q3 - d.q1;
            let (fence_lo, fence_hi) = (d.q1 - 1.5 * iqr, d.q3 + 1.5 * iqr);
            let within = s
                .times
                .iter()
                .copied()
                .filter(|t| (fence_lo..=fence_hi).contains(t));
            let (w_lo, w_hi) = within.fold((d.q1, d.q3), |(a, b), t| (a.min(t), b.max(t)));
            let line = BLACK.stroke_width(1);
            chart
                .draw_series([
                    Rectangle::new(
                        [(x - 0.25, d.q1), (x + 0.25, d.q3)],
                        colour.mix(0.25).filled(),
                    ),
                    Rectangle::new([(x - 0.25, d.q1), (x + 0.25, d.q3)], line),
                ])
                .or_draw(path)?;
            let segments = [
                vec![(x - 0.25, d.median), (x + 0.25, d.median)],
                vec![(x, d.q3), (x, w_hi)],
                vec![(x, d.q1), (x, w_lo)],
                vec![(x - 0.1, w_hi), (x + 0.1, w_hi)],
                vec![(x - 0.1, w_lo), (x + 0.1, w_lo)],
            ];
            chart
                .draw_series(segments.into_iter().enumerate().map(|(j, pts)| {
                    PathElement::new(pts, if j == 0 { BLACK.stroke_width(3) } else { line })
                }))
                .or_draw(path)?;
        }
        chart
            .draw_series(
                s.times.iter().enumerate().map(|(j, &t)| {
                    Circle::new((x + jitter(j, 0.4), t), 3, colour.mix(0.8).filled())
                }),
            )
            .or_draw(path)?;
    }
    root.present().or_draw(path)
}

/// Success rate per condition as a bar with its confidence interval as an error bar and the
/// count `k/n` above it. The bars start at 0, so their heights compare as proportions.
///
/// # Errors
/// [`PlotError::Empty`], [`PlotError::BadCount`] for `n = 0` or `successes > n`,
/// [`PlotError::BadInterval`], [`PlotError::Draw`].
pub fn success_bars(path: &Path, title: &str, series: &[ConditionSeries]) -> Result<()> {
    if series.is_empty() {
        return Err(PlotError::Empty);
    }
    for s in series {
        if s.n == 0 || s.successes > s.n {
            return Err(PlotError::BadCount {
                series: s.name.clone(),
                successes: s.successes,
                n: s.n,
            });
        }
        let (lo, hi) = (s.ci.lo, s.ci.hi);
        if !(0.0 <= lo && lo <= hi && hi <= 1.0) {
            return Err(PlotError::BadInterval {
                series: s.name.clone(),
                lo,
                hi,
            });
        }
    }
    let labels: Vec<String> = series.iter().map(|s| s.name.clone()).collect();
    let root = canvas(path, series.len());
    let level = series[0].ci.level;
    let y_desc = if series.iter().all(|s| s.ci.level == level) {
        format!("success rate ({:.0} % CI)", level * 100.0)
    } else {
        "success rate (CI)".to_owned()
    };
    let mut chart = category_chart(&root, path, title, &labels, 0.0..1.12, &y_desc)?;
    for (i, s) in series.iter().enumerate() {
        let x = i as f64;
        let rate = s.successes as f64 / s.n as f64;
        let colour = Palette99::pick(i).to_rgba();
        chart
            .draw_series([
                Rectangle::new([(x - 0.3, 0.0), (x + 0.3, rate)], colour.mix(0.5).filled()),
                Rectangle::new([(x - 0.3, 0.0), (x + 0.3, rate)], BLACK.stroke_width(1)),
            ])
            .or_draw(path)?;
        let (lo, hi) = (s.ci.lo, s.ci.hi);
        chart
            .draw_series([
                PathElement::new(vec![(x, lo), (x, hi)], BLACK.stroke_width(2)),
                PathElement::new(vec![(x - 0.08, lo), (x + 0.08, lo)], BLACK.stroke_width(2)),
                PathElement::new(vec![(x - 0.08, hi), (x + 0.08, hi)], BLACK.stroke_width(2)),
            ])
            .or_draw(path)?;
        centred_text(
            &mut chart,
            path,
            format!("{}/{}", s.successes, s.n),
            (x, (hi + 0.02).min(1.1)),
            BLACK,
        )?;
    }
    root.present().or_draw(path)
}

/// Per-seed differences `a − b` for each pair of conditions: every difference as a jittered
/// point, the median as a bar, and the zero line — how many seeds lie on either side of it is
/// what the sign and signed-rank tests judge.
///
/// # Errors
/// [`PlotError::Empty`], [`PlotError::NonFinite`], [`PlotError::Draw`].
pub fn paired_differences(path: &Path, title: &str, pairs: &[PairedSeries]) -> Result<()> {
    if pairs.is_empty() {
        return Err(PlotError::Empty);
    }
    let labels: Vec<String> = pairs.iter().map(|p| format!("{} − {}", p.a, p.b)).collect();
    for (p, label) in pairs.iter().zip(&labels) {
        check_values(label, &p.diffs)?;
    }
    let (lo, hi) = pairs
        .iter()
        .flat_map(|p| p.diffs.iter().copied())
        .fold((0.0f64, 0.0f64), |(a, b), d| (a.min(d), b.max(d)));
    let root = canvas(path, pairs.len());
    let y = padded(lo, hi);
    let y_mid = 0.5 * (y.start + y.end);
    let mut chart = category_chart(&root, path, title, &labels, y, "per-seed difference")?;
    let k = pairs.len() as f64;
    chart
        .draw_series(std::iter::once(PathElement::new(
            vec![(-0.5, 0.0), (k - 0.5, 0.0)],
            GREY.stroke_width(1),
        )))
        .or_draw(path)?;
    for (i, p) in pairs.iter().enumerate() {
        let x = i as f64;
        let colour = Palette99::pick(i).to_rgba();
        chart
            .draw_series(
                p.diffs.iter().enumerate().map(|(j, &d)| {
                    Circle::new((x + jitter(j, 0.4), d), 3, colour.mix(0.8).filled())
                }),
            )
            .or_draw(path)?;
        if p.diffs.is_empty() {
            centred_text(&mut chart, path, "no pairs".into(), (x, y_mid), GREY)?;
        }
        if let Ok(m) = stats::median(&p.diffs) {
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![(x - 0.3, m), (x + 0.3, m)],
                    RED.stroke_width(3),
                )))
                .or_draw(path)?;
        }
    }
    root.present().or_draw(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jitter_is_deterministic_and_bounded() {
        let a: Vec<f64> = (0..100).map(|j| jitter(j, 0.4)).collect();
        let b: Vec<f64> = (0..100).map(|j| jitter(j, 0.4)).collect();
        assert_eq!(a, b);
        assert!(a.iter().all(|x| x.abs() <= 0.2));
        // Spread: both halves get points.
        assert!(a.iter().filter(|&&x| x < 0.0).count() > 40);
    }

    #[test]
    fn padded_handles_a_point() {
        assert_eq!(padded(2.0, 2.0), 1.0..3.0);
        let r = padded(0.0, 10.0);
        assert!(r.start < 0.0 && r.end > 10.0);
    }
}
