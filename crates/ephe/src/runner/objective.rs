//! What the generation loop evaluates: an [`Objective`] maps a batch of candidates, each
//! with its [`EvalContext`], to one [`Outcome`] per candidate.
//!
//! Four ways to write one, from the closure a user already has:
//! - [`Parallel`]: `Fn(&[f64], EvalContext) -> T + Sync`, one candidate per call, on
//!   rayon's pool (deterministic at any thread count: each candidate carries its seed);
//! - [`Sequential`]: `FnMut(&[f64], EvalContext) -> T`, one candidate at a time, in order
//!   (hardware that allows one episode at a time);
//! - [`Batched`]: `Fn(&[&[f64]], &[EvalContext]) -> Vec<T> + Sync`, chunks of candidates
//!   evaluated in parallel (a batched simulator);
//! - any `FnMut(&[&[f64]], &[EvalContext]) -> Result<Vec<Outcome>>`: the whole request
//!   list at once, fallibly (a pool of evaluator processes, a remote cluster).
//!
//! `T` is anything that converts into an [`Outcome`]: an `f64` return, an `Option<f64>`
//! (`None` is an invalid episode) or a `Result<f64, E>` (`Err` is an invalid episode, its
//! message the reason).

use crate::error::{Error, Result};
use rayon::prelude::*;
use std::fmt::Display;

/// Where one evaluation sits: handed to the objective with the parameters.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EvalContext {
    /// The generation being evaluated.
    pub generation: u64,
    /// The candidate's index in the generation.
    pub sample: usize,
    /// 0 for the first evaluation of this candidate, k after k invalid episodes.
    pub attempt: u32,
    /// The episode's seed, [`seed::episode`](crate::seed::episode)`(episode_seed,
    /// generation, sample, attempt)`: use it for every random draw of the episode (start
    /// state, noise).
    pub seed: u64,
}

/// The result of one evaluation.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// The episode's return. One that is not finite (NaN, an infinity) is treated as
    /// [`Outcome::Invalid`]: evaluated again with the next attempt's seed, never told.
    Return(f64),
    /// The episode does not count (the robot fell off the table, the simulator failed): it
    /// is evaluated again with the next attempt's seed and never told.
    Invalid(String),
}

impl From<f64> for Outcome {
    fn from(r: f64) -> Outcome {
        Outcome::Return(r)
    }
}

impl From<Option<f64>> for Outcome {
    fn from(r: Option<f64>) -> Outcome {
        r.map_or_else(|| Outcome::Invalid("no return".into()), Outcome::Return)
    }
}

impl<E: Display> From<std::result::Result<f64, E>> for Outcome {
    fn from(r: std::result::Result<f64, E>) -> Outcome {
        r.map_or_else(|e| Outcome::Invalid(e.to_string()), Outcome::Return)
    }
}

/// Evaluates candidates; see the module documentation.
pub trait Objective {
    /// One outcome per candidate, in order: `params[i]` is evaluated under `contexts[i]`.
    /// An `Err` ends the run (an evaluator that cannot go on); an invalid episode is an
    /// [`Outcome::Invalid`] instead.
    ///
    /// # Errors
    /// Whatever the objective cannot recover from (an evaluator that died, a file it could
    /// not read): the loop stops with it. An episode that merely failed is
    /// [`Outcome::Invalid`], not an error; a result of the wrong length is refused by the
    /// loop.
    fn evaluate(&mut self, params: &[&[f64]], contexts: &[EvalContext]) -> Result<Vec<Outcome>>;
}

impl<F> Objective for F
where
    F: FnMut(&[&[f64]], &[EvalContext]) -> Result<Vec<Outcome>>,
{
    fn evaluate(&mut self, params: &[&[f64]], contexts: &[EvalContext]) -> Result<Vec<Outcome>> {
        self(params, contexts)
    }
}

/// One candidate per call, in parallel on rayon's pool.
#[derive(Debug, Clone, Copy)]
pub struct Parallel<F>(pub F);

impl<F, T> Objective for Parallel<F>
where
    F: Fn(&[f64], EvalContext) -> T + Sync,
    T: Into<Outcome> + Send,
{
    fn evaluate(&mut self, params: &[&[f64]], contexts: &[EvalContext]) -> Result<Vec<Outcome>> {
        let f = &self.0;
        Ok(params
            .par_iter()
            .zip(contexts)
            .map(|(p, &c)| f(p, c).into())
            .collect())
    }
}

/// One candidate at a time, in order.
#[derive(Debug, Clone, Copy)]
pub struct Sequential<F>(pub F);

impl<F, T> Objective for Sequential<F>
where
    F: FnMut(&[f64], EvalContext) -> T,
    T: Into<Outcome>,
{
    fn evaluate(&mut self, params: &[&[f64]], contexts: &[EvalContext]) -> Result<Vec<Outcome>> {
        Ok(params
            .iter()
            .zip(contexts)
            .map(|(p, &c)| (self.0)(p, c).into())
            .collect())
    }
}

/// Chunks of `chunk` candidates (the last may be shorter), evaluated in parallel.
#[derive(Debug, Clone, Copy)]
pub struct Batched<F> {
    /// Candidates per call (at least 1).
    pub chunk: usize,
    /// The batched evaluation.
    pub f: F,
}

impl<F, T> Objective for Batched<F>
where
    F: Fn(&[&[f64]], &[EvalContext]) -> Vec<T> + Sync,
    T: Into<Outcome> + Send,
{
    fn evaluate(&mut self, params: &[&[f64]], contexts: &[EvalContext]) -> Result<Vec<Outcome>> {
        let chunk = self.chunk.max(1);
        let f = &self.f;
        let parts: Vec<Result<Vec<Outcome>>> = params
            .par_chunks(chunk)
            .zip(contexts.par_chunks(chunk))
            .map(|(p, c)| {
                let out = f(p, c);
                if out.len() == p.len() {
                    Ok(out.into_iter().map(Into::into).collect())
                } else {
                    Err(Error::Objective(format!(
                        "a batched objective returned {} values for {} candidates; return one per candidate, in order",
                        out.len(),
                        p.len()
                    )))
                }
            })
            .collect();
        let mut all = Vec::with_capacity(params.len());
        for part in parts {
            all.extend(part?);
        }
        Ok(all)
    }
}
