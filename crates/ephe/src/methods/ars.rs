//! Augmented Random Search (Mania, Guy and Recht 2018, arXiv:1803.07055, Algorithms 1 and
//! 2), the field's reference method for linear policies on MuJoCo.
//!
//! Each generation draws N directions delta_k with i.i.d. standard-normal entries and asks
//! for the 2N antithetic candidates theta + nu delta_k and theta - nu delta_k (candidates
//! 2k and 2k + 1). Then, with r_k+ and r_k- their returns:
//! - the directions are ranked by max(r_k+, r_k-) and the best b kept (Algorithm 2,
//!   line 6; b = N keeps all of them);
//! - sigma_R is the standard deviation of the 2b returns kept (line 7);
//! - theta' = theta + alpha / (b sigma_R) sum_{k in top b} (r_k+ - r_k-) delta_k (line 7).
//!
//! The paper's four versions are settings of this one method and of the objective:
//! V1 (b = N, raw observations) and V1-t (b < N) here alone; V2 and V2-t add the running
//! observation normaliser of the paper's Algorithm 2 (lines 5 and 8), which belongs to the
//! objective (`ephe.gym.GymObjective(normalize=True)` in Python): the policy the optimizer
//! searches is then M diag(Sigma)^(-1/2) (x - mu). Algorithm 1 (basic random search, a
//! step alpha / N without sigma_R) is not offered: the paper's V1 already divides by
//! sigma_R.
//!
//! When the b kept directions' returns are all equal (sigma_R = 0) they carry no
//! information and theta stays [our choice; the paper's code would divide by zero].
//!
//! ```
//! use ephe::Optimizer;
//! use ephe::ars::ArsConfig;
//! // Maximise -|theta - (1, -1)|^2 from 0.
//! let mut opt = ArsConfig::new(vec![0.0, 0.0]).directions(4).top(2).step_size(0.1).seed(1).build()?;
//! for _ in 0..200 {
//!     let r: Vec<f64> = opt.ask().iter().map(|t| -((t[0] - 1.0).powi(2) + (t[1] + 1.0).powi(2))).collect();
//!     opt.tell(&r)?;
//! }
//! assert!((opt.mean()[0] - 1.0).abs() < 0.1 && (opt.mean()[1] + 1.0).abs() < 0.1);
//! # Ok::<(), ephe::Error>(())
//! ```

use crate::error::{Error, Result};
use crate::method::Details;
use crate::methods::shell::{Core, Rule, Step};
use crate::optimizer::{check_diverged, norm, pow2_scale, unsampleable};
use crate::param::{Candidates, check_mean};
use crate::seed::{self, Stream};
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// The settings of ARS; [`build`](ArsConfig::build) validates them. The defaults are those
/// of the ARS authors' code (8 directions, all kept, alpha 0.02, nu 0.03).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ArsConfig {
    /// theta_0, the initial parameters (the paper starts from 0).
    pub initial_mean: Vec<f64>,
    /// N, directions per generation (>= 1); each is evaluated twice, so a generation has
    /// 2N candidates.
    #[serde(default = "default_directions")]
    pub directions: usize,
    /// b, the best directions that enter the update (1 <= b <= N); None (the default)
    /// keeps all N (the paper's V1 and V2; b < N is V1-t and V2-t).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub top: Option<usize>,
    /// alpha (> 0), the step size.
    #[serde(default = "default_step_size")]
    pub step_size: f64,
    /// nu (> 0), the standard deviation of the exploration noise.
    #[serde(default = "default_noise")]
    pub noise: f64,
    /// Seed of the direction streams.
    #[serde(default)]
    pub seed: u64,
    /// Tell costs instead of returns: `tell` negates what it is given, so minimising f is
    /// maximising -f bit for bit; reports and stop rules then see the returns -f.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub minimize: bool,
}

fn default_directions() -> usize {
    8
}
fn default_step_size() -> f64 {
    0.02
}
fn default_noise() -> f64 {
    0.03
}

impl ArsConfig {
    /// The ARS code's defaults around `initial_mean`, seed 0.
    pub fn new(initial_mean: Vec<f64>) -> Self {
        ArsConfig {
            initial_mean,
            directions: default_directions(),
            top: None,
            step_size: default_step_size(),
            noise: default_noise(),
            seed: 0,
            minimize: false,
        }
    }

