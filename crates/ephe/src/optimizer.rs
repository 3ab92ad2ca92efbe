//! The ask/tell interface shared by every method, and the report of one generation.

use crate::error::{Error, Result};
pub use crate::method::Details;
use crate::param::Candidates;
use serde::{Deserialize, Serialize};

/// A black-box optimizer driven by ask/tell, maximising returns.
///
/// One generation is one [`ask`](Optimizer::ask) followed by one [`tell`](Optimizer::tell).
/// Asking again before telling hands out the same candidates. A rejected `tell` leaves the
/// optimizer exactly as it was, so the caller may correct the returns and tell again.
pub trait Optimizer {
    /// Number of policy parameters.
    fn dim(&self) -> usize;
    /// Number of candidates per generation (N).
    fn population(&self) -> usize;
    /// Index of the current generation (0 before the first tell).
    fn generation(&self) -> u64;
    /// The current mean of the search distribution: the deterministic policy to deploy
    /// (eta for EPHE and PGPE, theta for finite differences).
    fn mean(&self) -> &[f64];
    /// The current standard deviations, for methods that keep a distribution.
    fn std(&self) -> Option<&[f64]>;
    /// The candidates of the current generation (sampled on the first call, then stored).
    fn ask(&mut self) -> &Candidates;
    /// The candidates handed out by `ask` and not yet told, if any.
    fn pending(&self) -> Option<&Candidates>;
    /// True if [`Optimizer::put_pending_back`] can take back candidates an `ask` of this
    /// state handed out (false by default, and for restarts, whose pending batch is a
    /// slice of its current run's generation).
    fn takes_pending_back(&self) -> bool {
        false
    }
    /// Makes `candidates`, which an `ask` of this very state handed out, pending again, as
    /// if that ask had been kept (the CLI's ask record: `ephe::asked`). They are checked as
    /// a loaded state's pending candidates are.
    ///
    /// # Errors
    /// [`Error::InvalidState`] when candidates are pending already, when this optimizer
    /// does not take them back, or for candidates that are not `population` finite vectors
    /// of its dimension inside its bounds; the optimizer is then unchanged.
    fn put_pending_back(&mut self, candidates: Candidates) -> Result<()> {
        drop(candidates);
        Err(Error::InvalidState(
            "this optimizer does not take candidates back; ask it again".into(),
        ))
    }
    /// Before an `ask` draws, brings up to date the derived data the draw uses and the
    /// checkpoint keeps (CMA-ES's eigendecomposition, when its lazy schedule finds it
    /// due), and says whether it did: true means the checkpoint changed (it still holds
    /// the same generation, with nothing pending). The `ask` that follows draws the very
    /// candidates it would have drawn without this call. Nothing by default, and nothing
    /// while candidates are pending.
    ///
    /// `ephe ask` saves a state this changed, so that the `ephe tell` that takes the
    /// candidates back from the ask record does not repeat the work.
    fn refresh_for_ask(&mut self) -> bool {
        false
    }
    /// Takes one return per candidate, in the order of `ask`, and updates the distribution.
    ///
    /// # Errors
    /// [`Error::TellWithoutAsk`] with nothing pending, [`Error::WrongReturnCount`] for a
    /// count other than N, [`Error::NonFiniteReturn`] for NaN or infinity,
    /// [`Error::NonPositiveReturn`] for a return a method's weights cannot take (EPHE's raw
    /// weights), and [`Error::Diverged`] or [`Error::Overflow`] (or [`Error::InvalidState`]
    /// for CMA-ES) when the update leaves f64; the optimizer is then unchanged.
    fn tell(&mut self, returns: &[f64]) -> Result<Report>;
    /// Per coordinate, the scale of the next steps, for the TolX stopping rule: the std by
    /// default (CMA-ES: sigma max(|p_c,i|, sqrt(C_ii)), as pycma).
    fn step_scales(&self) -> Option<Vec<f64>> {
        self.std().map(<[f64]>::to_vec)
    }
    /// The condition number of the search covariance, for methods that adapt one.
    fn condition_number(&self) -> Option<f64> {
        None
    }
    /// About how many floating-point operations one ask and tell take: an order of
    /// magnitude, for a caller deciding whether the work is long enough to hand to another
    /// thread (the Python binding releases the GIL above 65,536). By default a few per
    /// candidate value, N x dim; a full covariance costs O(n^2) per candidate and its
    /// factorisation O(n^3).
    fn work_estimate(&self) -> f64 {
        (self.population() * self.dim()) as f64
    }
}

