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
    Error::File {
        message: format!("{what}: {e}"),
        kind: Some(e.kind()),
    }
}

/// A file error that no I/O call reported (the kind is None).
fn file_error(message: String) -> Error {
    Error::File {
        message,
        kind: None,
    }
}

/// The marker in the names of this module's temporary files:
/// `.<name>.ephe-tmp.<pid>.<random>` beside `<name>`.
const TEMP_MARKER: &str = ".ephe-tmp.";

/// Writes `bytes` to `path` atomically: a temporary file in the same directory, written,
/// synced when `durable`, then renamed over `path`, so a crash never leaves a torn file.
/// Without `durable` the rename is still atomic for a killed process, at a fraction of the
/// cost (for files whose loss only costs a recomputation).
///
/// The file keeps the mode of the file it replaces; a new file gets 0666 less the umask
/// (0644 under the usual 022, 0600 under 077). A temporary file left by a write of `path`
/// whose process has died (killed mid-write) is removed here (on Linux, where a process's
/// liveness can be read from /proc).
///
/// # Errors
/// [`Error::File`] naming the step that failed (the directory, the temporary file, the
/// write or the rename); `path` is then unchanged.
pub fn write_atomically(path: &Path, bytes: &[u8], durable: bool) -> Result<()> {
    write_atomically_with(path, durable, |out| {
        out.write_all(bytes)
            .map_err(|e| io_error(format!("writing {}", path.display()), e))
    })
}

/// [`write_atomically`] of what `fill` writes, streamed into the temporary file through a
/// 64 kB buffer: a large file (a megabyte of CMA-ES state) is never held whole in memory,
/// whose fresh pages cost a short command more than the writing.
///
/// # Errors
/// As [`write_atomically`], and `fill`'s own; `path` is then unchanged and the temporary
/// file removed.
pub fn write_atomically_with(
    path: &Path,
    durable: bool,
    fill: impl FnOnce(&mut dyn Write) -> Result<()>,
) -> Result<()> {
    write_atomically_keeping(path, durable, fill, false)
}

/// [`write_atomically_with`]; with `keep_spare`, the file replaced is kept as the spare of
/// [`replace_state_with`] (a hard link made before the rename, where the file has one link
/// and no spare exists; removed again if the rename fails).
fn write_atomically_keeping(
    path: &Path,
    durable: bool,
    fill: impl FnOnce(&mut dyn Write) -> Result<()>,
    keep_spare: bool,
) -> Result<()> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(|e| io_error(format!("creating {}", dir.display()), e))?;
    let name = path.file_name().unwrap_or_default().to_string_lossy();
    remove_stale_temporaries(dir, &name);
    let prefix = format!(".{name}{TEMP_MARKER}{}.", std::process::id());
    let mut builder = tempfile::Builder::new();
    builder.prefix(&prefix);
    #[cfg(unix)]
    let existing_mode = {
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(path)
            .ok()
            .filter(std::fs::Metadata::is_file)
            .map(|m| m.permissions().mode() & 0o7777);
        // Created with the replaced file's mode (never wider; the umask may narrow it,
        // and the exact mode is set below), else 0666 less the umask like any new file
        // (tempfile's default is 0600).
        builder.permissions(std::fs::Permissions::from_mode(mode.unwrap_or(0o666)));
        mode
    };
    let tmp = builder
        .tempfile_in(dir)
        .map_err(|e| io_error(format!("creating a temporary file in {}", dir.display()), e))?;
    #[cfg(unix)]
    if let Some(mode) = existing_mode {
        use std::os::unix::fs::PermissionsExt;
        tmp.as_file()
            .set_permissions(std::fs::Permissions::from_mode(mode))
            .map_err(|e| io_error(format!("setting permissions of {}", path.display()), e))?;
    }
    let mut out = std::io::BufWriter::with_capacity(1 << 16, tmp.as_file());
    fill(&mut out)?;
    out.flush()
        .and_then(|()| {
            if durable {
                tmp.as_file().sync_all()
            } else {
                Ok(())
            }
        })
        .map_err(|e| io_error(format!("writing {}", path.display()), e))?;
    drop(out);
    let spare = keep_spare.then(|| keep_as_spare(path)).flatten();
    tmp.persist(path).map_err(|e| {
        if let Some(spare) = &spare {
            let _ = std::fs::remove_file(spare);
        }
        io_error(
            format!("renaming the temporary file to {}", path.display()),
            e.error,
        )
    })?;
    Ok(())
}

