//! Policy Gradients with Parameter-based Exploration (PGPE).
//!
//! Like EPHE it samples deterministic policies theta_n ~ N(eta, diag sigma^2), but it moves
//! eta and sigma along a likelihood-ratio gradient estimate with learning rates
//! alpha_eta and alpha_sigma (the EPHE paper's section 2.1, Eqs. 7 and 8, with the
//! batch-mean baseline). Symmetric sampling (Sehnke et al. 2010, section 2.3) is an option.
//!
//! ```
//! use ephe::{Optimizer, PgpeConfig};
//! let mut opt = PgpeConfig::new(vec![0.0], 1.0)
//!     .learning_rate_mean(0.2)
//!     .learning_rate_std(0.05)
//!     .build()?;
//! for _ in 0..200 {
//!     let r: Vec<f64> = opt.ask().iter().map(|t| (-(t[0] - 1.0).powi(2)).exp()).collect();
//!     opt.tell(&r)?;
//! }
//! assert!((opt.mean()[0] - 1.0).abs() < 0.2);
//! # Ok::<(), ephe::Error>(())
//! ```
//!
//! Reference: F. Sehnke, C. Osendorfer, T. Rückstieß, A. Graves, J. Peters,
//! J. Schmidhuber, "Parameter-exploring policy gradients", Neural Networks 23 (2010)
//! 551-559, DOI 10.1016/j.neunet.2009.12.004.

use crate::ephe::sample_gaussian;
use crate::error::{Error, Result};
use crate::methods::shell::{Core, Rule, Step};
use crate::optimizer::{Details, check_diverged, norm, pow2_scale, ranking, unsampleable};
use crate::param::{Candidates, PerParam, check_mean};
use serde::{Deserialize, Serialize};

/// The settings of PGPE; [`build`](PgpeConfig::build) validates them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PgpeConfig {
    /// N, candidates per generation (>= 1; even with symmetric sampling). The paper: 20.
    #[serde(default = "default_population")]
    pub population: usize,
    /// eta_0, the initial mean.
    pub initial_mean: Vec<f64>,
    /// sigma_0, the initial standard deviation (> 0), scalar or per parameter.
    pub initial_std: PerParam,
    /// alpha_eta (> 0), scalar or per parameter; required (no default: it depends on the
    /// task's scale).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub learning_rate_mean: Option<PerParam>,
    /// alpha_sigma (> 0), scalar or per parameter; required.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub learning_rate_std: Option<PerParam>,
    /// Sample in pairs eta +- epsilon (Sehnke et al. 2010); default off, as in the paper.
    #[serde(default)]
    pub symmetric: bool,
    /// Lower bound on each sigma after an update (> 0; default 1e-3, TASKS.md section 4).
    #[serde(default = "default_std_floor")]
    pub std_floor: f64,
    /// Seed of the candidate sampling streams.
    #[serde(default)]
    pub seed: u64,
    /// Tell costs instead of returns: `tell` negates what it is given, so minimising f is
    /// maximising -f bit for bit; reports and stop rules then see the returns -f.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub minimize: bool,
    /// Box bounds on the candidates (clipped; see [`crate::bounds`]); none by default.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bounds: Option<crate::bounds::Bounds>,
}

fn default_population() -> usize {
    20
}
fn default_std_floor() -> f64 {
    1e-3
}

impl PgpeConfig {
    /// N = 20, no symmetric sampling, sigma floored at 1e-3, seed 0; the two learning
    /// rates are required and set by name, so they cannot be swapped:
    /// `PgpeConfig::new(mean, std).learning_rate_mean(1e-3).learning_rate_std(1e-4)`.
    pub fn new(initial_mean: Vec<f64>, initial_std: impl Into<PerParam>) -> Self {
        PgpeConfig {
            population: default_population(),
            initial_mean,
            initial_std: initial_std.into(),
            learning_rate_mean: None,
            learning_rate_std: None,
            symmetric: false,
            std_floor: default_std_floor(),
            seed: 0,
            minimize: false,
            bounds: None,
        }
    }

