//! The generation loop for an objective that runs in this process.

use crate::error::Result;
use crate::optimizer::{Optimizer, Report};
use crate::seed::{self, Stream};
use rayon::prelude::*;

/// Where one evaluation sits: handed to the objective with the parameters.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EvalContext {
    /// The generation being evaluated.
    pub generation: u64,
    /// The candidate's index in the generation.
    pub sample: usize,
    /// The episode's seed, `derive(episode_seed, [Episode, generation, sample])`: use it for
    /// every random draw of the episode (start state, noise).
    pub seed: u64,
}

/// When to stop.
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

/// Why a run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopReason {
    /// `max_generations` generations were run.
    MaxGenerations,
    /// A return reached `target_return`.
    TargetReached,
}

/// The reports of every generation, and why the run ended.
#[derive(Debug, Clone, PartialEq)]
pub struct RunOutcome {
    /// One report per generation, in order.
    pub reports: Vec<Report>,
    /// Why the run ended.
    pub stop: StopReason,
}

/// Runs `optimizer` on `objective` until a stop rule fires.
///
/// The candidates of a generation are evaluated in parallel on rayon's pool, each at a fixed
/// index with its own episode seed, so the result is bit-identical at any thread count.
/// `observer` sees every report (a progress bar, a log, a checkpoint).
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
    let mut reports = Vec::new();
    for _ in 0..options.max_generations {
        let report = generation(optimizer, &objective, options.episode_seed)?;
        observer(&report, optimizer);
        let reached = options
            .target_return
            .is_some_and(|t| report.returns.max >= t);
        reports.push(report);
        if reached {
            return Ok(RunOutcome {
                reports,
                stop: StopReason::TargetReached,
            });
        }
    }
    Ok(RunOutcome {
        reports,
        stop: StopReason::MaxGenerations,
    })
}

/// Runs one generation: ask, evaluate every candidate in parallel, tell.
///
/// Candidate `sample` of generation `g` gets the episode seed
/// `derive(episode_seed, [Episode, g, sample])` (see [`EvalContext::seed`]); it is the
/// building block of [`run`], for loops that checkpoint or log between generations.
/// On an error (for example a non-finite return) the optimizer is left as `tell` leaves it:
/// unchanged, with the generation still pending.
pub fn generation<O, F>(optimizer: &mut O, objective: &F, episode_seed: u64) -> Result<Report>
where
    O: Optimizer + ?Sized,
    F: Fn(&[f64], EvalContext) -> f64 + Sync,
{
    let generation = optimizer.generation();
    let candidates = optimizer.ask();
    let returns: Vec<f64> = (0..candidates.len())
        .into_par_iter()
        .map(|sample| {
            let seed = seed::derive(
                episode_seed,
                &[Stream::Episode as u64, generation, sample as u64],
            );
            let ctx = EvalContext {
                generation,
                sample,
                seed,
            };
            objective(candidates.get(sample), ctx)
        })
        .collect();
    optimizer.tell(&returns)
}

/// Like [`generation`], for an objective that evaluates several candidates at once (a
/// batched simulator): the candidates are cut into chunks of `batch` (the last may be
/// shorter), the chunks are evaluated in parallel, and `objective` gets each chunk's
/// parameters and contexts and returns one return per candidate, in order. The episode
/// seeds are those of [`generation`], so a batched objective that computes what a per-episode
/// one computes gives the same run.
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
    let generation = optimizer.generation();
    let candidates = optimizer.ask();
    let n = candidates.len();
    let batch = batch.max(1);
    let chunks: Vec<Vec<f64>> = (0..n.div_ceil(batch))
        .into_par_iter()
        .map(|c| {
            let (lo, hi) = (c * batch, ((c + 1) * batch).min(n));
            let params: Vec<&[f64]> = (lo..hi).map(|i| candidates.get(i)).collect();
            let contexts: Vec<EvalContext> = (lo..hi)
                .map(|sample| EvalContext {
                    generation,
                    sample,
                    seed: seed::derive(
                        episode_seed,
                        &[Stream::Episode as u64, generation, sample as u64],
                    ),
                })
                .collect();
            let mut returns = objective(&params, &contexts);
            // A short answer would misalign every later return: pad with NaN, which tell
            // rejects with the candidate's index.
            returns.resize(hi - lo, f64::NAN);
            returns
        })
        .collect();
    let returns: Vec<f64> = chunks.into_iter().flatten().collect();
    optimizer.tell(&returns)
}
