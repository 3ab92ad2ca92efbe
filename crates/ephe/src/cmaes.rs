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
//! state files of format 1 resume with. The eigendecomposition of C (nalgebra's symmetric
//! eigen solver) is computed when it is needed: once per generation, when sampling or
//! updating from a C it has not decomposed yet. A checkpoint stores only what cannot be derived
//! (C, the paths, sigma, the mean): B, D, the strategy parameters and the reported stds are
//! derived again when it is loaded.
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
use crate::optimizer::{
    Details, Dropped, Optimizer, Report, ReturnStats, check_state, check_tell, oriented, ranking,
};
use crate::param::{Candidates, PerParam, check_mean};
use crate::seed::{self, Stream};
use nalgebra::{DMatrix, DVector};
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// The settings of CMA-ES; [`build`](CmaesConfig::build) validates them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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
        }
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

    crate::param::common_setters!();

    /// lambda: the configured population or the tutorial's default.
    pub fn lambda(&self) -> usize {
        let n = self.initial_mean.len().max(1) as f64;
        self.population
            .unwrap_or(4 + (3.0 * n.ln()).floor() as usize)
    }

    /// Checks every setting and builds the optimizer.
    pub fn build(self) -> Result<Cmaes> {
        self.check()?;
        let n = self.initial_mean.len();
        let std = self.initial_std.positive("initial_std", n)?;
        let sigma = std.iter().sum::<f64>() / n as f64;
        let mut c = DMatrix::zeros(n, n);
        for i in 0..n {
            c[(i, i)] = (std[i] / sigma).powi(2);
        }
        Cmaes::assemble(
            CmaesState {
                mean: self.initial_mean.clone(),
                sigma,
                covariance: c.as_slice().to_vec(),
                path_sigma: vec![0.0; n],
                path_c: vec![0.0; n],
                generation: 0,
                pending: None,
                config: self,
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
            crate::param::check_sizes(population, n, true)?;
        } else {
            crate::param::check_sizes(default, n, true)?;
        }
        if let Some(b) = &self.bounds {
            b.resolve(&self.initial_mean)?;
        }
        Ok(self.lambda())
    }
}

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
    /// c_1.
    pub c_1: f64,
    /// c_mu.
    pub c_mu: f64,
    /// E||N(0, I)|| ~ sqrt(n) (1 - 1/(4n) + 1/(21 n^2)).
    pub chi_n: f64,
}

impl Parameters {
    /// The defaults for dimension `n` and population `lambda`, with the active update's
    /// negative weights or without (see the module doc).
    pub fn new(n: usize, lambda: usize, active: bool) -> Self {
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
        let c_1 = 2.0 / ((nf + 1.3).powi(2) + mu_eff);
        // Eq. 57 with alpha_mu = 2; the active update adds pycma's rank-mu offset 1/4.
        let offset = if active { 0.25 } else { 0.0 };
        let c_mu = (1.0 - c_1)
            .min(2.0 * (offset + mu_eff - 2.0 + 1.0 / mu_eff) / ((nf + 2.0).powi(2) + mu_eff));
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
        }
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
    /// B and D of the current C, once computed.
    eigen: Option<Eigen>,
}

/// What a CMA-ES checkpoint holds: everything that cannot be derived.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CmaesState {
    /// The config it was built from.
    pub config: CmaesConfig,
    /// m.
    pub mean: Vec<f64>,
    /// sigma.
    pub sigma: f64,
    /// C, n x n (symmetric, so row- and column-major alike); stored packed.
    #[serde(with = "crate::packed")]
    pub covariance: Vec<f64>,
    /// p_sigma.
    pub path_sigma: Vec<f64>,
    /// p_c.
    pub path_c: Vec<f64>,
    /// The generation counter.
    pub generation: u64,
    /// The candidates handed out and not yet told.
    pub pending: Option<Candidates>,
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

/// C = B D^2 B'.
#[derive(Debug, Clone)]
struct Eigen {
    /// Eigenvectors of C, column-major.
    basis: Vec<f64>,
    /// Square roots of its eigenvalues.
    scales: Vec<f64>,
}

crate::optimizer::checkpointed_as!(Cmaes, CmaesState);

impl Cmaes {
    /// The configuration it was built from.
    pub fn config(&self) -> &CmaesConfig {
        &self.state.config
    }

