//! `ephe._ephe.State`: the CLI's run state ([`ephe::state::State`]) with ask/tell on numpy
//! arrays, JSON and atomic, locked saves.

use crate::error;
use ephe::state::{State, status};
use ephe::{MethodConfig, Optimizer, Report};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// A run: the optimizer with its config, the root of the episode seeds, the best episode so
/// far and the last report. Its JSON is the state file of `ephe init | ask | tell | status |
/// drive`.
#[pyclass(module = "ephe._ephe", name = "State")]
#[derive(Clone)]
pub struct PyState {
    inner: State,
    /// The file it was read from or last saved to, and its text's fingerprint then: a
    /// save to that file refuses one that changed meanwhile (another process's tell).
    origin: Option<Origin>,
    /// The state's lock, held from `open` until `release` (shared by the run's views).
    lock: Option<Arc<HeldLock>>,
}

/// A state file as it was when this state last read or wrote it.
#[derive(Clone, Debug, PartialEq)]
struct Origin {
    /// The resolved path ([`ephe::files::resolve`]).
    path: PathBuf,
    /// A fingerprint of its text.
    fingerprint: u64,
}

/// The lock on a state file and the resolved path it is for.
#[derive(Debug)]
pub(crate) struct HeldLock {
    path: PathBuf,
    _lock: ephe::files::StateLock,
}

/// A state's origin and lock, for a write without the GIL (see [`Claimant::claim`]).
pub(crate) struct Claimant {
    origin: Option<Origin>,
    lock: Option<Arc<HeldLock>>,
}

/// The lock a write holds: its own, or a share of the one `open` took (so that a
/// `release` meanwhile, from a callback of `ephe.optimize`, does not drop it under the run).
pub(crate) struct Claim {
    _own: Option<ephe::files::StateLock>,
    _shared: Option<Arc<HeldLock>>,
}

impl Claimant {
    /// Prepares writing the state file at `path` (resolved) for a whole run or one save:
    /// takes the lock (or shares the one this state holds on that file, from `open`), then
    /// checks that the file has not changed since this state read or wrote it (unless
    /// `overwrite`).
    pub(crate) fn claim(&self, path: &Path, overwrite: bool) -> PyResult<Claim> {
        let shared = self.lock.as_ref().filter(|l| l.path == path).cloned();
        let own = match shared {
            Some(_) => None,
            None => Some(lock(path, false, "wait for it to finish and save again")?),
        };
        // A state that was not read from (or saved to) this file never replaces a run
        // there unasked: a fresh optimizer saved over an old checkpoint would lose it.
        let from_here = self.origin.as_ref().is_some_and(|o| o.path == path);
        if !from_here && !overwrite {
            let holds_something = std::fs::metadata(path).is_ok_and(|m| m.len() > 0);
            if holds_something {
                return Err(error(format!(
                    "{} already exists and this optimizer was not read from it; to go on from \
                     the run it holds, load it (ephe.load or ephe.open); to replace it, pass \
                     overwrite=True; or give another path",
                    path.display()
                )));
            }
        }
        if let Some(origin) = self
            .origin
            .as_ref()
            .filter(|o| o.path == path && !overwrite)
        {
            let now = match std::fs::metadata(path) {
                Ok(_) => Some(fingerprint(&read_state(path)?)),
                Err(_) => None,
            };
            if now != Some(origin.fingerprint) {
                return Err(error(format!(
                    "{} changed since this state was read or saved (another process asked, told or replaced it); load it again to go on from there, or pass overwrite=True to replace it with this state",
                    path.display()
                )));
            }
        }
        Ok(Claim {
            _own: own,
            _shared: shared,
        })
    }
}

/// The fingerprint of a state file's text (change detection, not security).
fn fingerprint(text: &[u8]) -> u64 {
    use std::hash::{Hash, Hasher};
    let mut h = std::collections::hash_map::DefaultHasher::new();
    text.hash(&mut h);
    h.finish()
}

/// Resolves a state path as the CLI does (links followed, the directory canonical).
fn resolved(path: &Path) -> PyResult<PathBuf> {
    ephe::files::resolve(path).map_err(error)
}

