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
/// next state is written over it in place (its blocks already allocated), synced, and
/// swapped with the state in one atomic step (Linux's `renameat2(RENAME_EXCHANGE)`), so
/// that the file replaced becomes the spare. No new file is made and none is deleted: on
/// ext4 mounted with `discard` a megabyte's replacement costs 1.4 ms instead of 3.4 (a
/// rename over a file frees and discards the old file's blocks; docs/PERFORMANCE.md). The
/// first write of a state (no spare yet) is [`write_atomically_with`]'s, which keeps the
/// replaced file as the spare (a hard link made before the rename). The spare is scratch:
/// it holds an older state, or part of one after a save that failed, and is never read.
///
/// [`write_atomically_with`] is used instead (and no spare kept) without `durable` (data
/// written over old blocks is not ordered before the exchange by the file system, as a new
/// file's is before a rename), on systems other than Linux with glibc, on a file system
/// without the exchange, for a lock of another path, and when the spare is not a plain file
/// of one link with the state's owner, group and mode (a link, a directory, a file
/// hard-linked elsewhere: never written; a spare of a mode the state no longer has, after
/// a `chmod`, is removed, and the file replaced then is not kept, so that no file that was
/// ever readable under the old mode receives a later state). A state hard-linked elsewhere
/// is never made a spare.
///
/// The spare is written under an exclusive `flock` of its own, and a reader of
/// [`read_file_bytes_bounded`] holds a shared one on the file it reads: a spare being read
/// (a reader that opened the state before the last save and is still reading) is not
/// written; the save then takes the temporary file's way.
///
/// # Errors
/// As [`write_atomically_with`]; `path` is then unchanged.
pub fn replace_state_with(
    path: &Path,
    lock: &StateLock,
    durable: bool,
    fill: impl FnOnce(&mut dyn Write) -> Result<()>,
) -> Result<()> {
    if lock.state != path || !durable {
        return write_atomically_with(path, durable, fill);
    }
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    match open_spare(path) {
        Spare::Usable(spare) => return write_over_spare(path, spare, fill),
        Spare::Busy => return write_atomically_keeping(path, durable, fill, false),
        Spare::Stale => {
            let _ = std::fs::remove_file(spare_path(path));
            return write_atomically_keeping(path, durable, fill, false);
        }
        Spare::Missing => {}
    }
    write_atomically_keeping(path, durable, fill, true)
}

/// What stands in a state's spare's place.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
enum Spare {
    /// Nothing (or nothing ephe would ever write or remove): a spare may be kept.
    Missing,
    /// The spare, opened for writing and locked exclusively.
    Usable(File),
    /// The spare, locked by a reader: written neither over nor away this time.
    Busy,
    /// A spare of another mode, owner or group than the state's: to be removed.
    Stale,
}

/// The spare of `path` when it is a plain file of one link with the state's owner, group
/// and mode, opened for writing (`O_NOFOLLOW`, and only after its type was read without
/// following a link; the file opened must be the one looked at) and locked exclusively.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn open_spare(path: &Path) -> Spare {
    use std::os::unix::fs::{MetadataExt, OpenOptionsExt};
    let name = spare_path(path);
    let (Ok(seen), Ok(state)) = (std::fs::symlink_metadata(&name), std::fs::metadata(path)) else {
        return Spare::Missing;
    };
    if !seen.is_file() || seen.nlink() != 1 {
        return Spare::Missing;
    }
    if (seen.uid(), seen.gid(), seen.mode()) != (state.uid(), state.gid(), state.mode()) {
        return Spare::Stale;
    }
    let Ok(file) = OpenOptions::new()
        .write(true)
        .custom_flags(nix::libc::O_NOFOLLOW | nix::libc::O_NONBLOCK)
        .open(&name)
    else {
        return Spare::Missing;
    };
    match file.metadata() {
        Ok(m) if (m.dev(), m.ino(), m.nlink()) == (seen.dev(), seen.ino(), 1) => {}
        _ => return Spare::Missing,
    }
    match file.try_lock() {
        Ok(()) => Spare::Usable(file),
        Err(_) => Spare::Busy,
    }
}

