//! Restarts for any method (`method = "restarts"`): IPOP (Auger and Hansen 2005, a larger
//! population at each restart) or a plain restart with the same population.
//!
//! A run of the base method goes on until a trigger fires (its std has shrunk below
//! `min_std_ratio` of where it started, its generations' mean return has not improved for
//! `patience` generations, or the last `tol_fun_generations` best returns and the current
//! generation's returns all lie within `tol_fun`); the next run starts with the
//! population multiplied by `population_factor` (2 is IPOP, 1 a plain restart), the initial
//! std of the base config (sigma reset) and a fresh sampling seed, from the mean the best
//! run so far ended at (`from = "best"`, the default) or from the base config's start
//! (`from = "initial"`, IPOP's restart from the initial region).
//!
//! **BIPOP** (`bipop = true`; Hansen 2009, "Benchmarking a BI-population CMA-ES on the
//! BBOB-2009 function testbed"): restarts alternate between a large regime (the IPOP
//! sequence: the k-th large run has population `population_factor`^k N, the initial std)
//! and a small regime, chosen whenever the episodes spent in small runs are fewer than
//! those spent in large ones (the first run counts for neither). A small run draws two
//! independent uniforms, U1 from the stream `[Restart, k, 1]` of the base seed and U2 from
//! `[Restart, k, 2]`, and has population N max(1, round((lambda_l / (2 N))^(U1^2))),
//! lambda_l the last large population (or `population_factor` N before any), and initial
//! std 10^(-2 U2) times the base's (Hansen 2009; pycma's `fmin` draws them with two calls
//! of `np.random.uniform()`). Rounding the population to a multiple of N keeps the batch
//! size [our adaptation]. A small run ends, as in pycma (`maxiter = 0.5 sum(large_i) /
//! popsize`), once it has spent half the episodes of the large regime so far. Every run's
//! `min_std_ratio` is measured against its own initial std, so a small run that starts at
//! a hundredth of the base's std is not restarted at once.
//!
//! **What is deployed.** Runs are compared by their best generation: the mean training
//! return of the candidates of a generation, the only figure every episode counts in
//! (evaluation episodes are never used). [`mean`](Optimizer::mean) is the current run's
//! mean while that run is the best so far (so until the first restart it is exactly the
//! base method's), and the final mean of the best earlier run otherwise. A report's
//! `mean` is that deployed mean, its `std` the current run's. [our choices]
//!
//! **Returns, batch by batch.** Each batch is checked when it is told, so an error always
//! names a return of the batch just told. For EPHE with the paper's raw weights this means
//! every return must be > 0 (the base method alone needs it of the elite only, which is
//! known only once the generation is whole) [a deviation, for errors that can be fixed].
//!
//! **Constant batch size.** The optimizer hands out candidates in batches of the base
//! population N whatever the current run's population (a multiple of N): a run of
//! population f N takes f asks and tells per generation of its own, and updates when the
//! last batch is told. So every iteration costs the same number of episodes for every
//! method, and curves and budgets stay comparable.
//!
//! ```
//! use ephe::restart::RestartsConfig;
//! use ephe::{CmaesConfig, MethodConfig, Optimizer};
//! let base = MethodConfig::Cmaes(CmaesConfig::new(vec![3.0; 4], 2.0).minimize(true));
//! let mut opt = RestartsConfig::ipop(base).build()?;
//! let rastrigin = |x: &[f64]| -> f64 {
//!     x.iter().map(|v| v * v - 10.0 * (std::f64::consts::TAU * v).cos() + 10.0).sum()
//! };
//! for _ in 0..400 {
//!     let costs: Vec<f64> = opt.ask().iter().map(rastrigin).collect();
//!     opt.tell(&costs)?;
//! }
//! assert!(opt.population() == 8 && opt.restarts() >= 1);
//! # Ok::<(), ephe::Error>(())
//! ```