/// Takes the lock on a resolved state path without waiting (or with `wait`); when it is
/// in use, says what to do: `hint` (another process), or release it (this process holds
/// it, through another optimizer, so waiting in this thread would wait for ever).
fn lock(path: &Path, wait: bool, hint: &str) -> PyResult<ephe::files::StateLock> {
    ephe::files::StateLock::acquire(path, wait).map_err(|e| match e {
        ephe::Error::InUse { holder, .. } if holder == Some(std::process::id()) => {
            crate::errors::library_error(&e, Some(format!(
                "{e}, this one: another optimizer holds it (an ephe.open block, or ephe.optimize writing this checkpoint); release it first, or use that optimizer"
            )))
        }
        ephe::Error::InUse { .. } => {
            crate::errors::library_error(&e, Some(format!("{e}; {hint}")))
        }
        other => error(other),
    })
}

impl PyState {
    /// The Rust state.
    pub fn inner(&self) -> &State {
        &self.inner
    }

    /// Replaces the Rust state (what `ephe.optimize`'s loop hands back).
    pub(crate) fn set_inner(&mut self, state: State) {
        self.inner = state;
    }

    fn fresh(inner: State) -> Self {
        PyState {
            inner,
            origin: None,
            lock: None,
        }
    }

    /// What a write to a state file needs to know of this state (its origin and its lock),
    /// taken out of the Python object so that the write can run without the GIL.
    pub(crate) fn claimant(&self) -> Claimant {
        Claimant {
            origin: self.origin.clone(),
            lock: self.lock.clone(),
        }
    }

    /// Records that `text` is now the file at `path` (resolved).
    pub(crate) fn saved(&mut self, path: PathBuf, text: &[u8]) {
        self.origin = Some(Origin {
            path,
            fingerprint: fingerprint(text),
        });
    }
}

/// Converts a Rust value to Python objects (dicts, lists, floats) through serde.
pub(crate) fn to_python<'py, T: serde::Serialize>(
    py: Python<'py>,
    value: &T,
) -> PyResult<Bound<'py, PyAny>> {
    pythonize::pythonize(py, value).map_err(|e| error(format!("cannot convert to Python: {e}")))
}

/// The Python `ephe.Report` of a report (its `best` an `ephe.Best`; vectors as numpy
/// arrays), the one form every report reaches Python in (a tell's, `last_report`, the
/// optimize loop's callback and result): each object made by `object.__new__` and its
/// fields set in its attribute dict, without Python frames (a frozen dataclass's
/// `__init__` sets each field through `object.__setattr__`; a Python constructor from a
/// dict cost 1.4 us of every tell).
pub(crate) fn report_object<'py>(py: Python<'py>, r: &Report) -> PyResult<Bound<'py, PyAny>> {
    let classes = report_classes(py)?;
    let best = instance_of(py, classes, &classes.best, |d| fill_best(d, r))?;
    instance_of(py, classes, &classes.report, |d| fill_report(d, r, best))
}

/// `object.__new__` and the classes of a report, looked up once.
struct ReportClasses {
    object_new: Py<PyAny>,
    report: Py<PyAny>,
    best: Py<PyAny>,
}

static REPORT_CLASSES: pyo3::sync::PyOnceLock<ReportClasses> = pyo3::sync::PyOnceLock::new();

fn report_classes(py: Python<'_>) -> PyResult<&ReportClasses> {
    REPORT_CLASSES.get_or_try_init(py, || {
        let optimizers = py.import("ephe._optimizers")?;
        Ok(ReportClasses {
            object_new: py
                .import("builtins")?
                .getattr("object")?
                .getattr("__new__")?
                .unbind(),
            report: optimizers.getattr("Report")?.unbind(),
            best: optimizers.getattr("Best")?.unbind(),
        })
    })
}

/// A new instance of `class` (`object.__new__`, no `__init__`) whose attribute dict `fill`
/// fills.
fn instance_of<'py>(
    py: Python<'py>,
    classes: &ReportClasses,
    class: &Py<PyAny>,
    fill: impl FnOnce(&Bound<'py, PyDict>) -> PyResult<()>,
) -> PyResult<Bound<'py, PyAny>> {
    use pyo3::intern;
    let object = classes.object_new.bind(py).call1((class.bind(py),))?;
    let fields = object
        .getattr(intern!(py, "__dict__"))?
        .cast_into::<PyDict>()
        .map_err(PyErr::from)?;
    fill(&fields)?;
    Ok(object)
}

/// The fields of the `Best` of a report.
fn fill_best(best: &Bound<'_, PyDict>, r: &Report) -> PyResult<()> {
    use pyo3::intern;
    let py = best.py();
    best.set_item(intern!(py, "value"), r.returns.max)?;
    best.set_item(
        intern!(py, "params"),
        PyArray1::from_slice(py, &r.best_candidate),
    )?;
    best.set_item(intern!(py, "generation"), r.generation)?;
    best.set_item(intern!(py, "candidate"), r.returns.best)
}

