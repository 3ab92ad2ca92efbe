//! Running an experiment: every (method, run) job in parallel, each checkpointed per
//! iteration so that an interrupted experiment resumes to the same bytes.
//!
//! A job's checkpoint is the library's one checkpoint, a state file
//! (`method<m>-run<r>.json`, [`ephe::state::State`]: the optimizer, its config, the episode
//! seed and the loop's [`Progress`], whose `evaluations` hold the evaluation of the mean after
//! every iteration), with the loop's JSON-lines log beside it (`method<m>-run<r>.jsonl`,
//! [`JsonLines`]: each iteration's report and evaluation), from which the rows of
//! `curves.csv` are rebuilt. The log is written before the state, so it may hold lines past
//! the state (a job killed in between); a resumed job drops them. A divergence is not stored:
//! the iteration whose update was refused is run again on resume and refused again (every
//! draw is seeded), and one whose mean could not be evaluated is in the log. Job files of
//! the format before (`{method, run, optimizer, rows, diverged_at}`) still resume: their rows
//! go to the state's `objective` section as `rows_before_log` (see [`EarlierRows`]).

use super::spec::ExperimentSpec;
use crate::io::atomic_write_fast;
use anyhow::{Context, Result, bail};
use ephe::runner::{Batched, Control, JsonLines, Progress, Runner, StopRules};
use ephe::seed::{self, Stream};
use ephe::state::State;
use ephe::{AnyOptimizer, Error as OptError, MethodConfig, Optimizer, Report};
use ephe_envs::task::EVAL_EPISODES;
use ephe_envs::{Evaluation, Task};
use indicatif::ProgressBar;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::fs::File;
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
///
/// # Errors
/// The first failing job's, its message naming the method and the run: a method config
/// that does not build ([`ExperimentSpec::method_config`]); with `resume`, a checkpoint
/// that cannot be read, is not JSON or not a valid state file, is of another config or
/// episode seed or has no progress, whose objective section is not a job's, or whose log
/// cannot be read, holds fewer iterations than the state or a line that is not the loop's
/// (a job file of the format before: one of another method, run or config, or
/// inconsistent); a log or checkpoint that cannot be opened or written; an error of the
/// optimizer or the loop other than a divergence (a divergence is recorded in the rows,
/// not an error).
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

/// Where a job's checkpoint lives: its state file and its log.
struct CheckpointFiles {
    state: PathBuf,
    log: PathBuf,
}

impl CheckpointFiles {
    fn new(dir: &Path, m: usize, r: usize) -> Self {
        CheckpointFiles {
            state: dir.join(format!("method{m}-run{r}.json")),
            log: dir.join(format!("method{m}-run{r}.jsonl")),
        }
    }
}

/// The state's `objective` section of a job resumed from a job file of the format before
/// the state file: the rows of the iterations that file held, which the log (begun at the
/// resume) has no lines for. The state's progress counts the generations since then.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EarlierRows {
    /// The rows of iterations 1..=k, as the job file held them.
    pub rows_before_log: Vec<Row>,
}

/// The job file of ephe before the state file became the checkpoint (still read).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct JobFile {
    method: usize,
    run: usize,
    optimizer: AnyOptimizer,
    rows: Vec<Row>,
    diverged_at: Option<u64>,
}

/// One line of the loop's JSON-lines log, as far as the rows need it.
#[derive(Debug, Deserialize)]
struct LogLine {
    report: Report,
    evaluation: Option<ephe::runner::Evaluation>,
}

/// A job as it stands when it starts or resumes.
struct Job {
    /// The run: optimizer, config, episode seed (its `progress` is in `progress`).
    state: State,
    /// The loop's counters so far.
    progress: Progress,
    /// The rows so far.
    rows: Vec<Row>,
    /// The iteration at which the run diverged, if it did.
    diverged_at: Option<u64>,
    /// The log, open for appending (None without checkpoints).
    log: Option<File>,
}

/// The row of an iteration from its report and the evaluation of the mean after it; a mean
/// that could not be evaluated (not finite) is a divergence.
fn row_of(
    iteration: u64,
    report: &Report,
    evaluation: Option<&ephe::runner::Evaluation>,
    spread_std: Option<f64>,
) -> Result<Row> {
    let Some(evaluation) = evaluation else {
        bail!("iteration {iteration} has no evaluation of the mean");
    };
    Ok(match evaluation.mean_return {
        Some(eval_return) => Row {
            iteration,
            mean_return: report.returns.mean,
            max_return: report.returns.max,
            min_return: report.returns.min,
            eval_return,
            mean_std: Some(spread_std.unwrap_or_else(|| report.mean_std())),
            diverged: false,
        },
        None => diverged_row(iteration),
    })
}

