//! CMA-ES (Hansen and Ostermeier 2001; as in Hansen, "The CMA Evolution Strategy: A
//! Tutorial", arXiv:1604.00772, 2016), ask/tell: the method the paper likens EPHE to and
//! names for comparison (section 5).
//!
//! Like EPHE it averages the best of N samples with rank weights; unlike EPHE it adapts a
//! global step size sigma by cumulative step-size adaptation (the evolution path p_sigma) and
//! the covariance by a rank-one (p_c) and a rank-mu update, which keeps it from collapsing
//! before it arrives. Returns are maximised. Defaults are the tutorial's (its Table 1):
//! lambda = 4 + floor(3 ln n), mu = floor(lambda / 2), w'_i = ln((lambda + 1) / 2) - ln i,
//! with the **active** covariance update by default (the tutorial's Eqs. 49-53 and 47: the
//! lambda - mu worst candidates enter the update of C with negative weights, which shrinks
//! C along directions that proved bad). Its c_mu is pycma 4.x's (the tutorial's with
//! pycma's rank-mu offset 1/4 in the numerator), so that the weights equal pycma's default
//! (`CMA_active=True`) ones; the step-size constants c_sigma and d_sigma are the
//! tutorial's. `active = false` is the positive-only variant exactly as before this option
//! existed (Table 1 of the 2016 tutorial, weights on the mu best only), which is what
//! state files of format 1 resume with.
//!
//! **Lazy eigendecomposition** (the tutorial's section B.2): C = B D^2 B' is decomposed
//! (after C has been kept exactly symmetric, tiny negative eigenvalues clamped at 0) only
//! when `ask` finds it due, that is when at least `decomposition_gap` generations have
//! passed since the last decomposition; in between, sampling (Eqs. 38-40) and C^(-1/2)
//! (Eq. 43, and the active update's Eq. 46) use the last B and D, while C itself is updated
//! every generation (Eq. 47). The default gap is pycma's `1 / (10 n (c_1 + c_mu))` below
//! [`FAER_FROM`] = 64 dimensions (under one generation there with the default lambda, so C
//! is decomposed every generation exactly as before) and purecma's five times longer
//! `0.5 / (n (c_1 + c_mu))` from 64 on (see `default_gap`); `decomposition_wait` sets it,
//! and `decomposition_wait = 0` decomposes every generation at any dimension.
//!
//! **Two arithmetic paths, one algorithm.** Below [`FAER_FROM`] dimensions the products are
//! loops in a fixed order (nalgebra's solver decomposes C), which keep the bits of earlier
//! versions; from 64 on, faer's eigensolver decomposes C and the sampling, C^(-1/2) and the
//! update of C run as faer's matrix products (`products`), one thread.
//!
//! **sep-CMA-ES** (Ros and Hansen 2008, `diagonal = true`): C is diagonal, only its n
//! variances are learnt, with c_1 and c_mu multiplied by (n + 2) / 3 (c_mu at most 1 - c_1);
//! sampling and the update are O(n) per candidate and nothing is decomposed.
//!
//! A checkpoint stores C, the paths, sigma, the mean and the schedule's last decomposition
//! (its generation, B and D, packed losslessly), so that loading one decomposes nothing (an
//! O(n^3) eigendecomposition, 20 to 50 ms at n = 256, was most of an `ephe ask` or `ephe
//! tell` there) and the run continues bit for bit; the strategy parameters and the reported
//! stds are derived. A loaded B and D are checked for their sizes, finite values, D >= 0,
//! unit columns and a sampling range within f64, not for being C's eigenvectors (an O(n^3)
//! check). Older states load too: those of the first lazy version (which stored the
//! decomposed C, `decomposed_at` and `decomposed_covariance`) are decomposed from that C
//! when they are loaded, those from before the lazy schedule when they are next needed,
//! which is what that version did every generation; either is written in the new form.
//!
//! ```
//! use ephe::{CmaesConfig, Optimizer};
//! // A narrow valley along theta_0 = theta_1, the optimum at (1, 1).
//! let f = |t: &[f64]| (-(50.0 * (t[0] - t[1]).powi(2) + (t[0] + t[1] - 2.0).powi(2))).exp();
//! let mut opt = CmaesConfig::new(vec![0.0, 0.0], 1.0).seed(3).build()?;
//! for _ in 0..150 {
//!     let r: Vec<f64> = opt.ask().iter().map(f).collect();
//!     opt.tell(&r)?;
//! }
//! assert!((opt.mean()[0] - 1.0).abs() < 1e-3 && (opt.mean()[1] - 1.0).abs() < 1e-3);
//! # Ok::<(), ephe::Error>(())
//! ```

use crate::error::{Error, Result};
use crate::methods::shell::{Core, Rule, Step};
use crate::optimizer::{Details, Dropped, ranking};
use crate::param::{Candidates, PerParam, check_mean};
use crate::seed::{self, Stream};
use nalgebra::{DMatrix, DVector};
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

mod products;

/// The settings of CMA-ES; [`build`](CmaesConfig::build) validates them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct CmaesConfig {
    /// lambda, candidates per generation (>= 2; default 4 + floor(3 ln n)).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub population: Option<usize>,
    /// m_0, the initial mean.
    pub initial_mean: Vec<f64>,
    /// The initial standard deviation per parameter: sigma_0 = its mean, and
    /// C_0 = diag((std_i / sigma_0)^2), so that the first samples have these stds.
    pub initial_std: PerParam,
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
    /// The active covariance update, with negative weights for the lambda - mu worst
    /// candidates (default `true`); `false` is the positive-only update.
    #[serde(default = "active_by_default")]
    pub active: bool,
    /// sep-CMA-ES (Ros and Hansen 2008): a diagonal C with the faster learning rates c_1 and
    /// c_mu times (n + 2) / 3; O(n) per candidate (default `false`: the full C).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub diagonal: bool,
    /// Generations that must pass between two eigendecompositions of C (finite, >= 0;
    /// default pycma's `1 / (10 n (c_1 + c_mu))` below 64 dimensions, purecma's
    /// `0.5 / (n (c_1 + c_mu))` from 64 on, see the module doc); 0 decomposes every
    /// generation. Ignored by sep-CMA-ES.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub decomposition_wait: Option<f64>,
}

fn active_by_default() -> bool {
    true
}

/// Marks a CMA-ES config written before the `active` setting existed (a JSON object with
/// `method = "cmaes"` or without a tag, and no `active` key) as positive-only, the update
/// it was written with.
pub(crate) fn keep_positive_update(config: &mut serde_json::Value) {
    let Some(object) = config.as_object_mut() else {
        return;
    };
    let tag = object.get("method").and_then(serde_json::Value::as_str);
    if matches!(tag, None | Some("cmaes")) && !object.contains_key("active") {
        object.insert("active".into(), serde_json::Value::Bool(false));
    }
}

impl CmaesConfig {
    /// The tutorial's defaults around `initial_mean` with `initial_std`, seed 0 (set it
    /// with [`seed`](CmaesConfig::seed)).
    pub fn new(initial_mean: Vec<f64>, initial_std: impl Into<PerParam>) -> Self {
        CmaesConfig {
            population: None,
            initial_mean,
            initial_std: initial_std.into(),
            seed: 0,
            minimize: false,
            bounds: None,
            active: true,
            diagonal: false,
            decomposition_wait: None,
        }
    }

    /// Chooses sep-CMA-ES (`true`: a diagonal C, Ros and Hansen 2008) or the full C
    /// (`false`, the default).
    pub fn diagonal(mut self, diagonal: bool) -> Self {
        self.diagonal = diagonal;
        self
    }

    /// Sets the generations between two eigendecompositions of C (0: every generation).
    pub fn decomposition_wait(mut self, generations: f64) -> Self {
        self.decomposition_wait = Some(generations);
        self
    }

