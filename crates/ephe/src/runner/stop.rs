//! When the generation loop stops: [`StopRules`], checked after every generation, and the
//! [`StopReason`] of the rule that fired.
//!
//! Every rule is off unless set. They are checked in the order of the fields below, and the
//! first that holds ends the run.

use super::progress::{LastGeneration, Progress, TOL_FUN_HISTORY};
use crate::optimizer::Optimizer;
use serde::{Deserialize, Serialize};
use std::time::Duration;

/// Why a run ended.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "reason")]
#[non_exhaustive]
pub enum StopReason {
    /// `max_generations` generations were run.
    MaxGenerations,
    /// The next generation would exceed `max_episodes` episodes.
    EpisodeBudget,
    /// A generation's best return reached `target_return`.
    TargetReached,
    /// `max_time` has passed.
    WallClock,
    /// The mean of the stds fell below `min_std` (EPHE's collapse).
    SigmaBelow,
    /// The best return has not improved for `patience` generations.
    NoImprovement,
    /// The returns are flat: the generation's returns and the last generations' best
    /// returns span less than `tol_fun`.
    TolFun,
    /// Every coordinate's step scale is below `tol_x`.
    TolX,
    /// The covariance's condition number exceeds `max_condition`.
    ConditionNumber,
    /// An observer stopped the run.
    Observer {
        /// What the observer said.
        message: String,
    },
}

impl std::fmt::Display for StopReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let text = match self {
            StopReason::MaxGenerations => "the generation limit was reached",
            StopReason::EpisodeBudget => "the episode budget was spent",
            StopReason::TargetReached => "the target return was reached",
            StopReason::WallClock => "the time limit passed",
            StopReason::SigmaBelow => "the search distribution collapsed (std below min_std)",
            StopReason::NoImprovement => "the best return stopped improving",
            StopReason::TolFun => "the returns are flat (tol_fun)",
            StopReason::TolX => "the steps are below tol_x",
            StopReason::ConditionNumber => "the covariance is ill-conditioned",
            StopReason::Observer { message } => {
                return write!(f, "an observer stopped the run: {message}");
            }
        };
        f.write_str(text)
    }
}

/// The stopping rules of a run; each is off when `None`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StopRules {
    /// Stop after this many generations in all (counting those before a resume).
    pub max_generations: Option<u64>,
    /// Stop before a generation that would take the episodes used (invalid ones
    /// included) beyond this budget.
    pub max_episodes: Option<u64>,
    /// Stop once a generation's best return is at least this (in the optimizer's sense:
    /// with `minimize`, give the negated cost).
    pub target_return: Option<f64>,
    /// Stop once this much wall-clock time has passed in this process.
    #[serde(with = "opt_seconds", default)]
    pub max_time: Option<Duration>,
    /// Stop when the mean of the search distribution's stds falls below this (methods
    /// without a std never stop by it).
    pub min_std: Option<f64>,
    /// Stop when the best return so far has not improved for this many generations.
    pub patience: Option<u64>,
    /// Stop when the current generation's returns, and the best returns of the last
    /// [`TOL_FUN_HISTORY`] generations, each span less than this (pycma's TolFun, for
    /// returns).
    pub tol_fun: Option<f64>,
    /// Stop when every coordinate's step scale ([`Optimizer::step_scales`]: the std, or for
    /// CMA-ES sigma max(|p_c,i|, sqrt(C_ii)) as pycma's TolX) is below this.
    pub tol_x: Option<f64>,
    /// Stop when the covariance's condition number ([`Optimizer::condition_number`]) is
    /// above this (pycma's default: 1e14).
    pub max_condition: Option<f64>,
}

/// Seconds as an optional float in serde.
mod opt_seconds {
    use serde::{Deserialize, Deserializer, Serializer};
    use std::time::Duration;

    pub fn serialize<S: Serializer>(d: &Option<Duration>, s: S) -> Result<S::Ok, S::Error> {
        match d {
            Some(d) => s.serialize_some(&d.as_secs_f64()),
            None => s.serialize_none(),
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<Duration>, D::Error> {
        let v: Option<f64> = Option::deserialize(d)?;
        v.map(|s| {
            Duration::try_from_secs_f64(s).map_err(|_| {
                serde::de::Error::custom(format!(
                    "max_time = {s}: give a non-negative number of seconds"
                ))
            })
        })
        .transpose()
    }
}

impl StopRules {
    /// No rule but a generation limit.
    pub fn generations(n: u64) -> StopRules {
        StopRules {
            max_generations: Some(n),
            ..StopRules::default()
        }
    }

    /// Checks the rules' values: every tolerance finite and positive, a finite target.
    ///
    /// # Errors
    /// [`crate::Error::NotPositive`] for a min_std, tol_fun, tol_x or max_condition that is
    /// not finite and > 0, [`crate::Error::NotFinite`] for a target_return that is not
    /// finite (each naming the rule). A budget is not required here; [`crate::Runner::run`]
    /// requires one.
    pub fn validate(&self) -> crate::Result<()> {
        let positive = [
            ("min_std", self.min_std),
            ("tol_fun", self.tol_fun),
            ("tol_x", self.tol_x),
            ("max_condition", self.max_condition),
        ];
        for (name, v) in positive {
            if let Some(v) = v {
                crate::param::check_positive(name, v)?;
            }
        }
        if let Some(t) = self.target_return
            && !t.is_finite()
        {
            return Err(crate::Error::NotFinite {
                name: "target_return",
                index: 0,
                value: t,
            });
        }
        Ok(())
    }

    /// The rule that holds before the next generation (budgets: generations, episodes,
    /// time), if any. `next_episodes` is what the next generation needs at least.
    pub(crate) fn before_generation(&self, p: &Progress, next_episodes: u64) -> Option<StopReason> {
        if self.max_generations.is_some_and(|g| p.generations >= g) {
            return Some(StopReason::MaxGenerations);
        }
        if self
            .max_episodes
            .is_some_and(|b| p.episodes.saturating_add(next_episodes) > b)
        {
            return Some(StopReason::EpisodeBudget);
        }
        if self.max_time.is_some_and(|t| p.elapsed() >= t) {
            return Some(StopReason::WallClock);
        }
        None
    }

    /// The rule that holds after a generation's report, if any.
    pub(crate) fn after_generation<O: Optimizer + ?Sized>(
        &self,
        last: &LastGeneration,
        optimizer: &O,
        p: &Progress,
    ) -> Option<StopReason> {
        if self.target_return.is_some_and(|t| last.max_return >= t) {
            return Some(StopReason::TargetReached);
        }
        if self
            .min_std
            .is_some_and(|m| last.mean_std.is_some_and(|s| s < m))
        {
            return Some(StopReason::SigmaBelow);
        }
        if self
            .patience
            .is_some_and(|g| p.generations.saturating_sub(p.best_generation) >= g)
        {
            return Some(StopReason::NoImprovement);
        }
        if let Some(tol) = self.tol_fun
            && last.max_return - last.min_return < tol
            && p.recent_best.len() >= TOL_FUN_HISTORY
        {
            let (lo, hi) = p
                .recent_best
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &v| {
                    (l.min(v), h.max(v))
                });
            if hi - lo < tol {
                return Some(StopReason::TolFun);
            }
        }
        if let Some(tol) = self.tol_x
            && optimizer
                .step_scales()
                .is_some_and(|s| s.iter().all(|&v| v < tol))
        {
            return Some(StopReason::TolX);
        }
        if let Some(max) = self.max_condition
            && optimizer.condition_number().is_some_and(|c| c > max)
        {
            return Some(StopReason::ConditionNumber);
        }
        None
    }
}
