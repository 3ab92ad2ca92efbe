//! Finite-difference policy gradient.
//!
//! Each generation perturbs the current parameters theta by N uniform steps
//! dtheta_n ~ U(-b, b) (per coordinate), evaluates J(theta + dtheta_n), and regresses
//! the returns on \[dtheta_n, 1\] by least squares: the slope is the gradient estimate and the
//! intercept stands for J(theta). Then theta += alpha * gradient (per coordinate).
//! When N < dim + 1 the system is underdetermined and the minimum-norm solution is taken
//! (the pseudo-inverse, through nalgebra's SVD).
//!
//! ```
//! use ephe::{FdConfig, Optimizer};
//! let mut opt = FdConfig::new(vec![0.0, 0.0], 0.5, 0.5).population(6).build()?;
//! for _ in 0..100 {
//!     let r: Vec<f64> = opt.ask().iter().map(|t| -(t[0] - 1.0).powi(2) - t[1].powi(2)).collect();
//!     opt.tell(&r)?;
//! }
//! assert!((opt.mean()[0] - 1.0).abs() < 0.05);
//! # Ok::<(), ephe::Error>(())
//! ```
//!
//! Reference: J. Peters, S. Schaal, "Reinforcement learning of motor skills with policy
//! gradients", Neural Networks 21 (2008) 682-697, DOI 10.1016/j.neunet.2008.02.003,
//! section 3.1 (the EPHE paper's ref. \[3\]).

use crate::error::{Error, Result};
use crate::methods::shell::{Core, Rule, Step};
use crate::optimizer::{Details, check_diverged, norm, pow2_scale, unsampleable};
use crate::param::{Candidates, PerParam, check_mean};
use crate::seed::{self, Stream};
use nalgebra::{DMatrix, DVector};
use rand::RngExt;
use serde::{Deserialize, Serialize};

/// The settings of finite differences; [`build`](FdConfig::build) validates them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct FdConfig {
    /// N, perturbations per generation (>= 1). The paper: 20.
    #[serde(default = "default_population")]
    pub population: usize,
    /// theta_0, the initial parameters.
    pub initial_mean: Vec<f64>,
    /// b (> 0): each perturbation coordinate is drawn from U(-b_i, b_i); scalar or per
    /// parameter.
    pub perturbation: PerParam,
    /// alpha (> 0), scalar or per parameter.
    pub learning_rate: PerParam,
    /// Seed of the perturbation streams.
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

impl FdConfig {
    /// N = 20 perturbations of half-width `perturbation`, step `learning_rate`, seed 0 (set
    /// it with [`seed`](FdConfig::seed)).
    pub fn new(
        initial_mean: Vec<f64>,
        perturbation: impl Into<PerParam>,
        learning_rate: impl Into<PerParam>,
    ) -> Self {
        FdConfig {
            population: default_population(),
            initial_mean,
            perturbation: perturbation.into(),
            learning_rate: learning_rate.into(),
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

    crate::registry::common_setters!();

    crate::registry::checked_build!(FiniteDifference);

    /// Builds the optimizer from checked settings, without the state checks.
    fn assemble(self) -> Result<FiniteDifference> {
        if self.population == 0 {
            return Err(Error::EmptyPopulation);
        }
        check_mean("initial_mean", &self.initial_mean)?;
        let dim = self.initial_mean.len();
        let half_width = self.perturbation.positive("perturbation", dim)?;
        let learning_rate = self.learning_rate.positive("learning_rate", dim)?;
        crate::param::check_sizes(self.population, dim, false)?;
        if let Some(b) = &self.bounds {
            b.resolve(&self.initial_mean)?;
        }
        Ok(FiniteDifference {
            theta: self.initial_mean.clone(),
            half_width,
            learning_rate,
            core: Core::new(self),
        })
    }
}

/// The finite-difference optimizer; build it from an [`FdConfig`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FiniteDifference {
    #[serde(flatten)]
    core: Core<FdConfig>,
    theta: Vec<f64>,
    half_width: Vec<f64>,
    learning_rate: Vec<f64>,
}

impl FiniteDifference {
    /// The configuration it was built from.
    pub fn config(&self) -> &FdConfig {
        &self.core.config
    }

