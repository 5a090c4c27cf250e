//! Where the fixtures' inputs come from: vision experts (seed 000 §IV-A) and the trajectory
//! table (seed 000 §V-A).
//!
//! Two small traits keep the runner independent of the perception and learning modules being
//! built in parallel; wiring one in is an `impl` of a few lines:
//!
//! ```ignore
//! impl VisionSource for perception::Pipeline {
//!     fn name(&self) -> String { "perception".into() }
//!     fn step(&mut self, x_ee: &Pose<f64>, t_s: f64, rng: &mut ChaCha8Rng) -> anyhow::Result<Vec<Expert>> {
//!         Ok(perception::Pipeline::step(self, x_ee, t_s, rng))
//!     }
//! }
//! ```
//!
//! Until they land, the sources here read files: a JSON of detections ([`FileVision`]) and a
//! table file ([`FileTrajectory`]). There is deliberately **no** source that turns the
//! scenario's ground-truth connector poses into "detections": a run without a vision source
//! has no vision experts, and the report says so.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use nalgebra::Matrix6;
use rand_chacha::ChaCha8Rng;
use serde::Deserialize;
use shared::Pose;
use shared::wire::table::{TrajectorySample, TrajectoryTable, decode_table};

/// One vision expert: the perception pipeline's type (one definition for the pipeline, the
/// file replay and the runner).
pub(crate) use crate::perception::Expert;

/// A camera + detector: called once per camera frame with the remote TCP pose.
pub(crate) trait VisionSource {
    /// A short name for the report.
    fn name(&self) -> String;
    /// The experts detected in the camera frame at time `t_s` with the TCP at `x_ee`.
    ///
    /// # Errors
    /// A source that cannot produce a frame (e.g. a broken file).
    fn step(
        &mut self,
        x_ee: &Pose<f64>,
        t_s: f64,
        rng: &mut ChaCha8Rng,
    ) -> anyhow::Result<Vec<Expert>>;
}

/// A provider of the trajectory fixture's table (GMR samples).
pub(crate) trait TrajectorySource {
    /// A short name for the report.
    fn name(&self) -> String;
    /// The table for trial `seed`.
    ///
    /// # Errors
    /// A source that cannot produce a table.
    fn table(&mut self, seed: u64) -> anyhow::Result<Vec<TrajectorySample>>;
}

#[derive(Debug, Clone, Deserialize)]
struct ExpertJson {
    id: u16,
    /// `[x, y, z, qw, qx, qy, qz]`.
    mean: [f64; 7],
    /// Full 6×6 covariance, row-major.
    #[serde(default)]
    cov: Option<[[f64; 6]; 6]>,
    /// Or its diagonal.
    #[serde(default)]
    cov_diag: Option<[f64; 6]>,
}

#[derive(Debug, Clone, Deserialize)]
struct FrameJson {
    t_s: f64,
    experts: Vec<ExpertJson>,
}

#[derive(Debug, Clone, Deserialize)]
struct DetectionsJson {
    frames: Vec<FrameJson>,
}

/// Detections recorded in a JSON file (e.g. the output of `host-sim detect`, or a recording
/// of a real camera), replayed by time:
///
/// ```json
/// {"frames": [{"t_s": 0.0, "experts": [
///     {"id": 6, "mean": [0.52, -0.015, 0.206, 0.0, 1.0, 0.0, 0.0],
///      "cov_diag": [1e-7, 1e-7, 1e-6, 1e-4, 1e-4, 1e-4]}]}]}
/// ```
///
/// Each call returns the experts of the latest frame with `t_s ≤ t` (none before the first).
#[derive(Debug, Clone)]
pub(crate) struct FileVision {
    path: PathBuf,
    frames: Vec<(f64, Vec<Expert>)>,
}

impl FileVision {
    /// Reads and validates `path`.
    ///
    /// # Errors
    /// Unreadable file, bad JSON, a non-unit quaternion, a missing or non-finite covariance.
    pub fn open(path: &Path) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("reading detections {}", path.display()))?;
        Self::parse(&text, path)
    }

    /// Parses and validates the text of the detections file `path`.
    ///
    /// # Errors
    /// Bad JSON, a non-unit quaternion, a missing or non-finite covariance.
    pub fn parse(text: &str, path: &Path) -> anyhow::Result<Self> {
        let json: DetectionsJson = serde_json::from_str(text)
            .with_context(|| format!("parsing detections {}", path.display()))?;
        let mut frames = Vec::new();
        for f in json.frames {
            let mut experts = Vec::new();
            for e in f.experts {
                let mean = Pose::from_array(e.mean)
                    .map_err(|err| anyhow::anyhow!("expert {}: bad mean: {err:?}", e.id))?;
                let cov = match (e.cov, e.cov_diag) {
                    (Some(c), _) => Matrix6::from_fn(|i, j| c[i][j]),
                    (None, Some(d)) => Matrix6::from_diagonal(&d.into()),
                    (None, None) => bail!("expert {}: no cov or cov_diag", e.id),
                };
                if !cov.iter().all(|x| x.is_finite()) {
                    bail!("expert {}: non-finite covariance", e.id);
                }
                experts.push(Expert {
                    id: e.id,
                    mean,
                    cov,
                });
            }
            frames.push((f.t_s, experts));
        }
        frames.sort_by(|a, b| a.0.total_cmp(&b.0));
        Ok(Self {
            path: path.to_path_buf(),
            frames,
        })
    }
}

