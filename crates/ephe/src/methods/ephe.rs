//! EM-based Policy Hyper Parameter Exploration (EPHE).
//!
//! Each generation draws N parameter vectors theta_n ~ N(eta, diag sigma^2), takes their
//! returns R_n, keeps the K best and sets eta and sigma to reward-weighted averages over
//! those K (Wang, Uchibe, Doya 2016, Eq. 9 and the algorithm box of section 2.2). There is
//! no gradient and no learning rate (our extensions add an optional one for the variance,
//! `variance_learning_rate`, and mirrored sampling).
//!
//! ```
//! use ephe::{EpheConfig, Optimizer};
//! let mut opt = EpheConfig::new(vec![0.0, 0.0], 2.0).build()?; // N = 20, K = 10
//! for _ in 0..50 {
//!     let returns: Vec<f64> = opt
//!         .ask()
//!         .iter()
//!         .map(|t| (-(t[0] - 1.0).powi(2) - (t[1] + 2.0).powi(2)).exp())
//!         .collect();
//!     opt.tell(&returns)?;
//! }
//! assert!((opt.mean()[0] - 1.0).abs() < 0.2 && (opt.mean()[1] + 2.0).abs() < 0.2);
//! # Ok::<(), ephe::Error>(())
//! ```
//!
//! Reference: H. Wang, E. Uchibe, K. Doya, "EM-based policy hyper parameter exploration:
//! application to standing and balancing of a two-wheeled smartphone robot", Artificial
//! Life and Robotics 21 (2016) 125-131, DOI 10.1007/s10015-015-0260-7.

use crate::baseline::{Baseline, History};
use crate::error::{Error, Result};
use crate::methods::shell::{Core, Rule, Step};
use crate::optimizer::{Details, ranking};
use crate::param::{Candidates, PerParam, check_mean};
use crate::seed::{self, Stream};
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// How the elite's returns become weights.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum Weights {
    /// w_k = R_k, the paper's choice; every elite return must be > 0.
    #[default]
    Raw,
    /// w_k = R_k - R_(K+1), the best non-elite return subtracted (the worst return when
    /// K = N), so any finite returns work; if every weight is then 0 (the elite all tie
    /// with the threshold), the elite is averaged with equal weights.
    Shifted,
    /// w_k = ln(K + 1/2) - ln k for the elite candidate of rank k = 1..K (best first): the
    /// positive, decreasing weights of CMA-ES's recombination (Hansen's tutorial, Eq. 49,
    /// with mu = K) in place of R_k in Eq. 9. They depend on the order of the returns only,
    /// so the update is invariant to any strictly increasing transformation of the returns,
    /// and returns of any sign work (a cost c: tell -c) [our extension].
    Rank,
}

/// How EPHE re-estimates sigma (or, with a full covariance, C) from the weighted elite.
///
/// With normalised weights w^_k = w_k / sum_j w_j and candidates that carry no information
/// (returns independent of theta), the paper's estimate around the new mean has expectation
/// (1 - sum_k w^_k^2) sigma^2: it shrinks sigma by sqrt(1 - 1/mu_eff), mu_eff = 1 / sum w^^2,
/// every generation whatever the landscape, which is most of EPHE's collapse. The other two
/// estimates are unbiased under that null [our extension; issue 13].
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum SigmaEstimate {
    /// sigma'^2 = sum_k w^_k (theta^k - eta')^2 around the new mean eta' (Eq. 9, second
    /// line; the paper's).
    #[default]
    NewMean,
    /// sigma'^2 = sum_k w^_k (theta^k - eta')^2 / (1 - sum_k w^_k^2): Eq. 9 corrected for its
    /// bias. With one effective sample (K = 1, or every weight on one candidate) there is no
    /// correction, and the uncorrected estimate (then the floor) is used.
    Unbiased,
    /// sigma'^2 = sum_k w^_k (theta^k - eta)^2 around the old mean eta (the candidates' own
    /// centre), as CMA-ES's rank-mu update.
    OldMean,
}

impl SigmaEstimate {
    /// True for the paper's estimate (so configs that keep it are written as before).
    pub fn is_paper(&self) -> bool {
        *self == SigmaEstimate::NewMean
    }

    /// The centre the deviations are taken around: the new mean or the old one.
    pub(crate) fn centre<'a>(self, old: &'a [f64], new: &'a [f64]) -> &'a [f64] {
        match self {
            SigmaEstimate::OldMean => old,
            _ => new,
        }
    }

