//! The methods, each in a module of its own (its config, its optimizer, its update rule
//! with the paper's equations, its report details): EPHE ([`ephe`], with its
//! [`baseline`]), EPHE with a full covariance ([`ephe_full`]), PGPE ([`pgpe`]), finite
//! differences ([`fd`]), CMA-ES and sep-CMA-ES ([`cmaes`]), ARS ([`ars`]) and restarts of
//! any of them ([`restart`]); [`method`] lists them once (`MethodConfig`, `AnyOptimizer`),
//! [`registry`] is what the front ends read of them, and `shell` (crate-private, so that
//! nothing outside can step an optimizer past its checks) is the part of an optimizer they
//! share (the config, the generation, the pending candidates, ask and tell). Each public
//! module is re-exported at the crate root (`ephe::cmaes`, ...).

pub mod ars;
pub mod baseline;
pub mod cmaes;
pub mod ephe;
pub mod ephe_full;
pub mod fd;
pub mod method;
pub mod pgpe;
pub mod registry;
pub mod restart;
pub(crate) mod shell;
