//! The input of `guide_table`: samples and probe points.

use arbitrary::Arbitrary;
use serde::Serialize;
use shared::wire::table::GuideSample;

use crate::common::{F, floats};

#[derive(Arbitrary, Serialize, Debug, Clone)]
pub enum Cov {
    /// `diag(v_i / 1e4)` m² (a few mm to cm of standard deviation), positive when `v_i > 0`.
    Diag([u16; 3]),
    Upper([F; 6]),
}

#[derive(Arbitrary, Serialize, Debug, Clone)]
pub struct Sample {
    pub s: F,
    pub mean: [F; 3],
    pub dmean: [F; 3],
    pub cov: Cov,
}

impl Sample {
    pub fn get(&self) -> GuideSample {
        GuideSample {
            s: self.s.get(),
            mean: floats(&self.mean),
            dmean: floats(&self.dmean),
            cov_upper: match &self.cov {
                Cov::Diag(d) => {
                    let v = |i: usize| f32::from(d[i]) / 1e4;
                    [v(0), 0.0, 0.0, v(1), 0.0, v(2)]
                }
                Cov::Upper(u) => floats(u),
            },
        }
    }
}

#[derive(Arbitrary, Serialize, Debug, Clone)]
pub struct Probe {
    pub s: F,
    pub x: [F; 3],
    pub j_min: F,
}

#[derive(Arbitrary, Serialize, Debug, Clone)]
pub struct Input {
    pub version: u16,
    pub samples: Vec<Sample>,
    pub probes: Vec<Probe>,
}

/// The enums of this input with their variant counts (for `seed::to_bytes`).
pub const ENUMS: &[(&str, u32)] = &[("F", 4), ("Cov", 2)];
