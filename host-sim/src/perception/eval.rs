//! Evaluation against ground truth: random camera poses over the board, rendered images,
//! Algorithm 1, and the errors of each detection against the connector it saw.
//!
//! Used by the acceptance tests (`host-sim/tests/perception.rs`: accuracy-versus-distance
//! table, χ² calibration) and to fit the covariance calibration of
//! [`super::detect::Inflation`] (docs/perception.md, "Calibration").

use nalgebra::{Matrix3, Matrix6, UnitQuaternion, Vector3, Vector6};
use rand::Rng;
use rand_distr::StandardNormal;
use shared::{Gaussian, Pose};

use super::PerceptionConfig;
use super::detect::{DetectorConfig, Inflation, detect, floor_variances};
use super::render::render;
use crate::scenario::cubesat::{BOARD_CENTRE, CONNECTOR_HEIGHT, tcp_down};

/// How to draw evaluation poses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseSampler {
    /// Camera height above the connector tops (m), drawn uniformly in this range.
    pub height: (f64, f64),
    /// Half-width of the square (around the board centre) the optical centre is drawn in (m).
    pub lateral: f64,
    /// Standard deviation of the camera tilt about each horizontal axis (rad).
    pub tilt_sigma: f64,
}

impl Default for PoseSampler {
    /// 8–35 cm, ±40 mm, tilt σ = 2° (the prior of the default covariance floor).
    fn default() -> Self {
        Self {
            height: (0.08, 0.35),
            lateral: 0.04,
            tilt_sigma: 2f64.to_radians(),
        }
    }
}

/// The TCP pose that puts the camera of `cfg` at `cam_pos` with yaw `yaw` about the
/// vertical and a world-frame tilt rotation vector `(tx, ty, 0)`.
pub fn tcp_for_camera(
    cfg: &PerceptionConfig,
    cam_pos: Vector3<f64>,
    yaw: f64,
    tilt: [f64; 2],
) -> Pose<f64> {
    let r_tilt = UnitQuaternion::from_scaled_axis(Vector3::new(tilt[0], tilt[1], 0.0));
    let r_cam = r_tilt * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw) * tcp_down();
    let m = &cfg.camera.mount;
    let r_ee = r_cam * m.orientation.inverse();
    Pose::new(cam_pos - r_ee * m.position, r_ee)
}

impl PoseSampler {
    /// One random TCP pose and the camera height it was drawn for.
    pub fn sample<R: Rng>(&self, cfg: &PerceptionConfig, rng: &mut R) -> (Pose<f64>, f64) {
        let h = rng.gen_range(self.height.0..=self.height.1);
        let top = BOARD_CENTRE[2] + CONNECTOR_HEIGHT;
        let p = Vector3::new(
            BOARD_CENTRE[0] + rng.gen_range(-self.lateral..=self.lateral),
            BOARD_CENTRE[1] + rng.gen_range(-self.lateral..=self.lateral),
            top + h,
        );
        let yaw = rng.gen_range(-core::f64::consts::PI..core::f64::consts::PI);
        let t: [f64; 2] = [
            rng.sample::<f64, _>(StandardNormal) * self.tilt_sigma,
            rng.sample::<f64, _>(StandardNormal) * self.tilt_sigma,
        ];
        (tcp_for_camera(cfg, p, yaw, t), h)
    }
}

/// One detection compared with the truth.
#[derive(Debug, Clone, PartialEq)]
pub struct Record {
    /// Connector letter.
    pub name: char,
    /// Camera height above the connector tops (m).
    pub height: f64,
    /// Connector depth along the optical axis (m).
    pub depth: f64,
    /// Connector length in the image (px).
    pub length_px: f64,
    /// `log_μ(truth)`: the error tangent at the detection's mean (world frame).
    pub err: Vector6<f64>,
    /// The same in the camera frame: `[lateral x, lateral y, depth; tilt x, tilt y, yaw]`.
    pub err_cam: Vector6<f64>,
    /// Raw eq. (6) covariance.
    pub raw_cov: Matrix6<f64>,
    /// Reported (calibrated) covariance.
    pub cov: Matrix6<f64>,
    /// Camera-to-world rotation.
    pub r_cam: Matrix3<f64>,
    /// Samples used.
    pub samples: usize,
    /// The orientation was within 90° of the truth (polarity right).
    pub polarity_ok: bool,
}

