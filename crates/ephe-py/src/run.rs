//! `ephe._ephe.run`: the loop of `ephe.optimize`, which is the Rust
//! [`ephe::runner::Runner`] on the [`State`] a Python optimizer wraps, with the
//! Python objective behind its [`Objective`](ephe::runner::Objective) and the Python callback
//! (and the checkpoint) behind an [`Observer`](ephe::runner::Observer).
//!
//! The loop runs without the GIL; it is taken only to call Python (the objective, the
//! callback). The seeds are the runner's, [`ephe::seed::episode`] on the state's root: those
//! of `ephe ask` and `ephe drive`.
//!
//! How Python answers map to the runner:
//! - a number is [`Outcome::Return`] (the runner makes one that is not finite, NaN or an
//!   infinity, an invalid episode);
//! - `None`, or an exception (a subclass of `Exception`), is [`Outcome::Invalid`], with
//!   "returned None" or "Type: message" as the reason (a batched objective that raises makes
//!   all its rows invalid);
//! - anything else (a string, a bool, a wrong number of rows), a `BaseException` that is
//!   not an `Exception` (`KeyboardInterrupt`, `SystemExit`), a signal (Ctrl-C while a native
//!   objective ran), or any exception of the callback ends the run: that Python exception is
//!   raised from `run`, as it is.

use crate::error;
use crate::state::{PyState, report_object, to_python};
use ephe::runner::{Control, Csv, EvalContext, JsonLines, Outcome, Progress, Runner, StopRules};
use ephe::state::State;
use ephe::{Error, Report};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1};
use pyo3::exceptions::PyException;
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyList};
use std::cell::RefCell;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// What Python said that the runner's errors cannot carry.
#[derive(Default)]
struct Failure {
    /// The Python exception that ended the run, raised again as it is.
    error: Option<PyErr>,
    /// Per candidate, the exception of its last invalid episode (the cause of
    /// "invalid N times").
    causes: HashMap<usize, PyErr>,
}

impl Failure {
    /// Keeps `e` to raise it after the run, and stops the runner.
    fn stop(&mut self, e: PyErr) -> Error {
        self.error = Some(e);
        Error::Objective("a Python exception ended the run".into())
    }
}

/// "Type: message" for an exception.
fn describe(py: Python<'_>, e: &PyErr) -> String {
    let name = e
        .get_type(py)
        .name()
        .map(|n| n.to_string())
        .unwrap_or_else(|_| "Exception".into());
    let text = e.value(py).str().map(|s| s.to_string()).unwrap_or_default();
    format!("{name}: {text}")
}

/// The Python types an answer is checked against: `numbers.Real` and `numpy.bool_`.
struct Types<'py> {
    real: Bound<'py, PyAny>,
    np_bool: Bound<'py, PyAny>,
}

impl<'py> Types<'py> {
    fn new(py: Python<'py>) -> PyResult<Self> {
        Ok(Types {
            real: py.import("numbers")?.getattr("Real")?,
            np_bool: py.import("numpy")?.getattr("bool_")?,
        })
    }

    /// An objective's answer as an outcome; an `Err` for an answer that is no return.
    fn outcome(&self, answer: &Bound<'py, PyAny>, generation: u64, id: usize) -> PyResult<Outcome> {
        if answer.is_none() {
            return Ok(Outcome::Invalid("returned None".into()));
        }
        let number = !answer.is_instance_of::<PyBool>()
            && !answer.is_instance(&self.np_bool)?
            && answer.is_instance(&self.real)?;
        if !number {
            return Err(error(format!(
                "the objective returned {} for candidate {id} of generation {generation}; \
                 return a number, or None for an invalid episode",
                answer.repr()?
            )));
        }
        Ok(Outcome::Return(answer.extract::<f64>()?))
    }
}

