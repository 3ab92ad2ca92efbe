//! The generation loop, once, for every front end (the CLI's experiments and `drive`, the
//! Python package, a user's own program): ask, evaluate (in parallel or in sequence, per
//! candidate or per batch), retry invalid episodes with fresh seeds, tell, record the
//! progress, call the observers, check the stopping rules.
//!
//! ```
//! use ephe::runner::{Parallel, Runner, StopReason, StopRules};
//! use ephe::{EpheConfig, Weights};
//! // Maximise -|theta - (1, 2)|^2 (negative returns: rank weights).
//! let mut opt = EpheConfig::new(vec![0.0, 0.0], 2.0).weights(Weights::Rank).seed(1).build()?;
//! let rules = StopRules { max_generations: Some(200), min_std: Some(1e-6), ..StopRules::default() };
//! let out = Runner::new(&mut opt)
//!     .stop(rules)
//!     .run(&mut Parallel(|t: &[f64], _| -((t[0] - 1.0).powi(2) + (t[1] - 2.0).powi(2))))?;
//! assert_eq!(out.stop, StopReason::SigmaBelow);
//! assert!(out.progress.best_return.unwrap() > -1e-6);
//! # Ok::<(), ephe::Error>(())
//! ```
//!
//! Determinism: candidate `sample` of generation `g`, attempt `a`, is evaluated with the seed
//! [`seed::episode`](crate::seed::episode)`(episode_seed, g, sample, a)`, whatever the
//! objective's parallelism, so a run is the same bit for bit at any thread count, and a run
//! resumed from a [`Checkpoint`] ends as the uninterrupted one.

mod legacy;
mod objective;
mod observer;
mod progress;
mod stop;

pub use legacy::{RunOptions, generation, generation_batched, run};
pub use objective::{Batched, EvalContext, Objective, Outcome, Parallel, Sequential};
pub use observer::{Checkpoint, Checkpointer, Control, Csv, JsonLines, Observer};
pub use progress::{Evaluation, LastGeneration, Progress, TOL_FUN_HISTORY};
pub use stop::{StopReason, StopRules};

use crate::error::{Error, Result};
use crate::optimizer::{Optimizer, Report};

/// One told generation: its report and what it cost.
#[derive(Debug, Clone, PartialEq)]
pub struct Generation {
    /// The report of the tell.
    pub report: Report,
    /// Episodes evaluated, invalid ones included.
    pub episodes: u64,
    /// Invalid episodes among them.
    pub invalid: u64,
}

/// Runs one generation: ask, evaluate every candidate, evaluate the invalid ones again
/// with their next attempt's seed (up to `max_invalid` times each), tell.
///
/// An invalid episode is never told. On an error (the objective's, a candidate invalid
/// more than `max_invalid` times, a rejected tell) the optimizer is left with the
/// generation pending, as `tell` leaves it.
///
/// # Errors
/// [`Error::TooManyInvalid`] when a candidate is invalid on every attempt, the objective's
/// errors, and those of [`Optimizer::tell`].
pub fn step<O, J>(
    optimizer: &mut O,
    objective: &mut J,
    episode_seed: u64,
    max_invalid: u32,
) -> Result<Generation>
where
    O: Optimizer + ?Sized,
    J: Objective + ?Sized,
{
    let generation = optimizer.generation();
    let candidates = optimizer.ask();
    let n = candidates.len();
    let mut returns: Vec<Option<f64>> = vec![None; n];
    let mut todo: Vec<usize> = (0..n).collect();
    let (mut episodes, mut invalid) = (0u64, 0u64);
    for attempt in 0..=max_invalid {
        let params: Vec<&[f64]> = todo.iter().map(|&i| candidates.get(i)).collect();
        let contexts: Vec<EvalContext> = todo
            .iter()
            .map(|&sample| EvalContext {
                generation,
                sample,
                attempt,
                seed: crate::seed::episode(episode_seed, generation, sample, attempt),
            })
            .collect();
        let outcomes = objective.evaluate(&params, &contexts)?;
        if outcomes.len() != todo.len() {
            return Err(Error::Objective(format!(
                "the objective returned {} outcomes for {} candidates; return one per candidate, in order",
                outcomes.len(),
                todo.len()
            )));
        }
        episodes += todo.len() as u64;
        let mut again = Vec::new();
        for (&i, outcome) in todo.iter().zip(outcomes) {
            // One rule for every front end: a return that is not finite (NaN, an
            // infinity) is an invalid episode, retried with the next attempt's seed.
            let outcome = match outcome {
                Outcome::Return(r) if !r.is_finite() => {
                    Outcome::Invalid(format!("the return is {r}, not a finite number"))
                }
                other => other,
            };
            match outcome {
                Outcome::Return(r) => returns[i] = Some(r),
                Outcome::Invalid(reason) => {
                    invalid += 1;
                    if attempt == max_invalid {
                        return Err(Error::TooManyInvalid {
                            generation,
                            sample: i,
                            attempts: attempt + 1,
                            reason,
                        });
                    }
                    again.push(i);
                }
            }
        }
        todo = again;
        if todo.is_empty() {
            break;
        }
    }
    let returns: Vec<f64> = returns.into_iter().map(|r| r.unwrap_or(f64::NAN)).collect();
    let report = optimizer.tell(&returns)?;
    Ok(Generation {
        report,
        episodes,
        invalid,
    })
}