/// The fields of a `Report`, `best` its `Best` (a dict or the object).
fn fill_report<'py>(d: &Bound<'py, PyDict>, r: &Report, best: Bound<'py, PyAny>) -> PyResult<()> {
    use pyo3::intern;
    let py = d.py();
    d.set_item(intern!(py, "generation"), r.generation)?;
    d.set_item(intern!(py, "mean_return"), r.returns.mean)?;
    d.set_item(intern!(py, "max_return"), r.returns.max)?;
    d.set_item(intern!(py, "min_return"), r.returns.min)?;
    d.set_item(intern!(py, "best"), best)?;
    d.set_item(intern!(py, "mean"), PyArray1::from_slice(py, &r.mean))?;
    match &r.std {
        Some(s) => d.set_item(intern!(py, "std"), PyArray1::from_slice(py, s))?,
        None => d.set_item(intern!(py, "std"), py.None())?,
    }
    d.set_item(intern!(py, "details"), to_python(py, &r.details)?)
}

/// Whether an ask or a tell of `optimizer` is long enough to be run without the GIL (so that
/// other Python threads run meanwhile): the method's own estimate of its work
/// ([`Optimizer::work_estimate`]) at least 65,536 operations. Below that the work takes
/// tens of microseconds, less than handing the GIL over and back.
fn long_work(optimizer: &ephe::AnyOptimizer) -> bool {
    optimizer.work_estimate() >= f64::from(1 << 16)
}

/// A state file's error (not a state, an inconsistent one) as its Python class and
/// fields, its message naming the file.
fn in_state_file(e: &ephe::Error, path: &Path) -> PyErr {
    let context = format!("in the state file {}: {e}", path.display());
    crate::errors::library_error(e, Some(context))
}

/// Reads a state file's text, refusing files larger than the CLI reads.
fn read_state(path: &Path) -> PyResult<Vec<u8>> {
    ephe::files::read_file_bytes_bounded(path, ephe::files::MAX_STATE_BYTES).map_err(|e| {
        let context = format!("reading the state file {}: {e}", path.display());
        crate::errors::library_error(&e, Some(context))
    })
}

#[pymethods]
impl PyState {
    /// A fresh run from the method's settings.
    ///
    /// `settings` is a dict with `method` (a name of [`ephe::methods`]) and the keys of the
    /// method's TOML config; the Rust build checks it. `episode_seed` is the
    /// root of the candidates' episode seeds.
    #[new]
    #[pyo3(signature = (settings, episode_seed = 0))]
    fn new(settings: &Bound<'_, PyAny>, episode_seed: u64) -> PyResult<Self> {
        let config: MethodConfig = pythonize::depythonize(settings).map_err(|e| {
            error(format!(
                "the settings do not make a method config: {e}; the keys are those of the method's TOML config"
            ))
        })?;
        let inner = State::new(config, episode_seed).map_err(error)?;
        Ok(PyState::fresh(inner))
    }

    /// Parses and checks a state file's text (what `to_json` and `ephe init` write).
    #[staticmethod]
    fn from_json(text: &str) -> PyResult<Self> {
        State::from_json(text).map(PyState::fresh).map_err(error)
    }

    /// The state file's text: compact JSON and a newline, exactly as the CLI writes it.
    fn to_json(&self) -> PyResult<String> {
        self.inner.to_json().map_err(error)
    }

    /// Reads and checks the state file at `path`.
    #[staticmethod]
    fn load(py: Python<'_>, path: PathBuf) -> PyResult<Self> {
        let resolved = resolved(&path)?;
        let text = py.detach(|| read_state(&resolved))?;
        let mut state = State::from_bytes(&text)
            .map(|s| PyState::fresh(ephe::asked::restore(s, &text, &resolved)))
            .map_err(|e| in_state_file(&e, &path))?;
        state.saved(resolved, &text);
        Ok(state)
    }