    /// The strategy parameters in use.
    pub fn parameters(&self) -> &Parameters {
        &self.params
    }

    /// The global step size sigma.
    pub fn sigma(&self) -> f64 {
        self.state.sigma
    }

    /// The covariance matrix C (column-major; sigma^2 C is the sampling covariance).
    pub fn covariance(&self) -> &[f64] {
        &self.state.covariance
    }

    /// Checks a state (the config, sizes, finite and symmetric C with a positive diagonal,
    /// positive sigma, paths, a sampling range within f64, pending candidates) and derives
    /// the strategy parameters and stds. No eigendecomposition is run here.
    fn from_parts(state: CmaesState) -> Result<Cmaes> {
        Cmaes::assemble(state, true)
    }

    /// [`from_parts`](Cmaes::from_parts), with the positive-definiteness check only when
    /// `check_definite` (a state from outside; built and updated ones are by construction).
    fn assemble(state: CmaesState, check_definite: bool) -> Result<Cmaes> {
        let lambda = state.config.check()?;
        let n = state.config.initial_mean.len();
        state.config.initial_std.positive("initial_std", n)?;
        let bad = |what: &str| Err(Error::InvalidState(format!("CMA-ES state: {what}")));
        let lens = [
            (state.covariance.len(), n * n),
            (state.path_sigma.len(), n),
            (state.path_c.len(), n),
        ];
        if lens.iter().any(|(a, b)| a != b) {
            return bad("the covariance or a path has the wrong size");
        }
        if !(state.sigma.is_finite() && state.sigma > 0.0) {
            return bad("sigma must be finite and > 0");
        }
        let c = &state.covariance;
        if c.iter()
            .chain(&state.path_sigma)
            .chain(&state.path_c)
            .any(|v| !v.is_finite())
        {
            return bad("the covariance and the paths must be finite");
        }
        if (0..n).any(|i| (0..i).any(|j| c[i * n + j] != c[j * n + i])) {
            return bad("the covariance must be symmetric");
        }
        if (0..n).any(|i| c[i * n + i] <= 0.0) {
            return bad("the covariance's diagonal must be > 0");
        }
        // A C that is not positive definite has no real B D (its negative eigenvalues
        // would be clamped to 0 and the search would silently lose directions). Checked
        // on states read from outside; the update keeps C positive definite (the active
        // update's negative weights are rescaled for it), so `tell` skips the O(n^3) cost.
        if check_definite && DMatrix::from_column_slice(n, n, c).cholesky().is_none() {
            return bad("the covariance is not positive definite");
        }
        let std: Vec<f64> = (0..n).map(|i| state.sigma * c[i * n + i].sqrt()).collect();
        // |(B D z)_i| <= sqrt(n C_ii) |z|_max, so this bounds every coordinate's draw.
        let spread = std.iter().map(|s| s * (n as f64).sqrt());
        check_state(
            n,
            lambda,
            state.generation,
            &state.mean,
            Some(&std),
            state.pending.as_ref(),
            state
                .config
                .bounds
                .as_ref()
                .map(|b| (b, state.config.initial_mean.as_slice())),
        )?;
        if let Some(i) = crate::optimizer::unsampleable(&state.mean, spread) {
            return bad(&format!(
                "mean[{i}] would be sampled beyond the range of f64"
            ));
        }
        Ok(Cmaes {
            params: Parameters::new(n, lambda, state.config.active),
            std,
            eigen: None,
            state,
        })
    }

    /// Checks a deserialised state (a checkpoint) for consistency. Deserialisation
    /// already checks everything, so this succeeds for every `Cmaes` that exists.
    pub fn validate(&self) -> Result<()> {
        Ok(())
    }

    /// B and D from C = B D^2 B', computed once per C.
    fn eigen(&mut self) -> &Eigen {
        let n = self.state.mean.len();
        let c = &self.state.covariance;
        self.eigen.get_or_insert_with(|| {
            let eig = DMatrix::from_column_slice(n, n, c).symmetric_eigen();
            Eigen {
                basis: eig.eigenvectors.as_slice().to_vec(),
                // Rounding can make a tiny eigenvalue negative: clamp it at 0.
                scales: eig.eigenvalues.iter().map(|&v| v.max(0.0).sqrt()).collect(),
            }
        })
    }
}

