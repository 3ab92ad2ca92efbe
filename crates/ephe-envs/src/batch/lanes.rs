//! Lane-wise kernels on `[f64; LANES]`: the batched rollouts' arithmetic.
//!
//! Every function is a loop over the lanes with no branch that depends on a lane's value
//! (selections compile to blends), so that LLVM vectorises it for whatever instruction set
//! the caller was compiled for (see [`super`] for the run-time dispatch). The transcendental
//! functions are those of [`crate::math`], which the scalar path uses too.

use crate::math;

/// Episodes stepped together: 8 doubles fill one AVX-512 register (two AVX2 registers).
pub const LANES: usize = 8;

/// One value per lane.
pub type V = [f64; LANES];

/// Lane-wise `f(a)`.
#[inline(always)]
pub fn map(a: &V, f: impl Fn(f64) -> f64) -> V {
    let mut out = [0.0; LANES];
    for l in 0..LANES {
        out[l] = f(a[l]);
    }
    out
}

/// Lane-wise e^x.
#[inline(always)]
pub fn exp(x: &V) -> V {
    map(x, math::exp)
}

/// Lane-wise (sin x, cos x).
#[inline(always)]
pub fn sin_cos(x: &V) -> (V, V) {
    let mut s = [0.0; LANES];
    let mut c = [0.0; LANES];
    for l in 0..LANES {
        (s[l], c[l]) = math::sin_cos(x[l]);
    }
    (s, c)
}

/// Lane-wise tanh.
#[inline(always)]
pub fn tanh(x: &V) -> V {
    map(x, math::tanh)
}