    /// The factor the weighted second moment is divided by, beyond the weights' sum:
    /// 1 - sum w^^2 for the unbiased estimate (1 with one effective sample), else 1.
    pub(crate) fn correction(self, weights: &[f64], weight_sum: f64) -> f64 {
        if self != SigmaEstimate::Unbiased {
            return 1.0;
        }
        let concentration: f64 = weights.iter().map(|w| (w / weight_sum).powi(2)).sum();
        let c = 1.0 - concentration;
        if c > 1e-12 { c } else { 1.0 }
    }
}

/// The settings of EPHE; [`build`](EpheConfig::build) validates them and gives diagonal
/// EPHE, [`build_full`](EpheConfig::build_full) the full-covariance variant
/// ([`EpheFull`](crate::EpheFull), `method = "ephe_full"`) from the same settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct EpheConfig {
    /// N, candidates per generation (>= 1). The paper: 20.
    #[serde(default = "default_population")]
    pub population: usize,
    /// K, the number of best candidates that enter the update (1 <= K <= N). The paper: 10.
    #[serde(default = "default_elite")]
    pub elite: usize,
    /// eta_0, the initial mean; its length is the number of policy parameters.
    pub initial_mean: Vec<f64>,
    /// sigma_0, the initial standard deviation (> 0), scalar or per parameter.
    pub initial_std: PerParam,
    /// How returns become weights (default: raw, as in the paper).
    #[serde(default)]
    pub weights: Weights,
    /// Lower bound on each sigma after an update (finite and > 0; default 1e-12). It only
    /// guards against a collapse to exactly 0 (K = 1, or identical elites), which would make
    /// the state invalid; the paper has none.
    #[serde(default = "default_std_floor")]
    pub std_floor: f64,
    /// How sigma is re-estimated (default: the paper's, around the new mean).
    #[serde(default, skip_serializing_if = "SigmaEstimate::is_paper")]
    pub sigma_estimate: SigmaEstimate,
    /// Cumulative step-size adaptation on top of Eq. 9 (default false, the paper's EPHE):
    /// every sigma_i is multiplied by CMA-ES's step-size factor
    /// exp((c_sigma / d_sigma) (||p_sigma|| / E||N(0, I)|| - 1)), with the evolution path
    /// p_sigma of the mean's steps in units of the old sigma (Hansen's tutorial, Eqs. 43-44,
    /// with C = diag sigma^2 and mu_eff = 1 / sum w^^2 of the normalised weights), so that
    /// sigma grows while the mean travels in one direction and shrinks when it circles
    /// [our extension; issue 13]. A generation in which at most one candidate enters the
    /// update (K = 1, or the baseline's corner cases) applies no factor and leaves the path
    /// as it is. Diagonal EPHE only.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub step_size_control: bool,
    /// c_v in (0, 1], how far each variance moves towards its new estimate:
    /// sigma_i'^2 = (1 - c_v) sigma_i^2 + c_v s_i^2, with s_i^2 the estimate of Eq. 9 (or of
    /// `sigma_estimate`), before step-size control (default 1: the paper's, which replaces
    /// sigma by its estimate). From K candidates each s_i^2 scatters by about sqrt(2 / mu_eff)
    /// of itself, so with c_v = 1 the stds take a multiplicative random walk; a smaller c_v
    /// averages the estimates over about 1 / c_v generations. This is the smoothed update of
    /// the cross-entropy method (de Boer, Kroese, Mannor, Rubinstein 2005, "A tutorial on the
    /// cross-entropy method", its smoothed updating) and, with `sigma_estimate = "old_mean"`, the
    /// rank-mu update of sep-CMA-ES (Ros and Hansen 2008) [our extension; issue 20].
    /// Diagonal EPHE only.
    #[serde(
        default = "default_variance_learning_rate",
        skip_serializing_if = "is_default_variance_learning_rate"
    )]
    // (schemars leaves a skipped default out of the schema; the registry reads it here.)
    #[schemars(extend("default" = 1.0))]
    pub variance_learning_rate: f64,
    /// Mirrored sampling (default false): the candidates come in pairs 2p, 2p + 1 =
    /// eta +- sigma z_p with one z_p ~ N(0, I) per pair (Brockhoff, Auger, Hansen, Arnold,
    /// Hohm 2010, "Mirrored sampling and sequential selection for evolution strategies"; the
    /// antithetic pairs of ARS and PGPE), so the sample's mean is exactly eta and a step
    /// along one direction is judged by both its signs; N must be even [our extension;
    /// issue 20]. Diagonal EPHE only.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub mirrored: bool,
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
    /// The adaptive baseline (see [`crate::baseline`]): the candidates above b, at most K,
    /// weighted R_k - b, instead of the K best weighted R_k. None (the default): the
    /// paper's fixed K. Diagonal EPHE only; `weights` must then be `raw`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub baseline: Option<Baseline>,
}

