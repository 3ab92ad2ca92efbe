//! The experiment in the shape of the generic results layout ([`ephe_report`]): its
//! [`ResultsSpec`] (the resolved config as TOML, the task's parameter names, ...) and one
//! [`RunRecord`] per job.

use super::run::RunResult;
use super::spec::ExperimentSpec;
use anyhow::Result;
use ephe::Optimizer;
pub use ephe_report::MethodSummary;
use ephe_report::{FinalEvaluation, ResultsSpec, Row, RunRecord};

/// The paragraph above the final-policy table of `summary.md`.
const FINAL_NOTE: &str = "The final mean (theta for FD) on the task's evaluation protocol; a run \
     succeeds when at least 9 of its 10 evaluation episodes succeed.";

/// The fully resolved configuration as TOML, and the first 16 hex digits of its SHA-256.
///
/// # Errors
/// A spec that TOML cannot write: a value it has no form for, such as a JSON `null` in a
/// method's settings.
pub fn config_and_hash(spec: &ExperimentSpec) -> Result<(String, String)> {
    let body = toml::to_string_pretty(spec)?;
    Ok(ephe_report::config_and_hash(&spec.name, &body))
}

/// The results layout's spec for `spec` (threads: rayon's pool).
///
/// # Errors
/// As [`config_and_hash`]: a spec that TOML cannot write.
pub fn results_spec(spec: &ExperimentSpec) -> Result<ResultsSpec> {
    Ok(ResultsSpec {
        name: spec.name.clone(),
        title: spec.title.clone(),
        description: spec.description.clone(),
        task: spec.task.name().to_string(),
        seed: spec.seed.to_string(),
        runs: spec.runs,
        iterations: spec.iterations,
        config_toml: toml::to_string_pretty(spec)?,
        param_names: spec.task.param_names(),
        success_return: None,
        final_policies_note: FINAL_NOTE.into(),
        paper_success: Some(
            spec.methods
                .iter()
                .filter_map(|m| m.paper_success.map(|p| (m.label.clone(), p)))
                .collect(),
        ),
        success_figure: spec.figures.success,
        parameters_figure: spec.figures.parameters,
        threads: Some(rayon::current_num_threads()),
    })
}

/// One record per job, in the jobs' order (method, run); the final parameters are the
/// optimizer's mean (theta for FD).
pub fn records(spec: &ExperimentSpec, results: &[RunResult]) -> Vec<RunRecord> {
    results
        .iter()
        .map(|res| RunRecord {
            label: spec.methods[res.method].label.clone(),
            run: res.run,
            rows: res
                .rows
                .iter()
                .map(|r| Row {
                    iteration: r.iteration,
                    mean_return: r.mean_return,
                    max_return: r.max_return,
                    min_return: r.min_return,
                    eval_return: Some(r.eval_return),
                    mean_std: r.mean_std,
                    diverged: r.diverged,
                })
                .collect(),
            final_params: res.optimizer.mean().to_vec(),
            evaluation: res.evaluation.as_ref().map(|e| FinalEvaluation {
                mean: e.mean,
                successes: e.successes,
                episodes: e.returns.len(),
                success: e.success,
            }),
            diverged_at: res.diverged_at,
        })
        .collect()
}
