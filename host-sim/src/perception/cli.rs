//! `host-sim detect` (Algorithm 1 on any PNG) and `host-sim render` (the synthetic camera).
//!
//! Both are thin: argument parsing and file I/O around [`super::detect::detect`] and
//! [`super::render::render`]. Image loading rules (documented in docs/perception.md):
//! 8-bit grayscale PNGs are used as they are; 16-bit gray is scaled to 8 bits; colour images
//! are converted to luma (Rec. 601) with a note on stderr, or refused with `--strict-gray`.

use std::path::{Path, PathBuf};

use clap::Args;
use image::{DynamicImage, GrayImage, Rgb, RgbImage};
use imageproc::drawing::{draw_filled_circle_mut, draw_line_segment_mut};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use shared::Pose;

use super::camera::Camera;
use super::detect::{self as alg1, Detection, DetectorConfig, PolarityMode, RotatedRect};
use super::error::PerceptionError;
use super::render::{RenderSettings, render};

/// Arguments of `host-sim detect`.
#[derive(Debug, Args)]
pub struct DetectArgs {
    /// The image (PNG; grayscale, or colour converted to luma).
    #[arg(long)]
    pub image: PathBuf,
    /// Camera TOML (intrinsics, optional [mount]); the shipped default when omitted.
    #[arg(long)]
    pub camera: Option<PathBuf>,
    /// TCP pose when the image was taken: "x y z qw qx qy qz" (m, unit quaternion).
    #[arg(long, allow_hyphen_values = true)]
    pub ee_pose: String,
    /// Thresholds T_i, comma or space separated (default 138 ± {0, 12, 24, 36}).
    #[arg(long, allow_hyphen_values = true)]
    pub thresholds: Option<String>,
    /// Known connector top face "length width" (m); default the CubeSat connector.
    #[arg(long)]
    pub connector_size: Option<String>,
    /// Do not look for the polarity mark: angles stay in (−90°, 90°] of the image.
    #[arg(long)]
    pub no_polarity: bool,
    /// Prior of the board's plane: "x y z", the world direction of a connector's TCP z axis
    /// (into the board, e.g. "0 0 -1" for a level board). A rectangle shows no tilt; without
    /// this the detections take the camera's tilt (fronto-parallel assumption).
    #[arg(long, allow_hyphen_values = true)]
    pub board_normal: Option<String>,
    /// Refuse colour images instead of converting them to luma.
    #[arg(long)]
    pub strict_gray: bool,
    /// Where to write the detections (JSON).
    #[arg(long)]
    pub out: PathBuf,
    /// Also write an annotated PNG (rectangles of every threshold, mark direction).
    #[arg(long)]
    pub annotate: Option<PathBuf>,
}

/// Arguments of `host-sim render`.
#[derive(Debug, Args)]
pub struct RenderArgs {
    /// TCP pose: "x y z qw qx qy qz".
    #[arg(long, allow_hyphen_values = true)]
    pub ee_pose: String,
    /// Camera TOML; the shipped default when omitted.
    #[arg(long)]
    pub camera: Option<PathBuf>,
    /// Time (s): drives the lighting drift.
    #[arg(long, default_value_t = 0.0)]
    pub t: f64,
    /// Noise seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output PNG.
    #[arg(long)]
    pub out: PathBuf,
}

/// Parses "x y z qw qx qy qz" (spaces or commas).
///
/// # Errors
/// [`PerceptionError::InvalidPose`].
pub fn parse_pose(s: &str) -> Result<Pose<f64>, PerceptionError> {
    let v = parse_numbers(s).map_err(PerceptionError::InvalidPose)?;
    let a: [f64; 7] = v.try_into().map_err(|v: Vec<f64>| {
        PerceptionError::InvalidPose(format!("{} numbers, need 7", v.len()))
    })?;
    Pose::from_array(a).map_err(|e| PerceptionError::InvalidPose(format!("{e:?}")))
}