impl FileVision {
    /// The times of the file's frames, sorted (the fuzz targets' oracle replays each).
    #[cfg(feature = "fuzzing")]
    pub(crate) fn frame_times(&self) -> impl Iterator<Item = f64> + '_ {
        self.frames.iter().map(|f| f.0)
    }
}

impl VisionSource for FileVision {
    fn name(&self) -> String {
        format!("file:{}", self.path.display())
    }

    fn step(
        &mut self,
        _x: &Pose<f64>,
        t_s: f64,
        _rng: &mut ChaCha8Rng,
    ) -> anyhow::Result<Vec<Expert>> {
        Ok(self
            .frames
            .iter()
            .rev()
            .find(|f| f.0 <= t_s)
            .map(|f| f.1.clone())
            .unwrap_or_default())
    }
}

/// A trajectory table from a file: `*.bin` holds the bytes of
/// [`shared::wire::table::encode_table`] (what is uploaded), `*.json` an array of
/// [`TrajectorySample`]s. The same table is used for every seed.
#[derive(Debug, Clone)]
pub(crate) struct FileTrajectory {
    path: PathBuf,
}

impl FileTrajectory {
    /// A source reading `path`.
    pub fn new(path: &Path) -> Self {
        Self {
            path: path.to_path_buf(),
        }
    }
}

impl TrajectorySource for FileTrajectory {
    fn name(&self) -> String {
        format!("file:{}", self.path.display())
    }

    fn table(&mut self, _seed: u64) -> anyhow::Result<Vec<TrajectorySample>> {
        let p = &self.path;
        let bytes = std::fs::read(p).with_context(|| format!("reading table {}", p.display()))?;
        parse_table_file(&bytes, p)
    }
}

/// The samples of a table file's bytes: `*.json` (UTF-8 text, an array of
/// [`TrajectorySample`]s) or the upload bytes ([`decode_table`]) otherwise.
///
/// # Errors
/// Text that is not UTF-8 or not such an array; bytes that do not decode.
pub(crate) fn parse_table_file(bytes: &[u8], p: &Path) -> anyhow::Result<Vec<TrajectorySample>> {
    if p.extension().is_some_and(|e| e == "json") {
        let text =
            std::str::from_utf8(bytes).with_context(|| format!("reading table {}", p.display()))?;
        let v: Vec<TrajectorySample> =
            serde_json::from_str(text).with_context(|| format!("parsing table {}", p.display()))?;
        Ok(v)
    } else {
        let mut t = TrajectoryTable::new();
        decode_table(bytes, &mut t)
            .map_err(|e| anyhow::anyhow!("decoding table {}: {e}", p.display()))?;
        Ok(t.into_iter().collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use shared::wire::table::encode_table;

    #[test]
    fn file_vision_replays_by_time() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("det.json");
        std::fs::write(
            &p,
            r#"{"frames": [
              {"t_s": 1.0, "experts": [{"id": 2, "mean": [0.5,0,0.2,0,1,0,0], "cov_diag": [1e-6,1e-6,1e-6,1e-4,1e-4,1e-4]}]},
              {"t_s": 0.0, "experts": []}]}"#,
        )
        .unwrap();
        let mut v = FileVision::open(&p).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let x = Pose::identity();
        assert!(v.step(&x, 0.5, &mut rng).unwrap().is_empty());
        let e = v.step(&x, 2.0, &mut rng).unwrap();
        assert_eq!(e.len(), 1);
        assert_eq!(e[0].id, 2);
        assert!((e[0].cov[(3, 3)] - 1e-4).abs() < 1e-12);
        std::fs::write(
            &p,
            r#"{"frames": [{"t_s": 0, "experts": [{"id": 1, "mean": [0,0,0,2,0,0,0]}]}]}"#,
        )
        .unwrap();
        assert!(FileVision::open(&p).is_err());
    }

    #[test]
    fn file_trajectory_bin_and_json_agree() {
        let s = TrajectorySample {
            t: 0.0,
            mean: [0.5, 0.0, 0.3, 0.0, 1.0, 0.0, 0.0],
            cov_upper: [1e-4; 21],
        };
        let samples = vec![s, TrajectorySample { t: 1.0, ..s }];
        let dir = tempfile::tempdir().unwrap();
        let mut buf = vec![0u8; 8192];
        let n = encode_table(&samples, &mut buf).unwrap();
        std::fs::write(dir.path().join("t.bin"), &buf[..n]).unwrap();
        std::fs::write(
            dir.path().join("t.json"),
            serde_json::to_string(&samples).unwrap(),
        )
        .unwrap();
        let a = FileTrajectory::new(&dir.path().join("t.bin"))
            .table(0)
            .unwrap();
        let b = FileTrajectory::new(&dir.path().join("t.json"))
            .table(0)
            .unwrap();
        assert_eq!(a, samples);
        assert_eq!(b, samples);
    }
}