/// Links the state file `path` as its spare, when it is a plain file of one link and the
/// spare's name is free: the spare's path then, else None (nothing was made).
fn keep_as_spare(path: &Path) -> Option<PathBuf> {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        use std::os::unix::fs::MetadataExt;
        let meta = std::fs::symlink_metadata(path).ok()?;
        if !meta.is_file() || meta.nlink() != 1 {
            return None;
        }
        let spare = spare_path(path);
        std::fs::hard_link(path, &spare).ok()?;
        Some(spare)
    }
    #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
    {
        let _ = path;
        None
    }
}

/// The marker of a state file's spare: `.<name>.ephe-spare` beside `<name>`.
const SPARE_MARKER: &str = ".ephe-spare";

/// The spare of the state file `path` (see [`replace_state_with`]).
pub fn spare_path(path: &Path) -> PathBuf {
    let name = path.file_name().unwrap_or_default().to_string_lossy();
    path.with_file_name(format!(".{name}{SPARE_MARKER}"))
}

/// Replaces the state file `path`, whose lock the caller holds, as atomically as
/// [`write_atomically_with`], by writing over its spare and exchanging the two.
///
/// The spare, `.<name>.ephe-spare` beside the state, is the state's previous file: the
/// next state is written over it in place (its blocks already allocated), synced when
/// `durable`, given the state's mode, and swapped with the state in one atomic step
/// (Linux's `renameat2(RENAME_EXCHANGE)`), so that the file replaced becomes the spare.
/// Nothing is allocated, freed or discarded on the disk: on ext4 mounted with `discard` a
/// megabyte's replacement costs 1.4 ms instead of 3.4 (the rename over a file alone 0.9:
/// it frees and discards the old file's blocks; docs/PERFORMANCE.md). The first write of
/// a state (no spare yet) is [`write_atomically_with`]'s, which keeps the replaced file as
/// the spare (a hard link made before the rename).
///
/// Where this cannot be done it falls back to [`write_atomically_with`]: another system
/// than Linux with glibc, a file system without the exchange, a lock of another path, a
/// spare that is not a plain file of one link (a link, a directory, a file hard-linked
/// elsewhere: never written), a state hard-linked elsewhere (never made a spare).
///
/// A reader that opened the state before a save reads a whole file as before as long as
/// it finishes before the save after next (which writes over that file);
/// [`read_file_bytes_bounded`] checks that the file did not change while it read it.
///
/// # Errors
/// As [`write_atomically_with`]; `path` is then unchanged (the spare may hold part of the
/// state that was being written).
pub fn replace_state_with(
    path: &Path,
    lock: &StateLock,
    durable: bool,
    fill: impl FnOnce(&mut dyn Write) -> Result<()>,
) -> Result<()> {
    if lock.state != path {
        return write_atomically_with(path, durable, fill);
    }
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    if let Some(spare) = open_spare(path) {
        return write_over_spare(path, spare, durable, fill);
    }
    write_atomically_keeping(path, durable, fill, true)
}

/// The spare of `path` opened for writing, when it is a plain file of one link owned by
/// this user (`O_NOFOLLOW`: a symbolic link in its place is not followed).
#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn open_spare(path: &Path) -> Option<File> {
    use std::os::unix::fs::{MetadataExt, OpenOptionsExt};
    let file = OpenOptions::new()
        .write(true)
        .custom_flags(nix::libc::O_NOFOLLOW | nix::libc::O_NONBLOCK)
        .open(spare_path(path))
        .ok()?;
    let meta = file.metadata().ok()?;
    let own = std::fs::metadata(path).ok()?;
    (meta.is_file() && meta.nlink() == 1 && meta.uid() == own.uid()).then_some(file)
}