/// How a run ended.
#[derive(Debug, Clone, PartialEq)]
pub struct RunOutcome {
    /// One report per generation run in this call, in order.
    pub reports: Vec<Report>,
    /// Why the run ended.
    pub stop: StopReason,
    /// The run's counters at the end (the best return so far among them).
    pub progress: Progress,
}

/// A hook the loop calls after each told generation, before the evaluation and the
/// observers, with the optimizer and the run's progress: the objective's own update (a
/// gymnasium observation normaliser).
type EndGeneration<'a, O> = Box<dyn FnMut(&O, &Progress) -> Result<()> + 'a>;

/// Evaluates the mean policy: `evaluate(mean, seeds)` returns one return per seed, or
/// None for an invalid episode.
type Evaluator<'a> = Box<dyn FnMut(&[f64], &[u64]) -> Result<Vec<Option<f64>>> + 'a>;

/// How often and on how many episodes the mean is evaluated.
struct EvaluationPlan<'a> {
    every: u64,
    episodes: usize,
    evaluate: Evaluator<'a>,
}

/// The loop: an optimizer, its stopping rules, observers, and how to seed and retry
/// episodes. Build it, then [`run`](Runner::run) it on an [`Objective`].
pub struct Runner<'a, O: ?Sized> {
    optimizer: &'a mut O,
    episode_seed: u64,
    rules: StopRules,
    max_invalid: u32,
    observers: Vec<Box<dyn Observer<O> + 'a>>,
    progress: Progress,
    end_generation: Option<EndGeneration<'a, O>>,
    evaluation: Option<EvaluationPlan<'a>>,
}

impl<'a, O: Optimizer + ?Sized> Runner<'a, O> {
    /// A loop for `optimizer` with episode seed root 0, no stopping rule yet (set at least
    /// a budget: `max_generations`, `max_episodes` or `max_time`), and up to 3
    /// re-evaluations of an invalid episode.
    pub fn new(optimizer: &'a mut O) -> Self {
        Runner {
            optimizer,
            episode_seed: 0,
            rules: StopRules::default(),
            max_invalid: 3,
            observers: Vec::new(),
            progress: Progress::default(),
            end_generation: None,
            evaluation: None,
        }
    }

    /// The root of the episode seeds (see [`EvalContext::seed`]).
    pub fn episode_seed(mut self, seed: u64) -> Self {
        self.episode_seed = seed;
        self
    }

    /// The stopping rules.
    pub fn stop(mut self, rules: StopRules) -> Self {
        self.rules = rules;
        self
    }

    /// How many times an invalid episode is evaluated again before the run fails.
    pub fn max_invalid(mut self, n: u32) -> Self {
        self.max_invalid = n;
        self
    }

    /// Adds an observer, called after every generation in the order added.
    pub fn observe(mut self, observer: impl Observer<O> + 'a) -> Self {
        self.observers.push(Box::new(observer));
        self
    }

    /// Calls `hook(optimizer, progress)` after each told generation, before the evaluation
    /// of the mean and the observers: the objective's own end of generation (a gymnasium
    /// adapter merges the observations it recorded into its normaliser there). An `Err`
    /// ends the run.
    pub fn end_generation(mut self, hook: impl FnMut(&O, &Progress) -> Result<()> + 'a) -> Self {
        self.end_generation = Some(Box::new(hook));
        self
    }