fn default_population() -> usize {
    20
}
fn default_elite() -> usize {
    10
}
fn default_std_floor() -> f64 {
    1e-12
}
fn default_variance_learning_rate() -> f64 {
    1.0
}
fn is_default_variance_learning_rate(c: &f64) -> bool {
    *c == 1.0
}

impl EpheConfig {
    /// The paper's settings (N = 20, K = 10, raw weights, std floor 1e-12) around the given
    /// start, seed 0 (set it with [`seed`](EpheConfig::seed)).
    pub fn new(initial_mean: Vec<f64>, initial_std: impl Into<PerParam>) -> Self {
        EpheConfig {
            population: default_population(),
            elite: default_elite(),
            initial_mean,
            initial_std: initial_std.into(),
            weights: Weights::Raw,
            std_floor: default_std_floor(),
            sigma_estimate: SigmaEstimate::NewMean,
            step_size_control: false,
            variance_learning_rate: default_variance_learning_rate(),
            mirrored: false,
            seed: 0,
            minimize: false,
            bounds: None,
            baseline: None,
        }
    }

    /// Turns cumulative step-size adaptation on or off.
    pub fn step_size_control(mut self, on: bool) -> Self {
        self.step_size_control = on;
        self
    }

    /// Sets c_v, how far each variance moves towards its new estimate.
    pub fn variance_learning_rate(mut self, c: f64) -> Self {
        self.variance_learning_rate = c;
        self
    }

    /// Turns mirrored sampling on or off.
    pub fn mirrored(mut self, on: bool) -> Self {
        self.mirrored = on;
        self
    }

    /// Sets the adaptive baseline.
    pub fn baseline(mut self, baseline: Baseline) -> Self {
        self.baseline = Some(baseline);
        self
    }

    /// Sets N.
    pub fn population(mut self, n: usize) -> Self {
        self.population = n;
        self
    }

    /// Sets K.
    pub fn elite(mut self, k: usize) -> Self {
        self.elite = k;
        self
    }

    /// Sets the weighting.
    pub fn weights(mut self, w: Weights) -> Self {
        self.weights = w;
        self
    }

    /// Sets how sigma is re-estimated.
    pub fn sigma_estimate(mut self, estimate: SigmaEstimate) -> Self {
        self.sigma_estimate = estimate;
        self
    }

    crate::registry::common_setters!();

    crate::registry::checked_build!(Ephe);

    /// Builds the optimizer from checked settings, without the state checks.
    fn assemble(self) -> Result<Ephe> {
        if self.population == 0 {
            return Err(Error::EmptyPopulation);
        }
        if self.elite == 0 || self.elite > self.population {
            return Err(Error::EliteOutOfRange {
                elite: self.elite,
                population: self.population,
                hint: if self.elite == 0 {
                    "raise K to at least 1"
                } else {
                    "lower K or raise N"
                },
            });
        }
        check_mean("initial_mean", &self.initial_mean)?;
        let std = self
            .initial_std
            .positive("initial_std", self.initial_mean.len())?;
        crate::param::check_positive("std_floor", self.std_floor)?;
        let c = self.variance_learning_rate;
        if !(c > 0.0 && c <= 1.0) {
            return Err(Error::InvalidSetting(format!(
                "variance_learning_rate must lie in (0, 1] (1 is the paper's EPHE), got {c}"
            )));
        }
        if self.mirrored && !self.population.is_multiple_of(2) {
            return Err(Error::InvalidSetting(format!(
                "mirrored sampling draws candidates in pairs, so the population must be even; got {}: set it to {}",
                self.population,
                if self.population > 1 {
                    format!("{} or {}", self.population - 1, self.population + 1)
                } else {
                    "2".into()
                }
            )));
        }
        crate::param::check_sizes(self.population, self.initial_mean.len(), false)?;
        if let Some(b) = &self.bounds {
            b.resolve(&self.initial_mean)?;
        }
        if let Some(b) = &self.baseline {
            b.check()?;
            if self.weights != Weights::Raw {
                return Err(Error::InvalidSetting(
                    "with a baseline the weights are R_k - b: remove `weights` (or set it to \"raw\")".into(),
                ));
            }
        }
        Ok(Ephe {
            mean: self.initial_mean.clone(),
            std,
            history: None,
            path: None,
            core: Core::new(self),
        })
    }
}

