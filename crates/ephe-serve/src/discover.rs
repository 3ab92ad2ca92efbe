//! Finding the runs under the roots given to `ephe serve`.
//!
//! A run is one of:
//! - a **state file** (`*.json` whose first bytes hold `"format"` and `"ephe-state/`), the
//!   checkpoint of `drive`, `ask`/`tell`, Python's `ephe.optimize(checkpoint=)`, the gym
//!   command line and `ephe.ray`, with its journal `<state>.journal.jsonl` and its loop log
//!   (`<stem>.jsonl`, or `log.jsonl` beside a `state.json`) when they exist;
//! - an **experiment directory**: one holding `curves.csv` (a finished `ephe run`, or a
//!   Python or Ray run directory) or a `.checkpoint/` folder of job logs (`ephe run` in
//!   progress).
//!
//! Each run gets an opaque id (a hash of its canonical path and kind): the pages address
//! runs by id only, so no path from a request ever reaches the file system. Paths are
//! canonicalised and kept only when they lie under a root, so a symbolic link that leads
//! out of the roots is ignored; links to directories are not followed (no loops).

use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};

/// Directories deeper than this below a root are not searched.
pub const MAX_DEPTH: usize = 6;

/// At most this many directory entries are looked at per scan (a root given by mistake,
/// such as `/`, stays cheap).
pub const MAX_ENTRIES: usize = 50_000;

/// What kind of run a [`Found`] is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Kind {
    /// A state file (with its journal or log, when present).
    State,
    /// An experiment or run directory (`curves.csv`, or `.checkpoint/` job logs).
    Experiment,
}

/// One run found by [`scan`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Found {
    /// The opaque id the pages use.
    pub id: String,
    /// Its kind.
    pub kind: Kind,
    /// The state file or the experiment directory (canonical).
    pub path: PathBuf,
    /// Its name as shown: the path relative to its root (the root's own name for a root).
    pub name: String,
}

/// The roots, canonicalised; a root that does not exist is an error.
///
/// # Errors
/// The operating system's error, with the root's path in the message.
pub fn canonical_roots(roots: &[PathBuf]) -> std::io::Result<Vec<PathBuf>> {
    roots
        .iter()
        .map(|r| {
            std::fs::canonicalize(r)
                .map_err(|e| std::io::Error::new(e.kind(), format!("{}: {e}", r.display())))
        })
        .collect()
}