fn parse_numbers(s: &str) -> Result<Vec<f64>, String> {
    s.split(|c: char| c == ',' || c.is_whitespace())
        .filter(|t| !t.is_empty())
        .map(|t| t.parse::<f64>().map_err(|e| format!("{t:?}: {e}")))
        .collect()
}

/// Parses a threshold list.
///
/// # Errors
/// [`PerceptionError::InvalidThresholds`] for non-numbers or values outside `1..=254`.
pub fn parse_thresholds(s: &str) -> Result<Vec<u8>, PerceptionError> {
    let v = parse_numbers(s).map_err(PerceptionError::InvalidThresholds)?;
    if v.is_empty() {
        return Err(PerceptionError::InvalidThresholds("empty list".into()));
    }
    v.iter()
        .map(|&x| {
            if x.fract() == 0.0 && (1.0..=254.0).contains(&x) {
                Ok(x as u8)
            } else {
                Err(PerceptionError::InvalidThresholds(format!(
                    "{x} is not an integer in 1..=254"
                )))
            }
        })
        .collect()
}

/// Loads an image as 8-bit grayscale (see the module documentation for the rules).
/// Returns the image and whether it was converted from colour.
///
/// # Errors
/// [`PerceptionError::ImageRead`] for unreadable files, [`PerceptionError::NotGrayscale`]
/// for colour images with `strict`.
pub fn load_gray(path: &Path, strict: bool) -> Result<(GrayImage, bool), PerceptionError> {
    let reader = image::ImageReader::open(path).map_err(|e| PerceptionError::ImageRead {
        path: path.to_path_buf(),
        source: image::ImageError::IoError(e),
    })?;
    gray_from_reader(reader, path, strict)
}

/// [`load_gray`] on the bytes of a file: the format is taken from `path`'s extension and
/// then from the bytes, as [`image::ImageReader::open`] does.
///
/// # Errors
/// As [`load_gray`].
pub fn decode_gray(
    bytes: &[u8],
    path: &Path,
    strict: bool,
) -> Result<(GrayImage, bool), PerceptionError> {
    let mut reader = image::ImageReader::new(std::io::Cursor::new(bytes));
    if let Ok(format) = image::ImageFormat::from_path(path) {
        reader.set_format(format);
    }
    gray_from_reader(reader, path, strict)
}

fn gray_from_reader<R: std::io::BufRead + std::io::Seek>(
    reader: image::ImageReader<R>,
    path: &Path,
    strict: bool,
) -> Result<(GrayImage, bool), PerceptionError> {
    let img = reader
        .with_guessed_format()
        .map_err(|e| PerceptionError::ImageRead {
            path: path.to_path_buf(),
            source: image::ImageError::IoError(e),
        })?
        .decode()
        .map_err(|source| PerceptionError::ImageRead {
            path: path.to_path_buf(),
            source,
        })?;
    match img {
        DynamicImage::ImageLuma8(g) => Ok((g, false)),
        DynamicImage::ImageLuma16(_)
        | DynamicImage::ImageLumaA8(_)
        | DynamicImage::ImageLumaA16(_) => Ok((img.into_luma8(), false)),
        other if strict => Err(PerceptionError::NotGrayscale {
            path: path.to_path_buf(),
            color: format!("{:?}", other.color()),
        }),
        other => Ok((other.into_luma8(), true)),
    }
}

/// One connector in the JSON output of `host-sim detect`.
#[derive(Debug, Serialize)]
pub struct JsonDetection {
    /// Index in this image.
    pub index: usize,
    /// Mean TCP target pose `[x, y, z, qw, qx, qy, qz]`.
    pub mean: [f64; 7],
    /// Calibrated 6×6 covariance (rows), tangent space of the mean.
    pub cov: [[f64; 6]; 6],
    /// Raw eq. (6) covariance before calibration.
    pub raw_cov: [[f64; 6]; 6],
    /// Number of samples (thresholds with a rectangle).
    pub samples: usize,
    /// Pixel rectangle at the threshold nearest to T_nom (angle in degrees, pointing at the
    /// polarity mark when resolved).
    pub rect: JsonRect,
    /// "mark" or "unresolved".
    pub polarity: super::detect::Polarity,
    /// Depth along the optical axis (m).
    pub depth: f64,
}

