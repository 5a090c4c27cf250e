//! The synthetic in-hand camera: a pinhole model with intrinsics from a TOML file, mounted on
//! the remote arm's TCP (seed 000 §IV-A: "Using an in-hand camera leads to an increasing
//! accuracy when approaching the target").
//!
//! ## Frames
//! - Camera frame: x right (u grows), y down (v grows), z along the optical axis.
//! - Pixel `(i, j)` has its centre at `(u, v) = (i, j)` (OpenCV's convention), so the ideal
//!   principal point of a `W×H` sensor is `((W−1)/2, (H−1)/2)`.
//! - The camera pose in the world is `x_ee ∘ mount`: `p_cam = p_ee + R_ee p_mount`,
//!   `R_cam = R_ee R_mount`, where `mount` is the camera pose in the TCP frame.
//!
//! The file format is documented in `docs/perception.md` and shipped as
//! `host-sim/cameras/default.toml`, which is also [`Camera::default`].

use std::path::Path;

use nalgebra::{Matrix3, Point3, UnitQuaternion, Vector2, Vector3};
use serde::{Deserialize, Serialize};
use shared::Pose;

use super::PerceptionError;

/// The shipped default camera file (also `Camera::default()`).
pub const DEFAULT_CAMERA_TOML: &str = include_str!("../../cameras/default.toml");

/// Pinhole intrinsics in pixels (no distortion: the renderer has none, and user images
/// should be undistorted first).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// Sensor width (px).
    pub width: u32,
    /// Sensor height (px).
    pub height: u32,
    /// Focal length along u (px).
    pub fx: f64,
    /// Focal length along v (px).
    pub fy: f64,
    /// Principal point u (px).
    pub cx: f64,
    /// Principal point v (px).
    pub cy: f64,
}

impl Intrinsics {
    /// Checks that this is a usable pinhole camera.
    ///
    /// # Errors
    /// [`PerceptionError::InvalidIntrinsics`] for a zero-size sensor, a non-positive or
    /// non-finite focal length, or a principal point outside the sensor.
    pub(crate) fn validate(&self) -> Result<(), PerceptionError> {
        let bad = |m: String| Err(PerceptionError::InvalidIntrinsics(m));
        if self.width == 0 || self.height == 0 || self.width > 1 << 15 || self.height > 1 << 15 {
            return bad(format!("sensor size {}x{}", self.width, self.height));
        }
        for (n, f) in [("fx", self.fx), ("fy", self.fy)] {
            if !(f.is_finite() && f > 0.0) {
                return bad(format!("{n} = {f} must be finite and > 0"));
            }
        }
        let inside = |c: f64, n: u32| c.is_finite() && (-0.5..=n as f64 - 0.5).contains(&c);
        if !inside(self.cx, self.width) || !inside(self.cy, self.height) {
            return bad(format!(
                "principal point ({}, {}) outside the {}x{} sensor",
                self.cx, self.cy, self.width, self.height
            ));
        }
        Ok(())
    }

    /// Checks that an image of `w×h` pixels was taken with this camera.
    ///
    /// # Errors
    /// [`PerceptionError::IntrinsicsMismatch`].
    pub(crate) fn check_image(&self, w: u32, h: u32) -> Result<(), PerceptionError> {
        if (w, h) == (self.width, self.height) {
            Ok(())
        } else {
            Err(PerceptionError::IntrinsicsMismatch {
                cam_w: self.width,
                cam_h: self.height,
                img_w: w,
                img_h: h,
            })
        }
    }

    /// Projects a camera-frame point to pixels; `None` behind the camera.
    pub(crate) fn project(&self, p: &Vector3<f64>) -> Option<Vector2<f64>> {
        (p.z > 1e-9)
            .then(|| Vector2::new(self.fx * p.x / p.z + self.cx, self.fy * p.y / p.z + self.cy))
    }

    /// The camera-frame ray through pixel `(u, v)`, scaled to `z = 1`.
    #[inline]
    pub(crate) fn ray(&self, u: f64, v: f64) -> Vector3<f64> {
        Vector3::new((u - self.cx) / self.fx, (v - self.cy) / self.fy, 1.0)
    }
}

/// The `[mount]` table of the camera file: the camera pose in the TCP frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MountFile {
    /// Position in the TCP frame (m).
    pub position: [f64; 3],
    /// Orientation `(w, x, y, z)` in the TCP frame.
    pub orientation: [f64; 4],
}

/// The camera TOML file: intrinsics at top level plus an optional `[mount]` (the default
/// mount of [`DEFAULT_CAMERA_TOML`] when missing, so a file for `host-sim detect` on a user
/// image needs only the intrinsics).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CameraFile {
    /// Intrinsics (flattened at the top level of the file).
    #[serde(flatten)]
    pub intrinsics: Intrinsics,
    /// Camera pose in the TCP frame.
    pub mount: Option<MountFile>,
}

/// A calibrated camera mounted on the TCP.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    /// Pinhole intrinsics.
    pub intrinsics: Intrinsics,
    /// Camera pose in the TCP frame.
    pub mount: Pose<f64>,
}