impl Record {
    /// Squared Mahalanobis distance of the truth under the reported Gaussian (6-D).
    pub fn mahalanobis_sq(&self) -> f64 {
        Gaussian::new(Pose::identity(), self.cov)
            .map(|g| g.mahalanobis_sq_tangent(&self.err))
            .unwrap_or(f64::INFINITY)
    }

    /// Squared Mahalanobis distance on the measured degrees of freedom only (lateral x, y,
    /// depth, yaw in the camera frame): the marginal of the reported Gaussian.
    pub fn mahalanobis_sq_4dof(&self) -> f64 {
        let c = to_camera(&self.cov, &self.r_cam);
        let idx = [0, 1, 2, 5];
        let m = nalgebra::Matrix4::from_fn(|i, j| c[(idx[i], idx[j])]);
        let e = nalgebra::Vector4::from_fn(|i, _| self.err_cam[idx[i]]);
        m.cholesky()
            .map(|ch| e.dot(&ch.solve(&e)))
            .unwrap_or(f64::INFINITY)
    }
}

/// A world-frame tangent covariance in camera axes: `Bᵀ Σ B`, `B = blockdiag(R, R)`.
pub fn to_camera(cov: &Matrix6<f64>, r: &Matrix3<f64>) -> Matrix6<f64> {
    let mut b = Matrix6::zeros();
    b.fixed_view_mut::<3, 3>(0, 0).copy_from(r);
    b.fixed_view_mut::<3, 3>(3, 3).copy_from(r);
    b.transpose() * cov * b
}

/// The outcome of one render.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Camera height above the connector tops (m).
    pub height: f64,
    /// Connectors fully in view.
    pub visible: usize,
    /// Fully visible connectors that were detected (matched).
    pub detected: usize,
    /// Detections that matched no connector.
    pub false_positives: usize,
    /// Matched detections.
    pub records: Vec<Record>,
}

/// Renders and detects at `x_ee`, matching each detection to the nearest connector
/// (position within 10 mm).
pub(crate) fn evaluate_at<R: Rng>(
    cfg: &PerceptionConfig,
    x_ee: &Pose<f64>,
    height: f64,
    t_s: f64,
    rng: &mut R,
) -> Frame {
    let (img, truth) = render(&cfg.camera, &cfg.render, x_ee, t_s, rng);
    let dets = detect(&img, &cfg.camera, x_ee, &cfg.detector).unwrap_or_default();
    let cp = cfg.camera.world_pose(x_ee);
    let mut frame = Frame {
        height,
        visible: truth.connectors.iter().filter(|c| c.fully_visible).count(),
        detected: 0,
        false_positives: 0,
        records: Vec::new(),
    };
    for d in &dets {
        let mu = d.gaussian.mean();
        let Some(t) = truth
            .connectors
            .iter()
            .filter(|c| (c.contact.position - mu.position).norm() < 0.010)
            .min_by(|a, b| {
                let da = (a.contact.position - mu.position).norm();
                let db = (b.contact.position - mu.position).norm();
                da.total_cmp(&db)
            })
        else {
            frame.false_positives += 1;
            continue;
        };
        if t.fully_visible {
            frame.detected += 1;
        }
        let err = mu.log(&t.contact);
        let rt = cp.rotation.transpose();
        let ep = rt * err.fixed_rows::<3>(0);
        let er = rt * err.fixed_rows::<3>(3);
        frame.records.push(Record {
            name: t.name,
            height,
            depth: d.depth,
            length_px: d.length_px,
            err,
            err_cam: Vector6::new(ep.x, ep.y, ep.z, er.x, er.y, er.z),
            raw_cov: d.raw_cov,
            cov: *d.gaussian.cov(),
            r_cam: cp.rotation,
            samples: d.samples,
            polarity_ok: err.fixed_rows::<3>(3).norm() < core::f64::consts::FRAC_PI_2,
        });
    }
    frame
}

/// `n` random frames from `sampler`.
pub fn evaluate<R: Rng>(
    cfg: &PerceptionConfig,
    sampler: &PoseSampler,
    n: usize,
    rng: &mut R,
) -> Vec<Frame> {
    (0..n)
        .map(|i| {
            let (x_ee, h) = sampler.sample(cfg, rng);
            evaluate_at(cfg, &x_ee, h, i as f64 / 30.0 * 7.0, rng)
        })
        .collect()
}

/// The χ²(1) median: half of a standard normal's squares fall below it.
pub const CHI2_1_MEDIAN: f64 = 0.454_936_423_119_572_8;