/// The task's evaluation protocol on the mean, one return per episode; a mean that is not
/// finite (the run diverged) gives no valid episode. The protocol's starts are fixed, so
/// the loop's evaluation seeds are not used. The loop's mean of these returns is the
/// protocol's mean, bit for bit (both sum in episode order; the tasks' returns are finite).
fn evaluate_mean(task: &Task, mean: &[f64]) -> Vec<Option<f64>> {
    match task.evaluate_batch(mean) {
        Ok(e) => e.returns.into_iter().map(Some).collect(),
        Err(_) => vec![None; EVAL_EPISODES],
    }
}

/// Opens (creating or truncating) a log to append to, cut to `len` bytes.
fn open_log(path: &Path, len: u64) -> Result<File> {
    let file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .with_context(|| format!("opening the log {}", path.display()))?;
    file.set_len(len)
        .with_context(|| format!("cutting the log {}", path.display()))?;
    Ok(file)
}

impl Job {
    /// A new job: a fresh optimizer from `config`, an empty log.
    fn new(
        config: MethodConfig,
        episode_seed: u64,
        files: Option<&CheckpointFiles>,
    ) -> Result<Job> {
        Ok(Job {
            state: State::new(config, episode_seed)?,
            progress: Progress::default(),
            rows: Vec::new(),
            diverged_at: None,
            log: files.map(|f| open_log(&f.log, 0)).transpose()?,
        })
    }

    /// Resumes a job from its checkpoint: a state file and its log, or a job file of the
    /// format before. The checkpoint must be of this job's config and episode seed.
    fn load(
        files: &CheckpointFiles,
        (m, r): (usize, usize),
        config: &MethodConfig,
        episode_seed: u64,
        spread_std: Option<f64>,
    ) -> Result<Job> {
        let path = &files.state;
        let text = crate::io::read_file_bounded(path, crate::io::MAX_STATE_BYTES)?;
        let value: serde_json::Value = serde_json::from_str(&text).with_context(|| {
            format!(
                "checkpoint {} is not valid JSON; rerun without --resume",
                path.display()
            )
        })?;
        let again = "rerun without --resume to start over";
        if value.get("format").is_none() && value.get("rows").is_some() {
            return Job::from_job_file(value, files, (m, r), config, episode_seed);
        }
        let state = State::from_json(&text).with_context(|| {
            format!(
                "checkpoint {} is not a valid state file; {again}",
                path.display()
            )
        })?;
        if state.config != *config || state.episode_seed != episode_seed {
            bail!(
                "checkpoint {} is of another job (its config or episode seed is not those of method {m} run {r}); {again}",
                path.display()
            );
        }
        let progress = match state.progress.clone() {
            Some(p) => p,
            None if state.optimizer.generation() == 0 => Progress::default(),
            None => bail!(
                "checkpoint {} has no progress of the loop; {again}",
                path.display()
            ),
        };
        let mut rows = match &state.objective {
            None => Vec::new(),
            Some(v) => {
                serde_json::from_value::<EarlierRows>(v.clone())
                    .with_context(|| {
                        format!(
                            "the objective section of checkpoint {} is not a job's; {again}",
                            path.display()
                        )
                    })?
                    .rows_before_log
            }
        };
        // The log's first `generations` lines are the run's; any after them were written
        // by a job killed before its state (the log is written first).
        let log_text = crate::io::read_file_bounded(&files.log, crate::io::MAX_STATE_BYTES)
            .with_context(|| {
                format!("reading the log of checkpoint {}; {again}", path.display())
            })?;
        let mut kept = 0usize;
        let mut lines = log_text.split_inclusive('\n');
        for k in 0..progress.generations {
            let line = lines
                .next()
                .filter(|l| l.ends_with('\n'))
                .with_context(|| {
                    format!(
                        "the log {} holds {k} iterations but the state {} has {}; {again}",
                        files.log.display(),
                        path.display(),
                        progress.generations
                    )
                })?;
            let entry: LogLine = serde_json::from_str(line).with_context(|| {
                format!(
                    "line {} of the log {} is not the loop's; {again}",
                    k + 1,
                    files.log.display()
                )
            })?;
            rows.push(row_of(
                rows.len() as u64 + 1,
                &entry.report,
                entry.evaluation.as_ref(),
                spread_std,
            )?);
            kept += line.len();
        }
        let diverged_at = rows
            .last()
            .filter(|row| row.diverged)
            .map(|row| row.iteration);
        Ok(Job {
            state,
            progress,
            rows,
            diverged_at,
            log: Some(open_log(&files.log, kept as u64)?),
        })
    }

