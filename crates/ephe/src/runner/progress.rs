//! What the loop knows about a run besides the optimizer: generations and episodes used,
//! the best return so far. It is part of a checkpoint, so a resumed run stops where an
//! uninterrupted one does.

use crate::error::{Error, Result};
use crate::optimizer::Report;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;
use std::time::{Duration, Instant};

/// Generations of best returns that [`StopRules::tol_fun`](super::StopRules::tol_fun) looks back over
/// (the progress keeps that many in `recent_best`).
pub const TOL_FUN_HISTORY: usize = 10;

/// The figures of a generation's report that the stop rules read.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LastGeneration {
    /// Its largest (oriented) return.
    pub max_return: f64,
    /// Its smallest (oriented) return.
    pub min_return: f64,
    /// The mean of the stds after its update (None for a method without a std).
    pub mean_std: Option<f64>,
}

impl LastGeneration {
    /// The figures of `report`.
    pub fn of(report: &Report) -> Self {
        LastGeneration {
            max_return: report.returns.max,
            min_return: report.returns.min,
            mean_std: report.std.as_ref().map(|_| report.mean_std()),
        }
    }
}

/// One evaluation of the mean policy during a run ([`Runner::evaluate_every`](super::Runner::evaluate_every)):
/// episodes on fixed seeds, not counted in the budget, their observations not recorded.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Evaluation {
    /// Generations told when the mean was evaluated (the mean after that many updates).
    pub generation: u64,
    /// Training episodes used by then (invalid ones included; evaluations never count).
    pub episodes: u64,
    /// The mean return of the valid evaluation episodes (None when none was valid).
    pub mean_return: Option<f64>,
    /// Evaluation episodes run.
    pub runs: u32,
    /// Of them, the valid ones (a finite return).
    pub valid: u32,
}

impl Evaluation {
    /// The evaluation of the mean after `generation` generations and `episodes` training
    /// episodes, from its episodes' returns (None or a non-finite value: invalid).
    pub fn of(generation: u64, episodes: u64, returns: &[Option<f64>]) -> Self {
        let valid: Vec<f64> = returns
            .iter()
            .filter_map(|r| r.filter(|v| v.is_finite()))
            .collect();
        let mean_return =
            (!valid.is_empty()).then(|| valid.iter().sum::<f64>() / valid.len() as f64);
        Evaluation {
            generation,
            episodes,
            mean_return,
            runs: u32::try_from(returns.len()).unwrap_or(u32::MAX),
            valid: u32::try_from(valid.len()).unwrap_or(u32::MAX),
        }
    }
}

/// The run's counters (serialised in checkpoints; the clock is not).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Progress {
    /// Generations told so far.
    pub generations: u64,
    /// Episodes evaluated so far, invalid ones included.
    pub episodes: u64,
    /// Invalid episodes so far.
    pub invalid_episodes: u64,
    /// The best return told so far (training returns only), if any.
    pub best_return: Option<f64>,
    /// The parameters that returned it.
    pub best_params: Option<Vec<f64>>,
    /// `generations` when `best_return` was last improved.
    pub best_generation: u64,
    /// The best returns of the last generations, oldest first (for TolFun).
    pub recent_best: VecDeque<f64>,
    /// What the stop rules read of the last generation's report, so that a run resumed
    /// from a checkpoint of the generation at which a rule fired stops there too (None
    /// before the first generation, and in older checkpoints).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub last: Option<LastGeneration>,
    /// The evaluations of the mean policy so far, oldest first (empty without
    /// [`Runner::evaluate_every`](super::Runner::evaluate_every)).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub evaluations: Vec<Evaluation>,
    /// When this process started the run.
    #[serde(skip, default = "Instant::now")]
    pub started: Instant,
}

impl Default for Progress {
    fn default() -> Self {
        Progress {
            generations: 0,
            episodes: 0,
            invalid_episodes: 0,
            best_return: None,
            best_params: None,
            best_generation: 0,
            recent_best: VecDeque::new(),
            last: None,
            evaluations: Vec::new(),
            started: Instant::now(),
        }
    }
}

