//! The simulator's file loaders from bytes, and the writers they round-trip with, for the
//! fuzz targets in `fuzz/` (feature `fuzzing`; not part of the simulator's API).
//!
//! Every loader of a user file in this crate reads the file and hands its contents to one
//! parser; the parsers are what is exposed here, so the fuzz targets run exactly the code a
//! file on disk goes through, without touching the file system:
//!
//! | file | loader | parser here |
//! |---|---|---|
//! | pose demonstration CSV (`host-sim train`, `--space pose`) | [`crate::learning::data::read_demo`] | [`parse_demo`] |
//! | numeric CSV (`--space euclidean`, `--means-init`) | [`crate::learning::data::read_numeric`] | [`parse_numeric`] |
//! | guide demonstration CSV (`host-sim guides add`) | [`crate::learning::guides::gmr4::read_path_demo`] | [`parse_path_demo`] |
//! | `model.json` | [`ModelFile::read`] | [`ModelFile::parse`] |
//! | `NAME.guide.json`, `index.json` of a library of guides | `Library::open` | [`parse_guide_file`], [`parse_index`] |
//! | detections JSON (`run --detections`) | `sim::sources::FileVision::open` | [`parse_detections`] |
//! | trajectory table `*.json` / `*.bin` (`run --table`) | `sim::sources::FileTrajectory` | [`parse_table_file`] |
//! | camera TOML (`--camera`) | `perception::camera::Camera::from_file` | [`parse_camera`] |
//! | PNG image (`host-sim detect`) | [`crate::perception::cli::load_gray`] | [`crate::perception::cli::decode_gray`] |
//!
//! The timing report `vf-firmware` writes and the engine reads is
//! `shared_host::timing::TimingReport::parse`.

use std::path::Path;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use shared::Pose;
use shared::wire::table::TrajectorySample;

pub use crate::learning::data::{Demo, Numeric, parse_demo, parse_numeric};
pub use crate::learning::guides::gmr4::{PathDemo, parse_path_demo};
pub use crate::learning::guides::library::GuideFile;
pub use crate::learning::model::ModelFile;
pub use crate::perception::Expert;
pub use crate::perception::camera::Camera;
pub use crate::perception::cli::decode_gray;
use crate::sim::sources::VisionSource;

/// The bytes `host-sim` writes for a pose demonstration.
pub fn write_demo(demo: &Demo) -> Vec<u8> {
    let mut out = Vec::new();
    // Writing into a Vec cannot fail.
    let _ = crate::learning::data::write_demo_to(&mut out, demo);
    out
}

/// The bytes `host-sim` writes for a numeric CSV file.
pub fn write_numeric(columns: &[String], values: &[f64]) -> Vec<u8> {
    let mut out = Vec::new();
    let _ = crate::learning::data::write_numeric_to(&mut out, columns, values);
    out
}

/// The bytes `host-sim guides` writes for a guide demonstration (`t,x,y,z`).
pub fn write_path_demo(demo: &PathDemo) -> Vec<u8> {
    let (cols, values) = crate::learning::guides::demos::path_demo_columns(demo);
    write_numeric(&cols, &values)
}

/// Parses and checks a guide file's text as `Library::open` does for the file at `path`.
///
/// # Errors
/// [`crate::learning::LearnError::CorruptLibrary`].
pub fn parse_guide_file(text: &str, path: &Path) -> crate::learning::Result<GuideFile> {
    crate::learning::guides::library::parse_guide_file(text, path).map(|e| e.file)
}

/// The text the library writes for `file`.
///
/// # Errors
/// serde_json's refusal, as [`crate::learning::LearnError::InvalidModel`].
pub fn guide_file_json(file: &GuideFile) -> crate::learning::Result<String> {
    crate::learning::guides::library::guide_file_json(file)
}

/// Parses and checks an `index.json` text as `Library::open` does.
///
/// # Errors
/// [`crate::learning::LearnError::CorruptLibrary`].
pub fn parse_index(text: &str, path: &Path) -> crate::learning::Result<Vec<String>> {
    crate::learning::guides::library::parse_index(text, path)
}

/// The text the library writes for an index of `guides`.
///
/// # Errors
/// serde_json's refusal, as [`crate::learning::LearnError::InvalidModel`].
pub fn index_json(guides: Vec<String>) -> crate::learning::Result<String> {
    crate::learning::guides::library::index_json(guides)
}

/// Parses a detections file and returns, for each frame time of the file (sorted), the
/// experts the replay serves at that time.
///
/// # Errors
/// Those of `FileVision::open` after reading the file.
pub fn parse_detections(text: &str, path: &Path) -> anyhow::Result<Vec<(f64, Vec<Expert>)>> {
    let mut v = crate::sim::sources::FileVision::parse(text, path)?;
    let times: Vec<f64> = v.frame_times().collect();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let x = Pose::identity();
    times
        .into_iter()
        .map(|t| Ok((t, v.step(&x, t, &mut rng)?)))
        .collect()
}

/// The samples of a trajectory table file (`*.json` text or upload bytes, by `path`'s
/// extension).
///
/// # Errors
/// Those of `FileTrajectory` after reading the file.
pub fn parse_table_file(bytes: &[u8], path: &Path) -> anyhow::Result<Vec<TrajectorySample>> {
    crate::sim::sources::parse_table_file(bytes, path)
}

/// Parses a camera TOML file's text.
///
/// # Errors
/// [`crate::perception::PerceptionError`] as `Camera::from_file`.
pub fn parse_camera(text: &str) -> Result<Camera, crate::perception::PerceptionError> {
    Camera::from_toml_str(text, Path::new("<fuzz>"))
}

/// A camera file's text that [`parse_camera`] reads back as `cam` (to round-trip precision
/// of the mount's quaternion, which the parser normalises).
///
/// # Errors
/// toml's refusal (a non-finite number).
pub fn camera_to_toml(cam: &Camera) -> Result<String, toml::ser::Error> {
    let a = cam.mount.to_array();
    toml::to_string(&crate::perception::camera::CameraFile {
        intrinsics: cam.intrinsics,
        mount: Some(crate::perception::camera::MountFile {
            position: [a[0], a[1], a[2]],
            orientation: [a[3], a[4], a[5], a[6]],
        }),
    })
}
