//! `ephe._ephe.Task`: one of the paper's tasks ([`ephe_envs::Task`]) on numpy arrays.

use crate::error;
use ephe_envs::{EndReason, Episode, Task, TaskKind};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rayon::prelude::*;

/// A pair of float64 arrays.
type ArrayPair<'py> = (Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>);

/// What `Task.episodes` returns: returns, steps, successes.
type EpisodeArrays<'py> = (
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<i64>>,
    Bound<'py, PyArray1<bool>>,
);

/// A task with TASKS.md's constants: the pendulum, the cart-pole or the robot.
#[pyclass(module = "ephe._ephe", name = "Task", frozen)]
pub struct PyTask {
    task: Task,
}

/// A readonly 1-D array as a slice (the Python layer hands over contiguous arrays).
fn slice<'a>(a: &'a PyReadonlyArray1<'_, f64>, what: &str) -> PyResult<&'a [f64]> {
    a.as_slice()
        .map_err(|e| error(format!("{what} must be a contiguous array: {e}")))
}

/// The end reason as Python sees it.
fn end_name(end: EndReason) -> &'static str {
    match end {
        EndReason::Terminated => "terminated",
        EndReason::Truncated => "truncated",
    }
}

/// Runs one episode per row of `params` with `seeds`, on the batched path, in parallel
/// chunks of the task's lanes. Each episode depends only on its row and seed, so the result
/// does not depend on the chunking or the thread count.
///
/// # Errors
/// `ephe.EpheError` when the number of rows (of `dim` values each) is not the number of
/// seeds, or a row is not a parameter vector of the task: another length than its
/// parameter count, or a value that is not finite (see [`Task::episodes_batch`]). Nothing
/// is run then.
pub fn run_batched(
    task: &Task,
    params: &[f64],
    dim: usize,
    seeds: &[u64],
) -> PyResult<Vec<Episode>> {
    let rows: Vec<&[f64]> = params.chunks_exact(dim.max(1)).collect();
    if rows.len() != seeds.len() {
        return Err(error(format!(
            "{} parameter vectors but {} seeds; give one seed per parameter vector",
            rows.len(),
            seeds.len()
        )));
    }
    let lanes = task.batch_lanes();
    let chunks: Vec<Result<Vec<Episode>, ephe_envs::EnvError>> = rows
        .par_chunks(lanes)
        .zip(seeds.par_chunks(lanes))
        .map(|(p, s)| task.episodes_batch(p, s))
        .collect();
    let mut out = Vec::with_capacity(rows.len());
    for c in chunks {
        out.extend(c.map_err(error)?);
    }
    Ok(out)
}

#[pymethods]
impl PyTask {
    /// The task named `name`: "pendulum", "cartpole" or "robot".
    #[new]
    fn new(name: &str) -> PyResult<Self> {
        let kind: TaskKind = name.parse().map_err(error)?;
        Ok(PyTask {
            task: Task::of_kind(kind),
        })
    }

