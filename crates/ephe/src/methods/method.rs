//! One config type, one optimizer type and one report type for all methods, chosen at run
//! time, generated from the one list of methods below (see [`crate::registry`]).
//!
//! Adding a method: write its module (its config implementing
//! [`Settings`], its optimizer implementing
//! [`Method`] and the crate's `shell::Rule`, its sampling and its update over the shared
//! `shell::Core`, from which it gets [`Optimizer`]; its details implementing
//! [`MethodDetails`]), declare the module in `methods/mod.rs`, and add one line to the list.

use crate::error::Result;
use crate::optimizer::{MethodDetails, Optimizer, Report};
use crate::param::Candidates;
use crate::registry::{self, Method, MethodInfo, Settings};
use serde::{Deserialize, Serialize};

/// Generates [`MethodConfig`], [`AnyOptimizer`] and [`Details`] from one list of
/// `Variant(OptimizerType, DetailsType)`; serde's tag of each is the variant's name in
/// snake_case, which a test checks against the method's [`Method::NAME`].
macro_rules! methods {
    ($($(#[$doc:meta])* $variant:ident($ty:ty, $details:ty)),* $(,)?) => {
        /// The config of any method, tagged by `method = "<name>"` in TOML and JSON.
        #[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
        #[serde(tag = "method", rename_all = "snake_case")]
        pub enum MethodConfig {
            $(#[doc = concat!("The config of ", stringify!($ty), ".")] $(#[$doc])* $variant(<$ty as Method>::Config),)*
        }

        /// An optimizer of any method; its serde form is a complete, resumable checkpoint.
        #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
        #[serde(tag = "method", rename_all = "snake_case")]
        #[allow(clippy::large_enum_variant)]
        pub enum AnyOptimizer {
            $(#[doc = concat!("An optimizer of ", stringify!($ty), ".")] $(#[$doc])* $variant($ty),)*
        }

        /// Figures particular to one method, tagged by its name.
        #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
        #[serde(tag = "method", rename_all = "snake_case")]
        #[non_exhaustive]
        pub enum Details {
            $(#[doc = concat!("The figures of ", stringify!($ty), ".")] $(#[$doc])* $variant($details),)*
        }

        impl MethodConfig {
            /// The method's short name.
            pub fn name(&self) -> &'static str {
                match self {
                    $(MethodConfig::$variant(_) => <$ty as Method>::NAME,)*
                }
            }

            fn settings(&self) -> &dyn SettingsView {
                match self {
                    $(MethodConfig::$variant(c) => c,)*
                }
            }

            fn settings_mut(&mut self) -> &mut dyn SettingsView {
                match self {
                    $(MethodConfig::$variant(c) => c,)*
                }
            }

            /// Checks the config and builds its optimizer.
            ///
            /// # Errors
            /// [`crate::Error`] naming the setting to change when the config is invalid.
            pub fn build(self) -> Result<AnyOptimizer> {
                Ok(match self {
                    $(MethodConfig::$variant(c) => AnyOptimizer::$variant(<$ty>::build(c)?),)*
                })
            }
        }

        /// Every method of the library, in the order of the list: the registry (built on
        /// the first call, from the configs' schemas and serde defaults, then kept).
        pub fn methods() -> &'static [MethodInfo] {
            static REGISTRY: std::sync::OnceLock<Vec<MethodInfo>> = std::sync::OnceLock::new();
            REGISTRY.get_or_init(|| vec![$(registry::info::<$ty>(|c| MethodConfig::$variant(c)),)*])
        }

        /// The names of the methods, in the order of the list (without building the
        /// registry: what a command line needs on every start).
        pub fn method_names() -> &'static [&'static str] {
            &[$(<$ty as Method>::NAME,)*]
        }

        impl AnyOptimizer {
            /// Checks a deserialised state (a checkpoint) for consistency.
            ///
            /// # Errors
            /// [`crate::Error::InvalidState`] (or the config's error) for an inconsistent
            /// state.
            pub fn validate(&self) -> Result<()> {
                match self {
                    $(AnyOptimizer::$variant(o) => o.validate(),)*
                }
            }

            /// The config the optimizer was built from.
            pub fn config(&self) -> MethodConfig {
                match self {
                    $(AnyOptimizer::$variant(o) => MethodConfig::$variant(o.config().clone()),)*
                }
            }

            /// The method's short name.
            pub fn name(&self) -> &'static str {
                match self {
                    $(AnyOptimizer::$variant(_) => <$ty as Method>::NAME,)*
                }
            }

            fn inner(&self) -> &dyn Optimizer {
                match self {
                    $(AnyOptimizer::$variant(o) => o,)*
                }
            }

            fn inner_mut(&mut self) -> &mut dyn Optimizer {
                match self {
                    $(AnyOptimizer::$variant(o) => o,)*
                }
            }
        }

        impl Details {
            /// The method the figures are of.
            pub fn method(&self) -> &'static str {
                match self {
                    $(Details::$variant(_) => <$ty as Method>::NAME,)*
                }
            }

            /// Every number the details hold (to check that a report is finite).
            pub fn figures(&self) -> Vec<f64> {
                match self {
                    $(Details::$variant(d) => d.figures(),)*
                }
            }
        }
    };
}