/// [`replace_state_with`] with the spare opened and locked: written over, cut to length,
/// synced, then exchanged with the state (or renamed over it where the exchange is
/// refused: no state to exchange with, a file system without the exchange).
#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn write_over_spare(
    path: &Path,
    spare: File,
    fill: impl FnOnce(&mut dyn Write) -> Result<()>,
) -> Result<()> {
    use nix::fcntl::{AT_FDCWD, RenameFlags, renameat2};
    let writing = |e| io_error(format!("writing {}", path.display()), e);
    let spare_name = spare_path(path);
    let mut out = std::io::BufWriter::with_capacity(1 << 16, &spare);
    fill(&mut out)?;
    let len = out.stream_position().map_err(writing)?;
    out.flush().map_err(writing)?;
    drop(out);
    spare.set_len(len).map_err(writing)?;
    spare.sync_all().map_err(writing)?;
    // The exclusive lock is held through the exchange: a reader that opened the spare's
    // name meanwhile waits, then finds its file is the state.
    let swapped = renameat2(
        AT_FDCWD,
        &spare_name,
        AT_FDCWD,
        path,
        RenameFlags::RENAME_EXCHANGE,
    );
    let result = match swapped {
        Ok(()) => Ok(()),
        Err(_) => std::fs::rename(&spare_name, path).map_err(|e| {
            io_error(
                format!("renaming {} to {}", spare_name.display(), path.display()),
                e,
            )
        }),
    };
    drop(spare);
    result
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
/// On Linux the file is read under a shared `flock` of its own, taken after it is opened
/// and held to the end of the read, and a file that is no longer the one at `path` once
/// locked is opened again: a state's spare is written over in place under an exclusive
/// one (see [`replace_state_with`]), so the file read is a whole state, whatever the saves
/// meanwhile. Where the lock cannot be taken (a file system without `flock`, or another
/// program holding an exclusive one for more than 5 s) the file is read as it is.
///
/// # Errors
/// As [`read_file_bounded`], but for the UTF-8 check; a file replaced each time it was
/// opened, eight times over.
pub fn read_file_bytes_bounded(path: &Path, limit: u64) -> Result<Vec<u8>> {
    let what = path.display().to_string();
    for _ in 0..8 {
        let file = File::open(path).map_err(|e| io_error(format!("opening {what}"), e))?;
        if !locked_as_named(&file, path) {
            continue;
        }
        let expected = file.metadata().map_or(0, |m| m.len());
        return read_bytes_sized(&file, limit, &what, expected);
    }
    Err(file_error(format!(
        "{what} was replaced each time it was opened, eight times over; is another program replacing it in a loop?"
    )))
}

/// Takes a shared lock on `file`, waiting at most `patience` for an exclusive one to go
/// (a save holds it for the milliseconds of a write; another program's lock on a state, which
/// ephe never takes for longer, must not hang a reader): false when it could not be taken.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn lock_shared_within(file: &File, patience: std::time::Duration) -> bool {
    let start = std::time::Instant::now();
    loop {
        match file.try_lock_shared() {
            Ok(()) => return true,
            Err(TryLockError::WouldBlock) if start.elapsed() < patience => {
                std::thread::sleep(std::time::Duration::from_millis(1));
            }
            Err(_) => return false,
        }
    }
}

/// Takes a shared lock on `file`, opened from `path`, and says whether it is still the file
/// at `path` (true where the lock or the check cannot be made: a reader then reads what it
/// opened, as before spares existed).
fn locked_as_named(file: &File, path: &Path) -> bool {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        use std::os::unix::fs::MetadataExt;
        let Ok(meta) = file.metadata() else {
            return true;
        };
        if !meta.is_file() || !lock_shared_within(file, std::time::Duration::from_secs(5)) {
            return true;
        }
        std::fs::metadata(path).is_ok_and(|now| (now.dev(), now.ino()) == (meta.dev(), meta.ino()))
    }
    #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
    {
        let _ = (file, path);
        true
    }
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
