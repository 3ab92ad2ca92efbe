//! Files that must not be lost: atomic writes, bounded reads, and the exclusive lock on a
//! state file. One implementation for the library's checkpoints, the CLI and the Python
//! package.
//!
//! The lock is the operating system's advisory lock (`flock` on Unix, `LockFileEx` on
//! Windows, through std's `File::try_lock`) on a lock file beside the state,
//! `<state>.lock`, which holds the id of the process that has it. The OS releases it when
//! the process ends, however it ends (`kill -9` included), so a stale lock cannot block a
//! run. The lock file itself is never deleted: deleting it would let two processes lock
//! two different files of the same name.

use crate::error::{Error, Result};
use std::fs::{File, OpenOptions, TryLockError};
use std::io::{Read, Seek, Write};
use std::path::{Path, PathBuf};

/// The largest state file read (a CMA-ES state at n = 2000 is about 16 MB packed).
pub const MAX_STATE_BYTES: u64 = 512 << 20;

/// The largest parameter, returns or TOML file read.
pub const MAX_INPUT_BYTES: u64 = 64 << 20;

fn io_error(what: String, e: std::io::Error) -> Error {
    Error::File(format!("{what}: {e}"))
}

/// Writes `bytes` to `path` atomically: a temporary file in the same directory, written,
/// synced when `durable`, then renamed over `path`, so a crash never leaves a torn file.
/// Without `durable` the rename is still atomic for a killed process, at a fraction of the
/// cost (for files whose loss only costs a recomputation).
pub fn write_atomically(path: &Path, bytes: &[u8], durable: bool) -> Result<()> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(|e| io_error(format!("creating {}", dir.display()), e))?;
    let mut tmp = tempfile::NamedTempFile::new_in(dir)
        .map_err(|e| io_error(format!("creating a temporary file in {}", dir.display()), e))?;
    // Temporary files are created private (0600); results are meant to be shared.
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        tmp.as_file()
            .set_permissions(std::fs::Permissions::from_mode(0o644))
            .map_err(|e| io_error(format!("setting permissions of {}", path.display()), e))?;
    }
    tmp.write_all(bytes)
        .and_then(|()| {
            if durable {
                tmp.as_file().sync_all()
            } else {
                Ok(())
            }
        })
        .map_err(|e| io_error(format!("writing {}", path.display()), e))?;
    tmp.persist(path).map_err(|e| {
        io_error(
            format!("renaming the temporary file to {}", path.display()),
            e.error,
        )
    })?;
    Ok(())
}

/// Reads at most `limit` bytes of UTF-8 text from `reader`; more is an error naming
/// `what`, so that `/dev/zero` or a wrong file cannot exhaust the memory.
pub fn read_bounded(reader: impl Read, limit: u64, what: &str) -> Result<String> {
    let mut bytes = Vec::new();
    reader
        .take(limit + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| io_error(format!("reading {what}"), e))?;
    if bytes.len() as u64 > limit {
        return Err(Error::File(format!(
            "{what} is larger than {limit} bytes; is it the right file?"
        )));
    }
    String::from_utf8(bytes).map_err(|_| Error::File(format!("{what} is not UTF-8 text")))
}

/// Reads a file of at most `limit` bytes as text.
pub fn read_file_bounded(path: &Path, limit: u64) -> Result<String> {
    let what = path.display().to_string();
    let file = File::open(path).map_err(|e| io_error(format!("opening {what}"), e))?;
    read_bounded(file, limit, &what)
}

/// The lock file beside a state file.
pub fn lock_path(state: &Path) -> PathBuf {
    let mut name = state.file_name().unwrap_or_default().to_os_string();
    name.push(".lock");
    state.with_file_name(name)
}

/// Held while a process works on a state file; dropping it releases the lock.
#[derive(Debug)]
pub struct StateLock {
    file: File,
}

impl StateLock {
    /// Takes the lock on `state`; when another process has it, fails at once with
    /// [`Error::InUse`] naming that process, or with `wait`, blocks until it is released.
    pub fn acquire(state: &Path, wait: bool) -> Result<StateLock> {
        let path = lock_path(state);
        if let Some(dir) = path.parent().filter(|p| !p.as_os_str().is_empty())
            && !dir.is_dir()
        {
            return Err(Error::File(format!(
                "the directory {} of the state file does not exist",
                dir.display()
            )));
        }
        let mut file = open(&path)?;
        match file.try_lock() {
            Ok(()) => {}
            Err(TryLockError::WouldBlock) if wait => file
                .lock()
                .map_err(|e| io_error(format!("waiting for the lock on {}", state.display()), e))?,
            Err(TryLockError::WouldBlock) => {
                let mut holder = String::new();
                let _ = file.read_to_string(&mut holder);
                return Err(Error::InUse {
                    path: state.display().to_string(),
                    holder: holder.trim().parse().ok(),
                });
            }
            Err(TryLockError::Error(e)) => {
                return Err(io_error(format!("locking {}", path.display()), e));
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

    /// Like [`acquire`](StateLock::acquire) for a process that only reads: where the lock
    /// file cannot be created (a read-only directory), it goes on without the lock, since
    /// the state is only ever replaced by an atomic rename and reads whole either way.
    pub fn acquire_for_reading(state: &Path, wait: bool) -> Result<Option<StateLock>> {
        match OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(lock_path(state))
        {
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::PermissionDenied | std::io::ErrorKind::ReadOnlyFilesystem
                ) =>
            {
                Ok(None)
            }
            _ => Self::acquire(state, wait).map(Some),
        }
    }
}

fn open(path: &Path) -> Result<File> {
    OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(path)
        .map_err(|e| io_error(format!("opening the lock file {}", path.display()), e))
}

impl Drop for StateLock {
    fn drop(&mut self) {
        // Clear the holder's id before the OS lock goes (it also goes on exit).
        let _ = self.file.set_len(0);
        let _ = self.file.unlock();
    }
}