methods! {
    /// EPHE (`method = "ephe"`).
    Ephe(crate::Ephe, crate::ephe::EpheDetails),
    /// EPHE with a full covariance matrix (`method = "ephe_full"`; the paper's future work).
    EpheFull(crate::EpheFull, crate::ephe::EpheDetails),
    /// PGPE (`method = "pgpe"`).
    Pgpe(crate::Pgpe, crate::pgpe::PgpeDetails),
    /// Finite differences (`method = "fd"`).
    Fd(crate::FiniteDifference, crate::fd::FdDetails),
    /// CMA-ES (`method = "cmaes"`).
    Cmaes(crate::Cmaes, crate::cmaes::CmaesDetails),
    /// Restarts of another method (`method = "restarts"`): IPOP, BIPOP or plain restarts.
    Restarts(crate::restart::Restarts, crate::restart::RestartsDetails),
    Ars(crate::ars::Ars, crate::ars::ArsDetails),
}

/// [`Settings`] as a trait object (its generic supertraits left out).
trait SettingsView {
    fn seed(&self) -> u64;
    fn set_seed(&mut self, seed: u64);
    fn minimizes(&self) -> bool;
    fn scale_std(&mut self, factor: f64);
    fn scale_population(&mut self, factor: usize) -> Option<()>;
    fn initial_mean(&self) -> &[f64];
    fn set_initial_mean(&mut self, mean: Vec<f64>);
    fn needs_positive_returns(&self) -> bool;
    fn spread_is_fixed(&self) -> bool;
    fn spread_std(&self, dim: usize) -> Result<Option<f64>>;
}

impl<S: Settings> SettingsView for S {
    fn seed(&self) -> u64 {
        Settings::seed(self)
    }
    fn set_seed(&mut self, seed: u64) {
        Settings::set_seed(self, seed)
    }
    fn minimizes(&self) -> bool {
        Settings::minimizes(self)
    }
    fn scale_std(&mut self, factor: f64) {
        Settings::scale_std(self, factor)
    }
    fn scale_population(&mut self, factor: usize) -> Option<()> {
        Settings::scale_population(self, factor)
    }
    fn initial_mean(&self) -> &[f64] {
        Settings::initial_mean(self)
    }
    fn set_initial_mean(&mut self, mean: Vec<f64>) {
        Settings::set_initial_mean(self, mean)
    }
    fn needs_positive_returns(&self) -> bool {
        Settings::needs_positive_returns(self)
    }
    fn spread_is_fixed(&self) -> bool {
        Settings::spread_is_fixed(self)
    }
    fn spread_std(&self, dim: usize) -> Result<Option<f64>> {
        Settings::spread_std(self, dim)
    }
}

impl MethodConfig {
    /// Sets the seed of the sampling streams (of the base method, for restarts).
    pub fn with_seed(mut self, seed: u64) -> Self {
        self.settings_mut().set_seed(seed);
        self
    }

    /// The seed of the sampling streams.
    pub fn seed(&self) -> u64 {
        self.settings().seed()
    }

    /// True when the method is told costs to minimise.
    pub fn minimizes(&self) -> bool {
        self.settings().minimizes()
    }

    /// The config with its initial spread (initial_std; FD's perturbation) multiplied by
    /// `factor`; restarts are returned as they are.
    pub fn with_std_scaled(mut self, factor: f64) -> Self {
        self.settings_mut().scale_std(factor);
        self
    }

