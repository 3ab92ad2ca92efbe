//! The results directory of an ephe run, written the same way by every front end (the
//! `ephe` command line, the Python package, its Ray driver):
//!
//! | file | what it holds |
//! |---|---|
//! | `config.toml` | the fully resolved configuration, with its hash in a comment |
//! | `curves.csv` | one row per (method, run, iteration) |
//! | `final.csv` | each run's final parameters and their evaluation |
//! | `summary.md` | learning-curve, evaluation-curve and final-policy tables (mean ± s.e., Wilson intervals) |
//! | `curves.svg`/`.png`, `eval_curves.svg`/`.png` | the curves, mean ± s.e. over runs |
//! | `success.svg`/`.png`, `parameters.svg`/`.png` | success rates and final parameters, when asked for |
//! | `timing.json` | the wall time (and threads), the only file that depends on the machine |
//!
//! The data model is neutral: a [`ResultsSpec`] (names, the config as TOML text, the
//! parameter names, ...) and one [`RunRecord`] per (method, run). [`write_results`] writes the
//! whole directory; [`Results`] gives its steps to a front end that adds its own sections
//! and figures (the CLI's paper claims, sweeps and trajectories). [`plot`] draws the
//! figures, [`stats`] computes the means, standard errors and Wilson intervals.

// Every public fallible function says how it fails (CI runs clippy with -D warnings).
#![warn(clippy::missing_errors_doc)]

pub mod layout;
pub mod plot;
pub mod stats;

pub use layout::{
    FinalEvaluation, MethodSummary, Results, ResultsSpec, Row, RunRecord, config_and_hash,
    timing_json, write_results,
};

/// What can go wrong while writing results.
///
/// A dedicated type rather than `anyhow`: the Python binding maps it to `ephe.EpheError`
/// and the CLI wraps it with context, and neither needs more than the message.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A file could not be written atomically (the step that failed is in the message).
    #[error(transparent)]
    File(#[from] ephe::Error),
    /// Another file-system operation failed.
    #[error("{what}: {source}")]
    Io {
        /// What was being done.
        what: String,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// Writing a CSV file failed.
    #[error("writing CSV: {0}")]
    Csv(#[from] csv::Error),
    /// The configuration cannot be written as TOML.
    #[error("the configuration cannot be written as TOML: {0}")]
    Toml(#[from] toml::ser::Error),
    /// plotters failed to draw a figure.
    #[error("drawing failed: {0}")]
    Draw(String),
    /// The records do not fit the spec (a parameter count, an empty run, ...).
    #[error("invalid results: {0}")]
    Invalid(String),
}

/// This crate's result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;
