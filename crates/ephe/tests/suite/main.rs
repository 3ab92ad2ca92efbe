//! The integration tests of the `ephe` crate, one module per subject, in one test binary
//! (one binary links and instantiates the crate's generic code once, where twenty did it
//! twenty times: most of a rebuild of the tests after a change to the crate).
//! `cargo test -p ephe --test suite cmaes_lazy::` runs one module's tests.

mod common;

mod acceptance;
mod ars;
mod baseline;
mod batched;
mod bounds;
mod cmaes;
mod cmaes_lazy;
mod ephe_smoothing;
mod errors;
mod full_covariance;
mod golden;
mod nothing_lost;
mod properties;
mod registry;
mod restarts;
mod robustness;
mod runner;
mod send_sync;
mod shell;
mod state_spare;
mod step_size;
mod update_rules;
