//! `ephe._ephe.State`: the CLI's run state ([`ephe::state::State`]) with ask/tell on numpy
//! arrays, JSON and atomic, locked saves.

use crate::error;
use ephe::state::{State, status};
use ephe::{MethodConfig, Optimizer, Report};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::{Path, PathBuf};

/// A run: the optimizer with its config, the root of the episode seeds, the best episode so
/// far and the last report. Its JSON is the state file of `ephe init | ask | tell | status |
/// drive`.
#[pyclass(module = "ephe._ephe", name = "State")]
#[derive(Clone)]
pub struct PyState {
    inner: State,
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
}

/// Converts a Rust value to Python objects (dicts, lists, floats) through serde.
fn to_python<'py, T: serde::Serialize>(py: Python<'py>, value: &T) -> PyResult<Bound<'py, PyAny>> {
    pythonize::pythonize(py, value).map_err(|e| error(format!("cannot convert to Python: {e}")))
}

/// A report as a dict whose vectors are numpy arrays.
pub(crate) fn report_dict<'py>(py: Python<'py>, r: &Report) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("generation", r.generation)?;
    d.set_item("mean_return", r.returns.mean)?;
    d.set_item("max_return", r.returns.max)?;
    d.set_item("min_return", r.returns.min)?;
    d.set_item("best", r.returns.best)?;
    d.set_item(
        "best_candidate",
        PyArray1::from_slice(py, &r.best_candidate),
    )?;
    d.set_item("mean", PyArray1::from_slice(py, &r.mean))?;
    match &r.std {
        Some(s) => d.set_item("std", PyArray1::from_slice(py, s))?,
        None => d.set_item("std", py.None())?,
    }
    d.set_item("details", to_python(py, &r.details)?)?;
    Ok(d)
}

/// Writes a state file's text at `path` as `save` does: the directory must exist, the CLI's
/// lock is taken (without waiting), then the text is written atomically and durably
/// ([`ephe::files`], the same code the CLI runs). Needs no GIL.
pub(crate) fn save_text(path: &Path, text: &str) -> PyResult<()> {
    let _lock = ephe::files::StateLock::acquire(path, false).map_err(|e| match e {
        ephe::Error::InUse { .. } => error(format!("{e}; wait for it to finish and save again")),
        other => error(other),
    })?;
    ephe::files::write_atomically(path, text.as_bytes(), true).map_err(error)
}

/// Reads a state file's text, refusing files larger than the CLI reads.
fn read_state(path: &Path) -> PyResult<String> {
    ephe::files::read_file_bounded(path, ephe::files::MAX_STATE_BYTES)
        .map_err(|e| error(format!("reading the state file {}: {e}", path.display())))
}

#[pymethods]
impl PyState {
    /// A fresh run from the method's settings.
    ///
    /// `settings` is a dict with `method` ("ephe", "ephe_full", "pgpe", "fd" or "cmaes") and
    /// the keys of the method's TOML config; the Rust build checks it. `episode_seed` is the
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
        Ok(PyState { inner })
    }

    /// Parses and checks a state file's text (what `to_json` and `ephe init` write).
    #[staticmethod]
    fn from_json(text: &str) -> PyResult<Self> {
        State::from_json(text)
            .map(|inner| PyState { inner })
            .map_err(error)
    }

    /// The state file's text: compact JSON and a newline, exactly as the CLI writes it.
    fn to_json(&self) -> PyResult<String> {
        self.inner.to_json().map_err(error)
    }

    /// Reads and checks the state file at `path`.
    #[staticmethod]
    fn load(py: Python<'_>, path: PathBuf) -> PyResult<Self> {
        let text = py.detach(|| read_state(&path))?;
        State::from_json(&text)
            .map(|inner| PyState { inner })
            .map_err(|e| error(format!("in the state file {}: {e}", path.display())))
    }

    /// Writes the state file at `path` atomically (temporary file, fsync, rename), holding
    /// the CLI's lock `<path>.lock` meanwhile; fails at once if an `ephe` command holds it.
    fn save(&self, py: Python<'_>, path: PathBuf) -> PyResult<()> {
        let text = self.to_json()?;
        py.detach(|| save_text(&path, &text))
    }

    /// The pending candidates as a new (N, dim) float64 array (a copy), drawing them when
    /// none are pending. Until `tell`, every call gives the same values.
    fn ask<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let candidates = self.inner.optimizer.ask();
        let (n, dim) = (candidates.len(), candidates.dim());
        let mut data = Vec::with_capacity(n * dim);
        for row in candidates.iter() {
            data.extend_from_slice(row);
        }
        let array = Array2::from_shape_vec((n, dim), data)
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
    /// `ask`) and returns the report as a dict. A rejected tell changes nothing.
    fn tell<'py>(
        &mut self,
        py: Python<'py>,
        returns: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let returns = returns
            .as_slice()
            .map_err(|e| error(format!("the returns must be a contiguous array: {e}")))?;
        let report = self.inner.tell(returns).map_err(error)?;
        report_dict(py, &report)
    }

    /// The episode seed of candidate `id` of `generation` at attempt `attempt` (0 first; an
    /// invalid episode is retried with the next attempt's seed).
    fn episode_seed(&self, generation: u64, id: usize, attempt: u32) -> u64 {
        self.inner.episode_seed(generation, id, attempt)
    }

    /// A copy of this state.
    fn copy(&self) -> Self {
        self.clone()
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

    /// The last report as a dict, or None before the first tell.
    #[getter]
    fn last_report<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        self.inner
            .last_report
            .as_ref()
            .map(|r| report_dict(py, r))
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
