//! Perception: the synthetic in-hand camera, probabilistic connector detection (seed 000
//! §IV-A, Algorithm 1, Fig. 3) and tracking, producing the vision experts of the MoE
//! (eq. (7)) that the simulator sends to the firmware at the camera rate.
//!
//! | module | what | paper |
//! |---|---|---|
//! | [`camera`] | pinhole intrinsics from TOML, the mount on the TCP | §IV-A ("in-hand camera") |
//! | [`render`](mod@render) | 8-bit grayscale images of the CubeSat backplane: lighting drift, shadows, soft edges, noise, FOV | Fig. 3, §VI-C |
//! | [`detect`](mod@detect) | Alg. 1: multi-threshold min-area rectangles, groupByXy, convertTo6d, MLE (eq. (5)–(6)), polarity, calibration | Alg. 1 |
//! | [`track`] | association by distance, error-state Kalman filter on R³×S³, track creation/drop | §IV-A, last paragraph |
//! | [`cli`] | `host-sim detect`, `host-sim render` | — |
//!
//! The contract with the rest of the simulator is [`Pipeline::step`]: the TCP pose in,
//! the tracked [`Expert`]s out. An expert's mean is a Gaussian over the TCP target pose in
//! the CubeSat convention: a perfect detection of connector `c` has mean `c.contact()`.
//! User-facing documentation (camera file, detector, calibration, measured figures):
//! `docs/perception.md`.

pub mod camera;
pub mod cli;
pub mod detect;
pub mod error;
pub mod eval;
pub mod render;
pub mod track;

use image::GrayImage;
use nalgebra::Matrix6;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use shared::Pose;

pub(crate) use camera::Camera;
pub use detect::{Detection, DetectorConfig, RotatedRect, detect};
pub use error::PerceptionError;
pub use render::{RenderSettings, RenderTruth, render};
pub use track::{Tracker, TrackerConfig};

/// A vision expert for the firmware's MoE (eq. (7)): a tracked connector.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Expert {
    /// Track id (stable while the connector stays tracked; never `u16::MAX`).
    pub id: u16,
    /// Mean TCP target pose (the connector's `contact()` pose for a perfect detection).
    pub mean: Pose<f64>,
    /// Covariance in the tangent space of `mean` (`[m; rad]`, world frame).
    pub cov: Matrix6<f64>,
}

/// Everything the perception pipeline needs: camera, renderer, detector, tracker.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PerceptionConfig {
    /// Camera intrinsics and mount (serialised as the camera TOML's numbers).
    #[serde(skip, default)]
    pub camera: Camera,
    /// Lighting, shadows, blur, noise.
    pub render: RenderSettings,
    /// Algorithm 1 settings and the covariance calibration.
    pub detector: DetectorConfig,
    /// Tracker settings.
    pub tracker: TrackerConfig,
    /// Camera frame rate (Hz): [`Pipeline::step`] renders a new frame at most this often.
    pub rate_hz: f64,
}

impl Default for PerceptionConfig {
    /// The shipped camera, the default lighting, 7 thresholds, the measured calibration,
    /// 30 Hz.
    fn default() -> Self {
        Self {
            camera: Camera::default(),
            render: RenderSettings::default(),
            detector: DetectorConfig::default(),
            tracker: TrackerConfig::default(),
            rate_hz: 30.0,
        }
    }
}

/// The whole perception loop: render → Alg. 1 → track → experts.
#[derive(Debug, Clone)]
pub struct Pipeline {
    cfg: PerceptionConfig,
    tracker: Tracker,
    last_frame: Option<f64>,
    last: Vec<Expert>,
    last_image: Option<GrayImage>,
    last_detections: Vec<Detection>,
}

impl Pipeline {
    /// A pipeline with no tracks yet.
    pub fn new(cfg: PerceptionConfig) -> Self {
        let tracker = Tracker::new(cfg.tracker);
        Self {
            cfg,
            tracker,
            last_frame: None,
            last: Vec::new(),
            last_image: None,
            last_detections: Vec::new(),
        }
    }

    /// The configuration.
    pub fn config(&self) -> &PerceptionConfig {
        &self.cfg
    }

    /// The tracker (all tracks, for inspection).
    pub fn tracker(&self) -> &Tracker {
        &self.tracker
    }

    /// The last rendered frame.
    pub fn last_image(&self) -> Option<&GrayImage> {
        self.last_image.as_ref()
    }

    /// The last frame's raw detections (before tracking).
    pub fn last_detections(&self) -> &[Detection] {
        &self.last_detections
    }

    /// One camera frame at time `t_s` with the TCP at `x_ee`: renders the in-hand image,
    /// runs Algorithm 1, updates the tracks and returns the confirmed tracks as experts.
    ///
    /// Called faster than `rate_hz`, it returns the previous frame's experts without
    /// rendering (the camera has no new image yet). A detector error (only possible with a
    /// misconfigured pipeline) counts as a frame without detections.
    pub fn step(&mut self, x_ee: &Pose<f64>, t_s: f64, rng: &mut ChaCha8Rng) -> Vec<Expert> {
        let period = if self.cfg.rate_hz > 0.0 {
            1.0 / self.cfg.rate_hz
        } else {
            0.0
        };
        if let Some(t0) = self.last_frame
            && t_s - t0 < period * 0.999
            && t_s >= t0
        {
            return self.last.clone();
        }
        self.last_frame = Some(t_s);
        let (img, _) = render(&self.cfg.camera, &self.cfg.render, x_ee, t_s, rng);
        let dets = detect(&img, &self.cfg.camera, x_ee, &self.cfg.detector).unwrap_or_default();
        let meas: Vec<_> = dets.iter().map(|d| d.gaussian).collect();
        self.tracker.update(t_s, &meas);
        self.last = self
            .tracker
            .confirmed()
            .map(|t| Expert {
                id: t.id,
                mean: t.mean,
                cov: t.cov,
            })
            .collect();
        self.last_image = Some(img);
        self.last_detections = dets;
        self.last.clone()
    }
}