    /// Takes the state file's lock (failing at once if an `ephe` command or another
    /// process holds it, or with `wait`, waiting for it), then reads it; the lock is held
    /// until `release`, so no other process can tell in between.
    #[staticmethod]
    #[pyo3(signature = (path, wait = false))]
    fn open(py: Python<'_>, path: PathBuf, wait: bool) -> PyResult<Self> {
        let resolved = resolved(&path)?;
        if !resolved.is_file() {
            let kind = if resolved.exists() {
                None
            } else {
                Some(std::io::ErrorKind::NotFound)
            };
            let message = format!(
                "{} is not a state file (missing, a directory or a device); create one with ephe.EPHE(...).save(path) or `ephe init`",
                path.display()
            );
            return Err(crate::errors::library_error(
                &ephe::Error::File {
                    message: message.clone(),
                    kind,
                },
                Some(message),
            ));
        }
        let (held, text) = py.detach(|| -> PyResult<_> {
            let held = lock(
                &resolved,
                wait,
                "wait for it to finish (or open it with wait=True)",
            )?;
            Ok((held, read_state(&resolved)?))
        })?;
        let mut state = State::from_bytes(&text)
            .map(|s| PyState::fresh(ephe::asked::restore(s, &text, &resolved)))
            .map_err(|e| in_state_file(&e, &path))?;
        state.saved(resolved.clone(), &text);
        state.lock = Some(Arc::new(HeldLock {
            path: resolved,
            _lock: held,
        }));
        Ok(state)
    }

    /// Releases the lock taken by `open` (nothing without one).
    fn release(&mut self) {
        self.lock = None;
    }

    /// True while this state holds its file's lock (from `open`).
    #[getter]
    fn locked(&self) -> bool {
        self.lock.is_some()
    }

    /// The resolved path of the file this state was read from or last saved to.
    #[getter]
    fn path(&self) -> Option<PathBuf> {
        self.origin.as_ref().map(|o| o.path.clone())
    }

    /// Writes the state file at `path` (default: the file it was read from) atomically
    /// (temporary file, fsync, rename), holding the CLI's lock `<path>.lock` meanwhile
    /// (or the lock `open` took); fails at once if an `ephe` command holds it, and refuses
    /// a file that changed since this state read or saved it unless `overwrite`.
    #[pyo3(signature = (path = None, overwrite = false))]
    fn save(&mut self, py: Python<'_>, path: Option<PathBuf>, overwrite: bool) -> PyResult<()> {
        let path = match path {
            Some(p) => resolved(&p)?,
            None => self.path().ok_or_else(|| {
                error("this state was not read from a file: give the path to save it to")
            })?,
        };
        let text = self
            .inner
            .encode(ephe::state::Encoding::for_path(&path))
            .map_err(error)?;
        let claimant = self.claimant();
        py.detach(|| -> PyResult<()> {
            let _claim = claimant.claim(&path, overwrite)?;
            ephe::files::write_atomically(&path, &text, true).map_err(error)
        })?;
        self.saved(path, &text);
        Ok(())
    }