    /// Chooses the active covariance update (`true`, the default) or the positive-only one.
    pub fn active(mut self, active: bool) -> Self {
        self.active = active;
        self
    }

    /// Sets lambda.
    pub fn population(mut self, n: usize) -> Self {
        self.population = Some(n);
        self
    }

    crate::registry::common_setters!();

    /// lambda: the configured population or the tutorial's default.
    pub fn lambda(&self) -> usize {
        let n = self.initial_mean.len().max(1) as f64;
        self.population
            .unwrap_or(4 + (3.0 * n.ln()).floor() as usize)
    }

    /// Checks every setting and builds the optimizer.
    ///
    /// # Errors
    /// [`Error::PopulationTooSmall`] for lambda < 2; [`Error::TooLarge`] for a full C of
    /// more than [`MAX_FULL_DIM`] parameters or too many values; [`Error::InvalidSetting`]
    /// for a `decomposition_wait` that is negative or not finite, or an `initial_std` that
    /// would sample beyond f64; the errors of [`PerParam::positive`] for `initial_std`, and
    /// [`Error::EmptyMean`], [`Error::NotFinite`] or [`Error::InvalidBounds`] for the mean
    /// and the bounds.
    pub fn build(self) -> Result<Cmaes> {
        self.check()?;
        let n = self.initial_mean.len();
        let std = self.initial_std.positive("initial_std", n)?;
        let sigma = std.iter().sum::<f64>() / n as f64;
        let variances: Vec<f64> = std.iter().map(|s| (s / sigma).powi(2)).collect();
        let (covariance, variances) = if self.diagonal {
            (Vec::new(), variances)
        } else {
            let mut c = DMatrix::zeros(n, n);
            for i in 0..n {
                c[(i, i)] = variances[i];
            }
            (c.as_slice().to_vec(), Vec::new())
        };
        Cmaes::assemble(
            CmaesState {
                mean: self.initial_mean.clone(),
                sigma,
                covariance,
                variances,
                decomposition: None,
                decomposed_at: None,
                decomposed_covariance: None,
                path_sigma: vec![0.0; n],
                path_c: vec![0.0; n],
                covariance_definite_xxh3: None,
                core: Core::new(self),
                basis: Dropped,
                scales: Dropped,
                std: Dropped,
                params: Dropped,
            },
            false,
        )
        .map_err(crate::error::as_setting)
    }

    /// Checks every setting but the stds; returns lambda.
    fn check(&self) -> Result<usize> {
        check_mean("initial_mean", &self.initial_mean)?;
        let n = self.initial_mean.len();
        let default = CmaesConfig::new(self.initial_mean.clone(), 1.0).lambda();
        if let Some(population) = self.population {
            if population < 2 {
                return Err(Error::PopulationTooSmall {
                    population,
                    default,
                });
            }
            crate::param::check_sizes(population, n, !self.diagonal)?;
        } else {
            crate::param::check_sizes(default, n, !self.diagonal)?;
        }
        if !self.diagonal && n > MAX_FULL_DIM {
            return Err(Error::TooLarge {
                name: "number of parameters of CMA-ES with a full C",
                value: n as u128,
                max: MAX_FULL_DIM as u128,
                hint: "set diagonal = true (sep-CMA-ES) for this many parameters: a full C's state file holds C and its eigenvectors, about 16 n^2 bytes, and state files are read up to 512 MiB",
            });
        }
        if let Some(wait) = self.decomposition_wait
            && !(wait.is_finite() && wait >= 0.0)
        {
            return Err(Error::InvalidSetting(format!(
                "decomposition_wait must be finite and >= 0 (generations; 0 decomposes C every generation), not {wait}"
            )));
        }
        if let Some(b) = &self.bounds {
            b.resolve(&self.initial_mean)?;
        }
        Ok(self.lambda())
    }
}

/// The most parameters of CMA-ES with a full C: its state file (C's lower triangle and the
/// eigenvectors B, packed in base64: about 16 n^2 bytes) must stay readable within
/// [`crate::files::MAX_STATE_BYTES`] (512 MiB), with room for the pending candidates.
pub const MAX_FULL_DIM: usize = 5000;

/// The strategy parameters of the tutorial's Table 1 for dimension n and population lambda.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Parameters {
    /// mu, the number of parents.
    pub mu: usize,
    /// The recombination weights w_1..w_mu (sum 1, decreasing).
    pub weights: Vec<f64>,
    /// The active update's weights w_(mu+1)..w_lambda of the worse candidates (<= 0,
    /// Eq. 53); empty for the positive-only update.
    pub negative_weights: Vec<f64>,
    /// mu_eff = 1 / sum w_i^2.
    pub mu_eff: f64,
    /// c_sigma.
    pub c_sigma: f64,
    /// d_sigma.
    pub d_sigma: f64,
    /// c_c.
    pub c_c: f64,
    /// c_1 (the tutorial's Eq. 57; times (n + 2) / 3 for sep-CMA-ES, Ros and Hansen 2008).
    pub c_1: f64,
    /// c_mu (Eq. 57 with pycma's offset; times (n + 2) / 3 for sep-CMA-ES, at most 1 - c_1).
    pub c_mu: f64,
    /// E||N(0, I)|| ~ sqrt(n) (1 - 1/(4n) + 1/(21 n^2)).
    pub chi_n: f64,
    /// The generations between two eigendecompositions of C: `decomposition_wait`, or
    /// the default of the module doc (pycma's below 64 dimensions, purecma's from 64 on;
    /// the tutorial's section B.2). Unused by sep-CMA-ES.
    pub decomposition_gap: f64,
}

impl Parameters {
    /// The defaults for dimension `n` and population `lambda`, with the active update's
    /// negative weights or without (see the module doc), for the full C.
    pub fn new(n: usize, lambda: usize, active: bool) -> Self {
        Parameters::of(n, lambda, active, false, None)
    }

    /// The parameters of a config: [`new`](Parameters::new)'s, or sep-CMA-ES's when
    /// `diagonal` (c_1 and c_mu times (n + 2) / 3, Ros and Hansen 2008, section 2; c_mu at
    /// most 1 - c_1), with the decomposition gap `wait` or pycma's default.
    pub fn of(n: usize, lambda: usize, active: bool, diagonal: bool, wait: Option<f64>) -> Self {
        let nf = n as f64;
        let mu = lambda / 2;
        // w'_i = ln((lambda + 1) / 2) - ln i, i = 1..lambda (Eq. 49).
        let raw: Vec<f64> = (1..=lambda)
            .map(|i| ((lambda as f64 + 1.0) / 2.0).ln() - (i as f64).ln())
            .collect();
        let total: f64 = raw[..mu].iter().sum();
        // The positive weights sum to 1 (Eq. 53, first case).
        let weights: Vec<f64> = raw[..mu].iter().map(|w| w / total).collect();
        // mu_eff = (sum w'_i)^2 / sum w'_i^2 over the mu best (Eq. 50).
        let mu_eff = 1.0 / weights.iter().map(|w| w * w).sum::<f64>();
        let c_sigma = (mu_eff + 2.0) / (nf + mu_eff + 5.0);
        let d_sigma = 1.0 + 2.0 * (((mu_eff - 1.0) / (nf + 1.0)).sqrt() - 1.0).max(0.0) + c_sigma;
        let c_c = (4.0 + mu_eff / nf) / (nf + 4.0 + 2.0 * mu_eff / nf);
        let mut c_1 = 2.0 / ((nf + 1.3).powi(2) + mu_eff);
        // Eq. 57 with alpha_mu = 2; the active update adds pycma's rank-mu offset 1/4.
        let offset = if active { 0.25 } else { 0.0 };
        let mut c_mu_raw =
            2.0 * (offset + mu_eff - 2.0 + 1.0 / mu_eff) / ((nf + 2.0).powi(2) + mu_eff);
        if diagonal {
            // sep-CMA-ES: c'_cov = (n + 2) / 3 c_cov (Ros and Hansen 2008).
            let speed = (nf + 2.0) / 3.0;
            c_1 *= speed;
            c_mu_raw *= speed;
        }
        let c_mu = (1.0 - c_1).min(c_mu_raw);
        let chi_n = nf.sqrt() * (1.0 - 1.0 / (4.0 * nf) + 1.0 / (21.0 * nf * nf));
        let negative_weights = if active && lambda > mu {
            // w_i = w'_i min(alpha_mu-, alpha_mueff-, alpha_posdef-) / sum |w'_j-| for the
            // worse lambda - mu (Eqs. 50-53).
            let worse = &raw[mu..];
            let abs_sum: f64 = worse.iter().map(|w| w.abs()).sum();
            let squares: f64 = worse.iter().map(|w| w * w).sum();
            if abs_sum > 0.0 {
                let mu_eff_minus = abs_sum * abs_sum / squares;
                let alpha_mu = 1.0 + c_1 / c_mu;
                let alpha_mu_eff = 1.0 + 2.0 * mu_eff_minus / (mu_eff + 2.0);
                let alpha_posdef = (1.0 - c_1 - c_mu) / (nf * c_mu);
                let scale = alpha_mu.min(alpha_mu_eff).min(alpha_posdef) / abs_sum;
                worse.iter().map(|w| w * scale).collect()
            } else {
                vec![0.0; worse.len()]
            }
        } else {
            Vec::new()
        };
        Parameters {
            mu,
            weights,
            negative_weights,
            mu_eff,
            c_sigma,
            d_sigma,
            c_c,
            c_1,
            c_mu,
            chi_n,
            decomposition_gap: wait.unwrap_or(default_gap(n, c_1 + c_mu)),
        }
    }
}