    /// Sets N, the directions per generation.
    pub fn directions(mut self, n: usize) -> Self {
        self.directions = n;
        self
    }

    /// Sets b, the directions kept.
    pub fn top(mut self, b: usize) -> Self {
        self.top = Some(b);
        self
    }

    /// Sets alpha.
    pub fn step_size(mut self, alpha: f64) -> Self {
        self.step_size = alpha;
        self
    }

    /// Sets nu.
    pub fn noise(mut self, nu: f64) -> Self {
        self.noise = nu;
        self
    }

    crate::registry::seed_minimize_setters!();

    /// b: the configured number of directions kept, or all of them.
    pub fn kept(&self) -> usize {
        self.top.unwrap_or(self.directions)
    }

    /// Checks every setting and builds the optimizer.
    ///
    /// # Errors
    /// A setting out of range, named with what to change.
    pub fn build(self) -> Result<Ars> {
        if self.directions == 0 {
            return Err(Error::InvalidSetting(
                "ars: directions = 0; give at least 1 (the ARS code's default is 8)".into(),
            ));
        }
        let b = self.kept();
        if b == 0 || b > self.directions {
            return Err(Error::InvalidSetting(format!(
                "ars: top = {b} must lie in 1..={} (the directions); lower top or raise directions",
                self.directions
            )));
        }
        check_mean("initial_mean", &self.initial_mean)?;
        crate::param::check_positive("step_size", self.step_size)?;
        crate::param::check_positive("noise", self.noise)?;
        let population = self
            .directions
            .checked_mul(2)
            .ok_or(Error::InvalidSetting("ars: directions is too large".into()))?;
        crate::param::check_sizes(population, self.initial_mean.len(), false)?;
        let built = Ars {
            theta: self.initial_mean.clone(),
            noise: vec![self.noise; self.initial_mean.len()],
            core: Core::new(self),
        };
        built.validate().map_err(crate::error::as_setting)?;
        Ok(built)
    }
}

/// The ARS optimizer; build it from an [`ArsConfig`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ars {
    #[serde(flatten)]
    core: Core<ArsConfig>,
    theta: Vec<f64>,
    /// nu in every coordinate: the spread [`Optimizer::std`](crate::Optimizer::std) reports.
    noise: Vec<f64>,
}

impl Ars {
    /// The configuration it was built from.
    pub fn config(&self) -> &ArsConfig {
        &self.core.config
    }

    /// Checks a deserialised state (a checkpoint) for consistency.
    ///
    /// # Errors
    /// [`Error::InvalidState`] for an inconsistent state.
    pub fn validate(&self) -> Result<()> {
        let c = &self.core.config;
        if self.noise.len() != self.theta.len() || self.noise.iter().any(|&v| v != c.noise) {
            return Err(Error::InvalidState(
                "ars state: the noise differs from the config".into(),
            ));
        }
        self.core
            .check(2 * c.directions, &self.theta, Some(&self.noise))
    }

    /// Direction k of the current generation: i.i.d. N(0, 1) entries from the stream
    /// (seed, generation, k).
    fn direction(&self, k: usize) -> Vec<f64> {
        let mut rng = seed::rng(
            self.core.config.seed,
            &[Stream::Sample as u64, self.core.generation, k as u64],
        );
        (0..self.theta.len())
            .map(|_| StandardNormal.sample(&mut rng))
            .collect()
    }
}

impl Rule for Ars {
    /// theta after the step.
    type Next = Vec<f64>;

    fn core(&self) -> &Core<ArsConfig> {
        &self.core
    }

    fn core_mut(&mut self) -> &mut Core<ArsConfig> {
        &mut self.core
    }

    fn centre(&self) -> &[f64] {
        &self.theta
    }

    fn spread(&self) -> Option<&[f64]> {
        Some(&self.noise)
    }

    fn candidate_count(&self) -> usize {
        2 * self.core.config.directions
    }

    /// Algorithm 2, lines 4-5: candidates 2k and 2k + 1 are theta +- nu delta_k.
    fn sample(&mut self) -> Candidates {
        let nu = self.core.config.noise;
        let mut c = Candidates::zeros(self.candidate_count(), self.theta.len());
        for k in 0..self.core.config.directions {
            let delta = self.direction(k);
            for (i, d) in delta.iter().enumerate() {
                c.get_mut(2 * k)[i] = self.theta[i] + nu * d;
                c.get_mut(2 * k + 1)[i] = self.theta[i] - nu * d;
            }
        }
        c
    }