/// The EPHE optimizer; build it from an [`EpheConfig`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ephe {
    #[serde(flatten)]
    core: Core<EpheConfig>,
    mean: Vec<f64>,
    std: Vec<f64>,
    /// The adaptive baseline's reward history (None before the first generation, and
    /// without a baseline).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    history: Option<History>,
    /// The step-size control's evolution path p_sigma (None before the first generation,
    /// and without step-size control).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    path: Option<Vec<f64>>,
}

impl Ephe {
    /// The configuration it was built from.
    pub fn config(&self) -> &EpheConfig {
        &self.core.config
    }

    /// The adaptive baseline's reward history, if any.
    pub fn history(&self) -> Option<&History> {
        self.history.as_ref()
    }

    /// Checks a deserialised state (a checkpoint) for consistency.
    ///
    /// # Errors
    /// The config's own build errors; [`Error::InvalidState`] naming what disagrees with
    /// it (the sizes, the stds, a baseline history without a baseline, the pending
    /// candidates).
    pub fn validate(&self) -> Result<()> {
        let rebuilt = self.core.config.clone().assemble()?;
        match (&self.history, &self.core.config.baseline) {
            (Some(_), None) => {
                return Err(Error::InvalidState(
                    "EPHE state: a baseline history without a baseline".into(),
                ));
            }
            (Some(h), Some(_)) if !h.is_valid() || h.generations != self.core.generation => {
                return Err(Error::InvalidState(
                    "EPHE state: the baseline history is not finite or not of this many generations".into(),
                ));
            }
            (None, Some(_)) if self.core.generation > 0 => {
                return Err(Error::InvalidState(
                    "EPHE state: the baseline history is missing".into(),
                ));
            }
            _ => {}
        }
        if let Some(p) = &self.path
            && (!self.core.config.step_size_control
                || p.len() != self.mean.len()
                || p.iter().any(|v| !v.is_finite()))
        {
            return Err(Error::InvalidState(
                "EPHE state: an evolution path without step-size control, of the wrong length or not finite".into(),
            ));
        }
        self.core
            .check(rebuilt.core.config.population, &self.mean, Some(&self.std))
    }
}

/// Draws theta_n = eta + sigma * z_n, z_n ~ N(0, I), from the stream (seed, generation, n).
pub(crate) fn sample_gaussian(
    seed: u64,
    generation: u64,
    mean: &[f64],
    std: &[f64],
    out: &mut Candidates,
) {
    for (n, row) in out.iter_mut().enumerate() {
        let mut rng = seed::rng(seed, &[Stream::Sample as u64, generation, n as u64]);
        for ((t, &m), &s) in row.iter_mut().zip(mean).zip(std) {
            let z: f64 = StandardNormal.sample(&mut rng);
            *t = m + s * z;
        }
    }
}

/// Mirrored pairs: candidates 2p and 2p + 1 are eta + sigma * z_p and eta - sigma * z_p,
/// z_p ~ N(0, I) from the stream (seed, generation, p) (PGPE's symmetric layout).
pub(crate) fn sample_mirrored(
    seed: u64,
    generation: u64,
    mean: &[f64],
    std: &[f64],
    out: &mut Candidates,
) {
    for p in 0..out.len() / 2 {
        let mut rng = seed::rng(seed, &[Stream::Sample as u64, generation, p as u64]);
        for (i, (&m, &s)) in mean.iter().zip(std).enumerate() {
            let z: f64 = StandardNormal.sample(&mut rng);
            let step = s * z;
            out.get_mut(2 * p)[i] = m + step;
            out.get_mut(2 * p + 1)[i] = m - step;
        }
    }
}

impl Rule for Ephe {
    /// eta, sigma, the baseline's history and the evolution path after the update.
    type Next = (Vec<f64>, Vec<f64>, Option<History>, Option<Vec<f64>>);