impl Default for Camera {
    /// The shipped `host-sim/cameras/default.toml`: 640×480, f = 600 px (56° horizontal field
    /// of view), 30 mm beside the tool axis and 100 mm behind the TCP, looking along it.
    fn default() -> Self {
        // The shipped file is checked by a test; fall back to the same numbers regardless.
        Self::from_toml_str(DEFAULT_CAMERA_TOML, Path::new("<default>")).unwrap_or(Self {
            intrinsics: Intrinsics {
                width: 640,
                height: 480,
                fx: 600.0,
                fy: 600.0,
                cx: 319.5,
                cy: 239.5,
            },
            mount: Pose::new(Vector3::new(0.03, 0.0, -0.10), UnitQuaternion::identity()),
        })
    }
}

impl Camera {
    /// Parses a camera file's text (`path` only names it in errors).
    ///
    /// # Errors
    /// [`PerceptionError::CameraParse`] for bad TOML or missing keys,
    /// [`PerceptionError::InvalidIntrinsics`] for unusable values.
    pub(crate) fn from_toml_str(text: &str, path: &Path) -> Result<Self, PerceptionError> {
        let file: CameraFile = toml::from_str(text).map_err(|e| PerceptionError::CameraParse {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        file.intrinsics.validate()?;
        let mount = match file.mount {
            Some(m) => {
                let [x, y, z] = m.position;
                let [w, qx, qy, qz] = m.orientation;
                Pose::from_array([x, y, z, w, qx, qy, qz])
                    .map_err(|e| PerceptionError::InvalidIntrinsics(format!("mount pose: {e:?}")))?
            }
            None => Self::default().mount,
        };
        Ok(Self {
            intrinsics: file.intrinsics,
            mount,
        })
    }

    /// Reads a camera file.
    ///
    /// # Errors
    /// [`PerceptionError::Io`] and those of [`Camera::from_toml_str`].
    pub(crate) fn from_file(path: &Path) -> Result<Self, PerceptionError> {
        let text = std::fs::read_to_string(path).map_err(|source| PerceptionError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml_str(&text, path)
    }

    /// The camera pose in the world for the TCP pose `x_ee` (`x_ee ∘ mount`).
    pub(crate) fn world_pose(&self, x_ee: &Pose<f64>) -> CameraPose {
        let r_ee = x_ee.orientation;
        let position = x_ee.position + r_ee * self.mount.position;
        let q = r_ee * self.mount.orientation;
        CameraPose {
            position,
            rotation: q.to_rotation_matrix().into_inner(),
        }
    }
}

/// A camera placed in the world: `p_world = position + rotation · p_cam`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraPose {
    /// Optical centre in the world (m).
    pub position: Vector3<f64>,
    /// Camera-to-world rotation.
    pub rotation: Matrix3<f64>,
}

impl CameraPose {
    /// A world point in the camera frame.
    pub fn to_camera(&self, p_world: &Vector3<f64>) -> Vector3<f64> {
        self.rotation.transpose() * (p_world - self.position)
    }

    /// A camera-frame point in the world.
    pub fn to_world(&self, p_cam: &Vector3<f64>) -> Vector3<f64> {
        self.position + self.rotation * p_cam
    }

    /// Projects a world point with `k`; `None` behind the camera.
    pub(crate) fn project(&self, k: &Intrinsics, p_world: &Point3<f64>) -> Option<Vector2<f64>> {
        k.project(&self.to_camera(&p_world.coords))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_default_parses() {
        let c = Camera::from_toml_str(DEFAULT_CAMERA_TOML, Path::new("default")).unwrap();
        assert_eq!(c, Camera::default());
        assert_eq!(c.intrinsics.width, 640);
        assert!((c.mount.position.z + 0.10).abs() < 1e-12);
    }

    #[test]
    fn bad_files_are_typed_errors() {
        let p = Path::new("x");
        assert!(matches!(
            Camera::from_toml_str("width = 3", p),
            Err(PerceptionError::CameraParse { .. })
        ));
        let t = "width=640\nheight=480\nfx=-1.0\nfy=600.0\ncx=319.5\ncy=239.5";
        assert!(matches!(
            Camera::from_toml_str(t, p),
            Err(PerceptionError::InvalidIntrinsics(_))
        ));
        let t = "width=640\nheight=480\nfx=600.0\nfy=600.0\ncx=900.0\ncy=239.5";
        assert!(matches!(
            Camera::from_toml_str(t, p),
            Err(PerceptionError::InvalidIntrinsics(_))
        ));
        let t = "width=640\nheight=480\nfx=600.0\nfy=600.0\ncx=319.5\ncy=239.5\n\
                 [mount]\nposition=[0.0,0.0,0.0]\norientation=[2.0,0.0,0.0,0.0]";
        assert!(matches!(
            Camera::from_toml_str(t, p),
            Err(PerceptionError::InvalidIntrinsics(_))
        ));
        let k = Camera::default().intrinsics;
        assert!(matches!(
            k.check_image(320, 240),
            Err(PerceptionError::IntrinsicsMismatch { .. })
        ));
    }

    #[test]
    fn projection_round_trip() {
        let cam = Camera::default();
        let x_ee = crate::scenario::cubesat::start_pose();
        let cp = cam.world_pose(&x_ee);
        let k = cam.intrinsics;
        let p = Point3::new(0.5, 0.05, 0.2);
        let uv = cp.project(&k, &p).unwrap();
        let z = cp.to_camera(&p.coords).z;
        let back = cp.to_world(&(k.ray(uv.x, uv.y) * z));
        assert!((back - p.coords).norm() < 1e-12);
    }
}