/// A pixel rectangle in the JSON output.
#[derive(Debug, Serialize)]
pub struct JsonRect {
    /// Centre (px).
    pub center: [f64; 2],
    /// `[long, short]` (px).
    pub size: [f64; 2],
    /// Long-side direction (deg).
    pub angle_deg: f64,
}

/// The JSON document of `host-sim detect`.
#[derive(Debug, Serialize)]
pub struct JsonOutput {
    /// The image file.
    pub image: String,
    /// Image size.
    pub width: u32,
    /// Image size.
    pub height: u32,
    /// Whether a colour image was converted to luma.
    pub converted_from_color: bool,
    /// Thresholds used.
    pub thresholds: Vec<u8>,
    /// The connectors (empty when none was found).
    pub detections: Vec<JsonDetection>,
}

fn rows(m: &nalgebra::Matrix6<f64>) -> [[f64; 6]; 6] {
    core::array::from_fn(|i| core::array::from_fn(|j| m[(i, j)]))
}

fn json_rect(r: &RotatedRect) -> JsonRect {
    JsonRect {
        center: r.center,
        size: r.size,
        angle_deg: r.angle.to_degrees(),
    }
}

/// The JSON form of detections.
pub(crate) fn to_json(d: &[Detection]) -> Vec<JsonDetection> {
    d.iter()
        .enumerate()
        .map(|(index, d)| JsonDetection {
            index,
            mean: d.gaussian.mean().to_array(),
            cov: rows(d.gaussian.cov()),
            raw_cov: rows(&d.raw_cov),
            samples: d.samples,
            rect: json_rect(&d.rect),
            polarity: d.polarity,
            depth: d.depth,
        })
        .collect()
}

/// Draws the detections onto a colour copy of the image: every threshold's rectangle in
/// yellow, the reference rectangle in green, a red dot at the mark end.
pub fn annotate(img: &GrayImage, dets: &[Detection]) -> RgbImage {
    let mut out = DynamicImage::ImageLuma8(img.clone()).into_rgb8();
    let poly = |out: &mut RgbImage, r: &RotatedRect, c: Rgb<u8>| {
        let k = r.corners();
        for i in 0..4 {
            let (a, b) = (k[i], k[(i + 1) % 4]);
            draw_line_segment_mut(out, (a.x as f32, a.y as f32), (b.x as f32, b.y as f32), c);
        }
    };
    for d in dets {
        for r in &d.rects {
            poly(&mut out, &r.rect, Rgb([255, 220, 0]));
        }
        poly(&mut out, &d.rect, Rgb([0, 230, 0]));
        let tip = nalgebra::Vector2::new(d.rect.center[0], d.rect.center[1])
            + d.rect.dir() * (0.5 * d.rect.size[0]);
        draw_filled_circle_mut(&mut out, (tip.x as i32, tip.y as i32), 3, Rgb([255, 0, 0]));
    }
    out
}

fn camera_from(path: &Option<PathBuf>) -> Result<Camera, PerceptionError> {
    match path {
        Some(p) => Camera::from_file(p),
        None => Ok(Camera::default()),
    }
}

