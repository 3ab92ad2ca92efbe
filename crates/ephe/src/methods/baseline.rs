//! EPHE's adaptive baseline, after Wang, Uchibe and Doya, "Adaptive baseline enhances
//! EM-based policy search", Frontiers in Neurorobotics 11:1 (2017),
//! doi 10.3389/fnbot.2017.00001: instead of a fixed K best, the candidates whose return
//! exceeds a baseline b computed from the reward history enter the update, weighted by
//! R_k - b.
//!
//! Our reference does not give the paper's history rule, so these choices are ours:
//! - **History.** m_g and v_g summarise generations 0..g: with `rate = None` (the default)
//!   the plain averages over every generation so far, m_g = (1 / (g + 1)) sum_j mean(R_j)
//!   and v_g = (1 / (g + 1)) sum_j var(R_j) ("the mean of past returns"; generations have
//!   the same N, so m_g is the mean of all past returns); with `rate = gamma` exponential
//!   moving averages m_g = (1 - gamma) m_(g-1) + gamma mean(R_g), likewise v_g.
//!   var(R_j) is the generation's own variance (its mean of squared deviations).
//! - **Baseline.** b_g = m_(g-1) + c sqrt(v_(g-1)), c = `std_multiple` (0: the mean). In
//!   generation 0, which has no history, the generation's own mean and variance stand in.
//! - **Selection.** The candidates with R_k > b_g, at most K of them (the best; set
//!   K = N for no cap), with weights R_k - b_g in Eq. 9. With none above b the mean and
//!   std stay as they are; with one, the mean moves to it and the std stays (one sample
//!   has no spread, and Eq. 9 would collapse sigma to its floor). The history is updated
//!   after every generation either way.

use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};

/// The adaptive baseline's settings (`baseline = { ... }` of an EPHE config).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Baseline {
    /// c in b = m + c sqrt(v) (default 0: the mean of the history).
    #[serde(default)]
    pub std_multiple: f64,
    /// gamma of an exponential moving average in (0, 1]; None (default): the plain
    /// average over all past generations.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rate: Option<f64>,
}

impl Baseline {
    /// The baseline at the history's mean (c = 0, plain average).
    pub fn mean() -> Self {
        Baseline {
            std_multiple: 0.0,
            rate: None,
        }
    }

    /// Checks the settings.
    pub(crate) fn check(&self) -> Result<()> {
        if !self.std_multiple.is_finite() {
            return Err(Error::InvalidSetting(format!(
                "baseline.std_multiple = {} must be finite",
                self.std_multiple
            )));
        }
        if let Some(r) = self.rate
            && !(r > 0.0 && r <= 1.0)
        {
            return Err(Error::InvalidSetting(format!(
                "baseline.rate = {r} must lie in (0, 1]; leave it out for the plain average of all past generations"
            )));
        }
        Ok(())
    }

    /// b for a generation with `returns`, given the history so far.
    pub(crate) fn value(&self, history: Option<&History>, returns: &[f64]) -> f64 {
        let (m, v) = match history {
            Some(h) => (h.mean, h.variance),
            None => moments(returns),
        };
        if self.std_multiple == 0.0 {
            m
        } else {
            m + self.std_multiple * v.sqrt()
        }
    }

    /// The history after a generation with `returns`.
    pub(crate) fn updated(&self, history: Option<&History>, returns: &[f64]) -> History {
        let (m, v) = moments(returns);
        match history {
            None => History {
                generations: 1,
                mean: m,
                variance: v,
            },
            Some(h) => {
                let g = h.generations + 1;
                let rate = self.rate.unwrap_or(1.0 / g as f64);
                History {
                    generations: g,
                    mean: h.mean + rate * (m - h.mean),
                    variance: h.variance + rate * (v - h.variance),
                }
            }
        }
    }
}

/// The reward history the baseline is computed from.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct History {
    /// Generations seen.
    pub generations: u64,
    /// m: the average of the generations' mean returns.
    pub mean: f64,
    /// v: the average of the generations' return variances.
    pub variance: f64,
}

impl History {
    /// True when the figures can be a history (finite, v >= 0, at least one generation).
    pub(crate) fn is_valid(&self) -> bool {
        self.generations > 0
            && self.mean.is_finite()
            && self.variance.is_finite()
            && self.variance >= 0.0
    }
}

/// The mean and the variance (mean squared deviation) of `returns`.
fn moments(returns: &[f64]) -> (f64, f64) {
    let n = returns.len() as f64;
    let mean = returns.iter().sum::<f64>() / n;
    let variance = returns.iter().map(|r| (r - mean) * (r - mean)).sum::<f64>() / n;
    (mean, variance)
}