    /// Sets N.
    pub fn population(mut self, n: usize) -> Self {
        self.population = n;
        self
    }

    /// Sets alpha_eta, the mean's learning rate (scalar or per parameter).
    pub fn learning_rate_mean(mut self, rate: impl Into<PerParam>) -> Self {
        self.learning_rate_mean = Some(rate.into());
        self
    }

    /// Sets alpha_sigma, the std's learning rate (scalar or per parameter).
    pub fn learning_rate_std(mut self, rate: impl Into<PerParam>) -> Self {
        self.learning_rate_std = Some(rate.into());
        self
    }

    /// Turns symmetric sampling on or off.
    pub fn symmetric(mut self, on: bool) -> Self {
        self.symmetric = on;
        self
    }

    crate::registry::common_setters!();

    crate::registry::checked_build!(Pgpe);

    /// Builds the optimizer from checked settings, without the state checks.
    fn assemble(self) -> Result<Pgpe> {
        if self.population == 0 {
            return Err(Error::EmptyPopulation);
        }
        if self.symmetric && self.population % 2 == 1 {
            return Err(Error::OddSymmetricPopulation {
                population: self.population,
            });
        }
        check_mean("initial_mean", &self.initial_mean)?;
        let dim = self.initial_mean.len();
        let std = self.initial_std.positive("initial_std", dim)?;
        let required = |rate: &Option<PerParam>, name: &'static str| {
            rate.as_ref()
                .ok_or(Error::Missing {
                    name,
                    hint: "PGPE's learning rates depend on the task's scale; the paper's are in TASKS.md section 4",
                })?
                .positive(name, dim)
        };
        let lr_mean = required(&self.learning_rate_mean, "learning_rate_mean")?;
        let lr_std = required(&self.learning_rate_std, "learning_rate_std")?;
        crate::param::check_positive("std_floor", self.std_floor)?;
        crate::param::check_sizes(self.population, dim, false)?;
        if let Some(b) = &self.bounds {
            if self.symmetric {
                return Err(Error::InvalidBounds(
                    "symmetric sampling cannot be combined with bounds: a clipped pair is no longer eta +- eps; turn one off".into(),
                ));
            }
            b.resolve(&self.initial_mean)?;
        }
        Ok(Pgpe {
            mean: self.initial_mean.clone(),
            std,
            lr_mean,
            lr_std,
            core: Core::new(self),
        })
    }
}

/// The PGPE optimizer; build it from a [`PgpeConfig`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pgpe {
    #[serde(flatten)]
    core: Core<PgpeConfig>,
    mean: Vec<f64>,
    std: Vec<f64>,
    lr_mean: Vec<f64>,
    lr_std: Vec<f64>,
}

impl Pgpe {
    /// The configuration it was built from.
    pub fn config(&self) -> &PgpeConfig {
        &self.core.config
    }

    /// Checks a deserialised state (a checkpoint) for consistency.
    ///
    /// # Errors
    /// [`Error::InvalidState`] when the learning rates, the sizes or the pending candidates
    /// disagree with the config; the config's own build errors.
    pub fn validate(&self) -> Result<()> {
        let rebuilt = self.core.config.clone().assemble()?;
        if rebuilt.lr_mean != self.lr_mean || rebuilt.lr_std != self.lr_std {
            return Err(Error::InvalidState(
                "learning rates differ from the config".into(),
            ));
        }
        self.core
            .check(self.core.config.population, &self.mean, Some(&self.std))
    }

    /// Symmetric pairs: candidates 2p and 2p+1 are eta + eps_p and eta - eps_p, with
    /// eps_p ~ N(0, diag sigma^2) from the stream (seed, generation, p): EPHE's mirrored
    /// sampler, the same layout and streams.
    fn sample_symmetric(&self, out: &mut Candidates) {
        crate::ephe::sample_mirrored(
            self.core.config.seed,
            self.core.generation,
            &self.mean,
            &self.std,
            out,
        );
    }