/// Runs `host-sim detect`.
///
/// # Errors
/// Any [`PerceptionError`] (bad image, camera file, pose, thresholds), and write failures.
pub fn detect_cmd(args: DetectArgs) -> Result<JsonOutput, PerceptionError> {
    let cam = camera_from(&args.camera)?;
    let x_ee = parse_pose(&args.ee_pose)?;
    let (img, converted) = load_gray(&args.image, args.strict_gray)?;
    if converted {
        eprintln!(
            "host-sim detect: {} is a colour image; converted to luma (Rec. 601)",
            args.image.display()
        );
    }
    let mut cfg = DetectorConfig::default();
    if let Some(t) = &args.thresholds {
        cfg.thresholds = parse_thresholds(t)?;
    }
    if let Some(s) = &args.connector_size {
        let v = parse_numbers(s).map_err(PerceptionError::InvalidConfig)?;
        match v[..] {
            [l, w] if l > 0.0 && w > 0.0 && l.is_finite() && w.is_finite() => {
                cfg.connector_size = [l.max(w), l.min(w)]
            }
            _ => {
                return Err(PerceptionError::InvalidConfig(format!(
                    "connector size {s:?}: need two positive numbers"
                )));
            }
        }
    }
    if args.no_polarity {
        cfg.polarity = PolarityMode::Ignore;
    }
    if let Some(s) = &args.board_normal {
        let v = parse_numbers(s).map_err(PerceptionError::InvalidConfig)?;
        match v[..] {
            [x, y, z]
                if [x, y, z].iter().all(|c| c.is_finite()) && x * x + y * y + z * z > 1e-18 =>
            {
                cfg.board_normal = Some([x, y, z])
            }
            _ => {
                return Err(PerceptionError::InvalidConfig(format!(
                    "board normal {s:?}: need three finite numbers, not all zero"
                )));
            }
        }
    }
    let dets = alg1::detect(&img, &cam, &x_ee, &cfg)?;
    let out = JsonOutput {
        image: args.image.display().to_string(),
        width: img.width(),
        height: img.height(),
        converted_from_color: converted,
        thresholds: cfg.threshold_list()?,
        detections: to_json(&dets),
    };
    let text = serde_json::to_string_pretty(&out)
        .map_err(|e| PerceptionError::InvalidConfig(e.to_string()))?;
    std::fs::write(&args.out, text).map_err(|source| PerceptionError::Io {
        path: args.out.clone(),
        source,
    })?;
    if let Some(p) = &args.annotate {
        annotate(&img, &dets)
            .save(p)
            .map_err(|source| PerceptionError::ImageWrite {
                path: p.clone(),
                source,
            })?;
    }
    Ok(out)
}

/// Runs `host-sim detect` for the CLI: prints one line per connector.
///
/// # Errors
/// As [`detect_cmd`].
pub fn detect(args: DetectArgs) -> anyhow::Result<()> {
    let out_path = args.out.clone();
    let out = detect_cmd(args)?;
    crate::outln!(
        "{} connector(s) in {} -> {}",
        out.detections.len(),
        out.image,
        out_path.display()
    )?;
    for d in &out.detections {
        let m = d.mean;
        crate::outln!(
            "  #{}: p = ({:.4}, {:.4}, {:.4}) m, q = ({:.4}, {:.4}, {:.4}, {:.4}), N = {}, sd_xy = {:.2} mm",
            d.index,
            m[0],
            m[1],
            m[2],
            m[3],
            m[4],
            m[5],
            m[6],
            d.samples,
            1e3 * (0.5 * (d.cov[0][0] + d.cov[1][1])).sqrt()
        )?;
    }
    Ok(())
}

/// Runs `host-sim render`.
///
/// # Errors
/// Bad pose or camera file, write failures.
pub fn render_cmd(args: RenderArgs) -> anyhow::Result<()> {
    let cam = camera_from(&args.camera)?;
    let x_ee = parse_pose(&args.ee_pose)?;
    let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
    let (img, truth) = render(&cam, &RenderSettings::default(), &x_ee, args.t, &mut rng);
    img.save(&args.out)
        .map_err(|source| PerceptionError::ImageWrite {
            path: args.out.clone(),
            source,
        })?;
    let visible: String = truth
        .connectors
        .iter()
        .filter(|c| c.fully_visible)
        .map(|c| c.name)
        .collect();
    crate::outln!(
        "{}: {}x{}, gain {:.3}, fully visible: {}",
        args.out.display(),
        img.width(),
        img.height(),
        truth.gain,
        if visible.is_empty() { "none" } else { &visible }
    )?;
    Ok(())
}