impl Optimizer for Cmaes {
    fn dim(&self) -> usize {
        self.state.mean.len()
    }

    fn population(&self) -> usize {
        self.state.config.lambda()
    }

    fn generation(&self) -> u64 {
        self.state.generation
    }

    fn mean(&self) -> &[f64] {
        &self.state.mean
    }

    fn std(&self) -> Option<&[f64]> {
        Some(&self.std)
    }

    /// x_k = m + sigma B D z_k, z_k ~ N(0, I) from the stream (seed, generation, k)
    /// (the tutorial's Eqs. 38-40).
    fn ask(&mut self) -> &Candidates {
        if self.state.pending.is_none() {
            let (n, lambda) = (self.state.mean.len(), self.state.config.lambda());
            let (seed, generation) = (self.state.config.seed, self.state.generation);
            let eigen = self.eigen().clone();
            let (b, d) = (&eigen.basis, &eigen.scales);
            let (mean, sigma) = (&self.state.mean, self.state.sigma);
            let mut c = Candidates::zeros(lambda, n);
            let mut dz = vec![0.0; n];
            for (k, row) in c.iter_mut().enumerate() {
                let mut rng = seed::rng(seed, &[Stream::Sample as u64, generation, k as u64]);
                for (j, v) in dz.iter_mut().enumerate() {
                    let z: f64 = StandardNormal.sample(&mut rng);
                    *v = d[j] * z;
                }
                for (i, x) in row.iter_mut().enumerate() {
                    let y: f64 = (0..n).map(|j| b[j * n + i] * dz[j]).sum();
                    *x = mean[i] + sigma * y;
                }
            }
            let config = &self.state.config;
            crate::bounds::apply(config.bounds.as_ref(), &config.initial_mean, &mut c);
            self.state.pending = Some(c);
        }
        self.state
            .pending
            .as_ref()
            .expect("pending was just filled")
    }

    fn pending(&self) -> Option<&Candidates> {
        self.state.pending.as_ref()
    }

    /// sigma max(|p_c,i|, sqrt(C_ii)), pycma's TolX quantity.
    fn step_scales(&self) -> Option<Vec<f64>> {
        let (st, n) = (&self.state, self.state.mean.len());
        Some(
            (0..n)
                .map(|i| st.sigma * st.path_c[i].abs().max(st.covariance[i * n + i].sqrt()))
                .collect(),
        )
    }

    /// (max D / min D)^2 of C = B D^2 B'.
    fn condition_number(&self) -> Option<f64> {
        let n = self.state.mean.len();
        let eig = DMatrix::from_column_slice(n, n, &self.state.covariance).symmetric_eigenvalues();
        let (lo, hi) = eig
            .iter()
            .fold((f64::INFINITY, 0.0f64), |(l, h), &v| (l.min(v), h.max(v)));
        Some(if lo > 0.0 { hi / lo } else { f64::INFINITY })
    }

