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
//! Per-parameter settings are a number, an array (one value per parameter), or, for tasks
//! with a parameter box (the robot), `{ box_fraction = f }` (f (hi - lo)) or
//! `{ box_squared = a }` (a (hi - lo)^2). `initial_mean = "uniform"` draws each run's start
//! from U(lo, hi).

use anyhow::{Context, Result, bail};
use ephe::seed::{self, Stream};
use ephe::{CmaesConfig, EpheConfig, FdConfig, MethodConfig, PerParam, PgpeConfig, Weights};
use ephe_envs::Task;
use rand::RngExt;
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

/// The optimizer family of a method entry.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MethodName {
    /// EPHE.
    Ephe,
    /// EPHE with a full covariance matrix (`ephe_full`).
    #[serde(rename = "ephe_full")]
    EpheFull,
    /// PGPE.
    Pgpe,
    /// Finite differences.
    Fd,
    /// CMA-ES, for comparison.
    Cmaes,
}

/// A per-parameter setting as written in an experiment file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Setting {
    /// One value for every parameter.
    Scalar(f64),
    /// One value per parameter.
    Vector(Vec<f64>),
    /// Relative to the task's parameter box.
    Box(BoxSetting),
}

/// A setting relative to the task's parameter box (lo, hi).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "snake_case")]
pub enum BoxSetting {
    /// f (hi - lo).
    BoxFraction(f64),
    /// a (hi - lo)^2.
    BoxSquared(f64),
}

/// The initial mean as written: a number, an array or `"uniform"` (drawn in the box).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum MeanSetting {
    /// The same value for every parameter.
    Scalar(f64),
    /// One value per parameter.
    Vector(Vec<f64>),
    /// `"uniform"`: each run draws it from U(lo, hi) of the task's box.
    Named(String),
}

/// One method entry (`[[methods]]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MethodSpec {
    /// Name in plots, CSV files and claims; unique within the experiment.
    pub label: String,
    /// ephe, ephe_full, pgpe, fd or cmaes.
    pub method: MethodName,
    /// N (default 20).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub population: Option<usize>,
    /// K, EPHE only (default 10).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub elite: Option<usize>,
    /// eta_0 (theta_0 for FD).
    pub initial_mean: MeanSetting,
    /// sigma_0, EPHE and PGPE.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub initial_std: Option<Setting>,
    /// raw, shifted or rank, EPHE only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub weights: Option<Weights>,
    /// sigma floor, EPHE and PGPE.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub std_floor: Option<f64>,
    /// alpha_eta, PGPE only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub learning_rate_mean: Option<Setting>,
    /// alpha_sigma, PGPE only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub learning_rate_std: Option<Setting>,
    /// Symmetric sampling, PGPE only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub symmetric: Option<bool>,
    /// Perturbation bounds, FD only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub perturbation: Option<Setting>,
    /// alpha, FD only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub learning_rate: Option<Setting>,
    /// Place in a learning-rate sweep: the family it belongs to and the rate's factor
    /// relative to the paper's rate (the x axis of the sweep figure).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sweep: Option<SweepPoint>,
    /// The paper's success rate for this method (drawn beside ours).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub paper_success: Option<f64>,
}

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
}

impl Claim {
    /// The method labels the claim names.
    fn labels(&self) -> Vec<&str> {
        match self {
            Claim::Ahead { method, others, .. } | Claim::Behind { method, others, .. } => {
                std::iter::once(method.as_str())
                    .chain(others.iter().map(String::as_str))
                    .collect()
            }
            Claim::Value { method, .. }
            | Claim::Success { method, .. }
            | Claim::MostSuccessful { method, .. } => vec![method.as_str()],
        }
    }
}

/// Reads and validates an experiment file; every error names the file.
pub fn load(path: &Path) -> Result<ExperimentSpec> {
    let text = crate::io::read_file_bounded(path, crate::io::MAX_INPUT_BYTES)
        .with_context(|| format!("reading experiment file {}", path.display()))?;
    parse(&text).with_context(|| format!("in experiment file {}", path.display()))
}

/// Parses and validates an experiment from TOML text.
pub fn parse(text: &str) -> Result<ExperimentSpec> {
    let mut spec: ExperimentSpec = toml::from_str(text)?;
    for m in &mut spec.methods {
        m.fill_defaults();
    }
    spec.validate()?;
    Ok(spec)
}