/// The default generations between two eigendecompositions for dimension `n` and
/// c_1 + c_mu = `rates`: below [`FAER_FROM`] dimensions pycma's 1 / (10 n (c_1 + c_mu))
/// (its `updatecovwait` default, also the tutorial's MATLAB code, in evaluations lambda
/// times that), which is under one generation there with the default lambda, so C is
/// decomposed every generation, as in every earlier version; from [`FAER_FROM`] on
/// Hansen's purecma.py's 0.5 / (n (c_1 + c_mu)) (its `lazy_gap_evals`, "chosen such that
/// eig takes 2 times the time of tell in >= 20-D"), five times pycma's, where the
/// O(n^3) decomposition would otherwise be most of a generation's cost. The evaluations it
/// costs are measured against pycma's in `crates/ephe/bench/cmaes_lazy_gap.py`.
fn default_gap(n: usize, rates: f64) -> f64 {
    let nf = n as f64;
    if n >= FAER_FROM {
        0.5 / (nf * rates)
    } else {
        1.0 / (10.0 * nf * rates)
    }
}

/// CMA-ES; build it from a [`CmaesConfig`].
///
/// Its serde form is [`CmaesState`]'s: loading one checks it as strictly as
/// [`CmaesConfig::build`] checks a config, and derives the rest.
#[derive(Debug, Clone, Deserialize)]
#[serde(try_from = "CmaesState")]
pub struct Cmaes {
    state: CmaesState,
    /// Derived from the config.
    params: Parameters,
    /// sigma sqrt(C_ii), for reports; derived.
    std: Vec<f64>,
}

/// What a CMA-ES checkpoint holds: everything that cannot be derived.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CmaesState {
    /// The config, the generation counter and the pending candidates.
    #[serde(flatten)]
    pub(crate) core: Core<CmaesConfig>,
    /// m.
    pub mean: Vec<f64>,
    /// sigma.
    pub sigma: f64,
    /// C, n x n (symmetric, so row- and column-major alike); stored packed. Empty for
    /// sep-CMA-ES, whose C is `variances`.
    #[serde(with = "crate::packed")]
    pub covariance: Vec<f64>,
    /// sep-CMA-ES's diagonal C (its n variances); empty for the full C.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub variances: Vec<f64>,
    /// The lazy schedule's last decomposition: the B and D that candidates are sampled
    /// with. `None` when nothing was decomposed yet, for sep-CMA-ES, and in states written
    /// before the lazy schedule: then C is decomposed when it is next needed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub decomposition: Option<Box<Decomposition>>,
    /// The first lazy version's schedule, the generation of the last decomposition: read,
    /// and converted into `decomposition` on load.
    #[serde(default, skip_serializing)]
    pub decomposed_at: Option<u64>,
    /// The first lazy version's C of generation `decomposed_at` when it was older than
    /// `covariance`: read, decomposed on load.
    #[serde(default, skip_serializing, with = "crate::packed::optional")]
    pub decomposed_covariance: Option<Vec<f64>>,
    /// p_sigma.
    pub path_sigma: Vec<f64>,
    /// p_c.
    pub path_c: Vec<f64>,
    /// The fingerprint written with a full C (`crate::packed::lower_xxh3`, the xxh3-128 of
    /// its packed bytes): C is positive definite when a state is written (made so by the
    /// update, or found so by a Cholesky factorisation on load), and a load that finds C
    /// bit for bit unchanged skips that factorisation (O(n^3), about 0.5 ms at n = 256,
    /// in every `ephe ask` and `tell`). A C without it, or changed since, is factorised.
    /// Read and taken on load: `None` in memory.
    #[serde(default, skip_serializing)]
    pub covariance_definite_xxh3: Option<String>,
    /// Derived values older versions stored (B, D, the stds, the strategy parameters):
    /// read and dropped.
    #[serde(default, skip_serializing)]
    pub basis: Dropped,
    /// See `basis`.
    #[serde(default, skip_serializing)]
    pub scales: Dropped,
    /// See `basis`.
    #[serde(default, skip_serializing)]
    pub std: Dropped,
    /// See `basis`.
    #[serde(default, skip_serializing)]
    pub params: Dropped,
}

/// One decomposition of the lazy schedule: C_g = B D^2 B' for the C of generation g.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Decomposition {
    /// g, the generation whose C this decomposes.
    pub generation: u64,
    /// B, the eigenvectors of C_g as columns, n x n column-major (packed).
    #[serde(with = "crate::packed::dense")]
    pub basis: Vec<f64>,
    /// D, the square roots of its eigenvalues (packed).
    #[serde(with = "crate::packed::dense")]
    pub scales: Vec<f64>,
}

/// From this dimension on, C is decomposed by faer's symmetric eigensolver, candidates
/// are sampled and C^(-1/2) and C's update computed by faer's matrix products (all in one
/// thread), and the default decomposition gap is purecma's; below it nalgebra's solver and
/// loops in a fixed order, which keep the results of earlier versions bit for bit (the
/// cart-pole's and the robot's policies; the pendulum's 256 parameters take the faer path,
/// so CMA-ES's runs there differ from earlier versions'). The threshold is the crate's one
/// ([`crate::linalg`]).
pub use crate::linalg::FAER_FROM;

impl Decomposition {
    /// B and D of the symmetric n x n matrix `c` of generation `generation` (rounding can
    /// make a tiny eigenvalue negative: it is clamped at 0).
    fn of(n: usize, c: &[f64], generation: u64) -> Decomposition {
        let (eigenvalues, basis) = crate::linalg::symmetric_eigen(c, n);
        Decomposition {
            generation,
            scales: eigenvalues.iter().map(|&v| v.max(0.0).sqrt()).collect(),
            basis,
        }
    }

