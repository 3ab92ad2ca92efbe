//! The record of an `ask` beside a state file (`<state>.asked.json`), so that asking writes
//! no candidates into the state itself.
//!
//! `ephe ask` records the candidates it hands out, with the generation and a digest of the
//! state file's bytes they were drawn from; `ephe tell` takes them back from the record
//! when the state file is still those bytes, and tells. The ask leaves the state file as it
//! is, but on a generation where CMA-ES's lazy schedule decomposes C: then it saves the
//! state with that decomposition first (the same run, nothing pending), and the record is of
//! the bytes it saved ([`crate::Optimizer::refresh_for_ask`]).
//! The record keeps the guard that the candidates pending in the state used to give:
//! returns are taken only for candidates that were asked for (a `tell` twice, or one
//! without an `ask`, is refused), and only for the state they were drawn from (a state
//! replaced or told since the ask is refused). The candidates are stored, not drawn again,
//! because a draw is the same bits only on the same kind of CPU (CMA-ES's and ephe_full's
//! linear algebra choose their vector instructions at run time), and a state file may be
//! asked on one machine and told on another. A record is written atomically without a
//! sync: one lost in a crash costs an `ask` again, which prints the same candidates.
//!
//! A state that holds its candidates pending (written by `drive`, by Python's `save` after
//! an `ask`, or by an ephe before this record) needs no record and is told as it always
//! was; so is an optimizer that cannot take candidates back (restarts), whose `ask` writes
//! them into the state.

use crate::error::{Error, Result};
use crate::param::Candidates;
use crate::state::State;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The record's format tag.
pub const FORMAT: &str = "ephe-asked/1";

/// The largest record read (at 2^20 candidate values, about 11 MB of base64).
const MAX_RECORD_BYTES: u64 = 64 << 20;

/// What an `ask` handed out, and of which state file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AskRecord {
    /// Always [`FORMAT`].
    pub format: String,
    /// The generation asked for.
    pub generation: u64,
    /// XXH3-128 of the state file's bytes when it was asked, 32 hex digits.
    pub state_xxh3: String,
    /// The number of candidates.
    pub population: usize,
    /// The candidates, row by row (population x dim values), packed as little-endian
    /// doubles ([`crate::packed::dense`]).
    #[serde(with = "crate::packed::dense")]
    pub candidates: Vec<f64>,
}

/// The digest of a state file's bytes, as a record holds it.
fn digest(state_bytes: &[u8]) -> String {
    format!("{:032x}", xxhash_rust::xxh3::xxh3_128(state_bytes))
}

impl AskRecord {
    /// The record of `candidates`, asked for `generation` of the state file `state_bytes`.
    pub fn of(state_bytes: &[u8], generation: u64, candidates: &Candidates) -> AskRecord {
        AskRecord {
            format: FORMAT.into(),
            generation,
            state_xxh3: digest(state_bytes),
            population: candidates.len(),
            candidates: candidates.as_slice().to_vec(),
        }
    }

    /// True if this is the record of an ask of generation `generation` of the state file
    /// whose bytes are `state_bytes`.
    pub fn is_of(&self, state_bytes: &[u8], generation: u64) -> bool {
        self.generation == generation && self.state_xxh3 == digest(state_bytes)
    }

    /// Makes the recorded candidates pending in `state` again
    /// ([`crate::Optimizer::put_pending_back`]).
    ///
    /// # Errors
    /// Candidates that do not fit the state (another shape, not finite, outside its
    /// bounds), or an optimizer that does not take them back; the state is then unchanged.
    pub fn put_back(&self, state: &mut State) -> Result<()> {
        use crate::Optimizer;
        let dim = state.optimizer.dim();
        if self.population == 0 || self.candidates.len() != self.population * dim {
            return Err(Error::InvalidState(format!(
                "the ask record holds {} values for {} candidates of {dim} parameters",
                self.candidates.len(),
                self.population
            )));
        }
        let mut candidates = Candidates::zeros(self.population, dim);
        for (row, recorded) in candidates.iter_mut().zip(self.candidates.chunks_exact(dim)) {
            row.copy_from_slice(recorded);
        }
        state.optimizer.put_pending_back(candidates)
    }

    /// The record's path beside the state file `state`: `<state>.asked.json`.
    pub fn path(state: &Path) -> PathBuf {
        let mut name = state.file_name().unwrap_or_default().to_os_string();
        name.push(".asked.json");
        state.with_file_name(name)
    }

    /// Reads the record beside `state`; None when there is none.
    ///
    /// # Errors
    /// [`Error::File`] for a record path that is not a regular file (a directory, a device
    /// or a pipe, which is not opened), one that cannot be read, or one that is not a
    /// record (another format, a key missing or unknown).
    pub fn read(state: &Path) -> Result<Option<AskRecord>> {
        let path = Self::path(state);
        match std::fs::metadata(&path) {
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Ok(m) if !m.is_file() => {
                return Err(Error::File {
                    message: format!(
                        "{} is not an ask record (a directory, a device or a pipe); remove it",
                        path.display()
                    ),
                    kind: None,
                });
            }
            _ => {}
        }
        let text = crate::files::read_file_bounded(&path, MAX_RECORD_BYTES)?;
        let record: AskRecord = serde_json::from_str(&text)
            .ok()
            .filter(|r: &AskRecord| r.format == FORMAT)
            .ok_or_else(|| Error::File {
                message: format!(
                    "{} is not a record of an ask ({FORMAT:?}); run `ephe ask` again to rewrite it",
                    path.display()
                ),
                kind: None,
            })?;
        Ok(Some(record))
    }

