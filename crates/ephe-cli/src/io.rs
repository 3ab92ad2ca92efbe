//! Files: atomic writes, bounded reads, parameter vectors, and stdout that reports a
//! closed pipe as an error instead of a panic.

use anyhow::{Context, Result, bail};
use std::io::{Read, Write};
use std::path::Path;

/// The largest state file read (a CMA-ES state at n = 2000 is about 80 MB).
pub const MAX_STATE_BYTES: u64 = 512 << 20;

/// The largest parameter, returns or TOML file read.
pub const MAX_INPUT_BYTES: u64 = 64 << 20;

/// Reads at most `limit` bytes of UTF-8 text from `reader`; more is an error naming `what`,
/// so that `/dev/zero` or a wrong file cannot exhaust the memory.
pub fn read_bounded(reader: impl Read, limit: u64, what: &str) -> Result<String> {
    let mut bytes = Vec::new();
    reader
        .take(limit + 1)
        .read_to_end(&mut bytes)
        .with_context(|| format!("reading {what}"))?;
    if bytes.len() as u64 > limit {
        bail!("{what} is larger than {limit} bytes; is it the right file?");
    }
    String::from_utf8(bytes).with_context(|| format!("{what} is not UTF-8 text"))
}

/// Reads a file of at most `limit` bytes as text.
pub fn read_file_bounded(path: &Path, limit: u64) -> Result<String> {
    let what = path.display().to_string();
    let file = std::fs::File::open(path).with_context(|| format!("opening {what}"))?;
    read_bounded(file, limit, &what)
}

/// Writes `text` and a newline to stdout and flushes it. A closed or full stdout is an
/// error (Rust's `println!` would panic), which callers get before they commit anything.
pub fn print_line(text: &str) -> Result<()> {
    let mut out = std::io::stdout().lock();
    out.write_all(text.as_bytes())
        .and_then(|()| out.write_all(b"\n"))
        .and_then(|()| out.flush())
        .context("writing to stdout (is it closed?)")
}

/// Writes `bytes` to `path` atomically: a temporary file in the same directory, flushed
/// and synced, then renamed over `path`, so a crash never leaves a torn file.
pub fn atomic_write(path: &Path, bytes: &[u8]) -> Result<()> {
    write_via_rename(path, bytes, true)
}

/// Like [`atomic_write`] without the sync: the rename is still atomic for a killed
/// process, at a fraction of the cost (checkpoints written every iteration).
pub fn atomic_write_fast(path: &Path, bytes: &[u8]) -> Result<()> {
    write_via_rename(path, bytes, false)
}

fn write_via_rename(path: &Path, bytes: &[u8], sync: bool) -> Result<()> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut tmp = tempfile::NamedTempFile::new_in(dir)
        .with_context(|| format!("creating a temporary file in {}", dir.display()))?;
    // Temporary files are created private (0600); results are meant to be shared.
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        tmp.as_file()
            .set_permissions(std::fs::Permissions::from_mode(0o644))
            .with_context(|| format!("setting permissions of {}", path.display()))?;
    }
    tmp.write_all(bytes)
        .and_then(|()| {
            if sync {
                tmp.as_file().sync_all()
            } else {
                Ok(())
            }
        })
        .with_context(|| format!("writing {}", path.display()))?;
    tmp.persist(path)
        .with_context(|| format!("renaming the temporary file to {}", path.display()))?;
    Ok(())
}

/// Reads a parameter vector: a JSON array of finite numbers.
pub fn read_params(path: &Path) -> Result<Vec<f64>> {
    let text = read_file_bounded(path, MAX_INPUT_BYTES)
        .with_context(|| format!("reading parameters from {}", path.display()))?;
    parse_params(&text).with_context(|| format!("in {}", path.display()))
}

/// Parses a JSON array of finite numbers.
pub fn parse_params(text: &str) -> Result<Vec<f64>> {
    let value: serde_json::Value =
        serde_json::from_str(text).context("the parameters must be a JSON array of numbers")?;
    let Some(items) = value.as_array() else {
        bail!("the parameters must be a JSON array of numbers, e.g. [1.0, 2.5]");
    };
    items
        .iter()
        .enumerate()
        .map(|(i, v)| match v.as_f64() {
            Some(x) if x.is_finite() => Ok(x),
            _ => bail!("parameter {i} is {v}, not a finite number"),
        })
        .collect()
}