    fn core(&self) -> &Core<EpheConfig> {
        &self.core
    }

    fn core_mut(&mut self) -> &mut Core<EpheConfig> {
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

    /// Algorithm box: draw theta_i^n ~ N(eta_i, sigma_i^2) for all i, n = 1..N.
    fn sample(&mut self) -> Candidates {
        let (config, generation) = (&self.core.config, self.core.generation);
        let mut c = Candidates::zeros(config.population, self.mean.len());
        if config.mirrored {
            sample_mirrored(config.seed, generation, &self.mean, &self.std, &mut c);
        } else {
            sample_gaussian(config.seed, generation, &self.mean, &self.std, &mut c);
        }
        c
    }

    fn update(&self, candidates: &Candidates, returns: &[f64]) -> Result<Step<Self::Next>> {
        // "Select K best trajectories from the sorted R(h^n)".
        let order = ranking(returns);
        let (elite, weights, threshold, history) = match &self.core.config.baseline {
            None => {
                let k = self.core.config.elite;
                let weights = elite_weights(self.core.config.weights, returns, &order, k)?;
                (&order[..k], weights, returns[order[k - 1]], None)
            }
            Some(b) => {
                // The candidates above the baseline, at most K, weighted R_k - b.
                let base = b.value(self.history.as_ref(), returns);
                let history = b.updated(self.history.as_ref(), returns);
                if !(base.is_finite() && history.is_valid()) {
                    return Err(Error::BadReturns(
                        "the returns are too large for the baseline's history (their mean or variance overflows f64); rescale them".into(),
                    ));
                }
                let above = order.iter().take_while(|&&n| returns[n] > base).count();
                let count = above.min(self.core.config.elite);
                let elite = &order[..count];
                let s =
                    crate::optimizer::pow2_scale(elite.iter().map(|&n| returns[n]).chain([base]));
                let weights: Vec<f64> = elite.iter().map(|&n| returns[n] * s - base * s).collect();
                (elite, weights, base, Some(history))
            }
        };
        let weight_sum: f64 = weights.iter().sum();
        let with_baseline = self.core.config.baseline.is_some();
        let (mean, std) = match elite.len() {
            // The baseline's corner cases: nothing above it (no update), or one candidate
            // (the mean moves to it; one sample has no spread, so sigma stays). A fixed
            // K = 1 keeps the paper's rule (sigma falls to its floor).
            0 => (self.mean.clone(), self.std.clone()),
            1 if with_baseline => (candidates.get(elite[0]).to_vec(), self.std.clone()),
            _ => {
                let mean = weighted_mean(candidates, elite, &weights, weight_sum);
                let std = self.weighted_std(candidates, elite, &weights, weight_sum, &mean);
                (mean, std)
            }
        };
        let (std, path) = if self.core.config.step_size_control && elite.len() > 1 {
            let normalised: Vec<f64> = weights.iter().map(|w| w / weight_sum).collect();
            let (std, path) = self.step_size(&mean, std, &normalised);
            (std, Some(path))
        } else {
            (std, self.path.clone())
        };
        check_update("ephe", &mean, &std)?;
        Ok(Step {
            mean: mean.clone(),
            std: Some(std.clone()),
            next: (mean, std, history, path),
            details: Details::Ephe(EpheDetails {
                elite_threshold: threshold,
                weight_sum: if weights.is_empty() {
                    0.0
                } else {
                    relative_weight_sum(&weights, weight_sum)
                },
            }),
            best: Some(order[0]),
        })
    }

    fn commit(&mut self, (mean, std, history, path): Self::Next) {
        self.mean = mean;
        self.std = std;
        self.history = history;
        self.path = path;
    }
}

impl Ephe {
    /// Cumulative step-size adaptation (see [`EpheConfig::step_size_control`]): the new
    /// stds and path from the new mean, the stds of Eq. 9 and the normalised weights.
    fn step_size(&self, mean: &[f64], std: Vec<f64>, weights: &[f64]) -> (Vec<f64>, Vec<f64>) {
        let n = mean.len() as f64;
        let mu_eff = 1.0 / weights.iter().map(|w| w * w).sum::<f64>();
        let c_sigma = (mu_eff + 2.0) / (n + mu_eff + 5.0);
        let d_sigma = 1.0 + 2.0 * (((mu_eff - 1.0) / (n + 1.0)).sqrt() - 1.0).max(0.0) + c_sigma;
        let chi_n = n.sqrt() * (1.0 - 1.0 / (4.0 * n) + 1.0 / (21.0 * n * n));
        let coef = (c_sigma * (2.0 - c_sigma) * mu_eff).sqrt();
        let zero = vec![0.0; mean.len()];
        let old = self.path.as_deref().unwrap_or(&zero);
        // p' = (1 - c_sigma) p + sqrt(c_sigma (2 - c_sigma) mu_eff) (eta' - eta) / sigma
        // (Eq. 43 with C^(-1/2) = diag(1 / sigma)).
        let path: Vec<f64> = old
            .iter()
            .zip(mean.iter().zip(&self.mean).zip(&self.std))
            .map(|(p, ((new, m), s))| (1.0 - c_sigma) * p + coef * (new - m) / s)
            .collect();
        let norm = path.iter().map(|v| v * v).sum::<f64>().sqrt();
        // sigma_i' = sigma_i^(Eq. 9) exp((c_sigma / d_sigma) (||p'|| / E||N(0, I)|| - 1))
        // (Eq. 44), at least the floor.
        let factor = ((c_sigma / d_sigma) * (norm / chi_n - 1.0)).exp();
        let floor = self.core.config.std_floor;
        let std = std.into_iter().map(|s| (s * factor).max(floor)).collect();
        (std, path)
    }