    /// The pending candidates as a new (N, dim) float64 array (a copy), drawing them when
    /// none are pending. Until `tell`, every call gives the same values.
    fn ask<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let optimizer = &mut self.inner.optimizer;
        // Long sampling (an eigendecomposition for CMA-ES) runs without the GIL; below
        // that, releasing and retaking it would cost more than the work.
        if long_work(optimizer) && optimizer.pending().is_none() {
            py.detach(|| {
                optimizer.ask();
            });
        }
        let candidates = optimizer.ask();
        // Copied row by row into a Rust vector that numpy then owns: one 40 kB memcpy (or
        // numpy's own copy) takes glibc's `rep movsb` path, ten times slower on this
        // machine (14 us against 1.2 at 20 x 256 candidates).
        let mut data = Vec::with_capacity(candidates.as_slice().len());
        for row in candidates.iter() {
            data.extend_from_slice(row);
        }
        let array = Array2::from_shape_vec((candidates.len(), candidates.dim()), data)
            .map_err(|e| error(format!("candidate matrix: {e}")))?;
        Ok(array.into_pyarray(py))
    }

    /// The episode seeds of the pending candidates (attempt 0) as a uint64 array, or None
    /// when nothing is pending.
    fn seeds<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<u64>>> {
        let generation = self.inner.optimizer.generation();
        self.inner.optimizer.pending().map(|c| {
            let seeds: Vec<u64> = (0..c.len())
                .map(|id| self.inner.episode_seed(generation, id, 0))
                .collect();
            seeds.into_pyarray(py)
        })
    }

    /// The candidates as `ephe ask` prints them (a dict: generation, candidates with id,
    /// seed and params), drawing them when none are pending.
    fn ask_output<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let out = self.inner.ask();
        to_python(py, &out)
    }

    /// Tells the returns (a contiguous float64 array, one per candidate in the order of
    /// `ask`) and returns the `ephe.Report`. A rejected tell changes nothing.
    fn tell<'py>(
        &mut self,
        py: Python<'py>,
        returns: &Bound<'py, PyArray1<f64>>,
    ) -> PyResult<Bound<'py, PyAny>> {
        // A copy (of a strided array too), so the update can run without the GIL while
        // Python code may run, and without a borrow of the array to register and release.
        let returns = returns
            .to_vec()
            .unwrap_or_else(|_| returns.to_owned_array().to_vec());
        let inner = &mut self.inner;
        let report = if long_work(&inner.optimizer) {
            py.detach(|| inner.tell_recorded(&returns))
        } else {
            inner.tell_recorded(&returns)
        }
        .map_err(error)?;
        report_object(py, report)
    }

    /// The episode seed of candidate `id` of `generation` at attempt `attempt` (0 first; an
    /// invalid episode is retried with the next attempt's seed).
    fn episode_seed(&self, generation: u64, id: usize, attempt: u32) -> u64 {
        self.inner.episode_seed(generation, id, attempt)
    }

    /// A copy of this state (which does not hold the original's lock).
    fn copy(&self) -> Self {
        PyState {
            lock: None,
            ..self.clone()
        }
    }

    /// True when both states are the same, value for value.
    fn __eq__(&self, other: &Self) -> bool {
        self.inner == other.inner
    }

    /// The method's short name.
    #[getter]
    fn method(&self) -> &'static str {
        self.inner.optimizer.name()
    }

    /// The config the optimizer was built from, as a dict of its TOML keys.
    #[getter]
    fn config<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_python(py, &self.inner.config)
    }

    /// The root of the episode seeds.
    #[getter]
    fn root_seed(&self) -> u64 {
        self.inner.episode_seed
    }

    /// The current generation (0 before the first tell).
    #[getter]
    fn generation(&self) -> u64 {
        self.inner.optimizer.generation()
    }

    /// Candidates per generation (N).
    #[getter]
    fn population(&self) -> usize {
        self.inner.optimizer.population()
    }

    /// Number of parameters.
    #[getter]
    fn dim(&self) -> usize {
        self.inner.optimizer.dim()
    }

    /// True when candidates have been asked for and not told.
    #[getter]
    fn pending(&self) -> bool {
        self.inner.optimizer.pending().is_some()
    }

    /// The mean of the search distribution (a new array).
    #[getter]
    fn mean<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, self.inner.optimizer.mean())
    }

    /// The standard deviations (a new array), or None for finite differences.
    #[getter]
    fn std<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<f64>>> {
        self.inner
            .optimizer
            .std()
            .map(|s| PyArray1::from_slice(py, s))
    }

    /// The last report (an `ephe.Report`), or None before the first tell.
    #[getter]
    fn last_report<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        self.inner
            .last_report
            .as_ref()
            .map(|r| report_object(py, r))
            .transpose()
    }

    /// The best episode so far as a dict (return, generation, id, params), or None.
    #[getter]
    fn best<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        let Some(b) = &self.inner.best else {
            return Ok(None);
        };
        let d = PyDict::new(py);
        d.set_item("return", b.ret)?;
        d.set_item("generation", b.generation)?;
        d.set_item("id", b.id)?;
        d.set_item("params", PyArray1::from_slice(py, &b.params))?;
        Ok(Some(d))
    }

    /// The loop's progress recorded by `ephe.optimize` or `ephe drive` (generations,
    /// episodes, invalid_episodes, best_return, best_params, best_generation, recent_best),
    /// as a dict, or None for a state no loop wrote.
    #[getter]
    fn progress<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        self.inner
            .progress
            .as_ref()
            .map(|p| to_python(py, p))
            .transpose()
    }

    /// The objective's own state (what its `state_dict()` returned at the last checkpoint,
    /// e.g. the gymnasium adapter's normaliser), as plain Python values, or None.
    #[getter]
    fn objective<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        self.inner
            .objective
            .as_ref()
            .map(|v| to_python(py, v))
            .transpose()
    }

    /// What `ephe status` prints, as a dict.
    fn status<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_python(py, &status(&self.inner))
    }

    fn __repr__(&self) -> String {
        format!(
            "State(method={:?}, dim={}, population={}, generation={})",
            self.inner.optimizer.name(),
            self.inner.optimizer.dim(),
            self.inner.optimizer.population(),
            self.inner.optimizer.generation()
        )
    }
}
