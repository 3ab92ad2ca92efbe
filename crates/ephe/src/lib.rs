//! Black-box policy search behind one ask/tell interface: EPHE (diagonal and full
//! covariance), PGPE, finite differences, CMA-ES (and sep-CMA-ES), ARS and restarts of any
//! of them.
//!
//! # How the pieces connect
//! - A method is configured by a validated, serde-able config ([`EpheConfig`],
//!   [`PgpeConfig`], [`FdConfig`], or [`MethodConfig`] to choose at run time); `build()`
//!   checks it once, so a built optimizer is always valid.
//! - Every optimizer implements [`Optimizer`]: [`ask`](Optimizer::ask) hands out the N
//!   candidate parameter vectors of a generation, [`tell`](Optimizer::tell) takes their
//!   returns (maximised) and returns a [`Report`]. [`Optimizer::mean`] is the policy to deploy.
//! - Randomness comes only from [`seed`]: each stream is derived from (seed, generation,
//!   sample), so results never depend on scheduling.
//! - [`runner`] is the one generation loop: a [`Runner`] asks, evaluates an
//!   [`runner::Objective`] (in parallel, in sequence, in batches, or fallibly), retries
//!   invalid episodes ([`Outcome::Invalid`]) with fresh seeds, tells, calls
//!   [`runner::Observer`]s (logs, checkpoints, a closure that may stop the run) and checks
//!   the [`StopRules`]; [`run`] is its simplest form. Environments and policies for it
//!   live in `ephe_envs::generic`; this crate knows no physics.
//! - [`Bounds`] keep every candidate in a box; `minimize` on every config tells costs.
//! - Optimizers serialise with serde: the state is a checkpoint ([`AnyOptimizer`] for any
//!   method), to be checked with `validate()` after loading; [`state::State`] adds the
//!   episode seeds, the best episode and the last report, and is the CLI's and the Python
//!   package's state file.
//!
//! # Ask/tell in a few lines
//! ```
//! use ephe::{EpheConfig, Optimizer};
//! // Maximise a positive return peaked at theta = (0.5, -0.5, 1.0).
//! let target = [0.5, -0.5, 1.0];
//! let mut opt = EpheConfig::new(vec![0.0; 3], 2.0).seed(7).build()?;
//! for _ in 0..60 {
//!     let returns: Vec<f64> = opt
//!         .ask()
//!         .iter()
//!         .map(|theta| {
//!             let d2: f64 = theta.iter().zip(&target).map(|(t, c)| (t - c).powi(2)).sum();
//!             (-d2).exp()
//!         })
//!         .collect();
//!     let report = opt.tell(&returns)?;
//!     if report.returns.max > 0.999 {
//!         break;
//!     }
//! }
//! assert!(opt.mean().iter().zip(&target).all(|(m, c)| (m - c).abs() < 0.2));
//! # Ok::<(), ephe::Error>(())
//! ```

// Every public fallible function says how it fails (CI runs clippy with -D warnings).
#![warn(clippy::missing_errors_doc)]

// The ask/tell interface and its parts, one module each; the methods, the files a run
// keeps, and the generation loop, one folder each.
pub mod bounds;
pub mod error;
pub mod linalg;
pub mod methods;
pub mod optimizer;
pub mod param;
pub mod runner;
pub mod seed;
pub mod store;

pub use crate::methods::{
    ars, baseline, cmaes, ephe, ephe_full, fd, method, pgpe, registry, restart,
};
pub use crate::store::{asked, files, packed, state, strict_json};

pub use crate::bounds::Bounds;
pub use crate::cmaes::{Cmaes, CmaesConfig};
pub use crate::ephe::{Ephe, EpheConfig, SigmaEstimate, Weights};
pub use crate::ephe_full::EpheFull;
pub use crate::error::{Error, Result};
pub use crate::fd::{FdConfig, FiniteDifference};
pub use crate::method::{AnyOptimizer, MethodConfig, method_names, methods};
pub use crate::optimizer::{Details, MethodDetails, Optimizer, Report, ReturnStats};
pub use crate::param::{Candidates, PerParam};
pub use crate::pgpe::{Pgpe, PgpeConfig};
pub use crate::registry::{Method, MethodInfo, Settings};
pub use crate::runner::{
    EvalContext, Outcome, RunOptions, RunOutcome, Runner, StopReason, StopRules, generation,
    generation_batched, run,
};
