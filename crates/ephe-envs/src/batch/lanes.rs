//! Lane-wise kernels on `[f64; L]`: the batched rollouts' arithmetic.
//!
//! Every function is a loop over the lanes with no branch that depends on a lane's value
//! (selections compile to blends), so that LLVM vectorises it for whatever instruction set
//! the caller was compiled for (see [`super`] for the run-time dispatch). The transcendental
//! functions are those of [`crate::math`], which the scalar path uses too.

use crate::math;

/// Lane-wise `f(a)`.
#[inline(always)]
pub fn map<const L: usize>(a: &[f64; L], f: impl Fn(f64) -> f64) -> [f64; L] {
    let mut out = [0.0; L];
    for l in 0..L {
        out[l] = f(a[l]);
    }
    out
}

/// Lane-wise e^x.
#[inline(always)]
pub fn exp<const L: usize>(x: &[f64; L]) -> [f64; L] {
    map(x, math::exp)
}

/// Lane-wise (sin x, cos x).
#[inline(always)]
pub fn sin_cos<const L: usize>(x: &[f64; L]) -> ([f64; L], [f64; L]) {
    let mut s = [0.0; L];
    let mut c = [0.0; L];
    for l in 0..L {
        (s[l], c[l]) = math::sin_cos(x[l]);
    }
    (s, c)
}

/// Lane-wise tanh.
#[inline(always)]
pub fn tanh<const L: usize>(x: &[f64; L]) -> [f64; L] {
    map(x, math::tanh)
}
