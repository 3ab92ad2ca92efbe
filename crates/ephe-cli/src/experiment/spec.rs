//! The experiment file: its TOML schema, its validation and the per-run method configs.
//!
//! ```toml
//! name = "fig2_cartpole"
//! title = "Fig. 2: cart-pole balancing"
//! runs = 20
//! iterations = 100
//! seed = 2
//! [task]
//! task = "cartpole"
//! [[methods]]
//! label = "EPHE"
//! method = "ephe"
//! initial_mean = [1.0, 1.0, 10.0, 1.0]
//! initial_std = 35.0
//! ```
//!
//! A method entry is the library's method config (`ephe::MethodConfig`: `method = ...` and
//! that method's keys, as in `ephe init --config`) plus `label`, `sweep` and
//! `paper_success`; see [`MethodSpec`](super::methods::MethodSpec) for the task-relative
//! values it may hold.

use anyhow::{Context, Result, bail};
use ephe::MethodConfig;
use ephe_envs::Task;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The most runs per method an experiment may ask for.
pub const MAX_RUNS: usize = 100_000;

/// The most iterations an experiment may ask for (its curves hold one row per iteration).
pub const MAX_ITERATIONS: u64 = 10_000_000;

/// One experiment: a task, methods, runs, iterations, seed, figures and the paper's claims.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExperimentSpec {
    /// Directory name under the results directory.
    pub name: String,
    /// Title of the plots and the summary.
    pub title: String,
    /// What the experiment shows, for the summary.
    #[serde(default)]
    pub description: String,
    /// Our reading of the results (Markdown), printed in the summary under "Discussion".
    /// Written after running the file with its seed: check it against the tables above it.
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub discussion: String,
    /// Independent runs per method.
    pub runs: usize,
    /// Iterations (generations) per run.
    pub iterations: u64,
    /// The experiment's seed; run r of every method uses the same derived seeds.
    pub seed: u64,
    /// The task and its constants.
    pub task: Task,
    /// The methods compared.
    pub methods: Vec<MethodSpec>,
    /// Extra figures.
    #[serde(default)]
    pub figures: FiguresSpec,
    /// The paper's claims checked in the summary.
    #[serde(default)]
    pub claims: Vec<Claim>,
}

pub use super::methods::MethodSpec;

/// A method's place in a learning-rate sweep.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepPoint {
    /// Family (one line of the sweep figure), e.g. "PGPE".
    pub group: String,
    /// Rate relative to the paper's (the x axis, log scale).
    pub factor: f64,
}

/// Optional figures.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FiguresSpec {
    /// Success-rate bars with 95 % Wilson intervals (Table 1).
    #[serde(default)]
    pub success: bool,
    /// One panel per parameter with the runs' final values (Fig. 5).
    #[serde(default)]
    pub parameters: bool,
    /// Final return against learning rate, per sweep group.
    #[serde(default)]
    pub sweep: bool,
    /// Episodes of policies sampled from one run's final distribution (Fig. 6).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trajectories: Option<TrajectoriesSpec>,
}

/// Fig. 6: `policies` policies drawn from the final distribution of `method`'s run `run`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrajectoriesSpec {
    /// Method label (EPHE or PGPE: a method with a distribution).
    pub method: String,
    /// Which run.
    #[serde(default)]
    pub run: usize,
    /// How many policies (one noisy episode each).
    pub policies: usize,
}