/// [`replace_state_with`] with the spare opened: written over, cut to length, synced,
/// given the state's mode, then exchanged with the state (or renamed over it where the
/// exchange is refused).
#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn write_over_spare(
    path: &Path,
    spare: File,
    durable: bool,
    fill: impl FnOnce(&mut dyn Write) -> Result<()>,
) -> Result<()> {
    use nix::fcntl::{AT_FDCWD, RenameFlags, renameat2};
    use std::os::unix::fs::PermissionsExt;
    let writing = |e| io_error(format!("writing {}", path.display()), e);
    let spare_name = spare_path(path);
    let mut out = std::io::BufWriter::with_capacity(1 << 16, &spare);
    fill(&mut out)?;
    let len = out.stream_position().map_err(writing)?;
    out.flush().map_err(writing)?;
    drop(out);
    spare.set_len(len).map_err(writing)?;
    if let Ok(meta) = std::fs::metadata(path) {
        let mode = meta.permissions().mode() & 0o7777;
        spare
            .set_permissions(std::fs::Permissions::from_mode(mode))
            .map_err(|e| io_error(format!("setting permissions of {}", path.display()), e))?;
    }
    if durable {
        spare.sync_all().map_err(writing)?;
    }
    drop(spare);
    match renameat2(
        AT_FDCWD,
        &spare_name,
        AT_FDCWD,
        path,
        RenameFlags::RENAME_EXCHANGE,
    ) {
        Ok(()) => Ok(()),
        // No state to exchange with (moved away), or a file system without the exchange:
        // the spare replaces the state as a temporary file would.
        Err(_) => std::fs::rename(&spare_name, path).map_err(|e| {
            io_error(
                format!("renaming {} to {}", spare_name.display(), path.display()),
                e,
            )
        }),
    }
}

/// Removes the temporary files of earlier writes of `name` in `dir` whose writing process
/// is gone (a write killed between creating and renaming its file). Best effort: a file
/// that cannot be removed stays, and nothing is removed where liveness cannot be read.
fn remove_stale_temporaries(dir: &Path, name: &str) {
    if !cfg!(target_os = "linux") {
        return;
    }
    let prefix = format!(".{name}{TEMP_MARKER}");
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let file_name = entry.file_name();
        let Some(rest) = file_name.to_str().and_then(|n| n.strip_prefix(&prefix)) else {
            continue;
        };
        let Some(pid) = rest.split('.').next().and_then(|p| p.parse::<u32>().ok()) else {
            continue;
        };
        let alive = Path::new("/proc").join(pid.to_string()).exists();
        if !alive && entry.file_type().is_ok_and(|t| t.is_file()) {
            let _ = std::fs::remove_file(entry.path());
        }
    }
}

/// Resolves the path of a state file once, so that its lock and its writes go to the same
/// file whatever name it is reached by: symbolic links are followed to their target (which
/// is then written through, the link staying a link), and the directory is made absolute
/// and canonical. A path that does not exist yet resolves within its canonical directory.
///
/// # Errors
/// [`Error::File`] when the directory does not exist, the path names no file (`/`, `..`),
/// or a chain of links is longer than 40.
pub fn resolve(path: &Path) -> Result<PathBuf> {
    let mut p = path.to_path_buf();
    for _ in 0..40 {
        match std::fs::symlink_metadata(&p) {
            Ok(m) if m.file_type().is_symlink() => {
                let target = std::fs::read_link(&p)
                    .map_err(|e| io_error(format!("reading the link {}", p.display()), e))?;
                p = match p.parent() {
                    Some(dir) if target.is_relative() => dir.join(target),
                    _ => target,
                };
            }
            _ => {
                let Some(name) = p.file_name() else {
                    return Err(file_error(format!(
                        "{} does not name a file; give the path of a state file",
                        path.display()
                    )));
                };
                let dir = p
                    .parent()
                    .filter(|d| !d.as_os_str().is_empty())
                    .unwrap_or(Path::new("."));
                let dir = std::fs::canonicalize(dir).map_err(|e| {
                    io_error(
                        format!("the directory {} of {}", dir.display(), path.display()),
                        e,
                    )
                })?;
                return Ok(dir.join(name));
            }
        }
    }
    Err(file_error(format!(
        "{}: more than 40 symbolic links in a chain",
        path.display()
    )))
}

/// Reads at most `limit` bytes of UTF-8 text from `reader`; more is an error naming
/// `what`, so that `/dev/zero` or a wrong file cannot exhaust the memory.
///
/// # Errors
/// [`Error::File`]: a read that failed (with its `kind`), more than `limit` bytes, or text
/// that is not UTF-8.
pub fn read_bounded(reader: impl Read, limit: u64, what: &str) -> Result<String> {
    read_bounded_sized(reader, limit, what, 0)
}

/// [`read_bounded`] into a buffer of `expected` bytes to start with (a file's length), so
/// that a large file is read without growing and copying the buffer.
fn read_bounded_sized(reader: impl Read, limit: u64, what: &str, expected: u64) -> Result<String> {
    let bytes = read_bytes_sized(reader, limit, what, expected)?;
    String::from_utf8(bytes).map_err(|_| file_error(format!("{what} is not UTF-8 text")))
}

