//! The one error type of the library.

/// Everything that can go wrong when building or driving an optimizer.
///
/// Each variant carries the offending values, and its message says what to change.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The population size N is zero.
    #[error("population size N=0; set N to at least 1 (the paper uses N=20)")]
    EmptyPopulation,
    /// The elite count K is outside 1..=N.
    #[error("elite count K={elite} must lie in 1..=N with population N={population}; {hint}")]
    EliteOutOfRange {
        /// K as given.
        elite: usize,
        /// N as given.
        population: usize,
        /// What to change.
        hint: &'static str,
    },
    /// The initial mean has no entries.
    #[error("the initial mean has no entries; give one value per policy parameter")]
    EmptyMean,
    /// A per-parameter setting has the wrong length.
    #[error(
        "{name} has {found} entries but the policy has {expected} parameters; give one value per parameter or a single scalar"
    )]
    DimensionMismatch {
        /// Name of the setting (as in the config file).
        name: &'static str,
        /// Number of policy parameters.
        expected: usize,
        /// Number of entries given.
        found: usize,
    },
    /// A setting that must be finite and strictly positive is not.
    #[error("{name}[{index}]={value} must be finite and > 0")]
    NotPositive {
        /// Name of the setting.
        name: &'static str,
        /// Index of the offending entry (0 for a scalar).
        index: usize,
        /// The offending value.
        value: f64,
    },
    /// A setting that must be finite is not.
    #[error("{name}[{index}]={value} must be finite")]
    NotFinite {
        /// Name of the setting.
        name: &'static str,
        /// Index of the offending entry.
        index: usize,
        /// The offending value.
        value: f64,
    },
    /// Symmetric sampling needs an even population.
    #[error("symmetric sampling pairs candidates (eta + eps, eta - eps), so N={population} must be even; use N={} or turn symmetric sampling off", population + 1)]
    OddSymmetricPopulation {
        /// N as given.
        population: usize,
    },
    /// `tell` was called with no pending `ask`.
    #[error("tell without a pending ask: call ask() for generation {generation} first")]
    TellWithoutAsk {
        /// The generation that would be told.
        generation: u64,
    },
    /// `tell` got the wrong number of returns.
    #[error(
        "tell got {found} returns but generation {generation} has {expected} candidates; give one return per candidate, in the order of ask()"
    )]
    WrongReturnCount {
        /// The current generation.
        generation: u64,
        /// N.
        expected: usize,
        /// Number of returns given.
        found: usize,
    },
    /// A return is NaN or infinite.
    #[error(
        "return of candidate {index} is {value}; every return must be finite (report a failed episode as a low finite return)"
    )]
    NonFiniteReturn {
        /// Candidate index.
        index: usize,
        /// The offending value.
        value: f64,
    },
    /// EPHE with raw weights got an elite return that is not strictly positive.
    #[error(
        "EPHE with weights = \"raw\" needs strictly positive returns (the paper's assumption), but elite candidate {index} returned {value}; make the reward positive (e.g. exp(-cost)) or set weights = \"shifted\" or \"rank\""
    )]
    NonPositiveReturn {
        /// Candidate index.
        index: usize,
        /// The offending value.
        value: f64,
    },
    /// An update produced a non-finite parameter; the optimizer was left unchanged.
    #[error("{method} update diverged: parameter {index} would become non-finite; {hint}")]
    Diverged {
        /// Method name.
        method: &'static str,
        /// Index of the first non-finite parameter.
        index: usize,
        /// What to change.
        hint: &'static str,
    },
    /// A required setting is missing.
    #[error("{name} is required: set it; {hint}")]
    Missing {
        /// The setting.
        name: &'static str,
        /// Where to find a value.
        hint: &'static str,
    },
    /// An update overflowed f64 arithmetic; the optimizer was left unchanged.
    #[error(
        "{method} update overflowed: {quantity} is not finite; the optimizer is unchanged; {hint}"
    )]
    Overflow {
        /// Method name.
        method: &'static str,
        /// What overflowed.
        quantity: &'static str,
        /// What to change.
        hint: &'static str,
    },
    /// A size is beyond what the library will allocate.
    #[error("{name} = {value} is too large: it must be at most {max}; {hint}")]
    TooLarge {
        /// The setting (or product of settings) as the user writes it.
        name: &'static str,
        /// The value given.
        value: u128,
        /// The largest value accepted.
        max: u128,
        /// What to change.
        hint: &'static str,
    },
    /// CMA-ES needs at least two candidates per generation.
    #[error(
        "CMA-ES population lambda={population} is too small: it must be at least 2 (the default for this dimension is {default}); raise population or leave it unset"
    )]
    PopulationTooSmall {
        /// lambda as given.
        population: usize,
        /// The tutorial's default lambda for the dimension.
        default: usize,
    },
    /// An objective failed (not an invalid episode: one that cannot go on).
    #[error("the objective failed: {0}")]
    Objective(String),
    /// An observer failed (a log or checkpoint that could not be written).
    #[error("an observer failed: {0}")]
    Observer(String),
    /// A candidate's episode was invalid on every attempt.
    #[error(
        "candidate {sample} of generation {generation} was invalid {attempts} times (last: {reason}); raise max_invalid or fix the evaluation"
    )]
    TooManyInvalid {
        /// The generation.
        generation: u64,
        /// The candidate.
        sample: usize,
        /// Evaluations made.
        attempts: u32,
        /// The last reason given.
        reason: String,
    },
    /// The loop was given no budget.
    #[error(
        "the run has no budget: set max_generations, max_episodes or max_time in the stop rules"
    )]
    NoBudget,
    /// Reading or writing a file failed.
    #[error("{message}")]
    File {
        /// What failed, on which path, and why.
        message: String,
        /// The operating system's kind of error (`NotFound`, `PermissionDenied`, ...) when
        /// an I/O call failed; `None` for a file whose content is refused (too large, not
        /// UTF-8) or a path that names no file.
        kind: Option<std::io::ErrorKind>,
    },
    /// Another process holds a state file's lock.
    #[error("{path} is in use by {}", holder.map_or("another process".to_string(), |p| format!("process {p}")))]
    InUse {
        /// The state file.
        path: String,
        /// The id of the process that holds it, when known.
        holder: Option<u32>,
    },
    /// A text is not a state file of this version.
    #[error("not a valid ephe state file (create one with `ephe init`): {0}")]
    NotAStateFile(String),
    /// The returns given to a state's tell are malformed.
    #[error("{0}")]
    BadReturns(String),
    /// Bounds that cannot hold.
    #[error("{0}")]
    InvalidBounds(String),
    /// A setting is out of its range (the message names it and what to change).
    #[error("{0}")]
    InvalidSetting(String),
    /// A stored state is inconsistent.
    #[error("invalid optimizer state: {0}")]
    InvalidState(String),
}

/// Shorthand for results of this crate.
pub type Result<T> = std::result::Result<T, Error>;

/// A state check failed on a freshly built optimizer: the fault is in the settings, so it
/// is reported as one (what `build` says, and what a loaded state would say).
pub(crate) fn as_setting(e: Error) -> Error {
    match e {
        Error::InvalidState(m) => Error::InvalidSetting(format!(
            "{m}; lower initial_std (or the perturbation) or rescale the parameters"
        )),
        other => other,
    }
}