/// A claim of the paper, checked against our curves (the iteration's mean return).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Claim {
    /// `method`'s mean curve is above each of `others` at every iteration in \[from, to\].
    Ahead {
        /// The claim in words.
        text: String,
        /// The method said to be ahead.
        method: String,
        /// The methods it beats.
        others: Vec<String>,
        /// First iteration (1-based).
        from: u64,
        /// Last iteration (default: the last).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        to: Option<u64>,
    },
    /// `method`'s mean curve is below each of `others` at every iteration in \[from, to\].
    Behind {
        /// The claim in words.
        text: String,
        /// The method said to be behind.
        method: String,
        /// The methods it is behind.
        others: Vec<String>,
        /// First iteration (1-based).
        from: u64,
        /// Last iteration (default: the last).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        to: Option<u64>,
    },
    /// The paper's value of `method`'s mean return at `iteration`: agreement when it lies
    /// within our mean +- 2 standard errors.
    Value {
        /// The claim in words.
        text: String,
        /// The method.
        method: String,
        /// The iteration (1-based).
        iteration: u64,
        /// The paper's value.
        paper: f64,
    },
    /// The paper's success rate of `method`: agreement when it lies in our 95 % Wilson
    /// interval.
    Success {
        /// The claim in words.
        text: String,
        /// The method.
        method: String,
        /// The paper's rate in \[0, 1\].
        paper: f64,
    },
    /// `method` has the highest success rate (ties count as agreement).
    MostSuccessful {
        /// The claim in words.
        text: String,
        /// The method.
        method: String,
    },
    /// `method`'s mean evaluation return (of its deployed mean policy, over the runs, which
    /// share their seeds with every other method's) is at least each of `others`' at each
    /// of `iterations`, less `tolerance` times its magnitude (0.005: within 0.5 %).
    EvalAtLeast {
        /// The claim in words.
        text: String,
        /// The method.
        method: String,
        /// The methods it is compared with.
        others: Vec<String>,
        /// The iterations (1-based).
        iterations: Vec<u64>,
        /// The relative shortfall allowed (default 0).
        #[serde(default)]
        tolerance: f64,
    },
    /// At least `runs` of `method`'s runs succeed (the final policies).
    SuccessesAtLeast {
        /// The claim in words.
        text: String,
        /// The method.
        method: String,
        /// The number of successful runs required.
        runs: usize,
    },
}

impl Claim {
    /// Checks what would make a claim unable to fail, or unable to pass.
    fn check(&self) -> Result<()> {
        match self {
            Claim::EvalAtLeast {
                text,
                others,
                iterations,
                tolerance,
                ..
            } => {
                if others.is_empty() || iterations.is_empty() {
                    bail!(
                        "claim {text:?}: eval_at_least needs at least one of `others` and one of `iterations`"
                    );
                }
                if !(tolerance.is_finite() && (0.0..1.0).contains(tolerance)) {
                    bail!(
                        "claim {text:?}: tolerance = {tolerance} must lie in [0, 1) (0.005 is 0.5 %)"
                    );
                }
            }
            // More than the experiment's runs (a shrunk run, --runs 3) is not checked.
            Claim::SuccessesAtLeast { text, runs: 0, .. } => {
                bail!("claim {text:?}: runs = 0 always holds; ask for at least 1 successful run");
            }
            Claim::Ahead { text, others, .. } | Claim::Behind { text, others, .. }
                if others.is_empty() =>
            {
                bail!("claim {text:?}: `others` names no method");
            }
            _ => {}
        }
        Ok(())
    }

    /// The method labels the claim names.
    fn labels(&self) -> Vec<&str> {
        match self {
            Claim::Ahead { method, others, .. }
            | Claim::Behind { method, others, .. }
            | Claim::EvalAtLeast { method, others, .. } => std::iter::once(method.as_str())
                .chain(others.iter().map(String::as_str))
                .collect(),
            Claim::Value { method, .. }
            | Claim::Success { method, .. }
            | Claim::MostSuccessful { method, .. }
            | Claim::SuccessesAtLeast { method, .. } => vec![method.as_str()],
        }
    }
}

/// Reads and validates an experiment file; every error names the file.
///
/// # Errors
/// A file that cannot be read or is larger than
/// [`MAX_INPUT_BYTES`](crate::io::MAX_INPUT_BYTES); those of [`parse`].
pub fn load(path: &Path) -> Result<ExperimentSpec> {
    let text = crate::io::read_file_bounded(path, crate::io::MAX_INPUT_BYTES)
        .with_context(|| format!("reading experiment file {}", path.display()))?;
    parse(&text).with_context(|| format!("in experiment file {}", path.display()))
}

/// Parses and validates an experiment from TOML text.
///
/// # Errors
/// TOML that does not parse or does not fit the schema (an unknown or missing key, a value
/// of the wrong type); a method whose config cannot be completed with its defaults
/// ([`MethodSpec::fill_defaults`]); those of [`ExperimentSpec::validate`].
pub fn parse(text: &str) -> Result<ExperimentSpec> {
    let mut spec: ExperimentSpec = toml::from_str(text)?;
    let (task, seed) = (spec.task.clone(), spec.seed);
    for m in &mut spec.methods {
        m.fill_defaults(&task, seed)
            .with_context(|| format!("in method {:?}", m.label))?;
    }
    spec.validate()?;
    Ok(spec)
}