    /// Eq. (9), second line, around the new mean eta_i:
    /// sigma_i = sqrt(sum_k R_k (theta_i^k - eta_i)^2 / sum_k R_k); or around the old mean,
    /// or divided by 1 - sum w^^2 (see SigmaEstimate); at least the floor.
    fn weighted_std(
        &self,
        candidates: &Candidates,
        elite: &[usize],
        weights: &[f64],
        weight_sum: f64,
        mean: &[f64],
    ) -> Vec<f64> {
        let estimate = self.core.config.sigma_estimate;
        let centre = estimate.centre(&self.mean, mean);
        let mut std = vec![0.0; self.mean.len()];
        for (&n, &w) in elite.iter().zip(weights) {
            for ((v, &t), &m) in std.iter_mut().zip(candidates.get(n)).zip(centre) {
                *v += w * (t - m) * (t - m);
            }
        }
        let floor = self.core.config.std_floor;
        let correction = estimate.correction(weights, weight_sum);
        let c = self.core.config.variance_learning_rate;
        std.iter_mut().zip(&self.std).for_each(|(v, &s)| {
            let estimate = *v / weight_sum / correction;
            // c_v = 1 is the paper's: sigma is replaced by its estimate; otherwise
            // sigma'^2 = (1 - c_v) sigma^2 + c_v s^2 (see `variance_learning_rate`).
            let variance = if c == 1.0 {
                estimate
            } else {
                (1.0 - c) * s * s + c * estimate
            };
            *v = variance.sqrt().max(floor);
        });
        std
    }
}

/// Eq. (9), first line: eta_i = sum_k R_k theta_i^k / sum_k R_k over the elite, with
/// `weights` the R_k in rank order. (Accumulated row by row for contiguous access; the
/// order of the sum is the rank, so permuting the candidates changes no bit.)
pub(crate) fn weighted_mean(
    candidates: &Candidates,
    elite: &[usize],
    weights: &[f64],
    weight_sum: f64,
) -> Vec<f64> {
    let mut mean = vec![0.0; candidates.dim()];
    for (&n, &w) in elite.iter().zip(weights) {
        for (m, &t) in mean.iter_mut().zip(candidates.get(n)) {
            *m += w * t;
        }
    }
    mean.iter_mut().for_each(|m| *m /= weight_sum);
    mean
}

/// The sum of the weights divided by the largest one, in [1, K]: how many candidates
/// effectively carry the update (independent of the weights' common scale).
pub(crate) fn relative_weight_sum(weights: &[f64], weight_sum: f64) -> f64 {
    weight_sum / weights.iter().fold(0.0f64, |m, &w| m.max(w))
}

/// Rejects an EPHE update whose mean or std is not finite, or from which the next
/// generation's sampling could overflow: a distribution that has genuinely diverged.
pub(crate) fn check_update(method: &'static str, mean: &[f64], std: &[f64]) -> Result<()> {
    let hint = "the candidates are too far apart for f64 arithmetic; rescale the parameters or restart from a smaller initial_std";
    if let Some(index) = mean.iter().position(|m| !m.is_finite()) {
        return Err(Error::Diverged {
            method,
            index,
            hint,
        });
    }
    match crate::optimizer::unsampleable(mean, std.iter().copied()) {
        None => Ok(()),
        Some(index) => Err(Error::Diverged {
            method,
            index,
            hint,
        }),
    }
}

/// The weights of the elite `order[..k]`, in that order, each multiplied by the same power
/// of two (see [`pow2_scale`](crate::optimizer::pow2_scale)) so that the largest lies in
/// [0.5, 1).
///
/// Eq. (9) divides by the sum of the weights, so a common factor cancels: the update is
/// bit for bit the one from unscaled weights wherever those do not overflow, and finite
/// returns can no longer overflow the sums.
pub(crate) fn elite_weights(
    mode: Weights,
    returns: &[f64],
    order: &[usize],
    k: usize,
) -> Result<Vec<f64>> {
    let elite = &order[..k];
    let base = returns[order[k.min(order.len() - 1)]];
    let involved = elite.iter().map(|&n| returns[n]);
    let s = match mode {
        Weights::Raw => crate::optimizer::pow2_scale(involved),
        Weights::Shifted => crate::optimizer::pow2_scale(involved.chain([base])),
        Weights::Rank => 1.0,
    };
    match mode {
        Weights::Raw => {
            if let Some(&index) = elite.iter().find(|&&n| returns[n] <= 0.0) {
                return Err(Error::NonPositiveReturn {
                    index,
                    value: returns[index],
                });
            }
            Ok(elite.iter().map(|&n| returns[n] * s).collect())
        }
        Weights::Shifted => {
            // Scaled before the subtraction, so R_k - R_(K+1) cannot overflow either.
            let base = base * s;
            let w: Vec<f64> = elite.iter().map(|&n| returns[n] * s - base).collect();
            if w.iter().all(|&x| x == 0.0) {
                Ok(vec![1.0; k])
            } else {
                Ok(w)
            }
        }
        Weights::Rank => {
            let top = (k as f64 + 0.5).ln();
            Ok((1..=k).map(|rank| top - (rank as f64).ln()).collect())
        }
    }
}

/// EPHE's figures of one generation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EpheDetails {
    /// The K-th best return: the smallest return that entered the update.
    pub elite_threshold: f64,
    /// Sum of the elite's weights divided by the largest of them: from 1 (one candidate
    /// carries the update) to K (all weigh the same). Only the weights' ratios enter
    /// Eq. 9, so this is scale-free and always finite.
    pub weight_sum: f64,
}

