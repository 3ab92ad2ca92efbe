//! EPHE with a full covariance matrix: the extension the paper names as future work
//! ("taking into account the correlation of the parameters", section 5).
//!
//! Candidates are drawn from N(eta, C) instead of N(eta, diag sigma^2); the update keeps
//! EPHE's reward-weighted average over the K best (Eq. 9, first line) and replaces Eq. 9's
//! per-parameter variance by the reward-weighted covariance around the new mean:
//!
//! C'_ij = sum_k R_k (theta_i^k - eta'_i)(theta_j^k - eta'_j) / sum_k R_k,
//!
//! of which Eq. 9's second line is the diagonal. No learning rate is added. With K - 1 below
//! the number of parameters C' is singular, so a ridge rho I is added before the Cholesky
//! factorisation used for sampling: rho = std_floor^2, multiplied by 10 until the
//! factorisation succeeds [our choice; it only matters once the elite spans fewer dimensions
//! than there are parameters]. Beware what that means when the number of parameters is K or
//! more: C' has rank at most K - 1, so after the first update the candidates lie within
//! about std_floor (1e-12 by default) of a (K - 1)-dimensional affine subspace, and the
//! other directions are never explored again. Use K above the number of parameters, a
//! larger std_floor, or diagonal EPHE there. The settings are those of [`EpheConfig`]; build with
//! [`EpheConfig::build_full`]. The first generation is bit for bit that of diagonal EPHE.
//!
//! What it buys, measured on a narrow valley along theta_0 = theta_1 (the tests): after 5
//! generations its covariance is aligned with the valley (correlation > 0.9) in at least 17
//! of 20 seeds; but like diagonal EPHE it shrinks too fast to travel along the valley (with
//! N = 20, K = 10 and 60 generations from (0, 0), 19 of 20 runs of either variant end more
//! than 0.1 from the optimum), so it is no substitute for a step-size control such as
//! CMA-ES's.
//!
//! ```
//! use ephe::{EpheConfig, Optimizer};
//! // theta_0 and theta_1 must move together: a narrow valley along the diagonal.
//! let f = |t: &[f64]| (-(50.0 * (t[0] - t[1]).powi(2) + (t[0] + t[1] - 2.0).powi(2))).exp();
//! let mut opt = EpheConfig::new(vec![0.0, 0.0], 1.0).seed(3).build_full()?;
//! for _ in 0..5 {
//!     let r: Vec<f64> = opt.ask().iter().map(f).collect();
//!     opt.tell(&r)?;
//! }
//! let c = opt.covariance(); // row-major 2 x 2
//! assert!(c[1] / (c[0] * c[3]).sqrt() > 0.9); // sampled along the valley
//! # Ok::<(), ephe::Error>(())
//! ```

use crate::ephe::{EpheConfig, elite_weights, relative_weight_sum, weighted_mean};
use crate::error::{Error, Result};
use crate::methods::shell::{Core, Rule, Step};
use crate::optimizer::{Details, Dropped, Optimizer, ranking};
use crate::param::Candidates;
use crate::seed::{self, Stream};
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// EPHE with a full covariance matrix; build it with [`EpheConfig::build_full`].
///
/// Its serde form is [`EpheFullState`]'s: loading one checks it as strictly as
/// [`EpheConfig::build_full`] checks a config, and derives the Cholesky factor and the
/// stds again (the same bits: the factorisation is deterministic), but for a C read back
/// with its fingerprint matching: that C is trusted as positive definite, and factorised
/// when candidates are next sampled.
#[derive(Debug, Clone, Deserialize)]
#[serde(try_from = "EpheFullState")]
pub struct EpheFull {
    state: EpheFullState,
    /// The lower Cholesky factor L of C, row-major; derived: on load, or, for a C read back
    /// unchanged (its fingerprint matching), when candidates are next sampled (an `ephe
    /// tell` samples none, and so factorises C once, not twice).
    cholesky: Option<Vec<f64>>,
    /// sqrt(C_ii), for reports; derived.
    std: Vec<f64>,
}