    /// The task's name.
    #[getter]
    fn name(&self) -> &'static str {
        self.task.name()
    }

    /// Number of policy parameters.
    #[getter]
    fn dim(&self) -> usize {
        self.task.dim()
    }

    /// The names of the policy parameters, in order.
    #[getter]
    fn param_names(&self) -> Vec<String> {
        self.task.param_names()
    }

    /// The names of the state components, in order.
    #[getter]
    fn state_names(&self) -> Vec<&'static str> {
        self.task.state_names().to_vec()
    }

    /// Episodes one batched chunk steps together in SIMD lanes.
    #[getter]
    fn batch_lanes(&self) -> usize {
        self.task.batch_lanes()
    }

    /// The box (lo, hi) from which initial parameters are drawn, or None.
    #[getter]
    fn parameter_box<'py>(&self, py: Python<'py>) -> Option<ArrayPair<'py>> {
        self.task
            .parameter_box()
            .map(|(lo, hi)| (lo.into_pyarray(py), hi.into_pyarray(py)))
    }

    /// The task's own evaluation protocol (`ephe_envs::Task::protocol`) as JSON.
    #[getter]
    fn protocol_json(&self) -> PyResult<String> {
        serde_json::to_string(&self.task.protocol()).map_err(error)
    }

    /// An evaluation protocol on `params`: the task's own (as `ephe evaluate`), or the one
    /// given as JSON (`ephe_envs::task::Protocol`); a dict with the returns, their mean, the
    /// successes and the verdict.
    #[pyo3(signature = (params, protocol_json = None))]
    fn evaluate<'py>(
        &self,
        py: Python<'py>,
        params: PyReadonlyArray1<'py, f64>,
        protocol_json: Option<&str>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let p = slice(&params, "params")?.to_vec();
        let protocol = match protocol_json {
            Some(text) => serde_json::from_str::<ephe_envs::task::Protocol>(text)
                .map_err(|e| error(format!("the evaluation protocol: {e}")))?,
            None => self.task.protocol(),
        };
        let ev = py
            .detach(|| self.task.evaluate_with(&p, &protocol))
            .map_err(error)?;
        let d = PyDict::new(py);
        d.set_item("task", self.task.name())?;
        d.set_item("episodes", ev.returns.len())?;
        d.set_item("returns", ev.returns.into_pyarray(py))?;
        d.set_item("mean", ev.mean)?;
        d.set_item("successes", ev.successes)?;
        d.set_item("success", ev.success)?;
        Ok(d)
    }

    /// One episode per row of `params` (M, dim) with `seeds` (M,), on the batched SIMD path,
    /// in parallel on rayon with the GIL released. Returns (returns float64, steps int64,
    /// success bool), each of length M.
    fn episodes<'py>(
        &self,
        py: Python<'py>,
        params: PyReadonlyArray2<'py, f64>,
        seeds: PyReadonlyArray1<'py, u64>,
    ) -> PyResult<EpisodeArrays<'py>> {
        let dim = params.as_array().ncols();
        if dim != self.task.dim() {
            return Err(error(format!(
                "task {} takes {} parameters ({}), but the rows of params have {dim}",
                self.task.name(),
                self.task.dim(),
                self.task.param_order()
            )));
        }
        // Copied while the GIL is held: no Python code can change them during the run.
        let p: Vec<f64> = params
            .as_slice()
            .map_err(|e| error(format!("params must be a contiguous array: {e}")))?
            .to_vec();
        let s: Vec<u64> = seeds
            .as_slice()
            .map_err(|e| error(format!("seeds must be a contiguous array: {e}")))?
            .to_vec();
        let task = &self.task;
        let episodes = py.detach(|| run_batched(task, &p, dim, &s))?;
        let returns: Vec<f64> = episodes.iter().map(|e| e.ret).collect();
        let steps: Vec<i64> = episodes.iter().map(|e| e.steps as i64).collect();
        let success: Vec<bool> = episodes.iter().map(|e| e.success).collect();
        Ok((
            returns.into_pyarray(py),
            steps.into_pyarray(py),
            success.into_pyarray(py),
        ))
    }

    /// One training episode on the scalar path (the reference): a dict with return, steps,
    /// end ("terminated" or "truncated") and success.
    fn episode<'py>(
        &self,
        py: Python<'py>,
        params: PyReadonlyArray1<'py, f64>,
        seed: u64,
    ) -> PyResult<Bound<'py, PyDict>> {
        let p = slice(&params, "params")?.to_vec();
        let ep = py.detach(|| self.task.episode(&p, seed)).map_err(error)?;
        let d = PyDict::new(py);
        d.set_item("return", ep.ret)?;
        d.set_item("steps", ep.steps)?;
        d.set_item("end", end_name(ep.end))?;
        d.set_item("success", ep.success)?;
        Ok(d)
    }

    /// One recorded episode: a dict with return, steps, end, success and the trajectory as
    /// arrays: states (T, S) before each step, observations (T, O), actions (T,), rewards
    /// (T,), modes (T,) uint8 and final_state (S,).
    fn simulate<'py>(
        &self,
        py: Python<'py>,
        params: PyReadonlyArray1<'py, f64>,
        seed: u64,
    ) -> PyResult<Bound<'py, PyDict>> {
        let p = slice(&params, "params")?.to_vec();
        let ep = py
            .detach(|| self.task.episode_recorded(&p, seed))
            .map_err(error)?;
        let tr = ep.trajectory.unwrap_or_default();
        let matrix = |rows: Vec<Vec<f64>>, width: usize| -> PyResult<Bound<'py, PyArray2<f64>>> {
            let n = rows.len();
            let flat: Vec<f64> = rows.into_iter().flatten().collect();
            Array2::from_shape_vec((n, width), flat)
                .map(|a| a.into_pyarray(py))
                .map_err(|e| error(format!("trajectory: {e}")))
        };
        let width = |rows: &[Vec<f64>], default: usize| rows.first().map_or(default, Vec::len);
        let state_width = self.task.state_names().len();
        let obs_width = width(&tr.observations, state_width);
        let d = PyDict::new(py);
        d.set_item("return", ep.ret)?;
        d.set_item("steps", ep.steps)?;
        d.set_item("end", end_name(ep.end))?;
        d.set_item("success", ep.success)?;
        d.set_item("states", matrix(tr.states, state_width)?)?;
        d.set_item("observations", matrix(tr.observations, obs_width)?)?;
        d.set_item("actions", tr.actions.into_pyarray(py))?;
        d.set_item("rewards", tr.rewards.into_pyarray(py))?;
        d.set_item("modes", tr.modes.into_pyarray(py))?;
        d.set_item("final_state", tr.final_state.into_pyarray(py))?;
        Ok(d)
    }

    fn __repr__(&self) -> String {
        format!("Task({:?}, dim={})", self.task.name(), self.task.dim())
    }
}

impl PyTask {
    /// The Rust task.
    pub fn task(&self) -> &Task {
        &self.task
    }
}
