//! The exclusive lock on a state file, held for the whole of a command, so that two
//! commands on one run can never interleave (two tells of one generation, two drives).
//! The lock itself is the library's ([`ephe::files::StateLock`]); this adds the CLI's hint.

use anyhow::Result;
pub use ephe::files::StateLock;
use std::path::Path;

/// Takes the lock on `state` (waiting for it with `wait`), or says how to get it.
///
/// # Errors
/// Another process holds the lock and `wait` is false (the message names the holder where
/// known and suggests `--wait`); the state's directory does not exist, or the lock file
/// cannot be opened or locked (see [`StateLock::acquire`]).
pub fn acquire(state: &Path, wait: bool) -> Result<StateLock> {
    StateLock::acquire(state, wait).map_err(hint)
}

/// Takes the lock for a command that only reads (see
/// [`StateLock::acquire_for_reading`]).
///
/// # Errors
/// As [`acquire`], except that a lock file that cannot be created for want of permission
/// (a read-only directory) is no error: the command then reads without the lock.
pub fn acquire_for_reading(state: &Path, wait: bool) -> Result<Option<StateLock>> {
    StateLock::acquire_for_reading(state, wait).map_err(hint)
}

fn hint(e: ephe::Error) -> anyhow::Error {
    match e {
        ephe::Error::InUse { .. } => {
            anyhow::anyhow!("{e}; wait for it to finish (or pass --wait to queue behind it)")
        }
        other => other.into(),
    }
}