    /// Gradient estimates (grad_eta, grad_sigma) for the given candidates and returns,
    /// with the batch-mean baseline b.
    fn gradients(
        &self,
        candidates: &Candidates,
        returns: &[f64],
        order: &[usize],
        b: f64,
    ) -> (Vec<f64>, Vec<f64>) {
        let dim = self.mean.len();
        let mut g_mean = vec![0.0; dim];
        let mut g_std = vec![0.0; dim];
        if self.core.config.symmetric {
            // Eqs. (7), (8) applied to a pair, whose two log-likelihood gradients in eta
            // are +-eps / sigma^2 and in sigma equal (eps^2 - sigma^2) / sigma^3:
            // grad_eta = (1/P) sum_p (R+ - R-)/2 eps / sigma^2,
            // grad_sigma = (1/P) sum_p ((R+ + R-)/2 - b)(eps^2 - sigma^2) / sigma^3.
            let pairs = returns.len() / 2;
            for p in 0..pairs {
                let (rp, rm) = (returns[2 * p], returns[2 * p + 1]);
                let plus = candidates.get(2 * p);
                for i in 0..dim {
                    let (eps, s) = (plus[i] - self.mean[i], self.std[i]);
                    g_mean[i] += 0.5 * (rp - rm) * eps / (s * s);
                    g_std[i] += (0.5 * (rp + rm) - b) * (eps * eps - s * s) / (s * s * s);
                }
            }
            let scale = 1.0 / pairs as f64;
            g_mean
                .iter_mut()
                .chain(g_std.iter_mut())
                .for_each(|g| *g *= scale);
        } else {
            for &n in order {
                let theta = candidates.get(n);
                let adv = returns[n] - b;
                for i in 0..dim {
                    let (d, s) = (theta[i] - self.mean[i], self.std[i]);
                    // Eq. (7): d/d eta_i log p(theta | rho) = (theta_i - eta_i) / sigma_i^2.
                    g_mean[i] += adv * d / (s * s);
                    // Eq. (8): d/d sigma_i log p = ((theta_i - eta_i)^2 - sigma_i^2) / sigma_i^3.
                    g_std[i] += adv * (d * d - s * s) / (s * s * s);
                }
            }
            let scale = 1.0 / returns.len() as f64;
            g_mean
                .iter_mut()
                .chain(g_std.iter_mut())
                .for_each(|g| *g *= scale);
        }
        (g_mean, g_std)
    }
}

impl Rule for Pgpe {
    /// eta and sigma after the step.
    type Next = (Vec<f64>, Vec<f64>);

    fn core(&self) -> &Core<PgpeConfig> {
        &self.core
    }

    fn core_mut(&mut self) -> &mut Core<PgpeConfig> {
        &mut self.core
    }

    fn centre(&self) -> &[f64] {
        &self.mean
    }

    fn spread(&self) -> Option<&[f64]> {
        Some(&self.std)
    }

    fn candidate_count(&self) -> usize {
        self.core.config.population
    }

    /// theta_n ~ N(eta, diag sigma^2), or symmetric pairs eta +- eps_p.
    fn sample(&mut self) -> Candidates {
        let core = &self.core;
        let mut c = Candidates::zeros(core.config.population, self.mean.len());
        if core.config.symmetric {
            self.sample_symmetric(&mut c);
        } else {
            sample_gaussian(
                core.config.seed,
                core.generation,
                &self.mean,
                &self.std,
                &mut c,
            );
        }
        c
    }