/// Per-record camera-axis variances of the raw eq. (6) covariance and of the floor.
fn axis_variances(r: &Record, cfg: &DetectorConfig, f: f64) -> ([f64; 6], [f64; 6]) {
    let c = to_camera(&r.raw_cov, &r.r_cam);
    (
        core::array::from_fn(|i| c[(i, i)]),
        floor_variances(&cfg.cov_floor, r.depth, r.length_px, f),
    )
}

/// Fits the per-axis [`Inflation`] on `records` (with the floor of `cfg`): for each axis
/// group, the factor `c` for which the median of `e²/(c·σ²_raw + σ²_floor)` is the χ²(1)
/// median (robust to the few gross errors). `f` is the focal length (px). Tilt is not
/// fitted (a rectangle carries no tilt information; its variance is the floor's prior) and
/// stays at 1.
pub fn fit_inflation(records: &[Record], cfg: &DetectorConfig, f: f64) -> Inflation {
    let fit = |axes: &[usize]| -> f64 {
        let mut terms: Vec<(f64, f64, f64)> = Vec::new();
        for r in records {
            let (raw, floor) = axis_variances(r, cfg, f);
            for &a in axes {
                terms.push((r.err_cam[a].powi(2), raw[a], floor[a]));
            }
        }
        if terms.is_empty() {
            return 1.0;
        }
        let median_at = |c: f64| {
            let mut z: Vec<f64> = terms
                .iter()
                .map(|(e2, raw, fl)| e2 / (c * raw + fl).max(1e-300))
                .collect();
            z.sort_by(f64::total_cmp);
            z[z.len() / 2]
        };
        // The median falls as c grows: bisect on log c.
        let (mut lo, mut hi) = (-8.0f64, 12.0f64);
        for _ in 0..80 {
            let mid = 0.5 * (lo + hi);
            if median_at(10f64.powf(mid)) > CHI2_1_MEDIAN {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        10f64.powf(0.5 * (lo + hi))
    };
    Inflation {
        lateral: fit(&[0, 1]),
        depth: fit(&[2]),
        yaw: fit(&[5]),
        tilt: 1.0,
    }
}

/// Per-axis tail check: the fraction of `e²/(c·σ²_raw + σ²_floor)` above the χ²(1) 95 %
/// quantile (3.841) for lateral, depth and yaw, with the inflation of `cfg`.
pub fn axis_tails(records: &[Record], cfg: &DetectorConfig, f: f64) -> [f64; 3] {
    let c = &cfg.cov_inflation;
    let groups: [(&[usize], f64); 3] = [(&[0, 1], c.lateral), (&[2], c.depth), (&[5], c.yaw)];
    groups.map(|(axes, k)| {
        let mut n = 0usize;
        let mut out = 0usize;
        for r in records {
            let (raw, floor) = axis_variances(r, cfg, f);
            for &a in axes {
                n += 1;
                if r.err_cam[a].powi(2) / (k * raw[a] + floor[a]) > 3.841 {
                    out += 1;
                }
            }
        }
        out as f64 / n.max(1) as f64
    })
}

/// `r`'s covariance recomputed from its raw eq. (6) covariance with the calibration of `cfg`.
pub fn recalibrated(r: &Record, cfg: &DetectorConfig, k: &super::camera::Intrinsics) -> Record {
    let cp = super::camera::CameraPose {
        position: Vector3::zeros(),
        rotation: r.r_cam,
    };
    let cov = super::detect::calibrate_covariance(&r.raw_cov, &cp, k, r.depth, r.length_px, cfg);
    Record { cov, ..r.clone() }
}

/// The common scale `s` of the whole calibrated covariance (inflation and floor) for which
/// the `p`-quantile of the 6-D squared Mahalanobis distances equals `chi2_q`, the χ²(6)
/// quantile of `p`: `d²` scales as `1/s`.
pub fn joint_scale(
    records: &[Record],
    cfg: &DetectorConfig,
    k: &super::camera::Intrinsics,
    p: f64,
    chi2_q: f64,
) -> f64 {
    let mut d: Vec<f64> = records
        .iter()
        .map(|r| recalibrated(r, cfg, k).mahalanobis_sq())
        .collect();
    if d.is_empty() {
        return 1.0;
    }
    d.sort_by(f64::total_cmp);
    let i = ((d.len() as f64 * p) as usize).min(d.len() - 1);
    d[i] / chi2_q
}
