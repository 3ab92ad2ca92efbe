//! The part of an optimizer every method shares, written once: the config, the generation
//! counter and the pending candidates ([`Core`]), and the ask/tell shell around a method's
//! own update rule ([`Rule`]).
//!
//! A method implements [`Rule`]: how it samples a generation and how it updates from the
//! returns. [`Optimizer`] then comes for every rule from the one implementation here, which
//! does the rest the same way for all: `ask` hands out the stored candidates or samples and
//! clips them to the bounds; `tell` orients costs, checks the returns against the pending
//! candidates, refuses a report that is not finite, and only then applies the update and
//! advances the generation, so a refused `tell` leaves the optimizer as it was.

use crate::error::Result;
use crate::optimizer::{Details, Optimizer, Report, ReturnStats, check_state, check_tell};
use crate::param::Candidates;
use crate::registry::{Method, Settings};
use serde::{Deserialize, Serialize};

/// What every optimizer keeps beside its update rule's own state: the config it was built
/// from, the generation counter, and the candidates `ask` handed out and `tell` has not
/// taken yet. A method's struct holds it with `#[serde(flatten)]`, so the keys `config`,
/// `generation` and `pending` stand in its checkpoint beside the method's own, as they
/// always have.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Core<C> {
    pub(crate) config: C,
    pub(crate) generation: u64,
    pub(crate) pending: Option<Candidates>,
}

impl<C: Settings> Core<C> {
    /// The core of a fresh optimizer: generation 0, nothing pending.
    pub fn new(config: C) -> Self {
        Core {
            config,
            generation: 0,
            pending: None,
        }
    }

    /// The config the optimizer was built from.
    pub fn config(&self) -> &C {
        &self.config
    }

    /// The generation counter (0 before the first tell).
    pub fn generation(&self) -> u64 {
        self.generation
    }

    /// The candidates handed out and not yet told.
    pub fn pending(&self) -> Option<&Candidates> {
        self.pending.as_ref()
    }

    /// The checks of a loaded state that hold for every method: a generation counter that
    /// can advance, a finite mean of the config's length, positive finite stds from which
    /// sampling cannot overflow, and pending candidates of `population` finite vectors of
    /// that length inside the config's bounds.
    ///
    /// # Errors
    /// [`crate::Error::InvalidState`] naming the first of them that fails.
    pub fn check(&self, population: usize, mean: &[f64], std: Option<&[f64]>) -> Result<()> {
        let start = self.config.initial_mean();
        check_state(
            start.len(),
            population,
            self.generation,
            mean,
            std,
            self.pending.as_ref(),
            self.config.bounds().map(|b| (b, start)),
        )
    }
}

/// What one update produces besides the returns' statistics: the report's figures, and
/// the rule's next state, which the shell applies only once the report is found finite.
#[derive(Debug, Clone)]
pub struct Step<N> {
    /// The rule's state after the update (applied by [`Rule::commit`]).
    pub next: N,
    /// The mean after the update.
    pub mean: Vec<f64>,
    /// The stds after the update (None for a method that keeps none).
    pub std: Option<Vec<f64>>,
    /// The method's own figures of the generation.
    pub details: Details,
    /// The candidate the report names as the generation's best, for a rule that ranks
    /// the candidates itself; None takes the first largest return.
    pub best: Option<usize>,
}