    fn update(
        &self,
        candidates: &Candidates,
        returns: &[f64],
    ) -> Result<Step<(Vec<f64>, Vec<f64>)>> {
        // Sums run in rank order, so relabelling the candidates changes no bit.
        let order = ranking(returns);
        // The gradients are linear in the returns: estimate them from returns scaled by a
        // power of two (exact, so the same bits where nothing overflows) and undo the scale
        // at the end, so that finite returns cannot overflow the sums R_n - b.
        let s = pow2_scale(returns.iter().copied());
        let scaled: Vec<f64> = returns.iter().map(|r| r * s).collect();
        // Baseline b: the batch's mean return [TASKS.md section 4].
        let b = order.iter().map(|&n| scaled[n]).sum::<f64>() / returns.len() as f64;
        let (g_mean, g_std) = self.gradients(candidates, &scaled, &order, b);
        let (g_mean, g_std): (Vec<f64>, Vec<f64>) = (
            g_mean.iter().map(|g| g / s).collect(),
            g_std.iter().map(|g| g / s).collect(),
        );
        // Gradient ascent: eta += alpha_eta grad_eta; sigma += alpha_sigma grad_sigma,
        // sigma floored (after the divergence check, which a NaN must not slip past).
        let mean: Vec<f64> = (0..self.mean.len())
            .map(|i| self.mean[i] + self.lr_mean[i] * g_mean[i])
            .collect();
        let std: Vec<f64> = (0..self.mean.len())
            .map(|i| self.std[i] + self.lr_std[i] * g_std[i])
            .collect();
        check_diverged("pgpe", &mean, "lower learning_rate_mean")?;
        check_diverged("pgpe", &std, "lower learning_rate_std")?;
        let std: Vec<f64> = std
            .into_iter()
            .map(|v| v.max(self.core.config.std_floor))
            .collect();
        if let Some(index) = unsampleable(&mean, std.iter().copied()) {
            return Err(Error::Diverged {
                method: "pgpe",
                index,
                hint: "lower learning_rate_std",
            });
        }
        Ok(Step {
            mean: mean.clone(),
            std: Some(std.clone()),
            next: (mean, std),
            details: Details::Pgpe(PgpeDetails {
                baseline: b / s,
                mean_gradient_norm: norm(&g_mean),
                std_gradient_norm: norm(&g_std),
            }),
            best: None,
        })
    }

    fn commit(&mut self, (mean, std): (Vec<f64>, Vec<f64>)) {
        self.mean = mean;
        self.std = std;
    }
}

/// PGPE's figures of one generation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PgpeDetails {
    /// The baseline b subtracted from the returns.
    pub baseline: f64,
    /// Euclidean norm of the mean's gradient estimate.
    pub mean_gradient_norm: f64,
    /// Euclidean norm of the std's gradient estimate.
    pub std_gradient_norm: f64,
}

impl crate::optimizer::MethodDetails for PgpeDetails {
    fn figures(&self) -> Vec<f64> {
        vec![
            self.baseline,
            self.mean_gradient_norm,
            self.std_gradient_norm,
        ]
    }
}

impl crate::registry::Settings for PgpeConfig {
    crate::registry::common_settings!(bounds);
    fn scale_std(&mut self, factor: f64) {
        self.initial_std = self.initial_std.scaled(factor);
    }
    fn scale_population(&mut self, factor: usize) -> Option<()> {
        self.population = self.population.checked_mul(factor)?;
        Some(())
    }
}

impl crate::registry::Method for Pgpe {
    type Config = PgpeConfig;
    const NAME: &'static str = "pgpe";
    const CLASS: &'static str = "PGPE";
    const SUMMARY: &'static str = "PGPE (Sehnke et al. 2010): samples like EPHE, but moves mean and std along a likelihood-ratio gradient estimate with learning rates (the EPHE paper's Eqs. 7 and 8).";
    const ARGUMENTS: &'static [&'static str] = &[
        "initial_mean",
        "initial_std",
        "learning_rate_mean",
        "learning_rate_std",
    ];
    fn build(config: PgpeConfig) -> Result<Self> {
        config.build()
    }
    fn config(&self) -> &PgpeConfig {
        Pgpe::config(self)
    }
    fn validate(&self) -> Result<()> {
        Pgpe::validate(self)
    }
    fn example() -> PgpeConfig {
        PgpeConfig::new(vec![0.0; 2], 1.0)
            .learning_rate_mean(0.1)
            .learning_rate_std(0.05)
    }
}