    /// The config with its population (and EPHE's K) multiplied by `factor`; None when
    /// the product overflows, or for restarts (which are not nested).
    pub fn with_population_scaled(mut self, factor: usize) -> Option<Self> {
        self.settings_mut().scale_population(factor)?;
        Some(self)
    }

    /// The initial mean (theta_0 for finite differences; the base method's for restarts).
    pub fn initial_mean(&self) -> &[f64] {
        self.settings().initial_mean()
    }

    /// Sets the initial mean (theta_0 for finite differences).
    pub fn with_initial_mean(mut self, mean: Vec<f64>) -> Self {
        self.settings_mut().set_initial_mean(mean);
        self
    }

    /// True when the update needs positive returns (EPHE with the paper's raw weights).
    pub fn needs_positive_returns(&self) -> bool {
        self.settings().needs_positive_returns()
    }

    /// True when the candidates' spread never changes (finite differences, ARS).
    pub fn spread_is_fixed(&self) -> bool {
        self.settings().spread_is_fixed()
    }

    /// The mean std of the candidates' spread for a method whose reports carry no std
    /// (finite differences: U(-b_i, b_i) has std b_i / sqrt(3)), over `dim` parameters;
    /// None for the others.
    ///
    /// # Errors
    /// The config's error for a spread it would refuse.
    pub fn spread_std(&self, dim: usize) -> Result<Option<f64>> {
        self.settings().spread_std(dim)
    }
}

impl Optimizer for AnyOptimizer {
    fn dim(&self) -> usize {
        self.inner().dim()
    }
    fn population(&self) -> usize {
        self.inner().population()
    }
    fn generation(&self) -> u64 {
        self.inner().generation()
    }
    fn mean(&self) -> &[f64] {
        self.inner().mean()
    }
    fn std(&self) -> Option<&[f64]> {
        self.inner().std()
    }
    fn ask(&mut self) -> &Candidates {
        self.inner_mut().ask()
    }
    fn pending(&self) -> Option<&Candidates> {
        self.inner().pending()
    }
    fn takes_pending_back(&self) -> bool {
        self.inner().takes_pending_back()
    }
    fn put_pending_back(&mut self, candidates: Candidates) -> Result<()> {
        self.inner_mut().put_pending_back(candidates)
    }
    fn refresh_for_ask(&mut self) -> bool {
        self.inner_mut().refresh_for_ask()
    }
    fn tell(&mut self, returns: &[f64]) -> Result<Report> {
        self.inner_mut().tell(returns)
    }
    fn step_scales(&self) -> Option<Vec<f64>> {
        self.inner().step_scales()
    }
    fn condition_number(&self) -> Option<f64> {
        self.inner().condition_number()
    }
    fn work_estimate(&self) -> f64 {
        self.inner().work_estimate()
    }
}

#[cfg(test)]
mod tests {
    use crate::{CmaesConfig, EpheConfig, MethodConfig, Optimizer};

    /// The work estimates order the methods as their costs do: a diagonal method's is its
    /// candidate values, a full covariance's grows with n^2 per candidate and n^3.
    #[test]
    fn work_estimates_follow_the_covariance() {
        let estimate = |c: MethodConfig| c.build().unwrap().work_estimate();
        let ephe = estimate(MethodConfig::Ephe(EpheConfig::new(vec![0.0; 256], 1.0)));
        assert_eq!(ephe, 256.0 * 20.0);
        let sep = estimate(MethodConfig::Cmaes(
            CmaesConfig::new(vec![0.0; 256], 1.0)
                .population(20)
                .diagonal(true),
        ));
        assert_eq!(sep, 256.0 * 20.0);
        let full = |n: usize| {
            estimate(MethodConfig::Cmaes(
                CmaesConfig::new(vec![0.0; n], 1.0).population(20),
            ))
        };
        let full_ephe =
            |n: usize| estimate(MethodConfig::EpheFull(EpheConfig::new(vec![0.0; n], 1.0)));
        for n in [16, 64, 256] {
            assert!(full(n) > 2.0 * 20.0 * (n * n) as f64, "{n}");
            assert!(full_ephe(n) > full_ephe(n / 2) * 4.0, "{n}");
        }
        // Where the Python binding releases the GIL (65,536): the 64-parameter full
        // methods, not a diagonal one of 256 x 20 values.
        assert!(full(64) >= 65536.0 && full_ephe(64) >= 65536.0 && ephe < 65536.0);
    }
}