use crate::error::{Error, Result};
use crate::method::{AnyOptimizer, MethodConfig};
use crate::optimizer::{Details, Optimizer, Report, ReturnStats, check_tell, oriented};
use crate::param::Candidates;
use crate::seed;
use serde::{Deserialize, Serialize};

/// Where a restarted run starts.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum RestartFrom {
    /// The final mean of the best run so far.
    #[default]
    Best,
    /// The base config's initial mean.
    Initial,
}

/// The settings of a restarting optimizer; [`build`](RestartsConfig::build) checks them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct RestartsConfig {
    /// The method that is restarted (any but `restarts`), with its first run's settings.
    pub base: Box<MethodConfig>,
    /// The population of each run relative to the previous one (>= 1; 2 is IPOP).
    #[serde(default = "default_factor")]
    pub population_factor: usize,
    /// At most this many restarts (default 9); then the last run goes on.
    #[serde(default = "default_max_restarts")]
    pub max_restarts: u32,
    /// Restart when the largest std has shrunk below this fraction of the largest initial
    /// std of the run (default 1e-2; for CMA-ES the std is sigma sqrt(C_ii)). 0 turns the
    /// trigger off; it must be 0 for finite differences, whose perturbation never shrinks.
    #[serde(default = "default_min_std_ratio")]
    pub min_std_ratio: f64,
    /// Restart when a run's best generation mean return has not improved for this many of
    /// its generations (off by default).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub patience: Option<u64>,
    /// Restart when the best returns of the last `tol_fun_generations` generations and the
    /// current generation's returns span less than this (pycma's TolFun; off by default).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tol_fun: Option<f64>,
    /// The window of `tol_fun` in generations (default 10, pycma's 10 + 30 n / lambda
    /// rounded down to a fixed number).
    #[serde(default = "default_tol_fun_generations")]
    pub tol_fun_generations: usize,
    /// Where restarted runs start (default: the best run's final mean).
    #[serde(default)]
    pub from: RestartFrom,
    /// BIPOP: alternate large (IPOP) and small runs (see the module doc); default false.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub bipop: bool,
}

fn default_factor() -> usize {
    2
}
fn default_max_restarts() -> u32 {
    9
}
fn default_min_std_ratio() -> f64 {
    1e-2
}
fn default_tol_fun_generations() -> usize {
    10
}

impl RestartsConfig {
    /// IPOP around `base`: population doubled at each restart, the default triggers.
    pub fn ipop(base: MethodConfig) -> Self {
        RestartsConfig {
            base: Box::new(base),
            population_factor: default_factor(),
            max_restarts: default_max_restarts(),
            min_std_ratio: default_min_std_ratio(),
            patience: None,
            tol_fun: None,
            tol_fun_generations: default_tol_fun_generations(),
            from: RestartFrom::Best,
            bipop: false,
        }
    }

    /// BIPOP around `base`: large (IPOP) and small runs alternate by their budgets.
    pub fn bipop(base: MethodConfig) -> Self {
        RestartsConfig {
            bipop: true,
            ..RestartsConfig::ipop(base)
        }
    }

    /// Plain restarts around `base`: the same population every run.
    pub fn plain(base: MethodConfig) -> Self {
        RestartsConfig {
            population_factor: 1,
            ..RestartsConfig::ipop(base)
        }
    }