    /// Checks a deserialised state (a checkpoint) for consistency.
    ///
    /// # Errors
    /// [`Error::InvalidState`] when the perturbation, the learning rate, the sizes or the
    /// pending candidates disagree with the config; the config's own build errors.
    pub fn validate(&self) -> Result<()> {
        let rebuilt = self.core.config.clone().assemble()?;
        if rebuilt.half_width != self.half_width || rebuilt.learning_rate != self.learning_rate {
            return Err(Error::InvalidState(
                "perturbation or learning rate differs from the config".into(),
            ));
        }
        self.core
            .check(self.core.config.population, &self.theta, None)?;
        match unsampleable(&self.theta, self.half_width.iter().copied()) {
            None => Ok(()),
            Some(i) => Err(Error::InvalidState(format!(
                "theta[{i}] = {:e} with perturbation {:e} would be perturbed beyond the range of f64",
                self.theta[i], self.half_width[i]
            ))),
        }
    }
}

impl FiniteDifference {
    /// This generation's perturbations: dtheta_n,i = b_i (2 u - 1), u ~ U[0, 1) from the
    /// stream (seed, generation, n).
    pub fn perturbations(&self) -> Candidates {
        let core = &self.core;
        let mut d = Candidates::zeros(core.config.population, self.theta.len());
        for (n, row) in d.iter_mut().enumerate() {
            let mut rng = seed::rng(
                core.config.seed,
                &[Stream::Sample as u64, core.generation, n as u64],
            );
            for (x, &b) in row.iter_mut().zip(&self.half_width) {
                let u: f64 = rng.random();
                *x = b * (2.0 * u - 1.0);
            }
        }
        d
    }
}

/// Least-squares fit of `returns` on `[dtheta_n, 1]`: returns (gradient, intercept).
///
/// Solves min ||A x - J||_2 with A's rows \[dtheta_n, 1\]; among the minimisers it takes the
/// one of least norm (pseudo-inverse by SVD, singular values below
/// max(N, d+1) * eps * s_max treated as zero).
pub fn regress_gradient(perturbations: &[&[f64]], returns: &[f64]) -> (Vec<f64>, f64) {
    let n = returns.len();
    let dim = perturbations.first().map_or(0, |p| p.len());
    let a = DMatrix::from_fn(
        n,
        dim + 1,
        |r, c| {
            if c < dim { perturbations[r][c] } else { 1.0 }
        },
    );
    let j = DVector::from_column_slice(returns);
    let svd = a.svd(true, true);
    let s_max = svd.singular_values.max();
    let tol = (n.max(dim + 1) as f64) * f64::EPSILON * s_max;
    let x = svd
        .solve(&j, tol)
        .expect("both singular vector sets were computed");
    (x.as_slice()[..dim].to_vec(), x[dim])
}

impl Rule for FiniteDifference {
    /// theta after the step.
    type Next = Vec<f64>;

    fn core(&self) -> &Core<FdConfig> {
        &self.core
    }

    fn core_mut(&mut self) -> &mut Core<FdConfig> {
        &mut self.core
    }

    fn centre(&self) -> &[f64] {
        &self.theta
    }

    fn spread(&self) -> Option<&[f64]> {
        None
    }

    fn candidate_count(&self) -> usize {
        self.core.config.population
    }

    /// Candidates theta + dtheta_n (see [`FiniteDifference::perturbations`]).
    fn sample(&mut self) -> Candidates {
        let mut c = self.perturbations();
        for row in c.iter_mut() {
            row.iter_mut().zip(&self.theta).for_each(|(d, &m)| *d += m);
        }
        c
    }