impl ExperimentSpec {
    /// Checks everything a run would need, once, so that a bad file fails before any work.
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
            m.check_keys()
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
        }
        if let Some(t) = &self.figures.trajectories {
            let Some(m) = self.methods.iter().find(|m| m.label == t.method) else {
                return Err(unknown_label("figures.trajectories.method", &t.method));
            };
            if !matches!(m.method, MethodName::Ephe | MethodName::Pgpe) {
                bail!(
                    "figures.trajectories.method = {:?} is a {} method; the figure samples policies from a diagonal Gaussian, so name an EPHE or PGPE method",
                    t.method,
                    method_str(m.method)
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

    /// The config of method `m` for run `r`: settings resolved against the task, the run's
    /// seed `derive(seed, [Run, r])` and, for `initial_mean = "uniform"`, a start drawn from
    /// the stream `[Init, r]`. Every method's run r shares these seeds and this start
    /// (common random numbers, so that methods are compared on equal terms).
    pub fn method_config(&self, m: usize, r: usize) -> Result<MethodConfig> {
        let spec = &self.methods[m];
        let dim = self.task.dim();
        let mean = self.initial_mean(&spec.initial_mean, r)?;
        let resolve = |key: &'static str, s: &Option<Setting>| -> Result<PerParam> {
            let Some(s) = s else {
                bail!(
                    "`{key}` is required for method {:?}",
                    method_str(spec.method)
                );
            };
            self.resolve(key, s)
        };
        let run_seed = seed::derive(self.seed, &[Stream::Run as u64, r as u64]);
        let config = match spec.method {
            MethodName::Ephe | MethodName::EpheFull => {
                let mut c = EpheConfig::new(mean, resolve("initial_std", &spec.initial_std)?);
                c.population = spec.population.unwrap_or(c.population);
                c.elite = spec.elite.unwrap_or(c.elite);
                c.weights = spec.weights.unwrap_or(c.weights);
                c.std_floor = spec.std_floor.unwrap_or(c.std_floor);
                if spec.method == MethodName::Ephe {
                    MethodConfig::Ephe(c)
                } else {
                    MethodConfig::EpheFull(c)
                }
            }
            MethodName::Pgpe => {
                let mut c = PgpeConfig::new(mean, resolve("initial_std", &spec.initial_std)?)
                    .learning_rate_mean(resolve("learning_rate_mean", &spec.learning_rate_mean)?)
                    .learning_rate_std(resolve("learning_rate_std", &spec.learning_rate_std)?);
                c.population = spec.population.unwrap_or(c.population);
                c.symmetric = spec.symmetric.unwrap_or(c.symmetric);
                c.std_floor = spec.std_floor.unwrap_or(c.std_floor);
                MethodConfig::Pgpe(c)
            }
            MethodName::Fd => {
                let mut c = FdConfig::new(
                    mean,
                    resolve("perturbation", &spec.perturbation)?,
                    resolve("learning_rate", &spec.learning_rate)?,
                );
                c.population = spec.population.unwrap_or(c.population);
                MethodConfig::Fd(c)
            }
            MethodName::Cmaes => {
                let mut c = CmaesConfig::new(mean, resolve("initial_std", &spec.initial_std)?);
                c.population = spec.population;
                MethodConfig::Cmaes(c)
            }
        }
        .with_seed(run_seed);
        // Build once to run every check of the library (K <= N, sigma > 0, lengths...).
        config.clone().build()?;
        debug_assert_eq!(config_dim(&config), dim);
        Ok(config)
    }

    fn initial_mean(&self, setting: &MeanSetting, r: usize) -> Result<Vec<f64>> {
        let dim = self.task.dim();
        match setting {
            MeanSetting::Scalar(v) => {
                check_finite("initial_mean", &[*v])?;
                Ok(vec![*v; dim])
            }
            MeanSetting::Vector(v) => {
                if v.len() != dim {
                    bail!(
                        "initial_mean has {} values but task {} takes {} parameters ({})",
                        v.len(),
                        self.task.name(),
                        dim,
                        self.task.param_order()
                    );
                }
                check_finite("initial_mean", v)?;
                Ok(v.clone())
            }
            MeanSetting::Named(n) if n == "uniform" => {
                let (lo, hi) = self.parameter_box("initial_mean = \"uniform\"")?;
                let mut rng = seed::rng(self.seed, &[Stream::Init as u64, r as u64]);
                Ok(lo
                    .iter()
                    .zip(&hi)
                    .map(|(&l, &h)| rng.random_range(l..h))
                    .collect())
            }
            MeanSetting::Named(n) => bail!(
                "initial_mean = {n:?}: write a number, an array of {dim} numbers, or \"uniform\""
            ),
        }
    }

    fn parameter_box(&self, what: &str) -> Result<(Vec<f64>, Vec<f64>)> {
        self.task.parameter_box().with_context(|| {
            format!(
                "{what} needs a parameter box, and task {} has none; give explicit values",
                self.task.name()
            )
        })
    }

    fn resolve(&self, key: &'static str, s: &Setting) -> Result<PerParam> {
        let dim = self.task.dim();
        Ok(match s {
            Setting::Scalar(v) => PerParam::Scalar(*v),
            Setting::Vector(v) => {
                if v.len() != dim {
                    bail!(
                        "{key} has {} values but task {} takes {} parameters ({})",
                        v.len(),
                        self.task.name(),
                        dim,
                        self.task.param_order()
                    );
                }
                PerParam::Vector(v.clone())
            }
            Setting::Box(b) => {
                let (lo, hi) = self.parameter_box(key)?;
                let width = lo.iter().zip(&hi).map(|(l, h)| h - l);
                PerParam::Vector(match b {
                    BoxSetting::BoxFraction(f) => width.map(|w| f * w).collect(),
                    BoxSetting::BoxSquared(a) => width.map(|w| a * w * w).collect(),
                })
            }
        })
    }

    /// Labels of the methods, in order.
    pub fn labels(&self) -> Vec<String> {
        self.methods.iter().map(|m| m.label.clone()).collect()
    }
}

impl MethodSpec {
    /// Writes out the library's defaults for every key the method has and the file left
    /// out, so that `config.toml` is the complete configuration.
    fn fill_defaults(&mut self) {
        match self.method {
            MethodName::Ephe | MethodName::EpheFull => {
                let d = EpheConfig::new(Vec::new(), 1.0);
                self.population.get_or_insert(d.population);
                self.elite.get_or_insert(d.elite);
                self.weights.get_or_insert(d.weights);
                self.std_floor.get_or_insert(d.std_floor);
            }
            MethodName::Pgpe => {
                let d = PgpeConfig::new(Vec::new(), 1.0)
                    .learning_rate_mean(1.0)
                    .learning_rate_std(1.0);
                self.population.get_or_insert(d.population);
                self.symmetric.get_or_insert(d.symmetric);
                self.std_floor.get_or_insert(d.std_floor);
            }
            MethodName::Fd => {
                let d = FdConfig::new(Vec::new(), 1.0, 1.0);
                self.population.get_or_insert(d.population);
            }
            // CMA-ES's default population depends on the dimension: left to the library
            // (4 + floor(3 ln n)) when not given.
            MethodName::Cmaes => {}
        }
    }

    /// Rejects keys that the method does not have (a PGPE learning rate on EPHE, ...).
    fn check_keys(&self) -> Result<()> {
        let given: [(&str, bool); 8] = [
            ("elite", self.elite.is_some()),
            ("initial_std", self.initial_std.is_some()),
            ("weights", self.weights.is_some()),
            ("std_floor", self.std_floor.is_some()),
            ("learning_rate_mean", self.learning_rate_mean.is_some()),
            ("learning_rate_std", self.learning_rate_std.is_some()),
            ("symmetric", self.symmetric.is_some()),
            ("perturbation", self.perturbation.is_some()),
        ];
        let allowed: &[&str] = match self.method {
            MethodName::Ephe | MethodName::EpheFull => {
                &["elite", "initial_std", "weights", "std_floor"]
            }
            MethodName::Pgpe => &[
                "initial_std",
                "std_floor",
                "learning_rate_mean",
                "learning_rate_std",
                "symmetric",
            ],
            MethodName::Fd => &["perturbation"],
            MethodName::Cmaes => &["initial_std"],
        };
        let fd_rate = self.learning_rate.is_some() && self.method != MethodName::Fd;
        for (key, present) in given.into_iter().chain([("learning_rate", fd_rate)]) {
            if present && !allowed.contains(&key) {
                bail!(
                    "`{key}` does not apply to method {:?}; its keys are population, initial_mean, {}",
                    method_str(self.method),
                    match self.method {
                        MethodName::Ephe | MethodName::EpheFull =>
                            "elite, initial_std, weights, std_floor",
                        MethodName::Pgpe =>
                            "initial_std, learning_rate_mean, learning_rate_std, symmetric, std_floor",
                        MethodName::Fd => "perturbation, learning_rate",
                        MethodName::Cmaes => "initial_std",
                    }
                );
            }
        }
        if let Some(p) = self.paper_success
            && !(0.0..=1.0).contains(&p)
        {
            bail!("paper_success = {p}: a rate lies in [0, 1]");
        }
        if let Some(s) = &self.sweep
            && !(s.factor.is_finite() && s.factor > 0.0)
        {
            bail!("sweep.factor = {}: it must be a positive number", s.factor);
        }
        Ok(())
    }
}

fn method_str(m: MethodName) -> &'static str {
    match m {
        MethodName::Ephe => "ephe",
        MethodName::EpheFull => "ephe_full",
        MethodName::Pgpe => "pgpe",
        MethodName::Fd => "fd",
        MethodName::Cmaes => "cmaes",
    }
}

fn config_dim(c: &MethodConfig) -> usize {
    match c {
        MethodConfig::Ephe(c) | MethodConfig::EpheFull(c) => c.initial_mean.len(),
        MethodConfig::Pgpe(c) => c.initial_mean.len(),
        MethodConfig::Fd(c) => c.initial_mean.len(),
        MethodConfig::Cmaes(c) => c.initial_mean.len(),
    }
}

fn check_finite(key: &str, v: &[f64]) -> Result<()> {
    if let Some((i, x)) = v.iter().enumerate().find(|(_, x)| !x.is_finite()) {
        bail!("{key}[{i}] = {x}: values must be finite numbers");
    }
    Ok(())
}
