//! `ephe._ephe.write_results`: the results directory of `ephe run`
//! ([`ephe_report::write_results`]), from plain Python data. The typed wrapper is
//! `ephe.results`.

use crate::error;
use ephe_report::{ResultsSpec, RunRecord};
use pyo3::prelude::*;
use std::path::PathBuf;

/// Renders a configuration as TOML, the text `config.toml` holds and its hash is taken
/// of: tables' keys sorted, nested tables as `[sections]`.
fn config_toml(config: &Bound<'_, PyAny>) -> PyResult<String> {
    let table: toml::Table = pythonize::depythonize(config).map_err(|e| {
        error(format!(
            "config: {e} (it must be a dict of strings, numbers, booleans, lists and dicts; \
             None is not a TOML value)"
        ))
    })?;
    toml::to_string_pretty(&table).map_err(|e| error(format!("config: {e}")))
}

/// Writes the results directory `out` (created if missing): `config.toml` (`config`
/// rendered as TOML, with its hash), `curves.csv`, `final.csv`, `summary.md`, the figures
/// (SVG and PNG) and `timing.json` (`seconds`), each atomically.
///
/// `spec` is a dict of [`ResultsSpec`]'s fields (without `config_toml`); `runs` a list of
/// dicts of [`RunRecord`]'s (rows as dicts of [`ephe_report::Row`]'s fields, `evaluation`
/// a dict of [`ephe_report::FinalEvaluation`]'s or None). The file writing runs without
/// the GIL.
///
/// # Errors
/// `ephe.EpheError` for data that do not fit (an unknown or missing field, a parameter
/// count) or a file that cannot be written.
#[pyfunction]
#[pyo3(signature = (out, spec, config, runs, seconds))]
pub fn write_results(
    py: Python<'_>,
    out: PathBuf,
    spec: &Bound<'_, PyAny>,
    config: &Bound<'_, PyAny>,
    runs: &Bound<'_, PyAny>,
    seconds: f64,
) -> PyResult<()> {
    let mut spec: ResultsSpec =
        pythonize::depythonize(spec).map_err(|e| error(format!("spec: {e}")))?;
    spec.config_toml = config_toml(config)?;
    let runs: Vec<RunRecord> =
        pythonize::depythonize(runs).map_err(|e| error(format!("runs: {e}")))?;
    py.detach(|| ephe_report::write_results(&out, &spec, &runs, seconds))
        .map_err(error)
}