/// Summary statistics of one generation's returns.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReturnStats {
    /// Mean return.
    pub mean: f64,
    /// Largest return.
    pub max: f64,
    /// Smallest return.
    pub min: f64,
    /// Index of the candidate with the largest return (the first one on ties).
    pub best: usize,
}

impl ReturnStats {
    /// Statistics of a non-empty slice of finite returns. The mean is summed at a
    /// power-of-two scale (exact), so finite returns give a finite mean, with
    /// the bits of the plain sum wherever that sum does not overflow.
    pub fn of(returns: &[f64]) -> Self {
        let mut best = 0;
        let mut min = f64::INFINITY;
        for (i, &r) in returns.iter().enumerate() {
            if r > returns[best] {
                best = i;
            }
            min = min.min(r);
        }
        ReturnStats {
            mean: scaled_mean(returns.iter().copied()),
            max: returns[best],
            min,
            best,
        }
    }
}

/// A method's own figures of one generation: the type inside a [`Details`] variant.
pub trait MethodDetails {
    /// Every number it holds, for the check that a report is finite.
    fn figures(&self) -> Vec<f64>;
}

/// What one `tell` did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Report {
    /// The generation that was told (0 for the first).
    pub generation: u64,
    /// The returns' statistics.
    pub returns: ReturnStats,
    /// The parameters of the best candidate of the generation.
    pub best_candidate: Vec<f64>,
    /// The mean after the update.
    pub mean: Vec<f64>,
    /// The standard deviations after the update (None for finite differences).
    pub std: Option<Vec<f64>>,
    /// Method-specific figures.
    pub details: Details,
}

impl Report {
    /// Mean of the standard deviations (0 when the method keeps none).
    pub fn mean_std(&self) -> f64 {
        self.std
            .as_ref()
            .map_or(0.0, |s| s.iter().sum::<f64>() / s.len() as f64)
    }
}

impl Report {
    /// Rejects a report holding a number that is not finite, so that no state or file is
    /// ever written with one (JSON would turn it into `null`).
    pub(crate) fn check_finite(self, method: &'static str) -> Result<Report> {
        let d = self.details.figures();
        let r = &self.returns;
        let figures = [r.mean, r.max, r.min].into_iter().chain(d);
        let vectors = self
            .mean
            .iter()
            .chain(self.std.iter().flatten())
            .chain(&self.best_candidate);
        if figures.chain(vectors.copied()).all(f64::is_finite) {
            Ok(self)
        } else {
            Err(Error::Overflow {
                method,
                quantity: "a figure of the generation's report",
                hint: "the returns or parameters are too large for f64 arithmetic; rescale them",
            })
        }
    }
}

/// The power of two 2^-e that brings the largest magnitude among `values` into [0.5, 1)
/// (1 when every value is 0 or subnormal).
///
/// Multiplying by a power of two is exact, and it commutes with the rounding of sums,
/// products and quotients, so a weighted average computed from scaled weights carries the
/// same bits as the plain one wherever the plain one does not overflow, and cannot overflow
/// where the plain one would (values 2^1022 times smaller than the largest lose precision).
pub(crate) fn pow2_scale(values: impl IntoIterator<Item = f64>) -> f64 {
    let largest = values.into_iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let biased = ((largest.to_bits() >> 52) & 0x7ff) as i32;
    if biased == 0 || biased == 0x7ff {
        return 1.0;
    }
    // largest lies in [2^(biased - 1023), 2^(biased - 1022)); scale by 2^-(biased - 1022).
    pow2(1022 - biased)
}