    /// Checks every setting and builds the optimizer.
    ///
    /// # Errors
    /// [`Error::InvalidSetting`] for a restart setting out of range (naming it: a base that
    /// is itself `restarts`, a `population_factor` of 0, a `min_std_ratio` outside [0, 1) or
    /// given for a method without stds, a `tol_fun` that is not finite and > 0, ...) and
    /// every build error of the base method.
    pub fn build(self) -> Result<Restarts> {
        self.check()?;
        // Finite differences and ARS keep a fixed spread: a std ratio could never fire.
        // Checked when a run is built, not when one is loaded (older states still load).
        if self.base.spread_is_fixed() && self.min_std_ratio > 0.0 {
            return Err(Error::InvalidSetting(format!(
                "restarts: {} keeps a fixed spread (finite differences' perturbation, ARS's noise), so min_std_ratio can never fire; set min_std_ratio = 0 (patience and tol_fun work)",
                self.base.name()
            )));
        }
        let current = self.base.clone().build()?;
        let batch = current.population();
        let initial_scale = scale_of(&current).unwrap_or(0.0);
        Ok(Restarts {
            config: self,
            current: Box::new(current),
            restarts: 0,
            generation: 0,
            told: Vec::new(),
            pending: None,
            batch,
            initial_scale,
            run: RunRecord::fresh(),
            best: None,
            regimes: Regimes::default(),
        })
    }

    fn check(&self) -> Result<()> {
        let bad = |what: String| Err(Error::InvalidSetting(what));
        if matches!(*self.base, MethodConfig::Restarts(_)) {
            return bad("restarts: the base method cannot itself be `restarts`".into());
        }
        if self.population_factor == 0 {
            return bad(
                "restarts: population_factor = 0; use 1 (plain restarts) or 2 (IPOP)".into(),
            );
        }
        if !(self.min_std_ratio.is_finite() && (0.0..1.0).contains(&self.min_std_ratio)) {
            return bad(format!(
                "restarts: min_std_ratio = {} must lie in [0, 1) (0 turns it off)",
                self.min_std_ratio
            ));
        }
        if let Some(t) = self.tol_fun
            && !(t.is_finite() && t > 0.0)
        {
            return bad(format!("restarts: tol_fun = {t} must be finite and > 0"));
        }
        if self.patience == Some(0) {
            return bad(
                "restarts: patience = 0; give at least 1 generation or leave it out".into(),
            );
        }
        if self.tol_fun_generations == 0 {
            return bad("restarts: tol_fun_generations must be at least 1".into());
        }
        Ok(())
    }
}

/// What is kept of the run in progress.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct RunRecord {
    /// Its best generation mean return (None before its first generation).
    best_score: Option<f64>,
    /// Its generations since `best_score` last improved.
    stale: u64,
    /// The best return of each of its recent generations (at most `tol_fun_generations`).
    recent_best: Vec<f64>,
    /// Its episodes so far (for BIPOP's cap on a small run; 0 in older states).
    #[serde(default)]
    episodes: u64,
    /// Its largest initial std (or step scale), which `min_std_ratio` is measured against;
    /// None in older states, which measured every run against the base's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    initial_scale: Option<f64>,
}

impl RunRecord {
    fn fresh() -> Self {
        RunRecord {
            best_score: None,
            stale: 0,
            recent_best: Vec::new(),
            episodes: 0,
            initial_scale: None,
        }
    }

    /// The record of a run that starts with `scale` as its largest std.
    fn starting_at(scale: Option<f64>) -> Self {
        RunRecord {
            initial_scale: scale,
            ..RunRecord::fresh()
        }
    }
}

/// BIPOP's bookkeeping (all zero without BIPOP, and in states written before it).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Regimes {
    /// Large runs started so far.
    pub large_runs: u32,
    /// Episodes spent in large runs.
    pub large_budget: u64,
    /// Episodes spent in small runs.
    pub small_budget: u64,
    /// True while the run in progress is a small one.
    pub in_small_run: bool,
}

/// BIPOP's uniforms for restart `k` of a base config with sampling seed `seed`: U1 (the
/// population's exponent), the first draw of the stream `[Restart, k, 1]`, and U2 (the
/// step size's), the first draw of `[Restart, k, 2]`; independent streams.
pub fn small_regime_draws(seed: u64, k: u32) -> (f64, f64) {
    use rand::RngExt;
    let draw = |which: u64| {
        seed::rng(seed, &[seed::Stream::Restart as u64, k as u64, which]).random::<f64>()
    };
    (draw(1), draw(2))
}