    /// Checks a loaded decomposition against its state: the sizes, D >= 0, B's columns of
    /// unit length, a generation not after `generation`, and x = m + sigma B D z within
    /// f64 for |z| up to the sampling bound.
    fn check(&self, n: usize, generation: u64, mean: &[f64], sigma: f64) -> Result<()> {
        let bad = |what: &str| {
            Err(Error::InvalidState(format!(
                "CMA-ES state: decomposition: {what}; remove the `decomposition` key to have C decomposed afresh"
            )))
        };
        if self.basis.len() != n * n || self.scales.len() != n {
            return bad(&format!("B must be {n} x {n} and D hold {n} values"));
        }
        if self.generation > generation {
            return bad(&format!(
                "its generation {} is after the current one, {generation}",
                self.generation
            ));
        }
        if self.scales.iter().any(|&d| d < 0.0) {
            return bad("D must be >= 0");
        }
        // Eigenvectors from the solver have unit length to within about n ulps.
        if let Some(j) = self
            .basis
            .chunks_exact(n.max(1))
            .position(|column| (column.iter().map(|b| b * b).sum::<f64>() - 1.0).abs() > 1e-8)
        {
            return bad(&format!("column {j} of B is not of unit length"));
        }
        // |(B D z)_i| <= sum_j |B_ij| D_j |z|_max: summed column by column (B is
        // column-major), so that B is read in order, each row's sum still over j in order.
        let mut sums = vec![-0.0; n];
        for (column, d) in self.basis.chunks_exact(n.max(1)).zip(&self.scales) {
            for (sum, b) in sums.iter_mut().zip(column) {
                *sum += b.abs() * d;
            }
        }
        let spread = sums.into_iter().map(|s| sigma * s);
        if let Some(i) = crate::optimizer::unsampleable(mean, spread) {
            return bad(&format!(
                "mean[{i}] would be sampled beyond the range of f64"
            ));
        }
        Ok(())
    }
}

crate::optimizer::checkpointed_as!(Cmaes, CmaesState);

impl Cmaes {
    /// The configuration it was built from.
    pub fn config(&self) -> &CmaesConfig {
        &self.state.core.config
    }

    /// The strategy parameters in use.
    pub fn parameters(&self) -> &Parameters {
        &self.params
    }

    /// The global step size sigma.
    pub fn sigma(&self) -> f64 {
        self.state.sigma
    }

    /// The covariance matrix C (column-major; sigma^2 C is the sampling covariance). Empty
    /// for sep-CMA-ES: see [`variances`](Cmaes::variances).
    pub fn covariance(&self) -> &[f64] {
        &self.state.covariance
    }

    /// The diagonal of C (for sep-CMA-ES, all of C).
    pub fn variances(&self) -> Vec<f64> {
        let n = self.state.mean.len();
        (0..n).map(|i| self.c_ii(i)).collect()
    }

    /// The generation whose C the B and D in use decompose (the lazy schedule's last
    /// decomposition; `None` before the first and for sep-CMA-ES).
    pub fn decomposed_at(&self) -> Option<u64> {
        self.state.decomposition.as_ref().map(|d| d.generation)
    }

    /// The lazy schedule's last decomposition (B and D, the generation of the C they
    /// decompose); `None` before the first and for sep-CMA-ES.
    pub fn decomposition(&self) -> Option<&Decomposition> {
        self.state.decomposition.as_deref()
    }

    /// The fingerprint a state is written with (see
    /// [`CmaesState::covariance_definite_xxh3`]): that of the full C; none for sep-CMA-ES.
    fn covariance_fingerprint(&self) -> Option<String> {
        let n = self.state.mean.len();
        (!self.state.core.config.diagonal)
            .then(|| crate::packed::lower_xxh3(&self.state.covariance, n))
    }

    /// C_ii.
    fn c_ii(&self, i: usize) -> f64 {
        let st = &self.state;
        if st.core.config.diagonal {
            st.variances[i]
        } else {
            st.covariance[i * st.mean.len() + i]
        }
    }

    /// Checks a state (the config, sizes, finite and symmetric C with a positive diagonal,
    /// positive sigma, paths, a sampling range within f64, pending candidates, the lazy
    /// schedule) and derives the strategy parameters and the stds; a state of the first
    /// lazy version has its B and D derived (the only eigendecomposition a load runs).
    fn from_parts(mut state: CmaesState) -> Result<Cmaes> {
        let n = state.mean.len();
        let bad = |what: &str| Err(Error::InvalidState(format!("CMA-ES state: {what}")));
        let (at, old) = (state.decomposed_at, state.decomposed_covariance.as_ref());
        if state.decomposition.is_some() {
            if state.core.config.diagonal {
                return bad("sep-CMA-ES (diagonal) decomposes nothing: no decomposition");
            }
            if at.is_some() || old.is_some() {
                return bad(
                    "decomposed_at and decomposed_covariance (an older form) beside decomposition",
                );
            }
        }
        match at {
            None if old.is_some() => {
                return bad("decomposed_covariance without decomposed_at");
            }
            Some(_) if state.core.config.diagonal => {
                return bad("sep-CMA-ES (diagonal) decomposes nothing: no decomposed_at");
            }
            Some(g) if g > state.core.generation => {
                return bad("decomposed_at is after the current generation");
            }
            Some(g) if (g < state.core.generation) != old.is_some() => {
                return bad(
                    "decomposed_covariance is needed exactly when decomposed_at is before the current generation",
                );
            }
            _ => {}
        }
        if let Some(c) = old {
            check_covariance(n, c, true).map_err(|e| {
                Error::InvalidState(format!("CMA-ES state: decomposed_covariance: {e}"))
            })?;
        }
        let legacy = state.decomposed_covariance.take();
        let fingerprint = state.covariance_definite_xxh3.take();
        if fingerprint.is_some() && state.core.config.diagonal {
            return bad("sep-CMA-ES (diagonal) has no full C: no covariance_definite_xxh3");
        }
        let unchanged =
            crate::packed::matches_lower_xxh3(fingerprint.as_deref(), &state.covariance, n)
                .map_err(|e| Error::InvalidState(format!("CMA-ES state: {e}")))?;
        let mut opt = Cmaes::assemble(state, !unchanged)?;
        if let Some(at) = opt.state.decomposed_at.take() {
            // The first lazy version's schedule: decomposed here (from 64 dimensions on by
            // faer, where that version used nalgebra: the same B and D to rounding, not to
            // the bit), then checked as a stored one is.
            let c = legacy.as_deref().unwrap_or(&opt.state.covariance);
            opt.state.decomposition = Some(Box::new(Decomposition::of(n, c, at)));
        }
        if let Some(d) = &opt.state.decomposition {
            d.check(
                n,
                opt.state.core.generation,
                &opt.state.mean,
                opt.state.sigma,
            )?;
        } else if !opt.state.core.config.diagonal && opt.state.core.pending.is_some() {
            // Candidates handed out by a version that decomposed every generation (a state
            // without the schedule) were drawn with the current C's B and D.
            opt.decompose();
        }
        Ok(opt)
    }