/// What a full-covariance EPHE checkpoint holds: everything that cannot be derived.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EpheFullState {
    /// The config, the generation counter and the pending candidates.
    #[serde(flatten)]
    pub(crate) core: Core<EpheConfig>,
    /// eta.
    pub mean: Vec<f64>,
    /// C, dim x dim, symmetric (with its ridge: the matrix that is sampled); stored packed.
    #[serde(with = "crate::packed")]
    pub covariance: Vec<f64>,
    /// The Cholesky factor older versions stored (derived from C): read and dropped.
    #[serde(default, skip_serializing)]
    pub cholesky: Dropped,
    /// The stds older versions stored (derived from C): read and dropped.
    #[serde(default, skip_serializing)]
    pub std: Dropped,
    /// The fingerprint written with C (`crate::packed::lower_xxh3`, the xxh3-128 of its
    /// packed bytes). C is positive definite, and samples within f64, when a state is
    /// written (the update factorised it, or a load checked it), so a load that finds C bit
    /// for bit unchanged leaves its factorisation to the next sampling. A C without it, or
    /// changed since, is factorised and checked on load. Read and taken: `None` in memory.
    #[serde(default, skip_serializing)]
    pub covariance_definite_xxh3: Option<String>,
}

crate::optimizer::checkpointed_as!(EpheFull, EpheFullState);

impl EpheConfig {
    /// Checks every setting (as [`build`](EpheConfig::build)) and builds EPHE with a full
    /// covariance matrix, starting from C = diag(sigma_0^2).
    ///
    /// # Errors
    /// Those of [`EpheConfig::build`]; [`Error::InvalidSetting`] for an adaptive baseline,
    /// `step_size_control`, `mirrored` or `variance_learning_rate` (diagonal EPHE only), or
    /// for a C that would sample beyond f64;
    /// [`Error::TooLarge`] when the n x n covariance is too large.
    pub fn build_full(self) -> Result<EpheFull> {
        if self.baseline.is_some()
            || self.step_size_control
            || self.mirrored
            || self.variance_learning_rate != 1.0
        {
            return Err(Error::InvalidSetting(
                "the adaptive baseline, step_size_control, mirrored and variance_learning_rate are for method = \"ephe\" (diagonal); remove them".into(),
            ));
        }
        let diagonal = self.clone().build()?;
        crate::param::check_sizes(self.population, self.initial_mean.len(), true)?;
        let std = diagonal.std().map(<[f64]>::to_vec).unwrap_or_default();
        let dim = std.len();
        let mut covariance = vec![0.0; dim * dim];
        for i in 0..dim {
            covariance[i * dim + i] = std[i] * std[i];
        }
        EpheFull::from_parts(EpheFullState {
            mean: self.initial_mean.clone(),
            core: Core::new(self),
            covariance,
            cholesky: Dropped,
            std: Dropped,
            covariance_definite_xxh3: None,
        })
        .map_err(crate::error::as_setting)
    }
}

impl EpheFull {
    /// The configuration it was built from.
    pub fn config(&self) -> &EpheConfig {
        &self.state.core.config
    }

    /// The fingerprint a state is written with (see
    /// [`EpheFullState::covariance_definite_xxh3`]).
    fn covariance_fingerprint(&self) -> Option<String> {
        let dim = self.state.mean.len();
        Some(crate::packed::lower_xxh3(&self.state.covariance, dim))
    }

    /// The covariance C that the next candidates are drawn from, row-major.
    pub fn covariance(&self) -> &[f64] {
        &self.state.covariance
    }

