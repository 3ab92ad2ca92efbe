//! Box bounds on the parameters: every candidate a method hands out lies in
//! [lower_i, upper_i] for every i.
//!
//! Strategy: **clip** [our choice]. A coordinate drawn outside the box is set to the
//! nearest bound, in `ask`, before the candidate is stored; the repaired candidate is what
//! `ask` hands out, what the CLI journals and what `tell` updates from (EPHE's weighted
//! averages, CMA-ES's steps y = (x - m) / sigma, PGPE's gradients use x as evaluated; FD
//! regresses on x - theta). Clipping keeps the number of episodes fixed, which matters when
//! each costs a robot's minute; resampling would bias nothing near the bounds but costs
//! draws without bound. The mean itself is not clipped: it is a weighted average of
//! candidates inside the box, so it stays inside (FD's step may leave it, and its next
//! candidates are clipped). PGPE's symmetric sampling cannot be combined with bounds (a
//! clipped pair is no longer symmetric).

use crate::error::{Error, Result};
use crate::param::{Candidates, PerParam};
use serde::{Deserialize, Serialize};

/// Lower and upper bounds per parameter (or one scalar for all).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Bounds {
    /// lower_i, finite.
    pub lower: PerParam,
    /// upper_i, finite and > lower_i.
    pub upper: PerParam,
}

impl Bounds {
    /// The box [lower, upper].
    pub fn new(lower: impl Into<PerParam>, upper: impl Into<PerParam>) -> Self {
        Bounds {
            lower: lower.into(),
            upper: upper.into(),
        }
    }

    /// The bounds expanded to `dim` values each, checked: finite, lower < upper, and
    /// `start` (the initial mean) inside the box.
    pub(crate) fn resolve(&self, start: &[f64]) -> Result<Box> {
        let dim = start.len();
        let expand = |p: &PerParam, name: &'static str| -> Result<Vec<f64>> {
            let v = match p {
                PerParam::Scalar(x) => vec![*x; dim],
                PerParam::Vector(v) if v.len() == dim => v.clone(),
                PerParam::Vector(v) => {
                    return Err(Error::DimensionMismatch {
                        name,
                        expected: dim,
                        found: v.len(),
                    });
                }
            };
            match v.iter().position(|x| !x.is_finite()) {
                Some(index) => Err(Error::NotFinite {
                    name,
                    index,
                    value: v[index],
                }),
                None => Ok(v),
            }
        };
        let (lo, hi) = (
            expand(&self.lower, "bounds.lower")?,
            expand(&self.upper, "bounds.upper")?,
        );
        for i in 0..dim {
            if lo[i] >= hi[i] {
                return Err(Error::InvalidBounds(format!(
                    "bounds.lower[{i}] = {} must be below bounds.upper[{i}] = {}",
                    lo[i], hi[i]
                )));
            }
            if !(lo[i] <= start[i] && start[i] <= hi[i]) {
                return Err(Error::InvalidBounds(format!(
                    "initial_mean[{i}] = {} lies outside the bounds [{}, {}]; start inside the box",
                    start[i], lo[i], hi[i]
                )));
            }
        }
        Ok(Box { lo, hi })
    }
}

/// Resolved bounds.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Box {
    lo: Vec<f64>,
    hi: Vec<f64>,
}

impl Box {
    /// Clips every candidate into the box.
    pub(crate) fn clip(&self, candidates: &mut Candidates) {
        for row in candidates.iter_mut() {
            for ((x, &lo), &hi) in row.iter_mut().zip(&self.lo).zip(&self.hi) {
                *x = x.clamp(lo, hi);
            }
        }
    }

    /// True when `x` lies on a face of the box (a clipped candidate, or one drawn exactly
    /// there).
    pub(crate) fn touches(&self, x: &[f64]) -> bool {
        x.iter()
            .zip(&self.lo)
            .zip(&self.hi)
            .any(|((x, lo), hi)| x == lo || x == hi)
    }

    /// True when every candidate lies in the box.
    pub(crate) fn holds(&self, candidates: &Candidates) -> bool {
        candidates.iter().all(|row| {
            row.iter()
                .zip(&self.lo)
                .zip(&self.hi)
                .all(|((x, lo), hi)| lo <= x && x <= hi)
        })
    }
}

/// Clips freshly drawn candidates when the config has bounds (the bounds were checked when
/// the optimizer was built).
pub(crate) fn apply(bounds: Option<&Bounds>, start: &[f64], candidates: &mut Candidates) {
    if let Some(b) = bounds.and_then(|b| b.resolve(start).ok()) {
        b.clip(candidates);
    }
}

/// The resolved box of a config's bounds, if it has any (they were checked when the
/// optimizer was built).
pub(crate) fn resolved(bounds: Option<&Bounds>, start: &[f64]) -> Option<Box> {
    bounds.and_then(|b| b.resolve(start).ok())
}

/// Checks a loaded state's pending candidates against the config's bounds.
pub(crate) fn check_pending(
    bounds: &Bounds,
    start: &[f64],
    pending: Option<&Candidates>,
) -> Result<()> {
    if let Some(c) = pending
        && !bounds.resolve(start)?.holds(c)
    {
        return Err(Error::InvalidState(
            "a pending candidate lies outside the bounds".into(),
        ));
    }
    Ok(())
}