    /// [`from_parts`](Cmaes::from_parts) without the schedule, and with the
    /// positive-definiteness check only when `check_definite` (a state from outside whose C
    /// does not match its fingerprint; built and updated ones are by construction, and a
    /// matching fingerprint says C is one of those).
    fn assemble(state: CmaesState, check_definite: bool) -> Result<Cmaes> {
        let lambda = state.core.config.check()?;
        let n = state.core.config.initial_mean.len();
        state.core.config.initial_std.positive("initial_std", n)?;
        let bad = |what: &str| Err(Error::InvalidState(format!("CMA-ES state: {what}")));
        let (full, diagonal) = if state.core.config.diagonal {
            (0, n)
        } else {
            (n * n, 0)
        };
        let lens = [
            (state.covariance.len(), full),
            (state.variances.len(), diagonal),
            (state.path_sigma.len(), n),
            (state.path_c.len(), n),
        ];
        if lens.iter().any(|(a, b)| a != b) {
            return bad("the covariance or a path has the wrong size");
        }
        if !(state.sigma.is_finite() && state.sigma > 0.0) {
            return bad("sigma must be finite and > 0");
        }
        if state
            .path_sigma
            .iter()
            .chain(&state.path_c)
            .any(|v| !v.is_finite())
        {
            return bad("the covariance and the paths must be finite");
        }
        if state.core.config.diagonal {
            if state.variances.iter().any(|v| !v.is_finite()) {
                return bad("the covariance and the paths must be finite");
            }
            if state.variances.iter().any(|&v| v <= 0.0) {
                return bad("the covariance's diagonal must be > 0");
            }
        } else {
            check_covariance(n, &state.covariance, check_definite)
                .map_err(|e| Error::InvalidState(format!("CMA-ES state: {e}")))?;
        }
        let c_ii = |i: usize| {
            if state.core.config.diagonal {
                state.variances[i]
            } else {
                state.covariance[i * n + i]
            }
        };
        let std: Vec<f64> = (0..n).map(|i| state.sigma * c_ii(i).sqrt()).collect();
        // |(B D z)_i| <= sqrt(n C_ii) |z|_max, so this bounds every coordinate's draw.
        let spread = std.iter().map(|s| s * (n as f64).sqrt());
        state.core.check(lambda, &state.mean, Some(&std))?;
        if let Some(i) = crate::optimizer::unsampleable(&state.mean, spread) {
            return bad(&format!(
                "mean[{i}] would be sampled beyond the range of f64"
            ));
        }
        let config = &state.core.config;
        Ok(Cmaes {
            params: Parameters::of(
                n,
                lambda,
                config.active,
                config.diagonal,
                config.decomposition_wait,
            ),
            std,
            state,
        })
    }

    /// Checks a deserialised state (a checkpoint) for consistency. Deserialisation
    /// already checks everything, so this succeeds for every `Cmaes` that exists.
    ///
    /// # Errors
    /// None: deserialisation checks everything (see [`Cmaes`]); kept so that every
    /// optimizer has the same checkpoint API.
    pub fn validate(&self) -> Result<()> {
        Ok(())
    }

    /// Whether `ask` decomposes C now: nothing is decomposed yet, or at least
    /// `decomposition_gap` generations (and at least one) have passed since the last
    /// decomposition (pycma's `GaussFullSampler.update_now`).
    fn decomposition_due(&self) -> bool {
        match &self.state.decomposition {
            Some(d) => {
                let since = self.state.core.generation - d.generation;
                since > 0 && since as f64 >= self.params.decomposition_gap
            }
            None => true,
        }
    }

    /// Decomposes the current C (C = B D^2 B', the tutorial's Eq. 38) and records it in the
    /// schedule.
    fn decompose(&mut self) {
        let n = self.state.mean.len();
        self.state.decomposition = Some(Box::new(Decomposition::of(
            n,
            &self.state.covariance,
            self.state.core.generation,
        )));
    }

    /// sep-CMA-ES's tell: the tutorial's Eqs. 41-47 with a diagonal C (Ros and Hansen
    /// 2008): C^(-1/2) y = y / sqrt(diag C), and only the diagonal of Eq. 47 is kept.
    fn tell_diagonal(&self, returns: &[f64]) -> Result<Step<Cmaes>> {
        let st = &self.state;
        let candidates = st.core.pending.as_ref().expect("checked by check_tell");
        let n = st.mean.len();
        let p = &self.params;
        let order = ranking(returns);
        let sigma = st.sigma;
        let d: Vec<f64> = st.variances.iter().map(|v| v.sqrt()).collect();
        let inv = |y: &[f64]| -> Vec<f64> { y.iter().zip(&d).map(|(y, d)| y / d).collect() };
        let ranked = p.mu + p.negative_weights.len();
        let ys: Vec<Vec<f64>> = order[..ranked]
            .iter()
            .map(|&k| {
                candidates
                    .get(k)
                    .iter()
                    .zip(&st.mean)
                    .map(|(x, m)| (x - m) / sigma)
                    .collect()
            })
            .collect();
        // y_w (Eq. 41) and m' = m + sigma y_w (Eq. 42).
        let mut y_w = vec![0.0; n];
        for (y, &w) in ys.iter().zip(&p.weights) {
            for (a, b) in y_w.iter_mut().zip(y) {
                *a += b * w;
            }
        }
        let mean: Vec<f64> = st
            .mean
            .iter()
            .zip(&y_w)
            .map(|(m, y)| m + sigma * y)
            .collect();
        // p_sigma (Eq. 43), sigma (Eq. 44), h_sigma and p_c (Eq. 45).
        let ps_coef = (p.c_sigma * (2.0 - p.c_sigma) * p.mu_eff).sqrt();
        let path_sigma: Vec<f64> = st
            .path_sigma
            .iter()
            .zip(inv(&y_w))
            .map(|(ps, v)| (1.0 - p.c_sigma) * ps + ps_coef * v)
            .collect();
        let ps_norm = path_sigma.iter().map(|v| v * v).sum::<f64>().sqrt();
        let new_sigma = sigma * ((p.c_sigma / p.d_sigma) * (ps_norm / p.chi_n - 1.0)).exp();
        let h = self.h_sigma(ps_norm);
        let pc_coef = h * (p.c_c * (2.0 - p.c_c) * p.mu_eff).sqrt();
        let path_c: Vec<f64> = st
            .path_c
            .iter()
            .zip(&y_w)
            .map(|(pc, y)| (1.0 - p.c_c) * pc + pc_coef * y)
            .collect();
        // The diagonal of Eq. 47, with the active update's rescaled negative weights (Eq. 46).
        let delta = (1.0 - h) * p.c_c * (2.0 - p.c_c);
        let negative =
            self.negative_updates(&order, |i| inv(&ys[i]).iter().map(|v| v * v).sum::<f64>());
        let decay = self.decay(&negative);
        let factor = 1.0 + p.c_1 * delta - p.c_1 - decay;
        let mut variances: Vec<f64> = st
            .variances
            .iter()
            .zip(&path_c)
            .map(|(c, pc)| c * factor + (pc * pc) * p.c_1)
            .collect();
        for (y, &w) in ys.iter().zip(&p.weights) {
            let coef = p.c_mu * w;
            for (c, v) in variances.iter_mut().zip(y) {
                *c += (v * v) * coef;
            }
        }
        for &(i, w, norm2) in &negative {
            let coef = p.c_mu * w * n as f64 / norm2;
            for (c, v) in variances.iter_mut().zip(&ys[i]) {
                *c += (v * v) * coef;
            }
        }
        let update = Update {
            mean,
            sigma: new_sigma,
            covariance: Vec::new(),
            variances,
            path_sigma,
            path_c,
        };
        self.finish(update, returns, &order, ps_norm)
    }

    /// h_sigma of Eq. 45: 1 unless ||p_sigma|| is large (then p_c stalls), as a factor.
    fn h_sigma(&self, ps_norm: f64) -> f64 {
        let (p, n) = (&self.params, self.state.mean.len());
        let g = (self.state.core.generation + 1) as f64;
        let h_sigma = ps_norm / (1.0 - (1.0 - p.c_sigma).powf(2.0 * g)).sqrt()
            < (1.4 + 2.0 / (n as f64 + 1.0)) * p.chi_n;
        if h_sigma { 1.0 } else { 0.0 }
    }

