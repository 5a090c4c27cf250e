//! Input pieces and helpers shared by the fuzz targets.

use arbitrary::Arbitrary;
use serde::Serialize;
use shared::config::Config;
use shared::wire::messages::TableKind;
use shared::wire::table;

/// A float as the fuzzer chooses it. Raw bit patterns are mostly huge, tiny or NaN, so most
/// inputs would only exercise the rejections; the other variants keep values in the ranges
/// the code is meant for while still reaching the edges.
#[derive(Arbitrary, Serialize, Debug, Clone, Copy)]
pub enum F {
    /// `v / 1000`: −32.768 … 32.767 in steps of 0.001.
    Milli(i16),
    /// `v / 65535`: 0 … 1 (phases, times, weights).
    Unit(u16),
    /// `v / 1e6`: small offsets (µ-scale).
    Micro(i16),
    /// Any bit pattern (NaN, ±∞, subnormals, 3e38).
    Raw(f32),
}

impl F {
    /// The value.
    pub fn get(self) -> f32 {
        match self {
            F::Milli(v) => f32::from(v) / 1000.0,
            F::Unit(v) => f32::from(v) / 65535.0,
            F::Micro(v) => f32::from(v) / 1e6,
            F::Raw(v) => v,
        }
    }
}

/// Every `F` of an array.
pub fn floats<const N: usize>(v: &[F; N]) -> [f32; N] {
    core::array::from_fn(|i| v[i].get())
}

/// A table kind from two bytes: 0 trajectory, 1 guide (any index, also invalid ones ≥ 8),
/// 2 configuration.
#[derive(Arbitrary, Serialize, Debug, Clone, Copy)]
pub struct Kind {
    pub sel: u8,
    pub guide: u8,
}

impl Kind {
    /// The kind.
    pub fn get(self) -> TableKind {
        match self.sel % 3 {
            0 => TableKind::Trajectory,
            1 => TableKind::Guide(self.guide % 10),
            _ => TableKind::Config,
        }
    }
}

/// Postcard bytes of a configuration that validates.
pub fn config_bytes(c: &Config) -> Vec<u8> {
    let mut buf = vec![0u8; table::CONFIG_MAX_LEN];
    let n = table::encode_config(c, &mut buf).expect("a valid configuration encodes");
    buf.truncate(n);
    buf
}

/// Bytes patched at `(offset mod len, value)` positions.
pub fn patched(mut bytes: Vec<u8>, patches: &[(u16, u8)]) -> Vec<u8> {
    if bytes.is_empty() {
        return bytes;
    }
    for &(at, v) in patches {
        let i = usize::from(at) % bytes.len();
        bytes[i] = v;
    }
    bytes
}

/// Bitwise equality of two float slices (`==` would equate 0.0 and −0.0, and never NaN).
pub fn same_bits(a: &[f32], b: &[f32]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
}
