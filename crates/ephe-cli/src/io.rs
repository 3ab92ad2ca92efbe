//! Files: atomic writes, bounded reads, parameter vectors, and stdout that reports a
//! closed pipe as an error instead of a panic.

use anyhow::{Context, Result, bail};
use std::io::{Read, Write};
use std::path::Path;

pub use ephe::files::{MAX_INPUT_BYTES, MAX_STATE_BYTES};

/// Reads at most `limit` bytes of UTF-8 text from `reader` (see
/// [`ephe::files::read_bounded`]).
///
/// # Errors
/// Those of [`ephe::files::read_bounded`]: a read that fails, more than `limit` bytes, or
/// text that is not UTF-8.
pub fn read_bounded(reader: impl Read, limit: u64, what: &str) -> Result<String> {
    Ok(ephe::files::read_bounded(reader, limit, what)?)
}

/// Reads a file of at most `limit` bytes as text.
///
/// # Errors
/// Those of [`ephe::files::read_file_bounded`]: a file that cannot be opened or read, is
/// larger than `limit` bytes or is not UTF-8.
pub fn read_file_bounded(path: &Path, limit: u64) -> Result<String> {
    Ok(ephe::files::read_file_bounded(path, limit)?)
}

/// Writes `text` and a newline to stdout and flushes it. A closed or full stdout is an
/// error (Rust's `println!` would panic), which callers get before they commit anything.
///
/// # Errors
/// When stdout cannot be written or flushed: closed (a pipe whose reader has gone) or full.
pub fn print_line(text: &str) -> Result<()> {
    let mut out = std::io::stdout().lock();
    out.write_all(text.as_bytes())
        .and_then(|()| out.write_all(b"\n"))
        .and_then(|()| out.flush())
        .context("writing to stdout (is it closed?)")
}

/// Writes `bytes` to `path` atomically and durably (see [`ephe::files::write_atomically`]).
///
/// # Errors
/// Those of [`ephe::files::write_atomically`]: the directory cannot be created, or the
/// temporary file cannot be created, written, synced or renamed over `path`; `path` is then
/// unchanged.
pub fn atomic_write(path: &Path, bytes: &[u8]) -> Result<()> {
    Ok(ephe::files::write_atomically(path, bytes, true)?)
}

/// Like [`atomic_write`] without the sync: the rename is still atomic for a killed
/// process, at a fraction of the cost (checkpoints written every iteration).
///
/// # Errors
/// As [`atomic_write`] (without the sync).
pub fn atomic_write_fast(path: &Path, bytes: &[u8]) -> Result<()> {
    Ok(ephe::files::write_atomically(path, bytes, false)?)
}

/// Reads a parameter vector: a JSON array of finite numbers.
///
/// # Errors
/// A file that cannot be read or is larger than [`MAX_INPUT_BYTES`] (see
/// [`read_file_bounded`]); text that [`parse_params`] refuses.
pub fn read_params(path: &Path) -> Result<Vec<f64>> {
    let text = read_file_bounded(path, MAX_INPUT_BYTES)
        .with_context(|| format!("reading parameters from {}", path.display()))?;
    parse_params(&text).with_context(|| format!("in {}", path.display()))
}

/// Parses a JSON array of finite numbers.
///
/// # Errors
/// Text that is not JSON, JSON that is not an array, or an entry that is not a finite
/// number.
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
