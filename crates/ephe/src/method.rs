//! One config type and one optimizer type for all methods, chosen at run time.

use crate::error::Result;
use crate::optimizer::{Optimizer, Report};
use crate::param::Candidates;
use crate::restart::{Restarts, RestartsConfig};
use crate::{
    Cmaes, CmaesConfig, Ephe, EpheConfig, EpheFull, FdConfig, FiniteDifference, Pgpe, PgpeConfig,
};
use serde::{Deserialize, Serialize};

/// The config of any method, tagged by `method = "ephe" | "pgpe" | "fd"` in TOML and JSON.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "method", rename_all = "lowercase")]
pub enum MethodConfig {
    /// EPHE.
    Ephe(EpheConfig),
    /// EPHE with a full covariance matrix (`method = "ephe_full"`; the paper's future work).
    #[serde(rename = "ephe_full")]
    EpheFull(EpheConfig),
    /// PGPE.
    Pgpe(PgpeConfig),
    /// Finite differences.
    Fd(FdConfig),
    /// CMA-ES (`method = "cmaes"`), for comparison.
    Cmaes(CmaesConfig),
    /// Restarts of another method (`method = "restarts"`): IPOP or plain restarts.
    Restarts(RestartsConfig),
}

impl MethodConfig {
    /// The method's short name.
    pub fn name(&self) -> &'static str {
        match self {
            MethodConfig::Ephe(_) => "ephe",
            MethodConfig::EpheFull(_) => "ephe_full",
            MethodConfig::Pgpe(_) => "pgpe",
            MethodConfig::Fd(_) => "fd",
            MethodConfig::Cmaes(_) => "cmaes",
            MethodConfig::Restarts(_) => "restarts",
        }
    }

    /// Sets the seed of the sampling streams (of the base method, for restarts).
    pub fn with_seed(mut self, seed: u64) -> Self {
        match &mut self {
            MethodConfig::Ephe(c) | MethodConfig::EpheFull(c) => c.seed = seed,
            MethodConfig::Pgpe(c) => c.seed = seed,
            MethodConfig::Fd(c) => c.seed = seed,
            MethodConfig::Cmaes(c) => c.seed = seed,
            MethodConfig::Restarts(c) => {
                *c.base = c.base.as_ref().clone().with_seed(seed);
            }
        }
        self
    }

    /// The seed of the sampling streams.
    pub fn seed(&self) -> u64 {
        match self {
            MethodConfig::Ephe(c) | MethodConfig::EpheFull(c) => c.seed,
            MethodConfig::Pgpe(c) => c.seed,
            MethodConfig::Fd(c) => c.seed,
            MethodConfig::Cmaes(c) => c.seed,
            MethodConfig::Restarts(c) => c.base.seed(),
        }
    }

    /// True when the method is told costs to minimise.
    pub fn minimizes(&self) -> bool {
        match self {
            MethodConfig::Ephe(c) | MethodConfig::EpheFull(c) => c.minimize,
            MethodConfig::Pgpe(c) => c.minimize,
            MethodConfig::Fd(c) => c.minimize,
            MethodConfig::Cmaes(c) => c.minimize,
            MethodConfig::Restarts(c) => c.base.minimizes(),
        }
    }

    /// The config with its initial spread (initial_std; FD's perturbation) multiplied by
    /// `factor`; restarts are returned as they are.
    pub fn with_std_scaled(mut self, factor: f64) -> Self {
        match &mut self {
            MethodConfig::Ephe(c) | MethodConfig::EpheFull(c) => {
                c.initial_std = c.initial_std.scaled(factor)
            }
            MethodConfig::Pgpe(c) => c.initial_std = c.initial_std.scaled(factor),
            MethodConfig::Fd(c) => c.perturbation = c.perturbation.scaled(factor),
            MethodConfig::Cmaes(c) => c.initial_std = c.initial_std.scaled(factor),
            MethodConfig::Restarts(_) => {}
        }
        self
    }

    /// The config with its population (and EPHE's K) multiplied by `factor`; None when
    /// the product overflows, or for restarts (which are not nested).
    pub fn with_population_scaled(mut self, factor: usize) -> Option<Self> {
        match &mut self {
            MethodConfig::Ephe(c) | MethodConfig::EpheFull(c) => {
                c.population = c.population.checked_mul(factor)?;
                c.elite = c.elite.checked_mul(factor)?;
            }
            MethodConfig::Pgpe(c) => c.population = c.population.checked_mul(factor)?,
            MethodConfig::Fd(c) => c.population = c.population.checked_mul(factor)?,
            MethodConfig::Cmaes(c) => c.population = Some(c.lambda().checked_mul(factor)?),
            MethodConfig::Restarts(_) => return None,
        }
        Some(self)
    }

    /// Sets the initial mean (theta_0 for finite differences).
    pub fn with_initial_mean(mut self, mean: Vec<f64>) -> Self {
        match &mut self {
            MethodConfig::Ephe(c) | MethodConfig::EpheFull(c) => c.initial_mean = mean,
            MethodConfig::Pgpe(c) => c.initial_mean = mean,
            MethodConfig::Fd(c) => c.initial_mean = mean,
            MethodConfig::Cmaes(c) => c.initial_mean = mean,
            MethodConfig::Restarts(c) => {
                *c.base = c.base.as_ref().clone().with_initial_mean(mean);
            }
        }
        self
    }

    /// Checks the config and builds its optimizer.
    pub fn build(self) -> Result<AnyOptimizer> {
        Ok(match self {
            MethodConfig::Ephe(c) => AnyOptimizer::Ephe(c.build()?),
            MethodConfig::EpheFull(c) => AnyOptimizer::EpheFull(c.build_full()?),
            MethodConfig::Pgpe(c) => AnyOptimizer::Pgpe(c.build()?),
            MethodConfig::Fd(c) => AnyOptimizer::Fd(c.build()?),
            MethodConfig::Cmaes(c) => AnyOptimizer::Cmaes(c.build()?),
            MethodConfig::Restarts(c) => AnyOptimizer::Restarts(c.build()?),
        })
    }
}

