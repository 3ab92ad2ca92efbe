//! The simple entry points of earlier versions, kept as thin users of the loop:
//! [`run`] (a generation limit and a target), [`generation`] and [`generation_batched`]
//! (one generation, no invalid episodes).

use super::{Batched, EvalContext, Parallel, RunOutcome, Runner, StopRules, step};
use crate::error::Result;
use crate::optimizer::{Optimizer, Report};

/// When [`run`] stops.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunOptions {
    /// Stop after this many generations.
    pub max_generations: u64,
    /// Stop as soon as a generation's best return reaches this value.
    pub target_return: Option<f64>,
    /// Root of the episode seeds (see [`EvalContext::seed`]).
    pub episode_seed: u64,
}

impl Default for RunOptions {
    fn default() -> Self {
        RunOptions {
            max_generations: 100,
            target_return: None,
            episode_seed: 0,
        }
    }
}

/// Runs `optimizer` on `objective` (one candidate per call, in parallel) until
/// `max_generations` or the target; `observer` sees every report. The [`Runner`] offers
/// every other rule, observers that can stop, invalid episodes and checkpoints.
///
/// # Errors
/// Those of [`Optimizer::tell`] (a NaN return from `objective` among them), and
/// [`Error::NotFinite`](crate::Error::NotFinite) for a `target_return` that is not finite.
pub fn run<O, F>(
    optimizer: &mut O,
    objective: F,
    options: &RunOptions,
    mut observer: impl FnMut(&Report, &O),
) -> Result<RunOutcome>
where
    O: Optimizer + ?Sized,
    F: Fn(&[f64], EvalContext) -> f64 + Sync,
{
    let rules = StopRules {
        max_generations: Some(options.max_generations),
        target_return: options.target_return,
        ..StopRules::default()
    };
    Runner::new(optimizer)
        .episode_seed(options.episode_seed)
        .stop(rules)
        .max_invalid(0)
        .observe(move |r: &Report, o: &O, _: &super::Progress| {
            observer(r, o);
            Ok(super::Control::Continue)
        })
        .run(&mut Parallel(objective))
}

/// Runs one generation: ask, evaluate every candidate in parallel, tell. Candidate
/// `sample` of generation `g` gets the episode seed `derive(episode_seed, [Episode, g,
/// sample])`. On an error (for example a non-finite return) the optimizer is left as `tell`
/// leaves it: unchanged, with the generation still pending.
///
/// # Errors
/// Those of [`Optimizer::tell`] (a NaN return from `objective` among them).
pub fn generation<O, F>(optimizer: &mut O, objective: &F, episode_seed: u64) -> Result<Report>
where
    O: Optimizer + ?Sized,
    F: Fn(&[f64], EvalContext) -> f64 + Sync,
{
    step(optimizer, &mut Parallel(objective), episode_seed, 0).map(|g| g.report)
}

/// Like [`generation`], for an objective that evaluates `batch` candidates at once (a
/// batched simulator), the chunks in parallel; the seeds are those of [`generation`]. An
/// answer of the wrong length is an error.
///
/// # Errors
/// Those of [`Optimizer::tell`] (a NaN return from `objective`, or a batch of the wrong
/// length, among them).
pub fn generation_batched<O, F>(
    optimizer: &mut O,
    batch: usize,
    objective: &F,
    episode_seed: u64,
) -> Result<Report>
where
    O: Optimizer + ?Sized,
    F: Fn(&[&[f64]], &[EvalContext]) -> Vec<f64> + Sync,
{
    let mut batched = Batched {
        chunk: batch,
        f: objective,
    };
    step(optimizer, &mut batched, episode_seed, 0).map(|g| g.report)
}