    /// Checks a state (the config, a finite symmetric positive-definite C of the right size
    /// from which sampling stays within f64, the mean, pending candidates) and derives the
    /// Cholesky factor and the stds; for a C whose fingerprint matches, positive
    /// definiteness is trusted and the factor left to the next sampling.
    fn from_parts(mut state: EpheFullState) -> Result<EpheFull> {
        let fingerprint = state.covariance_definite_xxh3.take();
        let config = &state.core.config;
        config.clone().build()?;
        let dim = config.initial_mean.len();
        crate::param::check_sizes(config.population, dim, true)?;
        let c = &state.covariance;
        let bad = |what: String| Err(Error::InvalidState(format!("ephe_full state: {what}")));
        if c.len() != dim * dim {
            return bad(format!(
                "the covariance has {} entries, expected {dim} x {dim}",
                c.len()
            ));
        }
        if let Some(v) = c.iter().find(|v| !v.is_finite()) {
            return bad(format!("the covariance holds {v}"));
        }
        if !crate::linalg::is_symmetric(c, dim) {
            return bad("the covariance must be symmetric".into());
        }
        let unchanged = crate::packed::matches_lower_xxh3(fingerprint.as_deref(), c, dim)
            .map_err(|e| Error::InvalidState(format!("ephe_full state: {e}")))?;
        let std: Vec<f64> = (0..dim).map(|i| c[i * dim + i].sqrt()).collect();
        state
            .core
            .check(config.population, &state.mean, Some(&std))?;
        // The sampling-range check below needs no factor here: with C finite, sum_j |L_ij|
        // <= sqrt(i+1) sqrt(C_ii) (Cauchy-Schwarz, L L' = C) <= about 1e156 (C_ii <= f64::MAX,
        // i < 11,586), under half an ulp of any mean near f64::MAX (about 1e292): it fails
        // only where the stds' check above already has.
        if unchanged {
            return Ok(EpheFull {
                state,
                cholesky: None,
                std,
            });
        }
        let Some(cholesky) = cholesky(c, dim) else {
            return bad("the covariance is not positive definite".into());
        };
        if let Some(i) = crate::optimizer::unsampleable(&state.mean, row_bounds(&cholesky, dim)) {
            return bad(format!(
                "mean[{i}] = {} with Cholesky row {i} would sample beyond the range of f64",
                state.mean[i]
            ));
        }
        Ok(EpheFull {
            state,
            cholesky: Some(cholesky),
            std,
        })
    }

    /// Checks a deserialised state (a checkpoint) for consistency. Deserialisation
    /// already checks everything, so this succeeds for every `EpheFull` that exists.
    ///
    /// # Errors
    /// None: deserialisation checks everything (see [`EpheFull`]); kept so that every
    /// optimizer has the same checkpoint API.
    pub fn validate(&self) -> Result<()> {
        Ok(())
    }
}

/// Per coordinate, sum_j |L_ij| of the dim x dim Cholesky factor L (row-major): the most
/// |theta_i - eta_i| can move per unit of |z|.
fn row_bounds(cholesky: &[f64], dim: usize) -> impl Iterator<Item = f64> + '_ {
    cholesky
        .chunks_exact(dim.max(1))
        .map(|row| row.iter().map(|v| v.abs()).sum())
}

/// The factor that candidates are sampled with, for a C whose check was skipped on load
/// because its fingerprint matched: C's own Cholesky factor, which exists for every C that
/// ephe writes. For a C given a matching fingerprint by hand and not positive definite,
/// that of the first ridge that makes it so, or else diag(sqrt C_ii) (the diagonal is
/// checked > 0 on load): sampling never fails, nor panics, on a file.
fn sampling_factor(c: &[f64], dim: usize, floor: f64) -> Vec<f64> {
    cholesky(c, dim)
        .or_else(|| regularised_cholesky(c, dim, floor).map(|(l, _)| l))
        .unwrap_or_else(|| {
            let mut l = vec![0.0; dim * dim];
            for i in 0..dim {
                l[i * dim + i] = c[i * dim + i].sqrt();
            }
            l
        })
}

/// The lower Cholesky factor of the dim x dim matrix `m` (row-major), if it is positive
/// definite (nalgebra below [`crate::linalg::FAER_FROM`] dimensions, faer from it on).
fn cholesky(m: &[f64], dim: usize) -> Option<Vec<f64>> {
    crate::linalg::cholesky_lower(m, dim)
}