    /// Evaluates the mean policy after every `every`-th generation (counted as the run's
    /// progress counts them: generations 0 mod `every`) on `episodes` episodes, before the
    /// observers, so a log and a checkpoint hold it (in [`Progress::evaluations`]).
    ///
    /// `evaluate(mean, seeds)` runs one episode per seed and returns its return (None, or a
    /// value that is not finite, for an invalid episode; it is not retried). The seeds are
    /// [`seed::evaluation_episode`](crate::seed::evaluation_episode)`(episode_seed, k)` for
    /// `k < episodes`, the same at every evaluation. The evaluation episodes are not counted
    /// in any budget; the evaluator must not record their observations (a normaliser stays
    /// as the training left it). `every = 0` or `episodes = 0` evaluates nothing.
    pub fn evaluate_every(
        mut self,
        every: u64,
        episodes: usize,
        evaluate: impl FnMut(&[f64], &[u64]) -> Result<Vec<Option<f64>>> + 'a,
    ) -> Self {
        self.evaluation = (every > 0 && episodes > 0).then(|| EvaluationPlan {
            every,
            episodes,
            evaluate: Box::new(evaluate),
        });
        self
    }

    /// Continues from a checkpoint's counters (the optimizer being the checkpoint's).
    pub fn resume(mut self, progress: Progress) -> Self {
        self.progress = Progress {
            started: std::time::Instant::now(),
            ..progress
        };
        self
    }

    /// Runs generations until a stopping rule fires or an observer stops the run.
    ///
    /// # Errors
    /// [`Error::NoBudget`] for stop rules without a budget, [`Error::NotPositive`] or
    /// [`Error::NotFinite`] for a stop rule out of its range, [`Error::InvalidState`] for an
    /// inconsistent resumed progress; [`Error::TooManyInvalid`] when a candidate is invalid on every
    /// attempt; the objective's and the observers' errors; [`Optimizer::tell`]'s; a
    /// checkpoint's file errors ([`Error::File`]). The optimizer is left at its last good
    /// generation.
    pub fn run<J: Objective + ?Sized>(mut self, objective: &mut J) -> Result<RunOutcome> {
        self.rules.validate()?;
        self.progress.validate()?;
        let r = &self.rules;
        if r.max_generations.is_none() && r.max_episodes.is_none() && r.max_time.is_none() {
            return Err(Error::NoBudget);
        }
        let mut reports = Vec::new();
        let population = self.optimizer.population() as u64;
        // A resumed run whose last generation already met a rule stops where the
        // uninterrupted run stopped (the checkpoint is written before the rules are read).
        if let Some(last) = self.progress.last
            && let Some(reason) = self
                .rules
                .after_generation(&last, self.optimizer, &self.progress)
        {
            return Ok(RunOutcome {
                reports,
                stop: reason,
                progress: self.progress,
            });
        }
        let stop = loop {
            if let Some(reason) = self.rules.before_generation(&self.progress, population) {
                break reason;
            }
            let g = step(
                self.optimizer,
                objective,
                self.episode_seed,
                self.max_invalid,
            )?;
            self.progress.record(&g.report, g.episodes, g.invalid);
            if let Some(hook) = &mut self.end_generation {
                hook(self.optimizer, &self.progress)?;
            }
            self.evaluate_if_due()?;
            let mut stopped = None;
            for observer in &mut self.observers {
                if let Control::Stop(message) =
                    observer.observe(&g.report, self.optimizer, &self.progress)?
                {
                    stopped.get_or_insert(message);
                }
            }
            let last = LastGeneration::of(&g.report);
            let after = self
                .rules
                .after_generation(&last, self.optimizer, &self.progress);
            reports.push(g.report);
            if let Some(message) = stopped {
                break StopReason::Observer { message };
            }
            if let Some(reason) = after {
                break reason;
            }
        };
        Ok(RunOutcome {
            reports,
            stop,
            progress: self.progress,
        })
    }

    /// The evaluation of the mean after this generation, when one is due.
    fn evaluate_if_due(&mut self) -> Result<()> {
        let Some(plan) = &mut self.evaluation else {
            return Ok(());
        };
        let generation = self.progress.generations;
        if !generation.is_multiple_of(plan.every) {
            return Ok(());
        }
        let seeds: Vec<u64> = (0..plan.episodes)
            .map(|k| crate::seed::evaluation_episode(self.episode_seed, k))
            .collect();
        let returns = (plan.evaluate)(self.optimizer.mean(), &seeds)?;
        if returns.len() != seeds.len() {
            return Err(Error::Objective(format!(
                "the evaluator returned {} returns for {} evaluation episodes; return one per seed",
                returns.len(),
                seeds.len()
            )));
        }
        self.progress.evaluations.push(Evaluation::of(
            generation,
            self.progress.episodes,
            &returns,
        ));
        Ok(())
    }
}
