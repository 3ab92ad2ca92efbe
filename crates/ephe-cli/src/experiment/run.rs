//! Running an experiment: every (method, run) job in parallel, each checkpointed per
//! iteration so that an interrupted experiment resumes to the same bytes.

use super::spec::ExperimentSpec;
use crate::io::atomic_write_fast;
use anyhow::{Context, Result, bail};
use ephe::runner::{Batched, Control, Runner, StopRules};
use ephe::seed::{self, Stream};
use ephe::{AnyOptimizer, Error as OptError, MethodConfig, Optimizer};
use ephe_envs::Evaluation;
use indicatif::ProgressBar;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// One row of `curves.csv`: one (method, run, iteration).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Row {
    /// Iteration, from 1.
    pub iteration: u64,
    /// Mean return of the iteration's N episodes (the paper's curves).
    pub mean_return: f64,
    /// Best return of the iteration.
    pub max_return: f64,
    /// Worst return of the iteration.
    pub min_return: f64,
    /// Mean return of the updated mean policy on the task's evaluation protocol.
    pub eval_return: f64,
    /// Mean over parameters of the search distribution's std after the update (for FD,
    /// the std of its uniform perturbations, bound / sqrt 3); None once diverged.
    pub mean_std: Option<f64>,
    /// The run had diverged (non-finite parameters or returns) by this iteration.
    pub diverged: bool,
}

/// The state of one job after some iterations: what a checkpoint holds.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct JobState {
    /// Method index in the experiment.
    pub method: usize,
    /// Run index.
    pub run: usize,
    /// The optimizer, with its generation counter and any pending candidates.
    pub optimizer: AnyOptimizer,
    /// Rows so far.
    pub rows: Vec<Row>,
    /// The iteration at which the run diverged, if it did.
    pub diverged_at: Option<u64>,
}

/// One finished job.
#[derive(Debug, Clone)]
pub struct RunResult {
    /// Method index.
    pub method: usize,
    /// Run index.
    pub run: usize,
    /// One row per iteration.
    pub rows: Vec<Row>,
    /// The final optimizer.
    pub optimizer: AnyOptimizer,
    /// The final mean's evaluation (None when it diverged).
    pub evaluation: Option<Evaluation>,
    /// Iteration of divergence, if any.
    pub diverged_at: Option<u64>,
}

/// How to run.
#[derive(Debug, Clone, Default)]
pub struct RunControl {
    /// Where per-job checkpoints go (None: no checkpoints).
    pub checkpoint_dir: Option<PathBuf>,
    /// Continue from the checkpoints found there.
    pub resume: bool,
    /// Stop every job after this many iterations in total (to test resuming).
    pub stop_after: Option<u64>,
}

/// Runs every job of `spec` and returns them ordered by (method, run).
///
/// Jobs and the episodes inside a generation run in parallel on rayon's pool; every random
/// draw is derived from (seed, run, generation, sample), so the results do not depend on the
/// number of threads. Returns Ok(None) when `stop_after` interrupted the run.
pub fn run_experiment(
    spec: &ExperimentSpec,
    control: &RunControl,
    progress: &ProgressBar,
) -> Result<Option<Vec<RunResult>>> {
    let jobs: Vec<(usize, usize)> = (0..spec.methods.len())
        .flat_map(|m| (0..spec.runs).map(move |r| (m, r)))
        .collect();
    progress.set_length(jobs.len() as u64 * spec.iterations);
    let interrupted = AtomicU64::new(0);
    let results: Vec<Option<RunResult>> = jobs
        .par_iter()
        .map(|&(m, r)| {
            let out = run_job(spec, m, r, control, progress)
                .with_context(|| format!("method {:?}, run {r}", spec.methods[m].label))?;
            if out.is_none() {
                interrupted.fetch_add(1, Ordering::Relaxed);
            }
            Ok(out)
        })
        .collect::<Result<_>>()?;
    if interrupted.load(Ordering::Relaxed) > 0 {
        return Ok(None);
    }
    Ok(Some(results.into_iter().flatten().collect()))
}

fn checkpoint_path(dir: &Path, m: usize, r: usize) -> PathBuf {
    dir.join(format!("method{m}-run{r}.json"))
}