    /// The active update's terms (Eq. 47 with all lambda weights): for the worse
    /// candidates `ys[mu..]`, their index i in `ys`, weight w_i and ||C^(-1/2) y_i||^2
    /// (`norm2(i)`), by which the weight is rescaled to w_i n / ||C^(-1/2) y_i||^2 (Eq. 46).
    /// A clipped candidate is not a draw from N(m, sigma^2 C), so the rescaling does not
    /// bound its effect: it would shrink C along the box's faces until sigma diverges.
    /// Such candidates, and a y_i at the mean (no direction), get weight 0, in the sum of
    /// the factor too, so that the update stays neutral in expectation [our choice].
    fn negative_updates(
        &self,
        order: &[usize],
        norm2: impl Fn(usize) -> f64,
    ) -> Vec<(usize, f64, f64)> {
        let (st, p) = (&self.state, &self.params);
        let candidates = st.core.pending.as_ref().expect("checked by check_tell");
        let faces =
            crate::bounds::resolved(st.core.config.bounds.as_ref(), &st.core.config.initial_mean);
        let mut negative = Vec::new();
        for (i, (&w, &k)) in p.negative_weights.iter().zip(&order[p.mu..]).enumerate() {
            if faces.as_ref().is_some_and(|f| f.touches(candidates.get(k))) {
                continue;
            }
            let norm2 = norm2(p.mu + i);
            if norm2 > 0.0 {
                negative.push((p.mu + i, w, norm2));
            }
        }
        negative
    }

    /// c_mu sum_j w_j, the rank-mu part of the factor of C in Eq. 47 (c_mu for the
    /// positive-only update, whose weights sum to 1).
    fn decay(&self, negative: &[(usize, f64, f64)]) -> f64 {
        let p = &self.params;
        if p.negative_weights.is_empty() {
            p.c_mu
        } else {
            let total: f64 = p
                .weights
                .iter()
                .chain(negative.iter().map(|(_, w, _)| w))
                .sum();
            p.c_mu * total
        }
    }

    /// The next generation's state from `update` (nothing pending, no decomposition yet),
    /// checked as strictly as a loaded one (an overflowed C, sigma or mean is an error and
    /// leaves this optimizer unchanged), and the report's figures.
    fn finish(
        &self,
        update: Update,
        returns: &[f64],
        order: &[usize],
        ps_norm: f64,
    ) -> Result<Step<Cmaes>> {
        let st = &self.state;
        let p = &self.params;
        let new_sigma = update.sigma;
        let next = CmaesState {
            core: Core {
                config: st.core.config.clone(),
                generation: st.core.generation + 1,
                pending: None,
            },
            mean: update.mean,
            sigma: update.sigma,
            covariance: update.covariance,
            variances: update.variances,
            decomposition: None,
            decomposed_at: None,
            decomposed_covariance: None,
            path_sigma: update.path_sigma,
            path_c: update.path_c,
            covariance_definite_xxh3: None,
            basis: Dropped,
            scales: Dropped,
            std: Dropped,
            params: Dropped,
        };
        let next = Cmaes::assemble(next, false).map_err(|e| match e {
            // Name the real cause (an overflow, C no longer positive definite, ...).
            Error::InvalidState(cause) => Error::InvalidState(format!(
                "{cause}; this update was refused and the optimizer is unchanged (rescale the parameters or lower initial_std)"
            )),
            other => other,
        })?;
        Ok(Step {
            mean: next.state.mean.clone(),
            std: Some(next.std.clone()),
            next,
            details: Details::Cmaes(CmaesDetails {
                elite_threshold: returns[order[p.mu - 1]],
                sigma: new_sigma,
                path_ratio: ps_norm / p.chi_n,
            }),
            best: Some(order[0]),
        })
    }
}

/// What one tell computes (the tutorial's Eqs. 42-47): the next m, sigma, C (full, or
/// sep-CMA-ES's diagonal as `variances`) and the two paths.
struct Update {
    mean: Vec<f64>,
    sigma: f64,
    covariance: Vec<f64>,
    variances: Vec<f64>,
    path_sigma: Vec<f64>,
    path_c: Vec<f64>,
}

/// Checks a full C: n x n, finite, exactly symmetric, a positive diagonal, and, when
/// `definite`, positive definite (by a Cholesky factorisation, O(n^3)).
fn check_covariance(n: usize, c: &[f64], definite: bool) -> std::result::Result<(), String> {
    if c.len() != n * n {
        return Err("the covariance or a path has the wrong size".into());
    }
    if c.iter().any(|v| !v.is_finite()) {
        return Err("the covariance and the paths must be finite".into());
    }
    if !crate::linalg::is_symmetric(c, n) {
        return Err("the covariance must be symmetric".into());
    }
    if (0..n).any(|i| c[i * n + i] <= 0.0) {
        return Err("the covariance's diagonal must be > 0".into());
    }
    // A C that is not positive definite has no real B D (its negative eigenvalues would be
    // clamped to 0 and the search would silently lose directions). Checked on states read
    // from outside, unless C matches the fingerprint it was written with; the update keeps
    // C positive definite (the active update's negative weights are rescaled for it), so
    // `tell` skips the O(n^3) cost.
    if definite && !crate::linalg::positive_definite(c, n) {
        return Err("the covariance is not positive definite".into());
    }
    Ok(())
}

impl Rule for Cmaes {
    /// The next generation's optimizer, before the schedule's B and D are carried over.
    type Next = Cmaes;

    fn core(&self) -> &Core<CmaesConfig> {
        &self.state.core
    }

    fn core_mut(&mut self) -> &mut Core<CmaesConfig> {
        &mut self.state.core
    }

    fn centre(&self) -> &[f64] {
        &self.state.mean
    }

    fn spread(&self) -> Option<&[f64]> {
        Some(&self.std)
    }

    fn candidate_count(&self) -> usize {
        self.state.core.config.lambda()
    }

    /// x_k = m + sigma B D z_k, z_k ~ N(0, I) from the stream (seed, generation, k)
    /// (the tutorial's Eqs. 38-40), with the B and D of the last decomposition, which runs
    /// first when the lazy schedule finds it due; sep-CMA-ES: x_k = m + sigma D z_k with
    /// D = sqrt(diag C) (Ros and Hansen 2008).
    fn refresh(&mut self) -> bool {
        let due = !self.state.core.config.diagonal && self.decomposition_due();
        if due {
            self.decompose();
        }
        due
    }

    fn sample(&mut self) -> Candidates {
        let diagonal = self.state.core.config.diagonal;
        self.refresh();
        let (n, lambda) = (self.state.mean.len(), self.state.core.config.lambda());
        let (seed, generation) = (self.state.core.config.seed, self.state.core.generation);
        let (d, b): (Vec<f64>, Option<&[f64]>) = if diagonal {
            (
                self.state.variances.iter().map(|v| v.sqrt()).collect(),
                None,
            )
        } else {
            let eigen = self.state.decomposition.as_ref().expect("decomposed above");
            (eigen.scales.clone(), Some(&eigen.basis))
        };
        let (mean, sigma) = (&self.state.mean, self.state.sigma);
        let mut c = Candidates::zeros(lambda, n);
        let draw = |k: usize, dz: &mut [f64]| {
            let mut rng = seed::rng(seed, &[Stream::Sample as u64, generation, k as u64]);
            for (j, v) in dz.iter_mut().enumerate() {
                let z: f64 = StandardNormal.sample(&mut rng);
                *v = d[j] * z;
            }
        };
        match b {
            Some(b) if n >= FAER_FROM => {
                // Y = B (D Z) for the whole generation in one product, written into the
                // candidates (row k is column k of the n x lambda Y).
                let mut dz = vec![0.0; n * lambda];
                for (k, column) in dz.chunks_exact_mut(n).enumerate() {
                    draw(k, column);
                }
                products::basis_times(b, n, &dz, c.as_mut_slice());
                for row in c.iter_mut() {
                    for (x, m) in row.iter_mut().zip(mean) {
                        *x = m + sigma * *x;
                    }
                }
            }
            _ => {
                let mut dz = vec![0.0; n];
                let mut y = vec![0.0; n];
                for (k, row) in c.iter_mut().enumerate() {
                    draw(k, &mut dz);
                    match b {
                        None => y.copy_from_slice(&dz),
                        Some(b) => {
                            // y = B (D z), column by column: y_i = sum_j B_ij (D z)_j
                            // summed over j in order, as the row-by-row dot product
                            // did, but reading B contiguously.
                            y.fill(-0.0);
                            for (column, &s) in b.chunks_exact(n).zip(&dz) {
                                for (v, &b) in y.iter_mut().zip(column) {
                                    *v += b * s;
                                }
                            }
                        }
                    }
                    for ((x, m), v) in row.iter_mut().zip(mean).zip(&y) {
                        *x = m + sigma * v;
                    }
                }
            }
        }
        c
    }