    /// Writes the record beside `state`, atomically, without a sync (a lost record costs
    /// an `ask` again).
    ///
    /// # Errors
    /// A record path that is not a regular file; those of
    /// [`crate::files::write_atomically`].
    pub fn write(&self, state: &Path) -> Result<()> {
        let path = Self::path(state);
        if std::fs::symlink_metadata(&path).is_ok_and(|m| !m.is_file()) {
            return Err(Error::File {
                message: format!(
                    "{} is not an ask record (a directory, a device, a pipe or a link); remove it",
                    path.display()
                ),
                kind: None,
            });
        }
        let mut text =
            crate::packed::json_strings_raw(|| serde_json::to_string(self)).map_err(|e| {
                Error::File {
                    message: format!("cannot serialise the ask record: {e}"),
                    kind: None,
                }
            })?;
        text.push('\n');
        crate::files::write_atomically(&path, text.as_bytes(), false)
    }

    /// Removes the record beside `state` (none there, or something else in its place, is
    /// no error: only a regular file is removed).
    ///
    /// # Errors
    /// [`Error::File`] when it exists and cannot be removed.
    pub fn remove(state: &Path) -> Result<()> {
        let path = Self::path(state);
        if !std::fs::symlink_metadata(&path).is_ok_and(|m| m.is_file()) {
            return Ok(());
        }
        std::fs::remove_file(&path).map_err(|e| Error::File {
            message: format!("removing {}: {e}", path.display()),
            kind: Some(e.kind()),
        })
    }
}

/// `state` (read from `state_bytes`) with the candidates of a recorded ask pending again,
/// as if the `ask` had written them: when it holds none, and the record beside `path` is of
/// its generation and of these bytes. Otherwise (no record, an unreadable or stale one)
/// `state` as it was. For the readers of a state (`ephe status`, the live page, Python's
/// `load`), which show or continue an ask in progress.
pub fn restore(mut state: State, state_bytes: &[u8], path: &Path) -> State {
    use crate::Optimizer;
    if state.optimizer.pending().is_none()
        && let Ok(Some(record)) = AskRecord::read(path)
        && record.is_of(state_bytes, state.optimizer.generation())
    {
        // A record that does not fit leaves the state as it was.
        let _ = record.put_back(&mut state);
    }
    state
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{EpheConfig, MethodConfig, Optimizer};

    fn fresh() -> (State, Vec<u8>) {
        let config = MethodConfig::Ephe(EpheConfig::new(vec![0.0; 3], 1.0));
        let state = State::new(config, 1).unwrap();
        let bytes = state.to_json().unwrap().into_bytes();
        (state, bytes)
    }

    /// The digest is XXH3-128 of the file's bytes (a value of the reference
    /// implementation, `xxhsum -H2` of an empty file), and the record tells states apart.
    #[test]
    fn the_digest_is_xxh3_128_of_the_bytes() {
        assert_eq!(digest(b""), "99aa06d3014798d86001c324468d497f");
        let (mut state, bytes) = fresh();
        let asked = state.optimizer.ask().clone();
        let record = AskRecord::of(&bytes, 0, &asked);
        assert!(record.is_of(&bytes, 0));
        assert!(!record.is_of(&bytes, 1));
        let mut other = bytes.clone();
        other[5] ^= 1;
        assert!(!record.is_of(&other, 0));
    }

    /// `put_back` makes the recorded candidates pending, exactly; candidates of another
    /// shape or not finite are refused with the state unchanged; restore takes only a
    /// record of these bytes, and a record path that is a directory is named, not read.
    #[test]
    fn recorded_candidates_come_back_exactly_or_not_at_all() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("run.json");
        let (state, bytes) = fresh();
        let mut asked_state = state.clone();
        let asked = asked_state.optimizer.ask().clone();
        let record = AskRecord::of(&bytes, 0, &asked);
        record.write(&path).unwrap();
        assert_eq!(AskRecord::read(&path).unwrap().as_ref(), Some(&record));
        assert_eq!(restore(state.clone(), &bytes, &path), asked_state);
        // A later generation's state, or other bytes: as they were.
        let mut later = asked_state.clone();
        let n = later.ask().candidates.len();
        later.tell(&vec![1.0; n]).unwrap();
        assert_eq!(restore(later.clone(), &bytes, &path), later);
        assert_eq!(restore(state.clone(), b"{}", &path), state);
        for bad in [
            AskRecord {
                candidates: record.candidates[1..].to_vec(),
                ..record.clone()
            },
            AskRecord {
                candidates: vec![f64::NAN; record.candidates.len()],
                ..record.clone()
            },
        ] {
            let mut s = state.clone();
            assert!(bad.put_back(&mut s).is_err());
            assert_eq!(s, state);
        }
        std::fs::write(AskRecord::path(&path), "{}").unwrap();
        assert!(
            AskRecord::read(&path)
                .unwrap_err()
                .to_string()
                .contains("ephe ask")
        );
        assert_eq!(restore(state.clone(), &bytes, &path), state);
        AskRecord::remove(&path).unwrap();
        AskRecord::remove(&path).unwrap();
        assert_eq!(AskRecord::read(&path).unwrap(), None);
        std::fs::create_dir(AskRecord::path(&path)).unwrap();
        let e = AskRecord::read(&path).unwrap_err().to_string();
        assert!(e.contains("not an ask record"), "{e}");
        assert!(record.write(&path).is_err());
        AskRecord::remove(&path).unwrap();
        assert!(AskRecord::path(&path).is_dir());
    }
}