/// The matrix `c + rho I` with rho = floor^2 multiplied by 10 until it is positive
/// definite, and its lower Cholesky factor (row-major); None when no finite ridge makes it
/// so (a diverged covariance).
///
/// Below [`crate::linalg::FAER_FROM`] dimensions the ridges are tried in order from
/// floor^2. From it on (where a rank-deficient C' needed a dozen failed factorisations,
/// most of a tell at 256 parameters) the search starts at the first ridge of at least
/// n eps max_i C_ii, where rounding makes a rank-deficient C + rho I fail, and walks down
/// while the factorisation still succeeds, or up until it does: the same ridge as the
/// ordered scan wherever success is monotone in rho (as it is in exact arithmetic, C being
/// positive semi-definite), in two or three factorisations.
fn regularised_cholesky(c: &[f64], dim: usize, floor: f64) -> Option<(Vec<f64>, Vec<f64>)> {
    // floor > 0 (checked by the config), and floor^2 is at least the smallest subnormal,
    // so the ridge grows by x10 steps until the factorisation succeeds or rho overflows.
    // The ridges by repeated multiplication, as the ordered scan always took them.
    let mut ridges = Vec::new();
    let mut rho = (floor * floor).max(f64::from_bits(1));
    while rho.is_finite() {
        ridges.push(rho);
        rho *= 10.0;
    }
    // Two factor buffers serve every attempt, the last success and the trial (at 256
    // parameters a fresh buffer per attempt was most of the fresh memory, and so of the
    // time, of an `ephe tell`); each attempt forms its shifted matrix in the factor's
    // buffer, and only the ridge kept has its C + rho I formed again, at the end.
    let mut trial = Vec::new();
    let attempt = |k: usize, l: &mut Vec<f64>| {
        crate::linalg::cholesky_lower_shifted_into(c, dim, ridges[k], l)
    };
    let shifted = |k: usize| {
        let mut m = c.to_vec();
        for i in 0..dim {
            m[i * dim + i] += ridges[k];
        }
        m
    };
    if dim < crate::linalg::FAER_FROM {
        let k = (0..ridges.len()).find(|&k| attempt(k, &mut trial))?;
        return Some((trial, shifted(k)));
    }
    let largest = (0..dim).map(|i| c[i * dim + i]).fold(0.0, f64::max);
    let rounding = dim as f64 * f64::EPSILON * largest;
    let start = ridges
        .iter()
        .position(|&r| r >= rounding)
        .unwrap_or(ridges.len().saturating_sub(1));
    let mut found = Vec::new();
    let kept = if attempt(start, &mut found) {
        // Down while the factorisation still succeeds.
        let mut k = start;
        while k > 0 && attempt(k - 1, &mut trial) {
            std::mem::swap(&mut found, &mut trial);
            k -= 1;
        }
        k
    } else {
        (start + 1..ridges.len()).find(|&k| attempt(k, &mut found))?
    };
    Some((found, shifted(kept)))
}

impl Rule for EpheFull {
    /// eta, C, its Cholesky factor and the stds after the update.
    type Next = (Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>);

    fn core(&self) -> &Core<EpheConfig> {
        &self.state.core
    }

    fn core_mut(&mut self) -> &mut Core<EpheConfig> {
        &mut self.state.core
    }

    fn centre(&self) -> &[f64] {
        &self.state.mean
    }

    fn spread(&self) -> Option<&[f64]> {
        Some(&self.std)
    }

    fn candidate_count(&self) -> usize {
        self.state.core.config.population
    }

    /// The sampling and the covariance update, about 2 N n^2, and the Cholesky factor of
    /// every tell, n^3 / 3.
    fn work(&self) -> f64 {
        let (n, population) = (self.dim() as f64, self.candidate_count() as f64);
        2.0 * population * n * n + n.powi(3) / 3.0
    }