/// An optimizer of any method; its serde form is a complete, resumable checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "method", rename_all = "lowercase")]
pub enum AnyOptimizer {
    /// EPHE.
    Ephe(Ephe),
    /// EPHE with a full covariance matrix.
    #[serde(rename = "ephe_full")]
    EpheFull(EpheFull),
    /// PGPE.
    Pgpe(Pgpe),
    /// Finite differences.
    Fd(FiniteDifference),
    /// CMA-ES.
    Cmaes(Cmaes),
    /// Restarts of another method.
    Restarts(Restarts),
}

macro_rules! dispatch {
    ($self:expr, $o:ident => $body:expr) => {
        match $self {
            AnyOptimizer::Ephe($o) => $body,
            AnyOptimizer::EpheFull($o) => $body,
            AnyOptimizer::Pgpe($o) => $body,
            AnyOptimizer::Fd($o) => $body,
            AnyOptimizer::Cmaes($o) => $body,
            AnyOptimizer::Restarts($o) => $body,
        }
    };
}

impl AnyOptimizer {
    /// Checks a deserialised state (a checkpoint) for consistency.
    pub fn validate(&self) -> Result<()> {
        dispatch!(self, o => o.validate())
    }

    /// The config the optimizer was built from.
    pub fn config(&self) -> MethodConfig {
        match self {
            AnyOptimizer::Ephe(o) => MethodConfig::Ephe(o.config().clone()),
            AnyOptimizer::EpheFull(o) => MethodConfig::EpheFull(o.config().clone()),
            AnyOptimizer::Pgpe(o) => MethodConfig::Pgpe(o.config().clone()),
            AnyOptimizer::Fd(o) => MethodConfig::Fd(o.config().clone()),
            AnyOptimizer::Cmaes(o) => MethodConfig::Cmaes(o.config().clone()),
            AnyOptimizer::Restarts(o) => MethodConfig::Restarts(o.config().clone()),
        }
    }

    /// The method's short name.
    pub fn name(&self) -> &'static str {
        match self {
            AnyOptimizer::Ephe(_) => "ephe",
            AnyOptimizer::EpheFull(_) => "ephe_full",
            AnyOptimizer::Pgpe(_) => "pgpe",
            AnyOptimizer::Fd(_) => "fd",
            AnyOptimizer::Cmaes(_) => "cmaes",
            AnyOptimizer::Restarts(_) => "restarts",
        }
    }
}

impl Optimizer for AnyOptimizer {
    fn dim(&self) -> usize {
        dispatch!(self, o => o.dim())
    }
    fn population(&self) -> usize {
        dispatch!(self, o => o.population())
    }
    fn generation(&self) -> u64 {
        dispatch!(self, o => o.generation())
    }
    fn mean(&self) -> &[f64] {
        dispatch!(self, o => o.mean())
    }
    fn std(&self) -> Option<&[f64]> {
        dispatch!(self, o => o.std())
    }
    fn ask(&mut self) -> &Candidates {
        dispatch!(self, o => o.ask())
    }
    fn pending(&self) -> Option<&Candidates> {
        dispatch!(self, o => o.pending())
    }
    fn tell(&mut self, returns: &[f64]) -> Result<Report> {
        dispatch!(self, o => o.tell(returns))
    }
    fn step_scales(&self) -> Option<Vec<f64>> {
        dispatch!(self, o => o.step_scales())
    }
    fn condition_number(&self) -> Option<f64> {
        dispatch!(self, o => o.condition_number())
    }
}