    fn update(&self, _candidates: &Candidates, returns: &[f64]) -> Result<Step<Vec<f64>>> {
        // Returns at a power-of-two scale (exact): r+ - r- and sigma_R cannot overflow, and
        // their ratio, all the update uses, has the same bits.
        let s = pow2_scale(returns.iter().copied());
        let (plus, minus): (Vec<f64>, Vec<f64>) = (0..self.core.config.directions)
            .map(|k| (returns[2 * k] * s, returns[2 * k + 1] * s))
            .unzip();
        // Algorithm 2, line 6: directions by max(r+, r-), best first, ties by index.
        let mut order: Vec<usize> = (0..plus.len()).collect();
        let score = |k: usize| plus[k].max(minus[k]);
        order.sort_by(|&a, &b| score(b).total_cmp(&score(a)).then(a.cmp(&b)));
        let kept = &order[..self.core.config.kept()];
        // Line 7: sigma_R, the (population) std of the 2b returns kept.
        let used: Vec<f64> = kept.iter().flat_map(|&k| [plus[k], minus[k]]).collect();
        let mean_r = used.iter().sum::<f64>() / used.len() as f64;
        let var_r = used.iter().map(|r| (r - mean_r).powi(2)).sum::<f64>() / used.len() as f64;
        let sigma_r = var_r.sqrt();
        let dim = self.theta.len();
        let mut step = vec![0.0; dim];
        if sigma_r > 0.0 {
            // Line 7: theta += alpha / (b sigma_R) sum_k (r_k+ - r_k-) delta_k.
            let factor = self.core.config.step_size / (kept.len() as f64 * sigma_r);
            for &k in kept {
                let delta = self.direction(k);
                let weight = (plus[k] - minus[k]) * factor;
                for i in 0..dim {
                    step[i] += weight * delta[i];
                }
            }
        }
        let theta: Vec<f64> = (0..dim).map(|i| self.theta[i] + step[i]).collect();
        check_diverged("ars", &theta, "lower step_size")?;
        if let Some(index) = unsampleable(&theta, self.noise.iter().copied()) {
            return Err(Error::Diverged {
                method: "ars",
                index,
                hint: "lower step_size",
            });
        }
        Ok(Step {
            mean: theta.clone(),
            next: theta,
            std: Some(self.noise.clone()),
            details: Details::Ars(ArsDetails {
                reward_std: sigma_r / s,
                step_norm: norm(&step),
            }),
            best: None,
        })
    }

    fn commit(&mut self, theta: Vec<f64>) {
        self.theta = theta;
    }
}

/// ARS's figures of one generation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArsDetails {
    /// sigma_R, the standard deviation of the 2b returns that entered the update.
    pub reward_std: f64,
    /// The Euclidean norm of the step theta' - theta.
    pub step_norm: f64,
}

impl crate::optimizer::MethodDetails for ArsDetails {
    fn figures(&self) -> Vec<f64> {
        vec![self.reward_std, self.step_norm]
    }
}

impl crate::registry::Settings for ArsConfig {
    crate::registry::common_settings!();
    fn spread_is_fixed(&self) -> bool {
        true
    }
    fn scale_std(&mut self, factor: f64) {
        self.noise *= factor;
    }
    fn scale_population(&mut self, factor: usize) -> Option<()> {
        self.directions = self.directions.checked_mul(factor)?;
        if let Some(b) = &mut self.top {
            *b = b.checked_mul(factor)?;
        }
        Some(())
    }
}

impl crate::registry::Method for Ars {
    type Config = ArsConfig;
    const NAME: &'static str = "ars";
    const CLASS: &'static str = "ARS";
    const SUMMARY: &'static str = "Augmented Random Search (Mania, Guy and Recht 2018): N antithetic pairs theta +- nu delta; the best b directions by max(r+, r-) step theta by alpha / (b sigma_R) sum (r+ - r-) delta.";
    const ARGUMENTS: &'static [&'static str] = &["initial_mean"];
    fn build(config: ArsConfig) -> Result<Self> {
        config.build()
    }
    fn config(&self) -> &ArsConfig {
        Ars::config(self)
    }
    fn validate(&self) -> Result<()> {
        Ars::validate(self)
    }
    fn example() -> ArsConfig {
        ArsConfig::new(vec![0.0; 2])
    }
}
