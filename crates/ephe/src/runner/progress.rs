//! What the loop knows about a run besides the optimizer: generations and episodes used,
//! the best return so far. It is part of a checkpoint, so a resumed run stops where an
//! uninterrupted one does.

use crate::optimizer::Report;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;
use std::time::{Duration, Instant};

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
        ) == (
            o.generations,
            o.episodes,
            o.invalid_episodes,
            o.best_return,
            &o.best_params,
            o.best_generation,
            &o.recent_best,
        )
    }
}

impl Progress {
    /// Time since this process started the run.
    pub fn elapsed(&self) -> Duration {
        self.started.elapsed()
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
        self.recent_best.push_back(report.returns.max);
        if self.recent_best.len() > super::stop::TOL_FUN_HISTORY {
            self.recent_best.pop_front();
        }
    }
}