/// A finished run that was the best so far.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct FinishedRun {
    /// Its best generation mean return.
    score: f64,
    /// The mean it ended at.
    mean: Vec<f64>,
}

/// A restarting optimizer; build it from a [`RestartsConfig`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Restarts {
    config: RestartsConfig,
    /// The run in progress.
    current: Box<AnyOptimizer>,
    /// Restarts so far.
    restarts: u32,
    /// Batches told (the generation counter seen from outside).
    generation: u64,
    /// The returns of the current run's generation told so far, batch by batch.
    told: Vec<f64>,
    /// The batch handed out and not yet told.
    pending: Option<Candidates>,
    /// N, the base population: the size of every batch.
    batch: usize,
    /// The largest initial std (or step scale) of the base config.
    initial_scale: f64,
    run: RunRecord,
    /// The best finished run, if any.
    best: Option<FinishedRun>,
    /// BIPOP's regimes.
    #[serde(default)]
    regimes: Regimes,
}

/// The largest std of an optimizer, or its largest step scale when it has no std.
fn scale_of(o: &AnyOptimizer) -> Option<f64> {
    let max = |v: &[f64]| v.iter().fold(0.0f64, |m, &s| m.max(s));
    match o.std() {
        Some(s) => Some(max(s)),
        None => o.step_scales().map(|s| max(&s)),
    }
}

impl Restarts {
    /// The configuration it was built from.
    pub fn config(&self) -> &RestartsConfig {
        &self.config
    }

    /// Restarts so far.
    pub fn restarts(&self) -> u32 {
        self.restarts
    }

    /// The run in progress.
    pub fn current(&self) -> &AnyOptimizer {
        &self.current
    }

    /// BIPOP's bookkeeping.
    pub fn regimes(&self) -> Regimes {
        self.regimes
    }

    /// The population of the run in progress (a multiple of the batch size).
    pub fn run_population(&self) -> usize {
        self.current.population()
    }

    /// True while a finished run beats the current one (then it is the deployed mean).
    fn earlier_run_is_best(&self) -> bool {
        match (&self.best, self.run.best_score) {
            (Some(_), None) => true,
            (Some(b), Some(s)) => b.score > s,
            (None, _) => false,
        }
    }

    /// Checks a deserialised state (a checkpoint) for consistency.
    ///
    /// # Errors
    /// [`Error::InvalidState`] when the run in progress, the told returns, the restart
    /// count or the best run's record do not fit the config; the base method's own
    /// validation errors.
    pub fn validate(&self) -> Result<()> {
        let bad = |what: &str| Err(Error::InvalidState(format!("restarts state: {what}")));
        self.config.check()?;
        self.current.validate()?;
        if self.current.name() != self.config.base.name() {
            return bad("the run in progress is not of the base method");
        }
        let base = self.config.base.clone().build()?;
        let population = self.current.population();
        if self.batch != base.population()
            || !population.is_multiple_of(self.batch)
            || self.current.dim() != base.dim()
        {
            return bad("the batch size or the run's population does not fit the base config");
        }
        if !self.told.len().is_multiple_of(self.batch)
            || self.told.len() >= population
            || self.told.iter().any(|r| !r.is_finite())
        {
            return bad("the returns told so far do not form whole batches of finite returns");
        }
        if self.restarts > self.config.max_restarts {
            return bad("more restarts than max_restarts");
        }
        let r = &self.regimes;
        if !self.config.bipop && *r != Regimes::default() {
            return bad("BIPOP bookkeeping without bipop");
        }
        if r.large_runs > self.restarts || r.in_small_run && self.restarts == 0 {
            return bad("BIPOP bookkeeping that does not fit the restart count");
        }
        if self.generation == u64::MAX {
            return bad("the generation counter is at its maximum");
        }
        // Derived from the base config; stored only so a checkpoint reads in one step.
        if self.initial_scale.to_bits() != scale_of(&base).unwrap_or(0.0).to_bits() {
            return bad("initial_scale is not the base config's largest initial std");
        }
        let r = &self.run;
        if r.best_score.is_some_and(|s| !s.is_finite())
            || r.recent_best.len() > self.config.tol_fun_generations
            || r.recent_best.iter().any(|v| !v.is_finite())
            || r.initial_scale
                .is_some_and(|s| !(s.is_finite() && s >= 0.0))
        {
            return bad("the run's record (best score, recent best returns) is malformed");
        }
        let expected = self.told.len() / self.batch;
        match (&self.pending, self.current.pending()) {
            (None, _) => {}
            (Some(p), Some(all)) if p.len() == self.batch && p.dim() == base.dim() => {
                if (0..self.batch).any(|i| p.get(i) != all.get(expected * self.batch + i)) {
                    return bad("the pending batch is not the run's next batch");
                }
            }
            _ => return bad("a batch is pending but the run has no matching candidates"),
        }
        if !self.told.is_empty() && self.current.pending().is_none() {
            return bad("returns are told but the run has no pending generation");
        }
        if let Some(b) = &self.best
            && (b.mean.len() != base.dim()
                || !b.score.is_finite()
                || b.mean.iter().any(|v| !v.is_finite()))
        {
            return bad("the best run's record is malformed");
        }
        Ok(())
    }