impl ExperimentSpec {
    /// Checks everything a run would need, once, so that a bad file fails before any work.
    ///
    /// # Errors
    /// A `name` that is empty or holds characters other than letters, digits, `_` and `-`;
    /// `runs` outside 1..=[`MAX_RUNS`] or `iterations` outside 1..=[`MAX_ITERATIONS`]; no
    /// method, a label used twice, or a method that [`MethodSpec::check`] or
    /// [`ExperimentSpec::method_config`] (for run 0) refuses; a claim that names an unknown
    /// label or that cannot fail or cannot pass (no `others`, an `eval_at_least` without
    /// iterations or with a tolerance outside [0, 1), `successes_at_least` with `runs = 0`);
    /// a trajectories figure of an unknown method, of a method other than EPHE or PGPE, of a
    /// run beyond `runs` or of no policy; a sweep figure without a method in a sweep.
    pub fn validate(&self) -> Result<()> {
        if self.name.is_empty()
            || !self
                .name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
        {
            bail!(
                "name = {:?}: use letters, digits, '_' and '-' only (it names the output directory)",
                self.name
            );
        }
        if !(1..=MAX_RUNS).contains(&self.runs) {
            bail!("runs = {}: give 1..={MAX_RUNS} runs per method", self.runs);
        }
        if !(1..=MAX_ITERATIONS).contains(&self.iterations) {
            bail!(
                "iterations = {}: give 1..={MAX_ITERATIONS} iterations",
                self.iterations
            );
        }
        if self.methods.is_empty() {
            bail!("no [[methods]]: add at least one method");
        }
        for (i, m) in self.methods.iter().enumerate() {
            if self.methods[..i].iter().any(|o| o.label == m.label) {
                bail!(
                    "methods: label {:?} is used twice; labels must be unique",
                    m.label
                );
            }
            m.check()
                .and_then(|()| self.method_config(i, 0).map(drop))
                .with_context(|| format!("in method {:?}", m.label))?;
        }
        let known = |label: &str| self.methods.iter().any(|m| m.label == label);
        let unknown_label = |key: &str, label: &str| {
            let labels: Vec<&str> = self.methods.iter().map(|m| m.label.as_str()).collect();
            anyhow::anyhow!("{key}: no method is labelled {label:?}; the labels are {labels:?}")
        };
        for claim in &self.claims {
            for label in claim.labels() {
                if !known(label) {
                    return Err(unknown_label("claims", label));
                }
            }
            claim.check()?;
        }
        if let Some(t) = &self.figures.trajectories {
            let Some(m) = self.methods.iter().find(|m| m.label == t.method) else {
                return Err(unknown_label("figures.trajectories.method", &t.method));
            };
            if !matches!(m.method_name(), "ephe" | "pgpe") {
                bail!(
                    "figures.trajectories.method = {:?} is a {} method; the figure samples policies from a diagonal Gaussian, so name an EPHE or PGPE method",
                    t.method,
                    m.method_name()
                );
            }
            if t.run >= self.runs {
                bail!(
                    "figures.trajectories.run = {} but runs = {}; runs are numbered from 0",
                    t.run,
                    self.runs
                );
            }
            if t.policies == 0 {
                bail!("figures.trajectories.policies = 0: draw at least one policy");
            }
        }
        if self.figures.sweep && self.methods.iter().all(|m| m.sweep.is_none()) {
            bail!("figures.sweep = true but no method has a `sweep = {{ group, factor }}` entry");
        }
        Ok(())
    }

    /// The config of method `m` for run `r` (see [`MethodSpec::config`]).
    ///
    /// # Errors
    /// Those of [`MethodSpec::config`].
    pub fn method_config(&self, m: usize, r: usize) -> Result<MethodConfig> {
        self.methods[m].config(&self.task, self.seed, r)
    }

    /// Labels of the methods, in order.
    pub fn labels(&self) -> Vec<String> {
        self.methods.iter().map(|m| m.label.clone()).collect()
    }
}