/// The bytes of [`read_bounded_sized`], text or not.
fn read_bytes_sized(reader: impl Read, limit: u64, what: &str, expected: u64) -> Result<Vec<u8>> {
    let capacity = usize::try_from(expected.min(limit).saturating_add(1)).unwrap_or(0);
    let mut bytes = Vec::with_capacity(capacity);
    reader
        .take(limit + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| io_error(format!("reading {what}"), e))?;
    if bytes.len() as u64 > limit {
        return Err(file_error(format!(
            "{what} is larger than {limit} bytes; is it the right file?"
        )));
    }
    Ok(bytes)
}

/// Reads a file of at most `limit` bytes as text.
///
/// # Errors
/// Those of [`read_bounded`], and [`Error::File`] when the file cannot be opened (with its
/// `kind`, e.g. `NotFound`).
pub fn read_file_bounded(path: &Path, limit: u64) -> Result<String> {
    let what = path.display().to_string();
    let file = File::open(path).map_err(|e| io_error(format!("opening {what}"), e))?;
    let expected = file.metadata().map(|m| m.len()).unwrap_or(0);
    read_bounded_sized(file, limit, &what, expected)
}

/// Reads a file of at most `limit` bytes, text or not (a state file, JSON or CBOR: see
/// [`crate::state::State::from_bytes`]).
///
/// A regular file is read again when it changed while it was read (its length, its
/// modification or its status change time differ after the read): a state's spare is
/// written over in place (see [`replace_state_with`]), so a reader that holds no lock and
/// lags two saves behind would otherwise read parts of two states.
///
/// # Errors
/// As [`read_file_bounded`], but for the UTF-8 check; a file that changed during each of
/// three reads.
pub fn read_file_bytes_bounded(path: &Path, limit: u64) -> Result<Vec<u8>> {
    let what = path.display().to_string();
    for _ in 0..3 {
        let file = File::open(path).map_err(|e| io_error(format!("opening {what}"), e))?;
        let before = file.metadata().ok();
        let expected = before.as_ref().map_or(0, std::fs::Metadata::len);
        let bytes = read_bytes_sized(&file, limit, &what, expected)?;
        match (before, file.metadata()) {
            (Some(before), Ok(after)) if before.is_file() && !same_version(&before, &after) => {}
            _ => return Ok(bytes),
        }
    }
    Err(file_error(format!(
        "{what} changed while it was read, three times over; is another program writing it in place?"
    )))
}

/// Whether two looks at one open file saw the same contents: the same length, modification
/// time and (on Unix) status change time.
fn same_version(a: &std::fs::Metadata, b: &std::fs::Metadata) -> bool {
    #[cfg(unix)]
    let same_ctime = {
        use std::os::unix::fs::MetadataExt;
        (a.ctime(), a.ctime_nsec()) == (b.ctime(), b.ctime_nsec())
    };
    #[cfg(not(unix))]
    let same_ctime = true;
    a.len() == b.len() && a.modified().ok() == b.modified().ok() && same_ctime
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
    /// The state file it locks (as given to [`StateLock::acquire`]).
    state: PathBuf,
}

impl StateLock {
    /// Takes the lock on `state`; when another process has it, fails at once with
    /// [`Error::InUse`] naming that process, or with `wait`, blocks until it is released.
    ///
    /// # Errors
    /// [`Error::InUse`] (naming the holder's process where known) when another process
    /// holds it and `wait` is false; [`Error::File`] when the state's directory does not
    /// exist or the lock file cannot be opened or locked.
    pub fn acquire(state: &Path, wait: bool) -> Result<StateLock> {
        let path = lock_path(state);
        if let Some(dir) = path.parent().filter(|p| !p.as_os_str().is_empty())
            && !dir.is_dir()
        {
            return Err(file_error(format!(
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
                // The holder's id: a few digits; an edited lock file cannot flood memory.
                let mut holder = String::new();
                let _ = (&mut file).take(32).read_to_string(&mut holder);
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
        Ok(StateLock {
            file,
            state: state.to_path_buf(),
        })
    }

    /// Like [`acquire`](StateLock::acquire) for a process that only reads: where the lock
    /// file cannot be created (a read-only directory), it goes on without the lock, since
    /// the state is only ever replaced by an atomic rename and reads whole either way.
    ///
    /// # Errors
    /// As [`StateLock::acquire`].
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
