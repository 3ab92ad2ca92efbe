//! An exclusive lock on a state file, held for the whole of a command, so that two
//! commands on one run can never interleave (two tells of one generation, two drives).
//!
//! The lock is the operating system's advisory lock (`flock` on Unix, `LockFileEx` on
//! Windows, through std's `File::try_lock`) on a lock file beside the state,
//! `<state>.lock`, which holds the id of the process that has it. The OS releases it when
//! the process ends, however it ends (`kill -9` included), so a stale lock cannot block a
//! run. The lock file itself is never deleted: deleting it would let two processes lock
//! two different files of the same name.

use anyhow::{Context, Result, bail};
use std::fs::{File, OpenOptions, TryLockError};
use std::io::{Read, Seek, Write};
use std::path::{Path, PathBuf};

/// Held while a command works on a state file; dropping it releases the lock.
#[derive(Debug)]
pub struct StateLock {
    file: File,
}

/// The lock file beside a state file.
pub fn lock_path(state: &Path) -> PathBuf {
    let mut name = state.file_name().unwrap_or_default().to_os_string();
    name.push(".lock");
    state.with_file_name(name)
}

impl StateLock {
    /// Takes the lock on `state`; when another process has it, fails at once naming that
    /// process, or with `wait`, blocks until it is released.
    pub fn acquire(state: &Path, wait: bool) -> Result<StateLock> {
        let path = lock_path(state);
        if let Some(dir) = path.parent().filter(|p| !p.as_os_str().is_empty())
            && !dir.is_dir()
        {
            bail!(
                "the directory {} of the state file does not exist",
                dir.display()
            );
        }
        let mut file = Self::open(&path)?;
        match file.try_lock() {
            Ok(()) => {}
            Err(TryLockError::WouldBlock) if wait => file
                .lock()
                .with_context(|| format!("waiting for the lock on {}", state.display()))?,
            Err(TryLockError::WouldBlock) => {
                let mut holder = String::new();
                let _ = file.read_to_string(&mut holder);
                let holder = holder.trim();
                bail!(
                    "{} is in use by {}; wait for it to finish (or pass --wait to queue behind it)",
                    state.display(),
                    if holder.is_empty() {
                        "another process".to_string()
                    } else {
                        format!("process {holder}")
                    }
                );
            }
            Err(TryLockError::Error(e)) => {
                return Err(e).with_context(|| format!("locking {}", path.display()));
            }
        }
        // Record who holds it, for the message above; failing to is not an error.
        let _ = file
            .set_len(0)
            .and_then(|()| file.rewind())
            .and_then(|()| write!(file, "{}", std::process::id()))
            .and_then(|()| file.flush());
        Ok(StateLock { file })
    }
}

impl StateLock {
    /// Like [`acquire`](StateLock::acquire) for a command that only reads: where the lock
    /// file cannot be created (a read-only directory), it goes on without the lock, since
    /// the state is only ever replaced by an atomic rename and reads whole either way.
    pub fn acquire_for_reading(state: &Path, wait: bool) -> Result<Option<StateLock>> {
        match Self::open(&lock_path(state)) {
            Err(e)
                if e.downcast_ref::<std::io::Error>().is_some_and(|io| {
                    matches!(
                        io.kind(),
                        std::io::ErrorKind::PermissionDenied
                            | std::io::ErrorKind::ReadOnlyFilesystem
                    )
                }) =>
            {
                Ok(None)
            }
            _ => Self::acquire(state, wait).map(Some),
        }
    }

    fn open(path: &Path) -> Result<File> {
        OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(path)
            .with_context(|| format!("opening the lock file {}", path.display()))
    }
}

impl Drop for StateLock {
    fn drop(&mut self) {
        // Clear the holder's id before the OS lock goes (it also goes on exit).
        let _ = self.file.set_len(0);
        let _ = self.file.unlock();
    }
}
