//! Files: atomic writes, parameter vectors.

use anyhow::{Context, Result, bail};
use std::io::Write;
use std::path::Path;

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
    let text = std::fs::read_to_string(path)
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