/// A method's own part of an optimizer: its sampling and its update rule, over a [`Core`].
/// Implementing it gives the type [`Optimizer`]; see the module doc for what the shell does.
pub trait Rule: Method {
    /// The state an update computes before it is applied.
    type Next;
    /// The shared part of the optimizer.
    fn core(&self) -> &Core<Self::Config>;
    /// The shared part of the optimizer, to change.
    fn core_mut(&mut self) -> &mut Core<Self::Config>;
    /// The current mean of the search distribution, the policy to deploy
    /// ([`Optimizer::mean`]; the names differ so that both traits can be in scope).
    fn centre(&self) -> &[f64];
    /// The current stds, for methods that keep a distribution ([`Optimizer::std`]).
    fn spread(&self) -> Option<&[f64]>;
    /// The number of candidates per generation ([`Optimizer::population`]).
    fn candidate_count(&self) -> usize;
    /// Draws this generation's candidates (the shell clips them to the bounds); it may
    /// refresh derived data first (CMA-ES's lazy decomposition, see [`Rule::refresh`]).
    fn sample(&mut self) -> Candidates;
    /// Brings up to date the derived data that sampling and the update of this
    /// generation's candidates use (CMA-ES's lazy decomposition); called when candidates
    /// are put back without sampling ([`Optimizer::put_pending_back`]) and before an ask
    /// ([`Optimizer::refresh_for_ask`]). True when it changed the checkpoint. Nothing
    /// (false) by default.
    fn refresh(&mut self) -> bool {
        false
    }
    /// The update from the generation's candidates and their returns (oriented for
    /// maximisation, as many as the candidates and finite).
    ///
    /// # Errors
    /// The method's refusals of these returns or of an update that leaves f64; the
    /// optimizer is then unchanged.
    fn update(&self, candidates: &Candidates, returns: &[f64]) -> Result<Step<Self::Next>>;
    /// Applies an update's next state (the shell then advances the generation).
    fn commit(&mut self, next: Self::Next);
    /// [`Optimizer::step_scales`]: the stds by default.
    fn tolx_scales(&self) -> Option<Vec<f64>> {
        self.spread().map(<[f64]>::to_vec)
    }
    /// [`Optimizer::condition_number`]: none by default.
    fn covariance_condition(&self) -> Option<f64> {
        None
    }
    /// [`Optimizer::work_estimate`]: N x dim by default.
    fn work(&self) -> f64 {
        (self.candidate_count() * self.centre().len()) as f64
    }
}

impl<R: Rule> Optimizer for R {
    fn dim(&self) -> usize {
        self.centre().len()
    }

    fn population(&self) -> usize {
        self.candidate_count()
    }

    fn generation(&self) -> u64 {
        self.core().generation
    }

    fn mean(&self) -> &[f64] {
        self.centre()
    }

    fn std(&self) -> Option<&[f64]> {
        self.spread()
    }

    fn ask(&mut self) -> &Candidates {
        if self.core().pending.is_none() {
            let mut candidates = self.sample();
            let config = &self.core().config;
            crate::bounds::apply(config.bounds(), config.initial_mean(), &mut candidates);
            self.core_mut().pending = Some(candidates);
        }
        self.core()
            .pending
            .as_ref()
            .expect("pending was just filled")
    }

    fn pending(&self) -> Option<&Candidates> {
        self.core().pending.as_ref()
    }

    fn takes_pending_back(&self) -> bool {
        true
    }

    fn put_pending_back(&mut self, candidates: Candidates) -> Result<()> {
        if self.core().pending.is_some() {
            return Err(crate::Error::InvalidState(
                "candidates are pending already".into(),
            ));
        }
        // The loaded state's check, with them pending; taken out again if it fails.
        self.core_mut().pending = Some(candidates);
        let checked = self
            .core()
            .check(self.candidate_count(), self.centre(), self.spread());
        if checked.is_err() {
            self.core_mut().pending = None;
        } else {
            self.refresh();
        }
        checked
    }

    fn refresh_for_ask(&mut self) -> bool {
        self.core().pending.is_none() && self.refresh()
    }

    fn tell(&mut self, returns: &[f64]) -> Result<Report> {
        let core = self.core();
        let generation = core.generation;
        let returns = &*crate::optimizer::oriented(returns, core.config.minimizes());
        let candidates = check_tell(generation, core.pending.as_ref(), returns)?;
        if generation + 1 == u64::MAX {
            // A state at the counter's maximum does not load (see `check_state`).
            return Err(crate::Error::InvalidState(
                "the generation counter would reach its maximum; start a new run from this mean"
                    .into(),
            ));
        }
        let step = self.update(candidates, returns)?;
        let stats = ReturnStats::of(returns);
        let report = Report {
            generation,
            best_candidate: candidates.get(step.best.unwrap_or(stats.best)).to_vec(),
            returns: stats,
            mean: step.mean,
            std: step.std,
            details: step.details,
        }
        .check_finite(R::NAME)?;
        self.commit(step.next);
        let core = self.core_mut();
        core.generation = generation + 1;
        core.pending = None;
        Ok(report)
    }

    fn step_scales(&self) -> Option<Vec<f64>> {
        self.tolx_scales()
    }

    fn condition_number(&self) -> Option<f64> {
        self.covariance_condition()
    }

    fn work_estimate(&self) -> f64 {
        self.work()
    }
}