    /// Whether a trigger fires for the current run after a generation with `returns`.
    fn triggered(&self, returns: &[f64]) -> bool {
        let c = &self.config;
        // Each run against its own start (older states: against the base's).
        let start = self.run.initial_scale.unwrap_or(self.initial_scale);
        if c.min_std_ratio > 0.0
            && let Some(scale) = scale_of(&self.current)
            && scale < c.min_std_ratio * start
        {
            return true;
        }
        // BIPOP: a small run may spend half the episodes of the large regime so far.
        if self.regimes.in_small_run
            && self.run.episodes as f64 >= 0.5 * self.regimes.large_budget as f64
        {
            return true;
        }
        if let Some(p) = c.patience
            && self.run.stale >= p
        {
            return true;
        }
        if let Some(tol) = c.tol_fun
            && self.run.recent_best.len() >= c.tol_fun_generations
        {
            let all = self.run.recent_best.iter().chain(returns);
            let (lo, hi) = all.fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &v| {
                (l.min(v), h.max(v))
            });
            if hi - lo < tol {
                return true;
            }
        }
        false
    }

    /// Starts the next run, if one is allowed and can be built; else the run goes on.
    fn restart(&mut self) {
        if self.restarts >= self.config.max_restarts {
            return;
        }
        let finished = FinishedRun {
            score: self.run.best_score.unwrap_or(f64::NEG_INFINITY),
            mean: self.current.mean().to_vec(),
        };
        let start = match self.config.from {
            RestartFrom::Best if self.earlier_run_is_best() => {
                self.best.as_ref().map(|b| b.mean.clone())
            }
            RestartFrom::Best => Some(finished.mean.clone()),
            RestartFrom::Initial => None,
        };
        let next = self.restarts + 1;
        let pf = self.config.population_factor as u64;
        let r = self.regimes;
        let small = self.config.bipop && r.small_budget < r.large_budget;
        let (factor, std_scale) = if small {
            // BIPOP's small regime (see the module doc).
            let (u1, u2) = small_regime_draws(self.config.base.seed(), next);
            let last_large = pf.checked_pow(r.large_runs.max(1)).unwrap_or(u64::MAX) as f64;
            let multiple = (0.5 * last_large).powf(u1 * u1).round().max(1.0);
            (Some(multiple as usize), 10f64.powf(-2.0 * u2))
        } else {
            let k = if self.config.bipop {
                r.large_runs + 1
            } else {
                next
            };
            (pf.checked_pow(k).and_then(|f| usize::try_from(f).ok()), 1.0)
        };
        let base = &self.config.base;
        // A fresh sampling seed for each run: derive(seed, [Restart, k]).
        let seed = seed::derive(base.seed(), &[seed::Stream::Restart as u64, next as u64]);
        let Some(config) = factor.and_then(|f| base.as_ref().clone().with_population_scaled(f))
        else {
            return;
        };
        let config = config.with_seed(seed).with_std_scaled(std_scale);
        let config = match start {
            Some(mean) => config.with_initial_mean(mean),
            None => config,
        };
        // A population past the library's limits (or a start its bounds reject) ends the
        // restarts; the current run goes on.
        let Ok(optimizer) = config.build() else {
            return;
        };
        if !self.earlier_run_is_best() && finished.score.is_finite() {
            self.best = Some(finished);
        }
        self.run = RunRecord::starting_at(scale_of(&optimizer));
        *self.current = optimizer;
        self.restarts = next;
        self.regimes.in_small_run = small;
        if !small && self.config.bipop {
            self.regimes.large_runs += 1;
        }
    }
}