/// The id of a run: the first 16 hex digits of SHA-256 of its kind and canonical path.
pub fn run_id(kind: Kind, path: &Path) -> String {
    let mut h = Sha256::new();
    h.update(format!("{kind:?}\0").as_bytes());
    h.update(path.as_os_str().as_encoded_bytes());
    h.finalize()[..8]
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// True when `path` (canonical) is one of `roots` or lies under one.
pub fn within(roots: &[PathBuf], path: &Path) -> bool {
    roots.iter().any(|r| path.starts_with(r))
}

/// True for a file whose first 512 bytes hold a state file's format tag (JSON or CBOR).
pub fn looks_like_state(path: &Path) -> bool {
    use std::io::Read;
    let Ok(file) = std::fs::File::open(path) else {
        return false;
    };
    let mut head = Vec::with_capacity(512);
    if file.take(512).read_to_end(&mut head).is_err() {
        return false;
    }
    // A CBOR state (ephe::state::Encoding::Cbor): the self-described tag, then the format.
    if head.starts_with(&ephe::state::CBOR_MAGIC) {
        return head.windows(11).any(|w| w == b"ephe-state/");
    }
    let head = String::from_utf8_lossy(&head);
    head.trim_start().starts_with('{')
        && head.contains("\"format\"")
        && head.contains("\"ephe-state/")
}

/// The journal of a state file: `<state>.journal.jsonl`.
pub fn journal_of(state: &Path) -> PathBuf {
    let mut name = state.file_name().unwrap_or_default().to_os_string();
    name.push(".journal.jsonl");
    state.with_file_name(name)
}

/// The lock file of a state file: `<state>.lock`.
pub fn lock_of(state: &Path) -> PathBuf {
    let mut name = state.file_name().unwrap_or_default().to_os_string();
    name.push(".lock");
    state.with_file_name(name)
}

/// The loop log of a state file: `<stem>.jsonl` beside it, or `log.jsonl` beside a
/// `state.json` (the gym command line's run directory); None when neither exists.
pub fn log_of(state: &Path) -> Option<PathBuf> {
    let own = state.with_extension("jsonl");
    if own.is_file() {
        return Some(own);
    }
    let gym = state.with_file_name("log.jsonl");
    (state.file_name().is_some_and(|n| n == "state.json") && gym.is_file()).then_some(gym)
}

/// Every run under `roots` (canonical, see [`canonical_roots`]), sorted by name.
pub fn scan(roots: &[PathBuf]) -> Vec<Found> {
    let mut found = Vec::new();
    let mut budget = MAX_ENTRIES;
    for root in roots {
        if root.is_file() {
            if looks_like_state(root) {
                push(&mut found, Kind::State, root.clone(), root, roots);
            }
        } else {
            walk(roots, root, root, 0, &mut budget, &mut found);
        }
    }
    found.sort_by(|a, b| a.name.cmp(&b.name).then(a.id.cmp(&b.id)));
    found.dedup_by(|a, b| a.id == b.id);
    found
}

fn push(found: &mut Vec<Found>, kind: Kind, path: PathBuf, root: &Path, roots: &[PathBuf]) {
    if !within(roots, &path) {
        return;
    }
    let name = match path.strip_prefix(root) {
        Ok(rel) if !rel.as_os_str().is_empty() => rel.display().to_string(),
        _ => root.file_name().map_or_else(
            || root.display().to_string(),
            |n| n.to_string_lossy().into(),
        ),
    };
    found.push(Found {
        id: run_id(kind, &path),
        kind,
        path,
        name,
    });
}

fn walk(
    roots: &[PathBuf],
    root: &Path,
    dir: &Path,
    depth: usize,
    budget: &mut usize,
    found: &mut Vec<Found>,
) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    let mut subdirs = Vec::new();
    let mut experiment = false;
    for entry in entries.flatten() {
        if *budget == 0 {
            return;
        }
        *budget -= 1;
        let name = entry.file_name();
        let name = name.to_string_lossy();
        let Ok(ty) = entry.file_type() else { continue };
        let path = entry.path();
        if (name == "curves.csv" && ty.is_file()) || (name == ".checkpoint" && ty.is_dir()) {
            experiment = true;
        } else if ty.is_dir() {
            if !name.starts_with('.') && name != "target" && name != "node_modules" {
                subdirs.push(path);
            }
        } else if (name.ends_with(".json") || name.ends_with(".cbor")) && !name.starts_with('.') {
            // A link is followed only to a file under a root.
            let Ok(real) = std::fs::canonicalize(&path) else {
                continue;
            };
            if within(roots, &real) && real.is_file() && looks_like_state(&real) {
                push(found, Kind::State, real, root, roots);
            }
        }
    }
    if experiment && let Ok(real) = std::fs::canonicalize(dir) {
        push(found, Kind::Experiment, real, root, roots);
    }
    if depth < MAX_DEPTH {
        for sub in subdirs {
            walk(roots, root, &sub, depth + 1, budget, found);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const STATE_HEAD: &str = "{\"format\":\"ephe-state/2\",\"config\":{}}";

    #[test]
    fn finds_states_and_experiments_and_ignores_links_out() {
        let outside = tempfile::tempdir().unwrap();
        std::fs::write(outside.path().join("secret.json"), STATE_HEAD).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path();
        std::fs::write(root.join("run.json"), STATE_HEAD).unwrap();
        std::fs::write(root.join("other.json"), "{\"a\": 1}").unwrap();
        std::fs::create_dir_all(root.join("results/fig1/.checkpoint")).unwrap();
        std::fs::create_dir_all(root.join("results/fig2")).unwrap();
        std::fs::write(root.join("results/fig2/curves.csv"), "").unwrap();
        #[cfg(unix)]
        {
            std::os::unix::fs::symlink(outside.path().join("secret.json"), root.join("link.json"))
                .unwrap();
            std::os::unix::fs::symlink(outside.path(), root.join("outdir")).unwrap();
        }
        let roots = canonical_roots(&[root.to_path_buf()]).unwrap();
        let found = scan(&roots);
        let names: Vec<&str> = found.iter().map(|f| f.name.as_str()).collect();
        assert_eq!(names, ["results/fig1", "results/fig2", "run.json"]);
        assert!(found.iter().all(|f| f.path.starts_with(&roots[0])));
        // Ids are opaque, stable and distinct.
        assert_eq!(found[2].id, run_id(Kind::State, &found[2].path));
        assert_eq!(found[2].id.len(), 16);
        assert_ne!(found[0].id, found[1].id);
    }

    #[test]
    fn a_file_root_is_one_run() {
        let dir = tempfile::tempdir().unwrap();
        let state = dir.path().join("s.json");
        std::fs::write(&state, STATE_HEAD).unwrap();
        let roots = canonical_roots(&[state]).unwrap();
        let found = scan(&roots);
        assert_eq!(found.len(), 1);
        assert_eq!(found[0].name, "s.json");
        assert!(canonical_roots(&[dir.path().join("missing")]).is_err());
    }
}
