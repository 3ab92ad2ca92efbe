//! The native half of the Python package `ephe` (the module `ephe._ephe`), built by maturin.
//!
//! Bindings only: the optimizers, the state file and the tasks are the Rust crates'
//! ([`ephe`], [`ephe::state`], [`ephe_envs`]); this crate converts between them and Python
//! objects and numpy arrays. The pythonic layer (one class per method, `ephe.optimize`, the
//! gymnasium adapter) is in `python/ephe/`.
//!
//! - [`state::PyState`] (`ephe._ephe.State`): an [`ephe::state::State`], the CLI's state
//!   file, with ask/tell on numpy arrays.
//! - [`run::run`] (`ephe._ephe.run`): the loop of `ephe.optimize`, the Rust
//!   [`ephe::runner::Runner`] with the Python objective and callback behind its traits.
//! - [`tasks::PyTask`] (`ephe._ephe.Task`): one of the paper's tasks; batched episodes run
//!   with the GIL released, on rayon.
//! - [`bench`](mod@bench): the Rust loops the benchmark script compares the Python calls with.
//!
//! Every error of the Rust crates becomes an `ephe.EpheError` (a `ValueError`) with the Rust
//! message: a subclass per kind of error, with its fields as attributes ([`errors`]).

use pyo3::prelude::*;

pub mod bench;
pub mod errors;
pub mod report;
pub mod run;
pub mod state;
pub mod tasks;

pub(crate) use errors::error;

/// The registry of methods ([`ephe::methods`]): a list of dicts, for each method its name,
/// Python class, summary, arguments and settings (key, doc, default, kind, JSON Schema).
/// The Python package generates its method classes from it.
#[pyfunction]
fn methods(py: Python<'_>) -> PyResult<Bound<'_, PyAny>> {
    pythonize::pythonize(py, ephe::methods()).map_err(error)
}

/// The module `ephe._ephe`.
#[pymodule]
fn _ephe(m: &Bound<'_, PyModule>) -> PyResult<()> {
    errors::register(m)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<state::PyState>()?;
    m.add_class::<tasks::PyTask>()?;
    m.add_function(wrap_pyfunction!(methods, m)?)?;
    m.add_function(wrap_pyfunction!(run::run, m)?)?;
    m.add_function(wrap_pyfunction!(report::write_results, m)?)?;
    m.add_function(wrap_pyfunction!(bench::bench_ask_tell, m)?)?;
    m.add_function(wrap_pyfunction!(bench::bench_episodes, m)?)?;
    Ok(())
}
