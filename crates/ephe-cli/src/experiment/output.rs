//! The experiment's data files: `config.toml` with its hash, `curves.csv`, `final.csv`,
//! and the per-method aggregates the figures and the summary are drawn from.

use super::run::RunResult;
use super::spec::ExperimentSpec;
use crate::stats::{mean, std_error};
use anyhow::Result;
use ephe::Optimizer;
use sha2::{Digest, Sha256};

/// The fully resolved configuration as TOML, and the first 16 hex digits of its SHA-256.
pub fn config_and_hash(spec: &ExperimentSpec) -> Result<(String, String)> {
    let body = toml::to_string_pretty(spec)?;
    let digest = Sha256::digest(body.as_bytes());
    let hash: String = digest[..8].iter().map(|b| format!("{b:02x}")).collect();
    let text = format!(
        "# ephe experiment {}, fully resolved (defaults filled in).\n# config sha256 {hash}\n{body}",
        spec.name
    );
    Ok((text, hash))
}

/// The first line of every CSV file: the config hash, as a `#` comment.
fn hash_line(hash: &str) -> String {
    format!("# config sha256 {hash}\n")
}

/// Formats a float so that it reads back to the same bits (Rust's shortest round trip).
fn num(x: f64) -> String {
    format!("{x}")
}

/// `curves.csv`: one row per (method, run, iteration), ordered by them.
pub fn curves_csv(spec: &ExperimentSpec, results: &[RunResult], hash: &str) -> Result<String> {
    let mut w = csv::Writer::from_writer(hash_line(hash).into_bytes());
    w.write_record([
        "method",
        "run",
        "iteration",
        "mean_return",
        "max_return",
        "min_return",
        "eval_return",
        "mean_std",
        "diverged",
    ])?;
    for res in results {
        for row in &res.rows {
            w.write_record([
                spec.methods[res.method].label.clone(),
                res.run.to_string(),
                row.iteration.to_string(),
                num(row.mean_return),
                num(row.max_return),
                num(row.min_return),
                num(row.eval_return),
                row.mean_std.map(num).unwrap_or_default(),
                u8::from(row.diverged).to_string(),
            ])?;
        }
    }
    Ok(String::from_utf8(w.into_inner()?)?)
}

/// `final.csv`: each run's final parameters (the mean; theta for FD), their evaluation
/// return, successes of 10 and success.
pub fn final_csv(spec: &ExperimentSpec, results: &[RunResult], hash: &str) -> Result<String> {
    let mut w = csv::Writer::from_writer(hash_line(hash).into_bytes());
    let mut header: Vec<String> = [
        "method",
        "run",
        "eval_return",
        "eval_successes",
        "success",
        "diverged_at",
    ]
    .map(String::from)
    .to_vec();
    header.extend(spec.task.param_names());
    w.write_record(&header)?;
    for res in results {
        let (ret, succ, ok) = match &res.evaluation {
            Some(e) => (num(e.mean), e.successes.to_string(), e.success),
            None => ("0".into(), "0".into(), false),
        };
        let mut rec = vec![
            spec.methods[res.method].label.clone(),
            res.run.to_string(),
            ret,
            succ,
            u8::from(ok).to_string(),
            res.diverged_at.map(|i| i.to_string()).unwrap_or_default(),
        ];
        rec.extend(res.optimizer.mean().iter().map(|&x| num(x)));
        w.write_record(&rec)?;
    }
    Ok(String::from_utf8(w.into_inner()?)?)
}

/// Per-method aggregates over runs.
#[derive(Debug, Clone)]
pub struct MethodSummary {
    /// Label.
    pub label: String,
    /// Per iteration (index i = iteration i + 1): mean and standard error over runs of the
    /// iteration's mean return.
    pub train: Vec<(f64, f64)>,
    /// The same for the evaluation return of the mean policy.
    pub eval: Vec<(f64, f64)>,
    /// Per iteration: mean over runs of the mean std.
    pub std: Vec<f64>,
    /// Runs whose final policy succeeded.
    pub successes: usize,
    /// Runs.
    pub runs: usize,
    /// Runs that diverged.
    pub diverged: usize,
    /// The final evaluation return of each run.
    pub final_eval: Vec<f64>,
    /// The final parameters of each run.
    pub final_params: Vec<Vec<f64>>,
}

/// Aggregates the results of every method.
pub fn summarise(spec: &ExperimentSpec, results: &[RunResult]) -> Vec<MethodSummary> {
    (0..spec.methods.len())
        .map(|m| {
            let runs: Vec<&RunResult> = results.iter().filter(|r| r.method == m).collect();
            let per_iter = |f: &dyn Fn(&super::run::Row) -> f64| -> Vec<(f64, f64)> {
                (0..spec.iterations as usize)
                    .map(|i| {
                        let v: Vec<f64> = runs.iter().map(|r| f(&r.rows[i])).collect();
                        (mean(&v), std_error(&v))
                    })
                    .collect()
            };
            let std = (0..spec.iterations as usize)
                .map(|i| {
                    let v: Vec<f64> = runs.iter().filter_map(|r| r.rows[i].mean_std).collect();
                    if v.is_empty() { f64::NAN } else { mean(&v) }
                })
                .collect();
            MethodSummary {
                label: spec.methods[m].label.clone(),
                train: per_iter(&|r| r.mean_return),
                eval: per_iter(&|r| r.eval_return),
                std,
                successes: runs
                    .iter()
                    .filter(|r| r.evaluation.as_ref().is_some_and(|e| e.success))
                    .count(),
                runs: runs.len(),
                diverged: runs.iter().filter(|r| r.diverged_at.is_some()).count(),
                final_eval: runs
                    .iter()
                    .map(|r| r.evaluation.as_ref().map_or(0.0, |e| e.mean))
                    .collect(),
                final_params: runs.iter().map(|r| r.optimizer.mean().to_vec()).collect(),
            }
        })
        .collect()
}