    /// sigma max(|p_c,i|, sqrt(C_ii)), pycma's TolX quantity.
    fn tolx_scales(&self) -> Option<Vec<f64>> {
        let st = &self.state;
        Some(
            (0..st.mean.len())
                .map(|i| st.sigma * st.path_c[i].abs().max(self.c_ii(i).sqrt()))
                .collect(),
        )
    }

    /// (max D / min D)^2 of the current C = B D^2 B' (computed afresh, not the lazy B and D).
    /// sep-CMA-ES: lambda n. Full: the sampling and the rank-mu update, about 2 lambda n^2,
    /// and the eigendecomposition, about 10 n^3, once every `decomposition_gap`
    /// generations.
    fn work(&self) -> f64 {
        let (n, lambda) = (self.state.mean.len() as f64, self.candidate_count() as f64);
        if self.state.core.config.diagonal {
            lambda * n
        } else {
            2.0 * lambda * n * n + 10.0 * n.powi(3) / self.params.decomposition_gap.max(1.0)
        }
    }

    fn covariance_condition(&self) -> Option<f64> {
        let n = self.state.mean.len();
        let (lo, hi) = if self.state.core.config.diagonal {
            self.state
                .variances
                .iter()
                .fold((f64::INFINITY, 0.0f64), |(l, h), &v| (l.min(v), h.max(v)))
        } else {
            DMatrix::from_column_slice(n, n, &self.state.covariance)
                .symmetric_eigenvalues()
                .iter()
                .fold((f64::INFINITY, 0.0f64), |(l, h), &v| (l.min(v), h.max(v)))
        };
        Some(if lo > 0.0 { hi / lo } else { f64::INFINITY })
    }

    /// The tutorial's Eqs. 41-47 (see the module doc), with C^(-1/2) = B D^-1 B' from the
    /// B and D the candidates were sampled with.
    fn update(&self, _candidates: &Candidates, returns: &[f64]) -> Result<Step<Cmaes>> {
        if self.state.core.config.diagonal {
            return self.tell_diagonal(returns);
        }
        let eigen = self
            .state
            .decomposition
            .as_ref()
            .expect("ask decomposes, and a loaded state with candidates pending has B and D");
        let st = &self.state;
        let candidates = st.core.pending.as_ref().expect("checked by check_tell");
        let n = st.mean.len();
        let p = &self.params;
        let order = ranking(returns);
        let sigma = st.sigma;
        // y_i = (x_i:lambda - m) / sigma for the mu best; y_w = sum w_i y_i (Eq. 41).
        // The active update also needs the lambda - mu worse candidates' y_i.
        let ranked = p.mu + p.negative_weights.len();
        let ys: Vec<DVector<f64>> = order[..ranked]
            .iter()
            .map(|&k| {
                DVector::from_iterator(
                    n,
                    candidates
                        .get(k)
                        .iter()
                        .zip(&st.mean)
                        .map(|(x, m)| (x - m) / sigma),
                )
            })
            .collect();
        let mut y_w = DVector::zeros(n);
        for (y, &w) in ys.iter().zip(&p.weights) {
            y_w += y * w;
        }
        // m' = m + sigma y_w (Eq. 42, c_m = 1).
        let mean: Vec<f64> = st
            .mean
            .iter()
            .zip(y_w.iter())
            .map(|(m, y)| m + sigma * y)
            .collect();
        // C^(-1/2) y_w = B D^-1 B' y_w. On the matrix path D^-1 B' is applied to y_w and
        // the worse y_i at once (their ||C^(-1/2) y_i||^2 = ||D^-1 B' y_i||^2, B being
        // orthogonal, for the active update below).
        let (b, d) = (&eigen.basis, &eigen.scales);
        let matrix = n >= FAER_FROM;
        let mut worse_norms = Vec::new();
        let c_inv_sqrt_y = if matrix {
            let mut columns = y_w.as_slice().to_vec();
            for y in &ys[p.mu..] {
                columns.extend_from_slice(y.as_slice());
            }
            let white = products::whitened(b, d, &columns);
            worse_norms = white[n..]
                .chunks_exact(n)
                .map(|w| w.iter().map(|v| v * v).sum::<f64>())
                .collect();
            let mut out = vec![0.0; n];
            products::basis_times(b, n, &white[..n], &mut out);
            DVector::from_vec(out)
        } else {
            inverse_sqrt(b, d, y_w.as_slice())
        };
        // p_sigma (Eq. 43) and sigma (Eq. 44).
        let ps_coef = (p.c_sigma * (2.0 - p.c_sigma) * p.mu_eff).sqrt();
        let path_sigma: Vec<f64> = st
            .path_sigma
            .iter()
            .zip(c_inv_sqrt_y.iter())
            .map(|(ps, v)| (1.0 - p.c_sigma) * ps + ps_coef * v)
            .collect();
        let ps_norm = path_sigma.iter().map(|v| v * v).sum::<f64>().sqrt();
        let new_sigma = sigma * ((p.c_sigma / p.d_sigma) * (ps_norm / p.chi_n - 1.0)).exp();
        // h_sigma (the stall of p_c when ||p_sigma|| is large) and p_c (Eq. 45).
        let h = self.h_sigma(ps_norm);
        let pc_coef = h * (p.c_c * (2.0 - p.c_c) * p.mu_eff).sqrt();
        let path_c: Vec<f64> = st
            .path_c
            .iter()
            .zip(y_w.iter())
            .map(|(pc, y)| (1.0 - p.c_c) * pc + pc_coef * y)
            .collect();
        // C' = (1 + c_1 delta(h) - c_1 - c_mu sum w_j) C + c_1 p_c p_c' + c_mu sum w_i y_i y_i'
        // (Eq. 47; delta(h) = (1 - h) c_c (2 - c_c)); the active update's negative weights
        // are rescaled to w_i n / ||C^(-1/2) y_i||^2 (Eq. 46).
        let delta = (1.0 - h) * p.c_c * (2.0 - p.c_c);
        let negative = self.negative_updates(&order, |i| {
            if matrix {
                worse_norms[i - p.mu]
            } else {
                inverse_sqrt(b, d, ys[i].as_slice()).norm_squared()
            }
        });
        let decay = self.decay(&negative);
        let factor = 1.0 + p.c_1 * delta - p.c_1 - decay;
        let mut terms: Vec<(&[f64], f64)> = Vec::with_capacity(ranked);
        for (y, &w) in ys.iter().zip(&p.weights) {
            terms.push((y.as_slice(), p.c_mu * w));
        }
        for &(i, w, norm2) in &negative {
            terms.push((ys[i].as_slice(), p.c_mu * w * n as f64 / norm2));
        }
        let c_old = &st.covariance;
        let c = if matrix {
            // factor C + c_1 p_c p_c' + sum coef_i y_i y_i' as one rank-(k + 1) product on
            // the lower triangle, mirrored.
            let mut c: Vec<f64> = c_old.iter().map(|o| o * factor).collect();
            let mut vectors = path_c.clone();
            let mut weighted: Vec<f64> = path_c.iter().map(|v| v * p.c_1).collect();
            for &(y, coef) in &terms {
                vectors.extend_from_slice(y);
                weighted.extend(y.iter().map(|v| v * coef));
            }
            products::add_outer_products(&mut c, n, &weighted, &vectors);
            c
        } else {
            // The rank-one and rank-mu terms, one rank-one update after the other on the
            // lower triangle (each entry gets the same operations in the same order as the
            // sum of outer products did), then mirrored: C stays exactly symmetric.
            let mut c = vec![0.0; n * n];
            for i in 0..n {
                let row = &mut c[i * n..i * n + i + 1];
                let (old, pci) = (&c_old[i * n..i * n + i + 1], path_c[i]);
                for ((v, &o), &pcj) in row.iter_mut().zip(old).zip(&path_c) {
                    *v = o * factor + (pci * pcj) * p.c_1;
                }
                for &(y, coef) in &terms {
                    let yi = y[i];
                    for (v, &yj) in row.iter_mut().zip(y) {
                        *v += (yi * yj) * coef;
                    }
                }
                // Keep C exactly symmetric against rounding ((C + C') / 2, as before).
                for v in row.iter_mut() {
                    *v = (*v + *v) * 0.5;
                }
            }
            // Row i's first i + 1 entries (c[i n + j], j <= i) onto the other triangle.
            crate::linalg::mirror_rows(&mut c, n);
            c
        };
        let update = Update {
            mean,
            sigma: new_sigma,
            covariance: c,
            variances: Vec::new(),
            path_sigma,
            path_c,
        };
        self.finish(update, returns, &order, ps_norm)
    }