    /// A job file of the format before the state file: its optimizer goes on with a new
    /// log; its rows go to the state's objective section ([`EarlierRows`]).
    fn from_job_file(
        value: serde_json::Value,
        files: &CheckpointFiles,
        (m, r): (usize, usize),
        config: &MethodConfig,
        episode_seed: u64,
    ) -> Result<Job> {
        let path = &files.state;
        let again = "rerun without --resume to start over";
        let old: JobFile = serde_json::from_value(value)
            .with_context(|| format!("checkpoint {} is not valid; {again}", path.display()))?;
        old.optimizer
            .validate()
            .with_context(|| format!("checkpoint {} is inconsistent; {again}", path.display()))?;
        if old.method != m || old.run != r {
            bail!(
                "checkpoint {} belongs to method {} run {}, not method {m} run {r}",
                path.display(),
                old.method,
                old.run
            );
        }
        if old.optimizer.config() != *config {
            bail!(
                "checkpoint {} is of another config of method {m} run {r}; {again}",
                path.display()
            );
        }
        let mut rows = old.rows;
        if let Some(at) = old.diverged_at {
            // The rows after the divergence are rebuilt (0 to the end).
            rows.truncate(usize::try_from(at).unwrap_or(usize::MAX));
        }
        let state = State {
            objective: Some(serde_json::to_value(EarlierRows {
                rows_before_log: rows.clone(),
            })?),
            optimizer: old.optimizer,
            ..State::new(config.clone(), episode_seed)?
        };
        Ok(Job {
            state,
            progress: Progress::default(),
            rows,
            diverged_at: old.diverged_at,
            log: Some(open_log(&files.log, 0)?),
        })
    }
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
    let spread_std = config.spread_std(spec.task.dim())?;
    let files = control
        .checkpoint_dir
        .as_ref()
        .map(|d| CheckpointFiles::new(d, m, r));
    let episode_root = seed::derive(spec.seed, &[Stream::Episode as u64, r as u64]);
    let mut job = match files
        .as_ref()
        .filter(|f| control.resume && f.state.exists())
    {
        Some(f) => Job::load(f, (m, r), &config, episode_root, spread_std)?,
        None => Job::new(config, episode_root, files.as_ref())?,
    };
    let iterations = spec.iterations;
    let done = (job.rows.len() as u64).min(iterations);
    progress.inc(done);
    let task = &spec.task;
    // Episodes run in SIMD lanes (bit for bit the scalar episodes, see ephe_envs::batch).
    let objective = |ps: &[&[f64]], ctxs: &[ephe::EvalContext]| {
        let seeds: Vec<u64> = ctxs.iter().map(|c| c.seed).collect();
        match task.episodes_batch(ps, &seeds) {
            Ok(eps) => eps.iter().map(|e| e.ret).collect(),
            // Non-finite parameters: the optimizer has diverged; tell rejects the NaN.
            Err(_) => vec![f64::NAN; ps.len()],
        }
    };
    let todo = iterations - done;
    let budget = control.stop_after.map_or(todo, |s| s.min(todo));
    let rows = &mut job.rows;
    let mut diverged_at = job.diverged_at;
    if diverged_at.is_none() && budget > 0 {
        // The library's loop, one iteration per generation, with the task's evaluation of
        // the mean after each; the log's line, the row and the state follow.
        let state_path = files.as_ref().map(|f| f.state.clone());
        let mut record = |report: &Report, state: &State, p: &Progress| {
            let iteration = rows.len() as u64 + 1;
            let evaluation = p
                .evaluations
                .last()
                .filter(|e| e.generation == p.generations);
            let row = row_of(iteration, report, evaluation, spread_std)
                .map_err(|e| OptError::Observer(format!("{e:#}")))?;
            let control = if row.diverged {
                diverged_at = Some(iteration);
                Control::Stop("diverged".into())
            } else {
                Control::Continue
            };
            rows.push(row);
            if let Some(path) = &state_path {
                let text = state.with_progress(p).to_json()?;
                atomic_write_fast(path, text.as_bytes())
                    .map_err(|e| OptError::Observer(format!("{e:#}")))?;
            }
            progress.inc(1);
            Ok(control)
        };
        let batched = &mut Batched {
            chunk: task.batch_lanes(),
            f: &objective,
        };
        let told = job.progress.generations;
        let mut runner = Runner::new(&mut job.state)
            .episode_seed(episode_root)
            .max_invalid(0)
            .stop(StopRules::generations(told + budget))
            .resume(job.progress.clone())
            .evaluate_every(1, EVAL_EPISODES, |mean, _| Ok(evaluate_mean(task, mean)));
        if let Some(log) = job.log.take() {
            runner = runner.observe(JsonLines(log));
        }
        match runner.observe(&mut record).run(batched) {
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
    // A diverged run scores 0 for its remaining iterations.
    while diverged_at.is_some() && (rows.len() as u64) < iterations {
        let iteration = rows.len() as u64 + 1;
        rows.push(diverged_row(iteration));
        progress.inc(1);
    }
    if diverged_at.is_none() && budget < todo {
        return Ok(None);
    }
    let optimizer = job.state.optimizer;
    let evaluation = match diverged_at {
        Some(_) => None,
        None => Some(task.evaluate_batch(optimizer.mean())?),
    };
    Ok(Some(RunResult {
        method: m,
        run: r,
        rows: job.rows,
        optimizer,
        evaluation,
        diverged_at,
    }))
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
