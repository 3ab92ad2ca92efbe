//! The ask/tell interface shared by every method, and the report of one generation.

use crate::error::{Error, Result};
use crate::param::Candidates;
use serde::{Deserialize, Serialize};

/// A black-box optimizer driven by ask/tell, maximising returns.
///
/// One generation is one [`ask`](Optimizer::ask) followed by one [`tell`](Optimizer::tell).
/// Asking again before telling hands out the same candidates. A rejected `tell` leaves the
/// optimizer exactly as it was, so the caller may correct the returns and tell again.
pub trait Optimizer {
    /// Number of policy parameters.
    fn dim(&self) -> usize;
    /// Number of candidates per generation (N).
    fn population(&self) -> usize;
    /// Index of the current generation (0 before the first tell).
    fn generation(&self) -> u64;
    /// The current mean of the search distribution: the deterministic policy to deploy
    /// (eta for EPHE and PGPE, theta for finite differences).
    fn mean(&self) -> &[f64];
    /// The current standard deviations, for methods that keep a distribution.
    fn std(&self) -> Option<&[f64]>;
    /// The candidates of the current generation (sampled on the first call, then stored).
    fn ask(&mut self) -> &Candidates;
    /// The candidates handed out by `ask` and not yet told, if any.
    fn pending(&self) -> Option<&Candidates>;
    /// Takes one return per candidate, in the order of `ask`, and updates the distribution.
    fn tell(&mut self, returns: &[f64]) -> Result<Report>;
}

/// Summary statistics of one generation's returns.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReturnStats {
    /// Mean return.
    pub mean: f64,
    /// Largest return.
    pub max: f64,
    /// Smallest return.
    pub min: f64,
    /// Index of the candidate with the largest return (the first one on ties).
    pub best: usize,
}

impl ReturnStats {
    /// Statistics of a non-empty slice of finite returns.
    pub fn of(returns: &[f64]) -> Self {
        let mut best = 0;
        let mut min = f64::INFINITY;
        for (i, &r) in returns.iter().enumerate() {
            if r > returns[best] {
                best = i;
            }
            min = min.min(r);
        }
        ReturnStats {
            mean: returns.iter().sum::<f64>() / returns.len() as f64,
            max: returns[best],
            min,
            best,
        }
    }
}

/// Figures particular to one method.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "method", rename_all = "lowercase")]
#[non_exhaustive]
pub enum Details {
    /// EPHE.
    Ephe {
        /// The K-th best return: the smallest return that entered the update.
        elite_threshold: f64,
        /// Sum of the weights of the elite.
        weight_sum: f64,
    },
    /// PGPE.
    Pgpe {
        /// The baseline b subtracted from the returns.
        baseline: f64,
        /// Euclidean norm of the mean's gradient estimate.
        mean_gradient_norm: f64,
        /// Euclidean norm of the std's gradient estimate.
        std_gradient_norm: f64,
    },
    /// Finite differences.
    Fd {
        /// The regression's intercept: the estimate of J(theta).
        intercept: f64,
        /// Euclidean norm of the gradient estimate.
        gradient_norm: f64,
    },
    /// CMA-ES.
    Cmaes {
        /// The mu-th best return: the smallest that entered the update.
        elite_threshold: f64,
        /// The global step size after the update.
        sigma: f64,
        /// ||p_sigma|| / E||N(0, I)||: above 1 sigma grows, below it shrinks.
        path_ratio: f64,
    },
}

/// What one `tell` did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Report {
    /// The generation that was told (0 for the first).
    pub generation: u64,
    /// The returns' statistics.
    pub returns: ReturnStats,
    /// The parameters of the best candidate of the generation.
    pub best_candidate: Vec<f64>,
    /// The mean after the update.
    pub mean: Vec<f64>,
    /// The standard deviations after the update (None for finite differences).
    pub std: Option<Vec<f64>>,
    /// Method-specific figures.
    pub details: Details,
}

impl Report {
    /// Mean of the standard deviations (0 when the method keeps none).
    pub fn mean_std(&self) -> f64 {
        self.std
            .as_ref()
            .map_or(0.0, |s| s.iter().sum::<f64>() / s.len() as f64)
    }
}

/// Checks a `tell` against the pending candidates: there must be some, the returns must
/// match them in number and all be finite.
pub(crate) fn check_tell<'a>(
    generation: u64,
    pending: Option<&'a Candidates>,
    returns: &[f64],
) -> Result<&'a Candidates> {
    let candidates = pending.ok_or(Error::TellWithoutAsk { generation })?;
    if returns.len() != candidates.len() {
        return Err(Error::WrongReturnCount {
            generation,
            expected: candidates.len(),
            found: returns.len(),
        });
    }
    if let Some((index, &value)) = returns.iter().enumerate().find(|(_, r)| !r.is_finite()) {
        return Err(Error::NonFiniteReturn { index, value });
    }
    Ok(candidates)
}

/// Indices of `returns` from best to worst; ties keep the lower index first, so the order
/// (and every sum taken in it) does not depend on how candidates were numbered.
pub(crate) fn ranking(returns: &[f64]) -> Vec<usize> {
    let mut order: Vec<usize> = (0..returns.len()).collect();
    order.sort_by(|&a, &b| returns[b].total_cmp(&returns[a]).then(a.cmp(&b)));
    order
}

/// Euclidean norm.
pub(crate) fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

/// Checks a deserialised optimizer state: vectors of the right length, a finite mean,
/// positive finite stds, pending candidates of the right shape.
pub(crate) fn check_state(
    dim: usize,
    population: usize,
    mean: &[f64],
    std: Option<&[f64]>,
    pending: Option<&Candidates>,
) -> Result<()> {
    let bad = |what: String| Err(Error::InvalidState(what));
    if mean.len() != dim || mean.iter().any(|m| !m.is_finite()) {
        return bad(format!("the mean must hold {dim} finite numbers"));
    }
    if let Some(s) = std
        && (s.len() != dim || s.iter().any(|v| !(v.is_finite() && *v > 0.0)))
    {
        return bad(format!("the std must hold {dim} finite numbers > 0"));
    }
    if let Some(c) = pending
        && (c.len() != population || c.dim() != dim)
    {
        return bad(format!(
            "pending candidates must be {population} vectors of {dim} numbers"
        ));
    }
    Ok(())
}

/// Rejects an update whose result is not finite (a learning rate far too large).
pub(crate) fn check_diverged(
    method: &'static str,
    values: &[f64],
    hint: &'static str,
) -> Result<()> {
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(index) => Err(Error::Diverged {
            method,
            index,
            hint,
        }),
    }
}