/// One request of the runner: the Python objective on `params`, one call per candidate or
/// one batched call.
fn evaluate(
    py: Python<'_>,
    objective: &Py<PyAny>,
    batch: bool,
    params: &[&[f64]],
    contexts: &[EvalContext],
    failure: &mut Failure,
) -> ephe::Result<Vec<Outcome>> {
    let types = Types::new(py).map_err(|e| failure.stop(e))?;
    let mut outcomes = Vec::with_capacity(params.len());
    let mut answer = |failure: &mut Failure,
                      result: PyResult<Bound<'_, PyAny>>,
                      c: &EvalContext|
     -> ephe::Result<()> {
        match result {
            Ok(a) => {
                let outcome = types
                    .outcome(&a, c.generation, c.sample)
                    .map_err(|e| failure.stop(e))?;
                failure.causes.remove(&c.sample);
                outcomes.push(outcome);
            }
            Err(e) if e.is_instance_of::<PyException>(py) => {
                outcomes.push(Outcome::Invalid(describe(py, &e)));
                failure.causes.insert(c.sample, e);
            }
            Err(e) => return Err(failure.stop(e)),
        }
        Ok(())
    };
    if batch {
        let n = params.len();
        let dim = params.first().map_or(0, |p| p.len());
        let matrix = Array2::from_shape_vec((n, dim), params.concat())
            .map_err(|e| failure.stop(error(format!("candidate matrix: {e}"))))?;
        let seeds: Vec<u64> = contexts.iter().map(|c| c.seed).collect();
        let answers: PyResult<Vec<Bound<'_, PyAny>>> = objective
            .bind(py)
            .call1((matrix.into_pyarray(py), seeds.into_pyarray(py)))
            .and_then(|a| a.try_iter()?.collect());
        match answers {
            Ok(answers) => {
                if answers.len() != n {
                    return Err(failure.stop(error(format!(
                        "the batched objective returned {} returns for {n} candidates; return \
                         one per row",
                        answers.len()
                    ))));
                }
                for (a, c) in answers.into_iter().zip(contexts) {
                    answer(failure, Ok(a), c)?;
                }
            }
            Err(e) if e.is_instance_of::<PyException>(py) => {
                for c in contexts {
                    answer(failure, Err(e.clone_ref(py)), c)?;
                }
            }
            Err(e) => return Err(failure.stop(e)),
        }
        py.check_signals().map_err(|e| failure.stop(e))?;
    } else {
        for (p, c) in params.iter().zip(contexts) {
            let result = objective
                .bind(py)
                .call1((PyArray1::from_slice(py, p), c.seed));
            answer(failure, result, c)?;
            py.check_signals().map_err(|e| failure.stop(e))?;
        }
    }
    Ok(outcomes)
}

/// The evaluation of the mean: `evaluate(mean, seeds)` from Python, one float or None per
/// seed (anything else, or an exception, ends the run: evaluation episodes are not retried).
fn evaluation(
    py: Python<'_>,
    evaluate: &Py<PyAny>,
    mean: &[f64],
    seeds: &[u64],
) -> PyResult<Vec<Option<f64>>> {
    let answer = evaluate.bind(py).call1((
        PyArray1::from_slice(py, mean),
        PyArray1::from_slice(py, seeds),
    ))?;
    let mut returns = Vec::with_capacity(seeds.len());
    for item in answer.try_iter()? {
        let item = item?;
        if item.is_none() {
            returns.push(None);
        } else if item.is_instance_of::<PyBool>() {
            return Err(error(
                "the evaluation returned a bool; return one float (or None) per seed",
            ));
        } else {
            returns.push(Some(item.extract::<f64>().map_err(|_| {
                error(format!(
                    "the evaluation returned {}, not a number; return one float (or None) per seed",
                    item.repr().map(|r| r.to_string()).unwrap_or_default()
                ))
            })?));
        }
    }
    Ok(returns)
}

/// After a generation: the Python optimizer gets the state as it is now (so that the
/// callback, `end_generation` and the objective see the told generations) and, when the
/// checkpoint was just written, that file as its origin (`saved`: the path and the text),
/// then the callback, if any, the report as a dict; a true answer stops the run.
fn notify(
    py: Python<'_>,
    callback: Option<&Py<PyAny>>,
    target: &Py<PyState>,
    report: &Report,
    state: &State,
    saved: Option<(&Path, &[u8])>,
) -> PyResult<Control> {
    {
        let mut target = target
            .bind(py)
            .try_borrow_mut()
            .map_err(|e| error(format!("the optimizer is in use: {e}")))?;
        target.set_inner(state.clone());
        if let Some((path, text)) = saved {
            target.saved(path.to_path_buf(), text);
        }
    }
    let Some(callback) = callback else {
        return Ok(Control::Continue);
    };
    let stop = callback
        .bind(py)
        .call1((report_object(py, report)?,))?
        .is_truthy()?;
    if target.bind(py).borrow().inner() != state {
        return Err(error(
            "the callback changed the optimizer during ephe.optimize; treat it as read-only \
             there (ask or tell it after the run)",
        ));
    }
    Ok(if stop {
        Control::Stop("the callback returned True".into())
    } else {
        Control::Continue
    })
}

