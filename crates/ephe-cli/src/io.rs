//! Files: atomic writes, bounded reads, parameter vectors, and stdout that reports a
//! closed pipe as an error instead of a panic.

use anyhow::{Context, Result, bail};
use std::io::{Read, Write};
use std::path::Path;

pub use ephe::files::{MAX_INPUT_BYTES, MAX_STATE_BYTES};

/// Reads at most `limit` bytes of UTF-8 text from `reader` (see
/// [`ephe::files::read_bounded`]).
pub fn read_bounded(reader: impl Read, limit: u64, what: &str) -> Result<String> {
    Ok(ephe::files::read_bounded(reader, limit, what)?)
}

/// Reads a file of at most `limit` bytes as text.
pub fn read_file_bounded(path: &Path, limit: u64) -> Result<String> {
    Ok(ephe::files::read_file_bounded(path, limit)?)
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

/// Writes `bytes` to `path` atomically and durably (see [`ephe::files::write_atomically`]).
pub fn atomic_write(path: &Path, bytes: &[u8]) -> Result<()> {
    Ok(ephe::files::write_atomically(path, bytes, true)?)
}

/// Like [`atomic_write`] without the sync: the rename is still atomic for a killed
/// process, at a fraction of the cost (checkpoints written every iteration).
pub fn atomic_write_fast(path: &Path, bytes: &[u8]) -> Result<()> {
    Ok(ephe::files::write_atomically(path, bytes, false)?)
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
