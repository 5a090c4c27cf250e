//! Covariances on the wire: a symmetric matrix travels as its row-major upper triangle in
//! `f32` (21 values for the 6×6 tangent covariance of R³×S³, 6 for the 3×3 position
//! covariance of a guide sample). This module is the one place that knows the order, so the
//! firmware, the simulator, the learning code and the tests cannot disagree on it.

use nalgebra::{Matrix3, Matrix6};

use super::messages::{COV_UPPER_LEN, COV3_UPPER_LEN};
use crate::Real;

/// `f32` as carried on the wire, from any scalar of the math (`f64` rounds to nearest).
#[inline]
fn to_wire<T: Real>(x: T) -> f32 {
    nalgebra::convert_unchecked::<T, f64>(x) as f32
}

/// The row-major upper triangle of a symmetric 6×6 matrix (`Σ[0,0], Σ[0,1], …, Σ[5,5]`).
pub fn pack6<T: Real>(m: &Matrix6<T>) -> [f32; COV_UPPER_LEN] {
    let mut out = [0.0f32; COV_UPPER_LEN];
    let mut it = out.iter_mut();
    for i in 0..6 {
        for j in i..6 {
            if let (Some(o), Some(&v)) = (it.next(), m.get((i, j))) {
                *o = to_wire(v);
            }
        }
    }
    out
}

/// The symmetric 6×6 matrix of a [`pack6`] triangle.
pub fn unpack6<T: Real>(u: &[f32; COV_UPPER_LEN]) -> Matrix6<T> {
    let mut m = Matrix6::zeros();
    let mut it = u.iter();
    for i in 0..6 {
        for j in i..6 {
            if let Some(&v) = it.next() {
                let v = T::lit(f64::from(v));
                if let Some(x) = m.get_mut((i, j)) {
                    *x = v;
                }
                if let Some(x) = m.get_mut((j, i)) {
                    *x = v;
                }
            }
        }
    }
    m
}

/// The row-major upper triangle of a symmetric 3×3 matrix (`Σ[0,0], Σ[0,1], Σ[0,2], Σ[1,1],
/// Σ[1,2], Σ[2,2]`).
pub fn pack3<T: Real>(m: &Matrix3<T>) -> [f32; COV3_UPPER_LEN] {
    [m.m11, m.m12, m.m13, m.m22, m.m23, m.m33].map(to_wire)
}

/// The symmetric 3×3 matrix of a [`pack3`] triangle.
pub fn unpack3<T: Real>(u: &[f32; COV3_UPPER_LEN]) -> Matrix3<T> {
    let [a, b, c, d, e, f] = u.map(|v| T::lit(f64::from(v)));
    Matrix3::new(a, b, c, b, d, e, c, e, f)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn six_by_six_round_trips_and_is_row_major() {
        let m = Matrix6::<f64>::from_fn(|i, j| (i.min(j) * 10 + i.max(j)) as f64);
        let u = pack6(&m);
        assert_eq!(u[0], 0.0);
        assert_eq!(u[1], 1.0);
        assert_eq!(u[6], 11.0);
        assert_eq!(u[20], 55.0);
        assert_eq!(unpack6::<f64>(&u), m);
        assert_eq!(unpack6::<f32>(&u), m.map(|x| x as f32));
    }

    #[test]
    fn three_by_three_round_trips() {
        let m = Matrix3::<f32>::new(1.0, 2.0, 3.0, 2.0, 4.0, 5.0, 3.0, 5.0, 6.0);
        assert_eq!(pack3(&m), [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        assert_eq!(unpack3::<f32>(&pack3(&m)), m);
    }
}