    fn tell(&mut self, returns: &[f64]) -> Result<Report> {
        let returns = &*oriented(returns, self.state.config.minimize);
        check_tell(self.state.generation, self.state.pending.as_ref(), returns)?;
        let eigen = self.eigen().clone();
        let st = &self.state;
        let candidates = st.pending.as_ref().expect("checked by check_tell");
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
        // C^(-1/2) y_w = B D^-1 B' y_w.
        let b = DMatrix::from_column_slice(n, n, &eigen.basis);
        let c_inv_sqrt_y = inverse_sqrt(&b, &eigen.scales, &y_w);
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
        let g = (st.generation + 1) as f64;
        let h_sigma = ps_norm / (1.0 - (1.0 - p.c_sigma).powf(2.0 * g)).sqrt()
            < (1.4 + 2.0 / (n as f64 + 1.0)) * p.chi_n;
        let h = if h_sigma { 1.0 } else { 0.0 };
        let pc_coef = h * (p.c_c * (2.0 - p.c_c) * p.mu_eff).sqrt();
        let path_c: Vec<f64> = st
            .path_c
            .iter()
            .zip(y_w.iter())
            .map(|(pc, y)| (1.0 - p.c_c) * pc + pc_coef * y)
            .collect();
        // C' = (1 + c_1 delta(h) - c_1 - c_mu) C + c_1 p_c p_c' + c_mu sum w_i y_i y_i'
        // (Eq. 47 with positive weights summing to 1; delta(h) = (1 - h) c_c (2 - c_c)).
        let delta = (1.0 - h) * p.c_c * (2.0 - p.c_c);
        let c_old = DMatrix::from_column_slice(n, n, &st.covariance);
        let pc = DVector::from_column_slice(&path_c);
        // The active update (Eq. 47 with all lambda weights): the factor of C has
        // c_mu sum_j w_j, and a negative weight is rescaled to w_i n / ||C^(-1/2) y_i||^2
        // (Eq. 46), which bounds what one bad candidate can remove from C.
        // A clipped candidate is not a draw from N(m, sigma^2 C), so the rescaling does not
        // bound its effect: it would shrink C along the box's faces until sigma diverges.
        // Such candidates, and a y_i at the mean (no direction), get weight 0, in the sum
        // of the factor too, so that the update stays neutral in expectation [our choice].
        let faces = crate::bounds::resolved(st.config.bounds.as_ref(), &st.config.initial_mean);
        let mut negative = Vec::new();
        for ((y, &w), &k) in ys[p.mu..]
            .iter()
            .zip(&p.negative_weights)
            .zip(&order[p.mu..])
        {
            if faces.as_ref().is_some_and(|f| f.touches(candidates.get(k))) {
                continue;
            }
            let norm2 = inverse_sqrt(&b, &eigen.scales, y).norm_squared();
            if norm2 > 0.0 {
                negative.push((y, w, norm2));
            }
        }
        let decay = if p.negative_weights.is_empty() {
            p.c_mu
        } else {
            let total: f64 = p
                .weights
                .iter()
                .chain(negative.iter().map(|(_, w, _)| w))
                .sum();
            p.c_mu * total
        };
        let mut c = c_old * (1.0 + p.c_1 * delta - p.c_1 - decay) + (&pc * pc.transpose()) * p.c_1;
        for (y, &w) in ys.iter().zip(&p.weights) {
            c += (y * y.transpose()) * (p.c_mu * w);
        }
        for (y, w, norm2) in negative {
            c += (y * y.transpose()) * (p.c_mu * w * n as f64 / norm2);
        }
        // Keep C exactly symmetric against rounding.
        let c = (&c + c.transpose()) * 0.5;
        // The next state is checked as strictly as a loaded one: an overflowed C, sigma or
        // mean is an error and leaves this optimizer unchanged.
        let next = Cmaes::assemble(
            CmaesState {
            config: st.config.clone(),
            mean,
            sigma: new_sigma,
            covariance: c.as_slice().to_vec(),
            path_sigma,
            path_c,
            generation: st.generation + 1,
            pending: None,
            basis: Dropped,
            scales: Dropped,
            std: Dropped,
            params: Dropped,
            },
            false,
        )
        .map_err(|e| match e {
            // Name the real cause (an overflow, C no longer positive definite, ...).
            Error::InvalidState(cause) => Error::InvalidState(format!(
                "{cause}; this update was refused and the optimizer is unchanged (rescale the parameters or lower initial_std)"
            )),
            other => other,
        })?;
        let report = Report {
            generation: st.generation,
            returns: ReturnStats::of(returns),
            best_candidate: candidates.get(order[0]).to_vec(),
            mean: next.state.mean.clone(),
            std: Some(next.std.clone()),
            details: Details::Cmaes {
                elite_threshold: returns[order[p.mu - 1]],
                sigma: new_sigma,
                path_ratio: ps_norm / p.chi_n,
            },
        }
        .check_finite("cmaes")?;
        *self = next;
        Ok(report)
    }
}

/// C^(-1/2) y = B D^-1 B' y (a zero scale, from a clamped rounding error, maps to 0).
fn inverse_sqrt(b: &DMatrix<f64>, scales: &[f64], y: &DVector<f64>) -> DVector<f64> {
    let bt_y = b.transpose() * y;
    let scaled = DVector::from_iterator(
        y.len(),
        bt_y.iter()
            .zip(scales)
            .map(|(v, d)| if *d > 0.0 { v / d } else { 0.0 }),
    );
    b * scaled
}
