//! What a run keeps on disk: the run state that the CLI, the Python package and every loop
//! checkpoint with ([`state`]), written atomically under a lock ([`files`]), with symmetric
//! matrices and other large vectors packed losslessly ([`packed`]) and read strictly
//! ([`strict_json`]: a key given twice is an error), and the record of an `ask` beside it
//! ([`asked`]). Each is re-exported at the crate root (`ephe::state`, ...).

pub mod asked;
pub mod files;
pub mod packed;
pub mod state;
pub mod strict_json;