    /// theta_n = eta + L z_n, z_n ~ N(0, I) from the stream (seed, generation, n), L L' = C.
    fn sample(&mut self) -> Candidates {
        let dim = self.state.mean.len();
        let floor = self.state.core.config.std_floor;
        let l = self
            .cholesky
            .get_or_insert_with(|| sampling_factor(&self.state.covariance, dim, floor));
        let (mean, core) = (&self.state.mean, &self.state.core);
        let (seed, generation, dim) = (core.config.seed, core.generation, mean.len());
        let population = core.config.population;
        let mut c = Candidates::zeros(population, dim);
        // theta = eta + L z for LANES candidates at a time: each (L z)_i is the sum over
        // j = 0..=i in that order, as `Iterator::sum` adds (from -0.0), so every value is
        // the one a candidate-by-candidate loop gives, bit for bit; the LANES sums are
        // independent chains the core adds side by side, where one sum waits on each add.
        const LANES: usize = 8;
        // z[j][k]: coordinate j of the block's candidate k, the LANES side by side, so that
        // the sums below read them as one vector.
        let mut z = vec![[0.0f64; LANES]; dim];
        for first in (0..population).step_by(LANES) {
            let lanes = LANES.min(population - first);
            for k in 0..lanes {
                let n = (first + k) as u64;
                let mut rng = seed::rng(seed, &[Stream::Sample as u64, generation, n]);
                for zj in z.iter_mut() {
                    zj[k] = StandardNormal.sample(&mut rng);
                }
            }
            for i in 0..dim {
                let mut lz = [-0.0f64; LANES];
                for (&lij, zj) in l[i * dim..=i * dim + i].iter().zip(&z) {
                    for (acc, &zjk) in lz.iter_mut().zip(zj) {
                        *acc += lij * zjk;
                    }
                }
                for (k, &v) in lz.iter().take(lanes).enumerate() {
                    c.get_mut(first + k)[i] = mean[i] + v;
                }
            }
        }
        c
    }

    fn update(&self, candidates: &Candidates, returns: &[f64]) -> Result<Step<Self::Next>> {
        let k = self.state.core.config.elite;
        let order = ranking(returns);
        let elite = &order[..k];
        let weights = elite_weights(self.state.core.config.weights, returns, &order, k)?;
        let weight_sum: f64 = weights.iter().sum();
        let dim = self.state.mean.len();
        // Eq. (9), first line, as in diagonal EPHE.
        let mean = weighted_mean(candidates, elite, &weights, weight_sum);
        // Eq. (9)'s second line generalised to the full matrix, around the new mean:
        // C_ij = sum_k R_k (theta_i^k - eta_i)(theta_j^k - eta_j) / sum_k R_k; or around the
        // old mean, or divided by 1 - sum w^^2 (see SigmaEstimate).
        let estimate = self.state.core.config.sigma_estimate;
        let centre = estimate.centre(&self.state.mean, &mean);
        let correction = estimate.correction(&weights, weight_sum);
        // The elites' deviations d^k from the centre, then C's lower triangle row by row:
        // each C_ij sums w_k d^k_i d^k_j, as (w_k d^k_i) d^k_j, over k in elite order from
        // 0.0, as one pass per elite over the whole matrix did, so the same bits; a row
        // stays in the cache across the elites where the passes went through memory.
        let deviations: Vec<Vec<f64>> = elite
            .iter()
            .map(|&n| {
                candidates
                    .get(n)
                    .iter()
                    .zip(centre)
                    .map(|(&t, &m)| t - m)
                    .collect()
            })
            .collect();
        let mut c = vec![0.0; dim * dim];
        for (i, row) in c.chunks_exact_mut(dim).enumerate() {
            for (d, &w) in deviations.iter().zip(&weights) {
                let wd = w * d[i];
                for (cij, &dj) in row[..=i].iter_mut().zip(&d[..=i]) {
                    *cij += wd * dj;
                }
            }
        }
        // The lower triangle divided row by row (the divisions vectorise), then mirrored.
        for (i, row) in c.chunks_exact_mut(dim).enumerate() {
            for v in &mut row[..=i] {
                *v = *v / weight_sum / correction;
            }
        }
        crate::linalg::mirror_rows(&mut c, dim);
        if let Some(index) = mean.iter().chain(&c).position(|v| !v.is_finite()) {
            return Err(Error::Diverged {
                method: "ephe_full",
                index: index.min(dim.saturating_sub(1)),
                hint: "the returns' scale overflowed the covariance; rescale the returns",
            });
        }
        let diverged = |index| Error::Diverged {
            method: "ephe_full",
            index,
            hint: "the candidates are too far apart for f64 arithmetic; rescale the parameters or the initial_std",
        };
        let Some((cholesky, covariance)) =
            regularised_cholesky(&c, dim, self.state.core.config.std_floor)
        else {
            return Err(diverged(0));
        };
        let std: Vec<f64> = (0..dim).map(|i| covariance[i * dim + i].sqrt()).collect();
        if let Some(index) = crate::optimizer::unsampleable(&mean, row_bounds(&cholesky, dim)) {
            return Err(diverged(index));
        }
        Ok(Step {
            mean: mean.clone(),
            std: Some(std.clone()),
            next: (mean, covariance, cholesky, std),
            details: Details::EpheFull(crate::ephe::EpheDetails {
                elite_threshold: returns[order[k - 1]],
                weight_sum: relative_weight_sum(&weights, weight_sum),
            }),
            best: Some(order[0]),
        })
    }