impl crate::optimizer::MethodDetails for EpheDetails {
    fn figures(&self) -> Vec<f64> {
        vec![self.elite_threshold, self.weight_sum]
    }
}

impl crate::registry::Settings for EpheConfig {
    crate::registry::common_settings!(bounds);
    fn needs_positive_returns(&self) -> bool {
        // (A full-covariance config with a baseline is refused when it is built.)
        self.weights == Weights::Raw && self.baseline.is_none()
    }
    fn scale_std(&mut self, factor: f64) {
        self.initial_std = self.initial_std.scaled(factor);
    }
    fn scale_population(&mut self, factor: usize) -> Option<()> {
        self.population = self.population.checked_mul(factor)?;
        self.elite = self.elite.checked_mul(factor)?;
        Some(())
    }
}

impl crate::registry::Method for Ephe {
    type Config = EpheConfig;
    const NAME: &'static str = "ephe";
    const CLASS: &'static str = "EPHE";
    const SUMMARY: &'static str = "EPHE (Wang, Uchibe and Doya 2016): N candidates from a diagonal Gaussian; the K best, weighted by their returns, set the new mean and std (Eq. 9); no learning rate.";
    const ARGUMENTS: &'static [&'static str] = &["initial_mean", "initial_std"];
    fn build(config: EpheConfig) -> Result<Self> {
        config.build()
    }
    fn config(&self) -> &EpheConfig {
        Ephe::config(self)
    }
    fn validate(&self) -> Result<()> {
        Ephe::validate(self)
    }
    fn example() -> EpheConfig {
        EpheConfig::new(vec![0.0; 2], 1.0)
    }
}
