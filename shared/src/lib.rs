//! # `shared` — the contract between the firmware core and the host simulator
//!
//! Everything both sides of the CAN bus need lives here exactly once:
//!
//! | module | what | paper |
//! |---|---|---|
//! | [`manifold`] | poses on R³×S³, `log`/`exp` maps, parallel transport | seed 000 §III-B, footnote 1 |
//! | [`gaussian`] | Gaussians on R³×S³: density, MLE, moment matching, products | seed 000 eq. (4)–(6), (9)–(10), (16) |
//! | [`kinematics`] | LWR4+ arm model: modified DH, FK, world-frame geometric Jacobian, `τ = Jᵀw`, wrench adjoint, link inertias | seed 000 §III-A, eq. (1)–(2) |
//! | [`config`] | the controller configuration (paper defaults, validation) | seed 000 §VI |
//! | [`error`] | the one typed error for bad numeric input | — |
//! | [`frame`] | the CAN / CAN FD frame value | — |
//! | [`bus`] | the [`bus::CanBus`] trait: the one hardware seam for CAN, its no_std backends (loopback, fault injector) | — |
//! | [`wire`] | the CAN FD protocol: id plan, typed messages, framing, reassembly, bus budget (`docs/protocol.md`) | — |
//!
//! The crate is `no_std` and its core never allocates: every function works on
//! fixed-size nalgebra types and borrowed slices, so it runs unchanged in the
//! allocation-free firmware tick (f32) and in the host-side learning code (f64).
//! All math is generic over [`Real`]. nalgebra is built with `libm-force`, so
//! transcendental functions come from `libm` on every target and a host build
//! computes bit-identical results to the Cortex-M build.
//!
//! There is no `std` feature and no `alloc` anywhere outside `#[cfg(test)]`: the host-side
//! bus backends (the userspace virtual CAN bus, SocketCAN, candump logging) live in the sibling
//! crate `shared-host` (`shared/host/`), which implements [`bus::CanBus`] for them.
#![no_std]
#![deny(missing_docs)]
// `unsafe` is denied everywhere but in `fastmath`, whose one `asm!` block is the Cortex-M
// hardware square root (see there why it is bit-identical to the software one).
#![deny(unsafe_code)]

pub mod bus;
pub mod config;
pub mod counters;
pub mod error;
pub mod fastmath;
pub mod frame;
pub mod gaussian;
pub mod kinematics;
pub mod manifold;
pub mod wire;

pub use error::MathError;
pub use gaussian::Gaussian;
pub use manifold::{Pose, Tangent};

/// The scalar type of all math in this crate: `f32` on the firmware, `f64` in
/// host-side learning.
///
/// nalgebra's [`nalgebra::RealField`] plus `Copy` (so generic code passes scalars by value
/// like the primitive floats they are), plus the few elementary functions the 1 kHz tick
/// calls most, routed per type through [`fastmath`]: on `f32` they are the fast paths of the
/// Cortex-M target, on `f64` plain libm. Implemented for `f32` and `f64`.
pub trait Real: nalgebra::RealField + Copy {
    /// Converts an `f64` literal (a tolerance, a constant from the paper) to `Self`.
    #[inline]
    fn lit(x: f64) -> Self {
        nalgebra::convert(x)
    }

    /// The correctly rounded square root (IEEE 754): the same bits as libm's on every
    /// target; one `vsqrt.f32` instruction on a Cortex-M FPU for `f32` ([`fastmath::sqrtf`]).
    #[inline]
    fn sqrt_ieee(self) -> Self {
        self.sqrt()
    }

    /// `(sin x, cos x)`; for `f32` computed in `f32` arithmetic only
    /// ([`fastmath::sin_cos_f32`]), so that a single-precision FPU needs no soft double.
    #[inline]
    fn sin_cos_r(self) -> (Self, Self) {
        self.sin_cos()
    }
}

impl Real for f32 {
    #[inline]
    fn sqrt_ieee(self) -> Self {
        fastmath::sqrtf(self)
    }

    #[inline]
    fn sin_cos_r(self) -> (Self, Self) {
        fastmath::sin_cos_f32(self)
    }
}

impl Real for f64 {}
