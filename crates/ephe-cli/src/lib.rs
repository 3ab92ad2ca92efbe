//! The `ephe` command line's modules, as a library so that fuzz targets and tests reach
//! its parsers (experiment files, evaluator replies). The binary (`src/main.rs`) is the
//! only intended user; the items are documented for maintainers, not as a stable API.

#![allow(missing_docs)]

pub mod drive;
pub mod experiment;
pub mod fuzzing;
pub mod heap;
pub mod io;
pub mod lock;
pub mod methods;
pub mod plot;
pub mod policy;
pub mod protocol;
pub mod protocol_cli;
pub mod simulate;
pub mod stats;