    fn update(&self, candidates: &Candidates, returns: &[f64]) -> Result<Step<Vec<f64>>> {
        // The exact perturbations, drawn again from their streams (candidate - theta
        // would round); with bounds, the perturbations the clipped candidates made.
        let deltas = match &self.core.config.bounds {
            None => self.perturbations(),
            Some(_) => {
                let mut d = candidates.clone();
                for row in d.iter_mut() {
                    row.iter_mut().zip(&self.theta).for_each(|(x, t)| *x -= t);
                }
                d
            }
        };
        let rows: Vec<&[f64]> = deltas.iter().collect();
        // The fit is linear in the returns: fit returns scaled by a power of two (exact, so
        // the same bits where nothing overflows) and undo the scale, so that finite returns
        // cannot overflow the solver's sums.
        let s = pow2_scale(returns.iter().copied());
        let scaled: Vec<f64> = returns.iter().map(|r| r * s).collect();
        let (gradient, intercept) = regress_gradient(&rows, &scaled);
        let (gradient, intercept): (Vec<f64>, f64) =
            (gradient.iter().map(|g| g / s).collect(), intercept / s);
        // theta += alpha * gradient, per coordinate.
        let theta: Vec<f64> = self
            .theta
            .iter()
            .zip(&self.learning_rate)
            .zip(&gradient)
            .map(|((t, a), g)| t + a * g)
            .collect();
        check_diverged("fd", &theta, "lower learning_rate")?;
        if let Some(index) = unsampleable(&theta, self.half_width.iter().copied()) {
            return Err(Error::Diverged {
                method: "fd",
                index,
                hint: "lower learning_rate",
            });
        }
        Ok(Step {
            mean: theta.clone(),
            next: theta,
            std: None,
            details: Details::Fd(FdDetails {
                intercept,
                gradient_norm: norm(&gradient),
            }),
            best: None,
        })
    }

    fn commit(&mut self, theta: Vec<f64>) {
        self.theta = theta;
    }
}

/// Finite differences' figures of one generation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FdDetails {
    /// The regression's intercept: the estimate of J(theta).
    pub intercept: f64,
    /// Euclidean norm of the gradient estimate.
    pub gradient_norm: f64,
}

impl crate::optimizer::MethodDetails for FdDetails {
    fn figures(&self) -> Vec<f64> {
        vec![self.intercept, self.gradient_norm]
    }
}

impl crate::registry::Settings for FdConfig {
    crate::registry::common_settings!(bounds);
    fn spread_is_fixed(&self) -> bool {
        true
    }
    /// The perturbations' std, U(-b_i, b_i) having std b_i / sqrt(3), averaged.
    fn spread_std(&self, dim: usize) -> Result<Option<f64>> {
        let b = self.perturbation.positive("perturbation", dim)?;
        Ok(Some(b.iter().sum::<f64>() / dim as f64 / 3f64.sqrt()))
    }
    fn scale_std(&mut self, factor: f64) {
        self.perturbation = self.perturbation.scaled(factor);
    }
    fn scale_population(&mut self, factor: usize) -> Option<()> {
        self.population = self.population.checked_mul(factor)?;
        Some(())
    }
}

impl crate::registry::Method for FiniteDifference {
    type Config = FdConfig;
    const NAME: &'static str = "fd";
    const CLASS: &'static str = "FD";
    const SUMMARY: &'static str = "Finite-difference policy gradient (Peters and Schaal 2008, section 3.1): N uniform perturbations in (-b, b), a least-squares gradient estimate, a step of theta along it.";
    const ARGUMENTS: &'static [&'static str] = &["initial_mean", "perturbation", "learning_rate"];
    fn build(config: FdConfig) -> Result<Self> {
        config.build()
    }
    fn config(&self) -> &FdConfig {
        FiniteDifference::config(self)
    }
    fn validate(&self) -> Result<()> {
        FiniteDifference::validate(self)
    }
    fn example() -> FdConfig {
        FdConfig::new(vec![0.0; 2], 0.5, 0.1)
    }
}