/// Runs (or resumes) one job; None when stopped by `stop_after`.
fn run_job(
    spec: &ExperimentSpec,
    m: usize,
    r: usize,
    control: &RunControl,
    progress: &ProgressBar,
) -> Result<Option<RunResult>> {
    let config = spec.method_config(m, r)?;
    let fd_std = fd_perturbation_std(&config, spec.task.dim())?;
    let checkpoint = control
        .checkpoint_dir
        .as_ref()
        .map(|d| checkpoint_path(d, m, r));
    let mut state = match checkpoint.as_ref().filter(|p| control.resume && p.exists()) {
        Some(p) => load_checkpoint(p, m, r)?,
        None => JobState {
            method: m,
            run: r,
            optimizer: config.build()?,
            rows: Vec::new(),
            diverged_at: None,
        },
    };
    progress.inc(state.rows.len() as u64);
    let task = &spec.task;
    let episode_root = seed::derive(spec.seed, &[Stream::Episode as u64, r as u64]);
    // Episodes run in SIMD lanes (bit for bit the scalar episodes, see ephe_envs::batch).
    let objective = |ps: &[&[f64]], ctxs: &[ephe::EvalContext]| {
        let seeds: Vec<u64> = ctxs.iter().map(|c| c.seed).collect();
        match task.episodes_batch(ps, &seeds) {
            Ok(eps) => eps.iter().map(|e| e.ret).collect(),
            // Non-finite parameters: the optimizer has diverged; tell rejects the NaN.
            Err(_) => vec![f64::NAN; ps.len()],
        }
    };
    let todo = spec.iterations - (state.rows.len() as u64).min(spec.iterations);
    let budget = control.stop_after.map_or(todo, |s| s.min(todo));
    let interrupted = budget < todo;
    let mut rows = std::mem::take(&mut state.rows);
    let mut diverged_at = state.diverged_at;
    if diverged_at.is_none() && budget > 0 {
        // The library's loop, one iteration per generation; after each, the mean policy's
        // evaluation makes the row, and the job's checkpoint is written.
        let mut record = |report: &ephe::Report, opt: &AnyOptimizer, _: &ephe::runner::Progress| {
            let iteration = rows.len() as u64 + 1;
            let (row, control) = match task.evaluate_batch(opt.mean()) {
                Ok(eval) => (
                    Row {
                        iteration,
                        mean_return: report.returns.mean,
                        max_return: report.returns.max,
                        min_return: report.returns.min,
                        eval_return: eval.mean,
                        mean_std: Some(fd_std.unwrap_or_else(|| report.mean_std())),
                        diverged: false,
                    },
                    Control::Continue,
                ),
                Err(_) => {
                    diverged_at = Some(iteration);
                    (diverged_row(iteration), Control::Stop("diverged".into()))
                }
            };
            rows.push(row);
            if let Some(p) = &checkpoint {
                save_job(p, m, r, opt, &rows, diverged_at)
                    .map_err(|e| OptError::Observer(format!("{e:#}")))?;
            }
            progress.inc(1);
            Ok(control)
        };
        let batched = &mut Batched {
            chunk: task.batch_lanes(),
            f: &objective,
        };
        let ran = Runner::new(&mut state.optimizer)
            .episode_seed(episode_root)
            .max_invalid(0)
            .stop(StopRules::generations(budget))
            .observe(&mut record)
            .run(batched);
        match ran {
            Ok(_) => {}
            // A rejected update (non-finite returns of diverged parameters, an overflow):
            // the run has diverged at this iteration.
            Err(
                OptError::NonFiniteReturn { .. }
                | OptError::Diverged { .. }
                | OptError::Overflow { .. },
            ) => {
                let iteration = rows.len() as u64 + 1;
                diverged_at = Some(iteration);
                rows.push(diverged_row(iteration));
                progress.inc(1);
            }
            Err(e) => return Err(e.into()),
        }
    }
    // A diverged run scores 0 for its remaining iterations (within this call's budget).
    let end = (spec.iterations - todo + budget) as usize;
    while diverged_at.is_some() && rows.len() < end {
        let iteration = rows.len() as u64 + 1;
        rows.push(diverged_row(iteration));
        progress.inc(1);
    }
    if let Some(p) = &checkpoint {
        save_job(p, m, r, &state.optimizer, &rows, diverged_at)?;
    }
    state.rows = rows;
    state.diverged_at = diverged_at;
    if interrupted {
        return Ok(None);
    }
    let evaluation = match state.diverged_at {
        Some(_) => None,
        None => Some(task.evaluate_batch(state.optimizer.mean())?),
    };
    Ok(Some(RunResult {
        method: m,
        run: r,
        rows: state.rows,
        optimizer: state.optimizer,
        evaluation,
        diverged_at: state.diverged_at,
    }))
}

/// Writes a job's checkpoint (fast: a lost checkpoint only costs a recomputation).
fn save_job(
    path: &Path,
    method: usize,
    run: usize,
    optimizer: &AnyOptimizer,
    rows: &[Row],
    diverged_at: Option<u64>,
) -> Result<()> {
    #[derive(Serialize)]
    struct View<'a> {
        method: usize,
        run: usize,
        optimizer: &'a AnyOptimizer,
        rows: &'a [Row],
        diverged_at: Option<u64>,
    }
    let view = View {
        method,
        run,
        optimizer,
        rows,
        diverged_at,
    };
    atomic_write_fast(path, &serde_json::to_vec(&view)?)
}

/// A diverged run scores 0 from its divergence on: its policy is unusable \[our choice\].
fn diverged_row(iteration: u64) -> Row {
    Row {
        iteration,
        mean_return: 0.0,
        max_return: 0.0,
        min_return: 0.0,
        eval_return: 0.0,
        mean_std: None,
        diverged: true,
    }
}

/// FD has no std; report that of its perturbations, U(-b, b) having std b / sqrt(3).
fn fd_perturbation_std(config: &MethodConfig, dim: usize) -> Result<Option<f64>> {
    Ok(match config {
        MethodConfig::Fd(c) => {
            let b = c.perturbation.positive("perturbation", dim)?;
            Some(b.iter().sum::<f64>() / dim as f64 / 3f64.sqrt())
        }
        _ => None,
    })
}

fn load_checkpoint(path: &Path, m: usize, r: usize) -> Result<JobState> {
    let text = crate::io::read_file_bounded(path, crate::io::MAX_STATE_BYTES)?;
    let state: JobState = serde_json::from_str(&text)
        .with_context(|| format!("checkpoint {} is not valid", path.display()))?;
    state
        .optimizer
        .validate()
        .with_context(|| format!("checkpoint {} is inconsistent", path.display()))?;
    if state.method != m || state.run != r {
        bail!(
            "checkpoint {} belongs to method {} run {}, not method {m} run {r}",
            path.display(),
            state.method,
            state.run
        );
    }
    Ok(state)
}