impl Optimizer for Restarts {
    fn dim(&self) -> usize {
        self.current.dim()
    }

    /// The batch size N, the base method's population, whatever the current run's.
    fn population(&self) -> usize {
        self.batch
    }

    fn generation(&self) -> u64 {
        self.generation
    }

    /// The deployed mean: the current run's, or the best earlier run's final mean while
    /// that one is better (see the module doc).
    fn mean(&self) -> &[f64] {
        match &self.best {
            Some(b) if self.earlier_run_is_best() => &b.mean,
            _ => self.current.mean(),
        }
    }

    /// The current run's stds.
    fn std(&self) -> Option<&[f64]> {
        self.current.std()
    }

    /// The next batch of the current run's generation (drawn when the batch is the first).
    fn ask(&mut self) -> &Candidates {
        if self.pending.is_none() {
            let first = self.told.len();
            let all = self.current.ask();
            let mut batch = Candidates::zeros(self.batch, all.dim());
            for (i, row) in batch.iter_mut().enumerate() {
                row.copy_from_slice(all.get(first + i));
            }
            self.pending = Some(batch);
        }
        self.pending.as_ref().expect("pending was just filled")
    }

    fn pending(&self) -> Option<&Candidates> {
        self.pending.as_ref()
    }

    fn step_scales(&self) -> Option<Vec<f64>> {
        self.current.step_scales()
    }

    fn condition_number(&self) -> Option<f64> {
        self.current.condition_number()
    }

    /// The current run's whole generation (a batch's tell may complete it).
    fn work_estimate(&self) -> f64 {
        self.current.work_estimate()
    }

