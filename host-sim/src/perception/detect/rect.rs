//! The rotated rectangle of Alg. 1 (OpenCV's `RotatedRect`) and the angle wrap.

use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

use super::PerceptionError;

/// A rotated rectangle in pixels (OpenCV's `RotatedRect`, with the long side first).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RotatedRect {
    /// Centre `(u, v)` (px).
    pub center: [f64; 2],
    /// `[long, short]` side lengths (px).
    pub size: [f64; 2],
    /// Direction of the long side in the image (rad, from +u towards +v). In `(−π/2, π/2]`
    /// as extracted; in `(−π, π]` pointing at the polarity mark once resolved.
    pub angle: f64,
}

impl RotatedRect {
    /// The rectangle of four corners in any order (as returned by
    /// `imageproc::geometry::min_area_rect`).
    ///
    /// # Errors
    /// [`PerceptionError::DegenerateRect`] for non-finite corners or a zero side.
    pub fn from_corners(c: &[Vector2<f64>; 4]) -> Result<Self, PerceptionError> {
        if c.iter().any(|p| !(p.x.is_finite() && p.y.is_finite())) {
            return Err(PerceptionError::DegenerateRect("non-finite corner".into()));
        }
        let centre: Vector2<f64> = c.iter().sum::<Vector2<f64>>() / 4.0;
        // Polygon order by angle around the centre (the crate's order is by x, then y).
        let mut p = *c;
        p.sort_by(|a, b| {
            let aa = (a.y - centre.y).atan2(a.x - centre.x);
            let bb = (b.y - centre.y).atan2(b.x - centre.x);
            aa.total_cmp(&bb)
        });
        let e: [Vector2<f64>; 4] = core::array::from_fn(|i| p[(i + 1) % 4] - p[i]);
        let side_a = (e[0].norm() + e[2].norm()) / 2.0;
        let side_b = (e[1].norm() + e[3].norm()) / 2.0;
        if !(side_a > 1e-9 && side_b > 1e-9) {
            return Err(PerceptionError::DegenerateRect(format!(
                "sides {side_a:.3} x {side_b:.3} px"
            )));
        }
        let (long, short, dir) = if side_a >= side_b {
            (side_a, side_b, e[0] - e[2])
        } else {
            (side_b, side_a, e[1] - e[3])
        };
        Ok(Self {
            center: [centre.x, centre.y],
            size: [long, short],
            angle: wrap_half_turn(dir.y.atan2(dir.x)),
        })
    }

    /// Unit vector of the long side.
    pub(crate) fn dir(&self) -> Vector2<f64> {
        Vector2::new(self.angle.cos(), self.angle.sin())
    }

    /// The four corners (for drawing).
    pub(crate) fn corners(&self) -> [Vector2<f64>; 4] {
        let d = self.dir() * (self.size[0] / 2.0);
        let n = Vector2::new(-self.dir().y, self.dir().x) * (self.size[1] / 2.0);
        let c = Vector2::new(self.center[0], self.center[1]);
        [c + d + n, c - d + n, c - d - n, c + d - n]
    }

    pub(super) fn check(&self) -> Result<(), PerceptionError> {
        let ok = self.center.iter().chain(&self.size).all(|x| x.is_finite())
            && self.angle.is_finite()
            && self.size[0] > 0.0
            && self.size[1] > 0.0;
        if ok {
            Ok(())
        } else {
            Err(PerceptionError::DegenerateRect(format!("{self:?}")))
        }
    }
}

/// Wraps an angle into `(−π/2, π/2]` (a line direction).
pub fn wrap_half_turn(a: f64) -> f64 {
    use core::f64::consts::PI;
    let mut a = a % PI;
    if a <= -PI / 2.0 {
        a += PI;
    } else if a > PI / 2.0 {
        a -= PI;
    }
    a
}