impl PartialEq for Progress {
    /// Equal counters (the clock aside).
    fn eq(&self, o: &Self) -> bool {
        (
            self.generations,
            self.episodes,
            self.invalid_episodes,
            self.best_return,
            &self.best_params,
            self.best_generation,
            &self.recent_best,
            self.last,
            &self.evaluations,
        ) == (
            o.generations,
            o.episodes,
            o.invalid_episodes,
            o.best_return,
            &o.best_params,
            o.best_generation,
            &o.recent_best,
            o.last,
            &o.evaluations,
        )
    }
}

impl Progress {
    /// Time since this process started the run.
    pub fn elapsed(&self) -> Duration {
        self.started.elapsed()
    }

    /// Checks counters read from a checkpoint: a best generation no later than the last,
    /// no more invalid episodes than episodes (and at least one episode per generation),
    /// a finite best return with its parameters, and a TolFun history no longer than the
    /// run. A resumed run trusts these, so an edited checkpoint must not reach the loop.
    ///
    /// # Errors
    /// [`Error::InvalidState`] naming the inconsistent counter.
    pub fn validate(&self) -> Result<()> {
        let bad = |what: String| Err(Error::InvalidState(format!("the run's progress: {what}")));
        if self.best_generation > self.generations {
            return bad(format!(
                "the best return was found at generation {} but only {} were told",
                self.best_generation, self.generations
            ));
        }
        if self.invalid_episodes > self.episodes || self.episodes < self.generations {
            return bad(format!(
                "{} episodes ({} invalid) cannot make {} generations",
                self.episodes, self.invalid_episodes, self.generations
            ));
        }
        if self.best_return.is_some_and(|b| !b.is_finite())
            || self.best_return.is_some() != self.best_params.is_some()
            || self
                .best_params
                .as_ref()
                .is_some_and(|p| p.iter().any(|v| !v.is_finite()))
            || (self.best_return.is_none() && self.generations > 0)
        {
            return bad("the best return and its parameters must be finite and given together once a generation is told".into());
        }
        if self.recent_best.len() as u64 > self.generations
            || self.recent_best.len() > TOL_FUN_HISTORY
            || self.recent_best.iter().any(|v| !v.is_finite())
        {
            return bad(format!(
                "the history of best returns holds {} values for {} generations (at most {})",
                self.recent_best.len(),
                self.generations,
                TOL_FUN_HISTORY
            ));
        }
        if let Some(l) = &self.last
            && (self.generations == 0
                || !l.max_return.is_finite()
                || !l.min_return.is_finite()
                || l.mean_std.is_some_and(|s| !s.is_finite()))
        {
            return bad(
                "the last generation's figures must be finite and follow a told generation".into(),
            );
        }
        let mut previous: Option<&Evaluation> = None;
        for e in &self.evaluations {
            let out_of_order =
                previous.is_some_and(|p| e.generation <= p.generation || e.episodes < p.episodes);
            if out_of_order
                || e.generation > self.generations
                || e.episodes > self.episodes
                || e.valid > e.runs
                || e.mean_return.is_some_and(|m| !m.is_finite())
                || e.mean_return.is_some() != (e.valid > 0)
            {
                return bad(format!(
                    "the evaluation at generation {} does not fit the run (evaluations in \
                     increasing generations, at most {} generations and {} episodes, a finite \
                     mean exactly when an episode was valid)",
                    e.generation, self.generations, self.episodes
                ));
            }
            previous = Some(e);
        }
        Ok(())
    }

    /// The training episodes used when an evaluation of the mean first reached `threshold`
    /// (None if none did): the "episodes to threshold" of a benchmark.
    pub fn episodes_to(&self, threshold: f64) -> Option<u64> {
        self.evaluations
            .iter()
            .find(|e| e.mean_return.is_some_and(|m| m >= threshold))
            .map(|e| e.episodes)
    }

    /// Counts a told generation.
    pub(crate) fn record(&mut self, report: &Report, episodes: u64, invalid: u64) {
        self.generations += 1;
        self.episodes += episodes;
        self.invalid_episodes += invalid;
        if self.best_return.is_none_or(|b| report.returns.max > b) {
            self.best_return = Some(report.returns.max);
            self.best_params = Some(report.best_candidate.clone());
            self.best_generation = self.generations;
        }
        self.last = Some(LastGeneration::of(report));
        self.recent_best.push_back(report.returns.max);
        if self.recent_best.len() > TOL_FUN_HISTORY {
            self.recent_best.pop_front();
        }
    }
}