    /// Stores the batch's returns; after the generation's last batch, tells them to the
    /// current run and restarts it when a trigger fires. Each batch is checked by the base
    /// method's rules when it is told, so an error names a return of this batch, which can
    /// be corrected: EPHE with raw weights needs every return > 0 here (which returns make
    /// the elite is known only once the generation is whole).
    fn tell(&mut self, returns: &[f64]) -> Result<Report> {
        let batch = check_tell(self.generation, self.pending.as_ref(), returns)?;
        let oriented_returns = oriented(returns, self.config.base.minimizes());
        if self.config.base.needs_positive_returns()
            && let Some(index) = oriented_returns.iter().position(|&r| r <= 0.0)
        {
            return Err(Error::NonPositiveReturn {
                index,
                value: returns[index],
            });
        }
        let stats = ReturnStats::of(&oriented_returns);
        let best_candidate = batch.get(stats.best).to_vec();
        let mut all = self.told.clone();
        all.extend_from_slice(returns);
        if self.generation + 1 == u64::MAX {
            // A state at the counter's maximum does not load (see `validate`), as for every
            // method (the shell's guard).
            return Err(Error::InvalidState(
                "the generation counter would reach its maximum; start a new run from this mean"
                    .into(),
            ));
        }
        let mut next = self.clone();
        next.pending = None;
        next.generation += 1;
        // BIPOP's budgets: the episodes of every run after the first, by regime.
        if next.config.bipop && next.restarts > 0 {
            let spent = returns.len() as u64;
            let r = &mut next.regimes;
            if r.in_small_run {
                r.small_budget = r.small_budget.saturating_add(spent);
            } else {
                r.large_budget = r.large_budget.saturating_add(spent);
            }
        }
        next.run.episodes = next.run.episodes.saturating_add(returns.len() as u64);
        let mut updated = false;
        if all.len() == self.current.population() {
            // The run's generation is complete: the base method's update.
            let report = next.current.tell(&all)?;
            updated = true;
            next.told.clear();
            let score = report.returns.mean;
            let run = &mut next.run;
            if run.best_score.is_none_or(|b| score > b) {
                run.best_score = Some(score);
                run.stale = 0;
            } else {
                run.stale = run.stale.saturating_add(1);
            }
            run.recent_best.push(report.returns.max);
            let window = next.config.tol_fun_generations;
            if run.recent_best.len() > window {
                run.recent_best.remove(0);
            }
            let generation_returns = oriented(&all, next.config.base.minimizes()).into_owned();
            if next.triggered(&generation_returns) {
                next.restart();
            }
        } else {
            next.told = all;
        }
        let report = Report {
            generation: self.generation,
            returns: stats,
            best_candidate,
            mean: next.mean().to_vec(),
            std: next.std().map(<[f64]>::to_vec),
            details: Details::Restarts(RestartsDetails {
                restarts: next.restarts,
                run_population: next.current.population(),
                updated,
            }),
        }
        .check_finite("restarts")?;
        *self = next;
        Ok(report)
    }
}

/// The figures of one batch of a restarting optimizer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RestartsDetails {
    /// Restarts so far (after this tell).
    pub restarts: u32,
    /// The population of the run in progress (a multiple of the batch size).
    pub run_population: usize,
    /// True when this batch completed a generation of the run and updated it.
    pub updated: bool,
}

impl crate::optimizer::MethodDetails for RestartsDetails {
    fn figures(&self) -> Vec<f64> {
        Vec::new()
    }
}

impl crate::registry::Settings for RestartsConfig {
    fn seed(&self) -> u64 {
        self.base.seed()
    }
    fn set_seed(&mut self, seed: u64) {
        *self.base = self.base.as_ref().clone().with_seed(seed);
    }
    fn minimizes(&self) -> bool {
        self.base.minimizes()
    }
    fn scale_std(&mut self, _factor: f64) {}
    fn scale_population(&mut self, _factor: usize) -> Option<()> {
        None
    }
    fn initial_mean(&self) -> &[f64] {
        self.base.initial_mean()
    }
    fn set_initial_mean(&mut self, mean: Vec<f64>) {
        *self.base = self.base.as_ref().clone().with_initial_mean(mean);
    }
}

impl crate::registry::Method for Restarts {
    type Config = RestartsConfig;
    const NAME: &'static str = "restarts";
    const CLASS: &'static str = "Restarts";
    const SUMMARY: &'static str = "Restarts of another method (Auger and Hansen 2005): IPOP (each run's population doubled), BIPOP or plain restarts, when a run's std collapses or its returns stall.";
    const ARGUMENTS: &'static [&'static str] = &["base"];
    fn build(config: RestartsConfig) -> Result<Self> {
        config.build()
    }
    fn config(&self) -> &RestartsConfig {
        Restarts::config(self)
    }
    fn validate(&self) -> Result<()> {
        Restarts::validate(self)
    }
    fn example() -> RestartsConfig {
        RestartsConfig::ipop(MethodConfig::Ephe(crate::EpheConfig::new(
            vec![0.0; 2],
            1.0,
        )))
    }
}