/// 2^k for k in -1074..=1023, exactly (subnormal below -1022).
fn pow2(k: i32) -> f64 {
    if k >= -1022 {
        f64::from_bits(((k + 1023) as u64) << 52)
    } else {
        f64::from_bits(1u64 << (k + 1074))
    }
}

/// The mean of finite values, summed in order at a power-of-two scale: finite for finite
/// inputs, and bit for bit `sum / len` wherever the plain sum does not overflow.
pub(crate) fn scaled_mean(values: impl Iterator<Item = f64> + Clone) -> f64 {
    let s = pow2_scale(values.clone());
    let (sum, count) = values.fold((0.0, 0usize), |(a, c), v| (a + v * s, c + 1));
    (sum / count as f64) / s
}

/// For an optimizer that keeps a `state: $state` of what cannot be derived and derives the
/// rest in `from_parts`: equality, serialisation and (checked) deserialisation through the
/// state alone. The state is written with a fingerprint of the optimizer's positive
/// definite covariance matrix (its `covariance_fingerprint()`), by which a load that finds
/// the matrix unchanged skips factorising it to check it again.
macro_rules! checkpointed_as {
    ($ty:ident, $state:ident) => {
        impl PartialEq for $ty {
            /// Two optimizers are equal when their checkpoints are (derived data aside).
            fn eq(&self, other: &Self) -> bool {
                self.state == other.state
            }
        }

        impl TryFrom<$state> for $ty {
            type Error = Error;
            fn try_from(state: $state) -> Result<$ty> {
                $ty::from_parts(state)
            }
        }

        impl Serialize for $ty {
            /// As its state, with the fingerprint of its covariance matrix
            /// (`covariance_definite_xxh3`, from its `covariance_fingerprint()`).
            fn serialize<S: serde::Serializer>(
                &self,
                s: S,
            ) -> std::result::Result<S::Ok, S::Error> {
                #[derive(Serialize)]
                struct Written<'a, T> {
                    #[serde(flatten)]
                    state: &'a T,
                    #[serde(skip_serializing_if = "Option::is_none")]
                    covariance_definite_xxh3: Option<String>,
                }
                Written {
                    state: &self.state,
                    covariance_definite_xxh3: self.covariance_fingerprint(),
                }
                .serialize(s)
            }
        }
    };
}
pub(crate) use checkpointed_as;

/// Checks a `tell` against the pending candidates: there must be some, the returns must
/// match them in number and all be finite.
pub(crate) fn check_tell<'a>(
    generation: u64,
    pending: Option<&'a Candidates>,
    returns: &[f64],
) -> Result<&'a Candidates> {
    let candidates = pending.ok_or(Error::TellWithoutAsk { generation })?;
    if returns.len() != candidates.len() {
        return Err(Error::WrongReturnCount {
            generation,
            expected: candidates.len(),
            found: returns.len(),
        });
    }
    if let Some((index, &value)) = returns.iter().enumerate().find(|(_, r)| !r.is_finite()) {
        return Err(Error::NonFiniteReturn { index, value });
    }
    Ok(candidates)
}

/// The returns as the method maximises them: negated when the config minimises costs.
pub(crate) fn oriented(values: &[f64], minimize: bool) -> std::borrow::Cow<'_, [f64]> {
    if minimize {
        std::borrow::Cow::Owned(values.iter().map(|v| -v).collect())
    } else {
        std::borrow::Cow::Borrowed(values)
    }
}

/// Indices of `returns` from best to worst; ties keep the lower index first, so the order
/// (and every sum taken in it) does not depend on how candidates were numbered.
pub(crate) fn ranking(returns: &[f64]) -> Vec<usize> {
    let mut order: Vec<usize> = (0..returns.len()).collect();
    order.sort_by(|&a, &b| returns[b].total_cmp(&returns[a]).then(a.cmp(&b)));
    order
}

