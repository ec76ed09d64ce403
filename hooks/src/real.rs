//! The floating-point type the kernels are written over.
//!
//! Every kernel is generic over [`Real`] so that an engine can trade precision for speed (f32 or f64) without a
//! second copy of the physics. Parameters are converted once, when a law set is compiled, never in the hot loop.

use num_traits::Float;
use std::fmt::Debug;

/// A floating-point scalar usable by the contact kernels: `f32` or `f64`.
pub trait Real: Float + Debug + Default + Send + Sync + 'static {
    /// Converts from `f64` (rounding to nearest for `f32`).
    fn of(x: f64) -> Self;
    /// Widens to `f64`.
    fn to_f64(self) -> f64;
}

impl Real for f64 {
    #[inline(always)]
    fn of(x: f64) -> Self {
        x
    }
    #[inline(always)]
    fn to_f64(self) -> f64 {
        self
    }
}

impl Real for f32 {
    #[inline(always)]
    fn of(x: f64) -> Self {
        x as f32
    }
    #[inline(always)]
    fn to_f64(self) -> f64 {
        self as f64
    }
}
