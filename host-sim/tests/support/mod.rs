//! What the learning reference tests share: reading the numbers of the reference JSON files
//! (written by the numpy, scikit-learn and `gmr` scripts) as vectors and matrices.

use nalgebra::DMatrix;
use serde_json::Value;

/// A JSON array of numbers.
pub fn vecf(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

/// A JSON array of rows of numbers.
pub fn mat(v: &Value) -> Vec<Vec<f64>> {
    v.as_array().unwrap().iter().map(vecf).collect()
}

/// A JSON array of rows as a matrix.
pub fn dmat(v: &Value) -> DMatrix<f64> {
    let rows = mat(v);
    DMatrix::from_row_iterator(rows.len(), rows[0].len(), rows.into_iter().flatten())
}