/// Euclidean norm; taken at a power-of-two scale when the plain sum of squares
/// overflows, so it is finite whenever the true norm is.
pub(crate) fn norm(v: &[f64]) -> f64 {
    let plain = v.iter().map(|x| x * x).sum::<f64>().sqrt();
    if plain.is_finite() {
        return plain;
    }
    let s = pow2_scale(v.iter().copied());
    v.iter().map(|x| (x * s) * (x * s)).sum::<f64>().sqrt() / s
}

/// The largest |z| a standard-normal draw can take, with a wide margin: rand_distr's
/// ziggurat gives |z| < 14 for every 53-bit uniform.
pub(crate) const Z_BOUND: f64 = 64.0;

/// The first coordinate i at which |mean_i| + Z_BOUND * spread_i is not finite: a
/// distribution from which sampling could overflow (`spread_i` bounds |theta_i - mean_i|
/// per unit of z).
pub(crate) fn unsampleable(mean: &[f64], spread: impl Iterator<Item = f64>) -> Option<usize> {
    mean.iter()
        .zip(spread)
        .position(|(m, s)| !(m.abs() + Z_BOUND * s).is_finite())
}

/// Checks a deserialised optimizer state: a generation counter that can advance, vectors
/// of the right length, a finite mean, positive finite stds from which sampling cannot
/// overflow, finite pending candidates of the right shape, inside the config's bounds
/// (`bounds`: the bounds and the initial mean they were checked against).
pub(crate) fn check_state(
    dim: usize,
    population: usize,
    generation: u64,
    mean: &[f64],
    std: Option<&[f64]>,
    pending: Option<&Candidates>,
    bounds: Option<(&crate::bounds::Bounds, &[f64])>,
) -> Result<()> {
    let bad = |what: String| Err(Error::InvalidState(what));
    if generation == u64::MAX {
        return bad("the generation counter is at its maximum".into());
    }
    if mean.len() != dim || mean.iter().any(|m| !m.is_finite()) {
        return bad(format!("the mean must hold {dim} finite numbers"));
    }
    if let Some(s) = std {
        if s.len() != dim || s.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
            return bad(format!("the std must hold {dim} finite numbers > 0"));
        }
        if let Some(i) = unsampleable(mean, s.iter().copied()) {
            return bad(format!(
                "mean[{i}] = {:e} with std {:e} would sample beyond the range of f64",
                mean[i], s[i]
            ));
        }
    }
    if let Some(c) = pending {
        if c.len() != population || c.dim() != dim || !c.is_well_formed() {
            return bad(format!(
                "pending candidates must be {population} vectors of {dim} numbers"
            ));
        }
        if c.iter().flatten().any(|v| !v.is_finite()) {
            return bad("a pending candidate holds a number that is not finite".into());
        }
    }
    if let Some((b, start)) = bounds {
        crate::bounds::check_pending(b, start, pending)?;
    }
    Ok(())
}

/// Rejects an update whose result is not finite (a learning rate far too large).
pub(crate) fn check_diverged(
    method: &'static str,
    values: &[f64],
    hint: &'static str,
) -> Result<()> {
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(index) => Err(Error::Diverged {
            method,
            index,
            hint,
        }),
    }
}

/// A key that older versions wrote and this one derives (a Cholesky factor, B and D, the
/// stds): read, checked for nothing, and dropped, so that old checkpoints still load while
/// every other unknown key is refused. Never written; every two are equal.
#[derive(Debug, Clone, Copy, Default)]
pub struct Dropped;

impl PartialEq for Dropped {
    fn eq(&self, _: &Self) -> bool {
        true
    }
}

impl<'de> Deserialize<'de> for Dropped {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        serde::de::IgnoredAny::deserialize(d).map(|_| Dropped)
    }
}