    fn commit(&mut self, (mean, covariance, cholesky, std): Self::Next) {
        self.state.mean = mean;
        self.state.covariance = covariance;
        self.cholesky = Some(cholesky);
        self.std = std;
    }
}

impl crate::registry::Method for EpheFull {
    type Config = EpheConfig;
    const NAME: &'static str = "ephe_full";
    const CLASS: &'static str = "EPHEFull";
    const SUMMARY: &'static str = "EPHE with a full covariance matrix, the paper's future work: the K best's return-weighted covariance replaces Eq. 9's variances; the settings are EPHE's.";
    const ARGUMENTS: &'static [&'static str] = &["initial_mean", "initial_std"];
    fn build(config: EpheConfig) -> Result<Self> {
        config.build_full()
    }
    fn config(&self) -> &EpheConfig {
        EpheFull::config(self)
    }
    fn validate(&self) -> Result<()> {
        EpheFull::validate(self)
    }
    fn example() -> EpheConfig {
        EpheConfig::new(vec![0.0; 2], 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// From 64 dimensions on (faer's Cholesky), a state read back unchanged has no factor
    /// until it samples, and then draws the same candidates, bit for bit, as the optimizer
    /// it was written from, whose factor came from the update.
    #[test]
    fn an_unchanged_c_is_factorised_when_it_samples_to_the_same_bits() {
        use crate::Optimizer;
        let mut opt = crate::EpheConfig::new(vec![0.1; 70], 0.4)
            .population(12)
            .elite(4)
            .seed(3)
            .build_full()
            .unwrap();
        for g in 0..2 {
            let n = opt.ask().len();
            let returns: Vec<f64> = (0..n).map(|i| ((i * 5 + g) % n) as f64).collect();
            opt.tell(&returns).unwrap();
        }
        let text = serde_json::to_string(&opt).unwrap();
        let mut back: EpheFull = serde_json::from_str(&text).unwrap();
        assert!(back.cholesky.is_none());
        let bits = |c: &Candidates| c.as_slice().iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        let asked = bits(back.ask());
        assert!(back.cholesky.is_some());
        assert_eq!(asked, bits(opt.ask()));
        // A changed C is factorised on load.
        let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
        v.as_object_mut()
            .unwrap()
            .remove("covariance_definite_xxh3");
        let checked: EpheFull = serde_json::from_value(v).unwrap();
        assert!(checked.cholesky.is_some());
    }

    /// A C that no finite ridge makes positive definite (given a matching fingerprint by
    /// hand) is sampled with diag(sqrt C_ii).
    #[test]
    fn a_forged_c_beyond_every_ridge_samples_with_its_diagonal() {
        let c = [4.0, f64::MAX, f64::MAX, 9.0];
        assert_eq!(sampling_factor(&c, 2, 1e-3), vec![2.0, 0.0, 0.0, 3.0]);
    }

    /// The ordered scan from floor^2, ridge by ridge (what every version before the faster
    /// search did at any size).
    fn ordered(c: &[f64], dim: usize, floor: f64) -> Option<(Vec<f64>, Vec<f64>)> {
        let mut rho = (floor * floor).max(f64::from_bits(1));
        while rho.is_finite() {
            let mut m = c.to_vec();
            for i in 0..dim {
                m[i * dim + i] += rho;
            }
            if let Some(l) = cholesky(&m, dim) {
                return Some((l, m));
            }
            rho *= 10.0;
        }
        None
    }

    /// The candidates drawn eight at a time are the serial formula's, theta = eta + L z
    /// with each (L z)_i summed j = 0..=i, bit for bit: for populations below, at and
    /// across the block of eight, with a covariance learnt from a few generations.
    #[test]
    fn candidates_drawn_in_blocks_are_the_serial_formulas() {
        use crate::Optimizer;
        for population in [3, 8, 13, 20] {
            let config = crate::EpheConfig::new(vec![0.25; 11], 0.7)
                .population(population)
                .elite(population.min(5))
                .seed(9);
            let mut opt = config.build_full().unwrap();
            for g in 0..3 {
                let n = opt.ask().len();
                let returns: Vec<f64> = (0..n).map(|i| 1.0 + ((i * 3 + g) % n) as f64).collect();
                opt.tell(&returns).unwrap();
            }
            let (dim, generation) = (11, opt.generation());
            let asked = opt.ask().clone();
            let l = opt.cholesky.as_ref().expect("factorised to sample");
            for n in 0..population {
                let mut rng = seed::rng(9, &[Stream::Sample as u64, generation, n as u64]);
                let z: Vec<f64> = (0..dim).map(|_| StandardNormal.sample(&mut rng)).collect();
                for i in 0..dim {
                    let lz: f64 = (0..=i).map(|j| l[i * dim + j] * z[j]).sum();
                    let serial = opt.state.mean[i] + lz;
                    assert_eq!(
                        asked.get(n)[i].to_bits(),
                        serial.to_bits(),
                        "{population} {n} {i}"
                    );
                }
            }
        }
    }

    #[test]
    fn the_faster_ridge_search_finds_the_ordered_scans_ridge() {
        // Both libraries' sides of FAER_FROM.
        for dim in [20, 80] {
            ridge_search_matches_the_ordered_scan(dim);
        }
    }

    fn ridge_search_matches_the_ordered_scan(dim: usize) {
        // Rank 9 (K - 1 for K = 10): sum of 9 outer products of fixed vectors, scaled up
        // and down; a full-rank matrix; and a diverged one (an infinite entry).
        let mut cases = Vec::new();
        for scale in [1e-6, 1.0, 1e6] {
            let mut c = vec![0.0; dim * dim];
            for k in 0..9 {
                let v: Vec<f64> = (0..dim)
                    .map(|i| (((i + 1) * (k + 3) * 7919) % 97) as f64 / 48.0 - 1.0)
                    .collect();
                for i in 0..dim {
                    for j in 0..dim {
                        c[i * dim + j] += scale * v[i] * v[j];
                    }
                }
            }
            cases.push(c);
        }
        cases.push(crate::linalg::tests::spd(dim));
        for (n, c) in cases.iter().enumerate() {
            for floor in [1e-12, 1e-6, 1e-2] {
                let fast = regularised_cholesky(c, dim, floor).expect("a finite ridge exists");
                assert_eq!(
                    Some(&fast),
                    ordered(c, dim, floor).as_ref(),
                    "case {n}, floor {floor}"
                );
            }
        }
        // faer's factorisation refuses an infinite entry; nalgebra's need not (the update
        // refuses a C that is not finite before the search, on both sides).
        if dim >= crate::linalg::FAER_FROM {
            let mut diverged = crate::linalg::tests::spd(dim);
            diverged[0] = f64::INFINITY;
            assert!(regularised_cholesky(&diverged, dim, 1e-12).is_none());
        }
    }
}