/// Runs the optimizer `state` on `objective` with the Rust `Runner` (see the module
/// documentation) and returns a dict: `reports` (report dicts), `stop` (the
/// `ephe::StopReason` name), `message` (its text), `episodes`, `invalid`.
///
/// After each generation the Python `state` is set to the runner's (the run works on a
/// copy: the Python object is not borrowed while Python code runs), the checkpoint is
/// written (the state file, atomically, as `State.save`; its lock is held for the whole
/// run, after checking that the file did not change since `state` read it), and
/// `callback(report) -> bool` is called (an `ephe.Report`); True stops the run.
/// `max_time` is in seconds. On an error the state is left as the runner leaves it (the
/// failed generation pending).
///
/// # Errors
/// Before the run: `ephe.EpheError` for a `max_time` that is negative or not a number; a
/// `checkpoint` whose directory does not exist (`StateError`), whose lock another process
/// holds (`StateInUse`), or that holds a run this state was not read from or that changed
/// since it was read (unless `overwrite`); with `resume`, a state with an objective section
/// but no `load_state_dict`; a `log` that cannot be opened. During it: stop rules without
/// a budget or out of range (`SettingError`); a candidate invalid on every attempt
/// (`InvalidEpisode`, caused by its last exception); a tell or an update the optimizer
/// refuses (`TellError`, `UpdateError`); a checkpoint that cannot be written
/// (`StateError`); an objective answer that is no return (a string, a bool, a wrong number
/// of rows), a `state_dict()` that is not plain data, an evaluation item that is a bool or
/// not a number, or a callback that changed the optimizer (`ephe.EpheError`). An
/// exception of the callback, `end_generation`, `state_dict`, `load_state_dict` or
/// `evaluate_mean`, a `BaseException` of the objective that is not an `Exception`, or a
/// signal (`KeyboardInterrupt`) is raised as it is.
#[pyfunction]
#[pyo3(signature = (
    state, objective, *, batch = false, max_generations = None, max_episodes = None,
    target_return = None, max_time = None, min_std = None, patience = None, tol_fun = None,
    tol_x = None, max_condition = None, max_invalid = 3, checkpoint = None, callback = None,
    resume = true, log = None, end_generation = None, state_dict = None, load_state_dict = None,
    evaluate_mean = None, eval_every = 0, eval_episodes = 0, overwrite = false
))]
#[allow(clippy::too_many_arguments)]
pub fn run(
    py: Python<'_>,
    state: Py<PyState>,
    objective: Py<PyAny>,
    batch: bool,
    max_generations: Option<u64>,
    max_episodes: Option<u64>,
    target_return: Option<f64>,
    max_time: Option<f64>,
    min_std: Option<f64>,
    patience: Option<u64>,
    tol_fun: Option<f64>,
    tol_x: Option<f64>,
    max_condition: Option<f64>,
    max_invalid: u32,
    checkpoint: Option<PathBuf>,
    callback: Option<Py<PyAny>>,
    resume: bool,
    log: Option<PathBuf>,
    end_generation: Option<Py<PyAny>>,
    state_dict: Option<Py<PyAny>>,
    load_state_dict: Option<Py<PyAny>>,
    evaluate_mean: Option<Py<PyAny>>,
    eval_every: u64,
    eval_episodes: usize,
    overwrite: bool,
) -> PyResult<Py<PyDict>> {
    let max_time = max_time
        .map(|s| {
            Duration::try_from_secs_f64(s).map_err(|_| {
                error(format!(
                    "max_time must be a non-negative number of seconds, got {s}"
                ))
            })
        })
        .transpose()?;
    let rules = StopRules {
        max_generations,
        max_episodes,
        target_return,
        max_time,
        min_std,
        patience,
        tol_fun,
        tol_x,
        max_condition,
    };
    // The checkpoint's lock is held for the whole run (an `ephe ask` on it meanwhile is
    // refused as in use), after checking that the file has not changed since the state was
    // read from it.
    let checkpoint = checkpoint
        .map(|p| ephe::files::resolve(&p).map_err(error))
        .transpose()?;
    let _checkpoint_claim = match &checkpoint {
        Some(path) => {
            let claimant = state.bind(py).borrow().claimant();
            Some(py.detach(|| claimant.claim(path, overwrite))?)
        }
        None => None,
    };
    let checkpoint_path = checkpoint.clone();
    let mut inner = state.bind(py).borrow().inner().clone();
    // Resuming: the loop's counters go on from the state's progress, and the objective gets
    // back the state it had at that checkpoint.
    let progress = if resume {
        inner.progress.clone().unwrap_or_default()
    } else {
        Progress::default()
    };
    if let (true, Some(saved)) = (resume, &inner.objective) {
        let Some(load) = &load_state_dict else {
            return Err(error(
                "the state holds its objective's own state (the `objective` section, e.g. a \
                 gymnasium normaliser) but this objective has no load_state_dict(); pass the \
                 kind of objective that wrote it, or resume=False to start the loop afresh",
            ));
        };
        load.bind(py).call1((to_python(py, saved)?,))?;
    }
    // The log: appended to, one line (or CSV row) per generation, flushed (lines past the
    // state were dropped by the Python side before). A `.csv` path is the CSV log, its
    // header written when the file is new or empty.
    let log_file = log
        .map(|p| {
            let file = std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(&p)
                .map_err(|e| error(format!("cannot open the log {}: {e}", p.display())))?;
            let csv = p.extension().is_some_and(|x| x.eq_ignore_ascii_case("csv"));
            let empty = file.metadata().map(|m| m.len() == 0).unwrap_or(true);
            Ok::<_, PyErr>((file, csv, empty))
        })
        .transpose()?;
    let root = inner.episode_seed;
    let target = state.clone_ref(py);
    let (inner, outcome, mut failure, last_text, episodes_at) = py.detach(move || {
        let failure = RefCell::new(Failure::default());
        let last_text = RefCell::new(None::<Vec<u8>>);
        // The progress and objective state of the last observed generation, for the state
        // the run leaves.
        let last = RefCell::new(None::<State>);
        // The run's training episodes after each generation of this call.
        let episodes_at = RefCell::new(Vec::<u64>::new());
        let mut objective = |params: &[&[f64]], contexts: &[EvalContext]| {
            Python::attach(|py| {
                evaluate(
                    py,
                    &objective,
                    batch,
                    params,
                    contexts,
                    &mut failure.borrow_mut(),
                )
            })
        };
        let observer = |report: &Report,
                        state: &State,
                        progress: &Progress|
         -> ephe::Result<Control> {
            let stop = |e: PyErr| failure.borrow_mut().stop(e);
            // The objective's state (after its end_generation, which the runner called)
            // goes into the state file with the loop's progress.
            episodes_at.borrow_mut().push(progress.episodes);
            let mut state = state.with_progress(progress);
            state.objective = Python::attach(|py| -> PyResult<_> {
                target
                    .bind(py)
                    .try_borrow_mut()
                    .map_err(|e| error(format!("the optimizer is in use: {e}")))?
                    .set_inner(state.clone());
                // A state_dict() of None: the objective has no state to keep (no section).
                state_dict
                    .as_ref()
                    .map(|f| f.bind(py).call0())
                    .transpose()?
                    .filter(|d| !d.is_none())
                    .map(|d| {
                        pythonize::depythonize(&d).map_err(|e| {
                            error(format!(
                                "the objective's state_dict() is not plain data (dicts, lists, \
                                 numbers, strings, None): {e}"
                            ))
                        })
                    })
                    .transpose()
            })
            .map_err(stop)?;
            let state = &state;
            *last.borrow_mut() = Some(state.clone());
            let written = match &checkpoint_path {
                Some(path) => {
                    let text = state.encode(ephe::state::Encoding::for_path(path))?;
                    ephe::files::write_atomically(path, &text, true).map_err(|e| stop(error(e)))?;
                    Some((path.as_path(), text))
                }
                None => None,
            };
            let saved = written.as_ref().map(|(p, t)| (*p, t.as_slice()));
            let control =
                Python::attach(|py| notify(py, callback.as_ref(), &target, report, state, saved));
            if let Some((_, text)) = written {
                *last_text.borrow_mut() = Some(text);
            }
            control.map_err(stop)
        };
        let mut runner = Runner::new(&mut inner)
            .episode_seed(root)
            .stop(rules)
            .max_invalid(max_invalid)
            .resume(progress);
        // The objective ends each told generation (the normaliser's update) before the
        // evaluation of the mean, the log and the checkpoint.
        if let Some(end) = &end_generation {
            runner = runner.end_generation(|state: &State, progress: &Progress| {
                // The objective sees the told generation (the Python optimizer is set to it).
                Python::attach(|py| -> PyResult<()> {
                    target
                        .bind(py)
                        .try_borrow_mut()
                        .map_err(|e| error(format!("the optimizer is in use: {e}")))?
                        .set_inner(state.with_progress(progress));
                    end.bind(py).call0().map(drop)
                })
                .map_err(|e| failure.borrow_mut().stop(e))
            });
        }
        if let Some(evaluate_mean) = &evaluate_mean {
            runner = runner.evaluate_every(eval_every, eval_episodes, |mean, seeds| {
                Python::attach(|py| evaluation(py, evaluate_mean, mean, seeds))
                    .map_err(|e| failure.borrow_mut().stop(e))
            });
        }
        match log_file {
            Some((file, true, empty)) => {
                runner = runner.observe(if empty {
                    Csv::new(file)
                } else {
                    Csv::appending(file)
                });
            }
            Some((file, false, _)) => runner = runner.observe(JsonLines(file)),
            None => {}
        }
        let outcome = runner.observe(observer).run(&mut objective);
        // The state keeps the last observed generation's progress and objective state.
        if let Some(last) = last.into_inner() {
            inner.progress = last.progress;
            inner.objective = last.objective;
        }
        (
            inner,
            outcome,
            failure.into_inner(),
            last_text.into_inner(),
            episodes_at.into_inner(),
        )
    });
    {
        let mut target = state
            .bind(py)
            .try_borrow_mut()
            .map_err(|e| error(format!("the optimizer is in use: {e}")))?;
        target.set_inner(inner);
        if let (Some(path), Some(text)) = (checkpoint, last_text) {
            target.saved(path, &text);
        }
    }
    let out = match outcome {
        Ok(out) => out,
        Err(e) => {
            if let Some(e) = failure.error.take() {
                return Err(e);
            }
            return Err(match &e {
                Error::TooManyInvalid {
                    generation,
                    sample,
                    attempts,
                    reason,
                } => {
                    let err = crate::errors::library_error(
                        &e,
                        Some(format!(
                            "candidate {sample} of generation {generation} was invalid \
                             {attempts} times (last: {reason}); raise max_invalid or fix the \
                             objective"
                        )),
                    );
                    err.set_cause(py, failure.causes.remove(sample));
                    err
                }
                _ => error(e),
            });
        }
    };
    let d = PyDict::new(py);
    let reports = PyList::empty(py);
    for r in &out.reports {
        reports.append(report_object(py, r)?)?;
    }
    d.set_item("reports", reports)?;
    let reason = pythonize::pythonize(py, &out.stop)
        .and_then(|v| Ok(v.get_item("reason")?))
        .map_err(|e| error(format!("cannot convert the stop reason: {e}")))?;
    d.set_item("stop", reason)?;
    d.set_item("message", out.stop.to_string())?;
    d.set_item("episodes", out.progress.episodes)?;
    d.set_item("invalid", out.progress.invalid_episodes)?;
    d.set_item("generations", out.progress.generations)?;
    d.set_item("episodes_at", episodes_at)?;
    let evaluations = pythonize::pythonize(py, &out.progress.evaluations)
        .map_err(|e| error(format!("cannot convert the evaluations: {e}")))?;
    d.set_item("evaluations", evaluations)?;
    Ok(d.unbind())
}