    fn commit(&mut self, next: Cmaes) {
        // The schedule goes on with the same B and D (sep-CMA-ES has none).
        let decomposition = self.state.decomposition.take();
        *self = next;
        self.state.decomposition = decomposition;
    }
}

/// C^(-1/2) y = B D^-1 B' y (a zero scale, from a clamped rounding error, maps to 0), B
/// column-major. Both products sum over the columns in order, term by term, as
/// nalgebra's matrix-vector product did before (the same bits), without forming B'.
fn inverse_sqrt(basis: &[f64], scales: &[f64], y: &[f64]) -> DVector<f64> {
    let n = scales.len();
    let mut out = vec![0.0; n];
    if n == 0 {
        return DVector::from_vec(out);
    }
    // (B' y)_j / D_j: column j of B against y.
    let scaled: Vec<f64> = basis
        .chunks_exact(n)
        .zip(scales)
        .map(|(column, d)| {
            let dot = column[1..]
                .iter()
                .zip(&y[1..])
                .fold(y[0] * column[0], |acc, (b, v)| v * b + acc);
            if *d > 0.0 { dot / d } else { 0.0 }
        })
        .collect();
    // B (D^-1 B' y): the columns of B weighted by it, added in order.
    for (k, (column, &s)) in basis.chunks_exact(n).zip(&scaled).enumerate() {
        for (o, &b) in out.iter_mut().zip(column) {
            *o = if k == 0 { s * b } else { s * b + *o };
        }
    }
    DVector::from_vec(out)
}

/// CMA-ES's figures of one generation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CmaesDetails {
    /// The mu-th best return: the smallest that entered the update.
    pub elite_threshold: f64,
    /// The global step size after the update.
    pub sigma: f64,
    /// ||p_sigma|| / E||N(0, I)||: above 1 sigma grows, below it shrinks.
    pub path_ratio: f64,
}

impl crate::optimizer::MethodDetails for CmaesDetails {
    fn figures(&self) -> Vec<f64> {
        vec![self.elite_threshold, self.sigma, self.path_ratio]
    }
}

impl crate::registry::Settings for CmaesConfig {
    crate::registry::common_settings!(bounds);
    fn scale_std(&mut self, factor: f64) {
        self.initial_std = self.initial_std.scaled(factor);
    }
    fn scale_population(&mut self, factor: usize) -> Option<()> {
        self.population = Some(self.lambda().checked_mul(factor)?);
        Some(())
    }
}

impl crate::registry::Method for Cmaes {
    type Config = CmaesConfig;
    const NAME: &'static str = "cmaes";
    const CLASS: &'static str = "CMAES";
    const SUMMARY: &'static str = "CMA-ES (Hansen's tutorial, arXiv:1604.00772) with the active covariance update and pycma's lazy eigendecomposition; sep-CMA-ES (Ros and Hansen 2008) with diagonal = true.";
    const ARGUMENTS: &'static [&'static str] = &["initial_mean", "initial_std"];
    fn build(config: CmaesConfig) -> Result<Self> {
        config.build()
    }
    fn config(&self) -> &CmaesConfig {
        Cmaes::config(self)
    }
    fn validate(&self) -> Result<()> {
        Cmaes::validate(self)
    }
    fn example() -> CmaesConfig {
        CmaesConfig::new(vec![0.0; 2], 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// B D^2 B' against C, and B' B against I, entry by entry.
    fn errors(n: usize, c: &[f64], d: &Decomposition) -> (f64, f64) {
        let b = |i: usize, j: usize| d.basis[j * n + i];
        let (mut reconstruction, mut orthogonality) = (0.0f64, 0.0f64);
        for i in 0..n {
            for j in 0..n {
                let bdb: f64 = (0..n)
                    .map(|k| b(i, k) * d.scales[k].powi(2) * b(j, k))
                    .sum();
                reconstruction = reconstruction.max((bdb - c[i * n + j]).abs());
                let btb: f64 = (0..n).map(|k| b(k, i) * b(k, j)).sum();
                orthogonality = orthogonality.max((btb - if i == j { 1.0 } else { 0.0 }).abs());
            }
        }
        (reconstruction, orthogonality)
    }

    #[test]
    fn both_eigensolvers_decompose_c() {
        // A symmetric positive definite C on each side of FAER_FROM.
        for n in [FAER_FROM - 1, FAER_FROM, 100] {
            let c = crate::linalg::tests::spd(n);
            let d = Decomposition::of(n, &c, 7);
            assert_eq!((d.generation, d.basis.len(), d.scales.len()), (7, n * n, n));
            let (reconstruction, orthogonality) = errors(n, &c, &d);
            assert!(
                reconstruction < 1e-12 && orthogonality < 1e-12,
                "n = {n}: {reconstruction:e}, {orthogonality:e}"
            );
            // The same C gives the same bits.
            assert_eq!(Decomposition::of(n, &c, 7), d);
        }
    }

    /// `refresh_for_ask` decomposes exactly when the lazy schedule is due (generations 0,
    /// 3, 6 with a wait of 3), says so, and changes nothing else: the ask after it draws
    /// the bits an ask without it draws, and the run goes on as one that never called it.
    /// With candidates pending, and for sep-CMA-ES, it does nothing.
    #[test]
    fn refresh_for_ask_decomposes_when_due_and_changes_no_draw() {
        use crate::Optimizer;
        for diagonal in [false, true] {
            let config = CmaesConfig::new(vec![0.5; 6], 0.3)
                .decomposition_wait(3.0)
                .diagonal(diagonal);
            let (mut refreshed, mut plain) =
                (config.clone().build().unwrap(), config.build().unwrap());
            for g in 0..8u64 {
                let before = refreshed.state.clone();
                let did = refreshed.refresh_for_ask();
                assert_eq!(did, !diagonal && g % 3 == 0, "generation {g}");
                if did {
                    assert_eq!(refreshed.decomposed_at(), Some(g));
                    let mut undone = refreshed.state.clone();
                    undone.decomposition.clone_from(&before.decomposition);
                    assert_eq!(undone, before, "only the decomposition changed");
                } else {
                    assert_eq!(refreshed.state, before, "generation {g}");
                }
                assert!(!refreshed.refresh_for_ask(), "done already at {g}");
                let asked = refreshed.ask().clone();
                assert_eq!(&asked, plain.ask(), "generation {g}");
                assert!(!refreshed.refresh_for_ask(), "pending at {g}");
                let returns: Vec<f64> = (0..asked.len())
                    .map(|i| ((i * 5 + g as usize) % 7) as f64)
                    .collect();
                refreshed.tell(&returns).unwrap();
                plain.tell(&returns).unwrap();
                assert_eq!(refreshed.state, plain.state, "generation {g}");
            }
        }
    }
}
