//! The record of an `ask` beside a state file (`<state>.asked.json`), so that asking writes
//! nothing to the state itself.
//!
//! A state's candidates are a function of the state: drawing them again gives the same
//! ones, bit for bit. So `ephe ask` leaves the state file as it is and records only which
//! generation it asked for and a digest of the candidates it printed; `ephe tell` draws
//! them again from the state, checks them against the record, and tells. The record keeps
//! the guard that the candidates pending in the state used to give: returns are taken only
//! for candidates that were asked for (a `tell` twice, or one without an `ask`, is refused),
//! and only if they are the candidates this state draws (a state replaced since the ask is
//! refused). A record is a few hundred bytes, written atomically without a sync: one lost
//! in a crash costs an `ask` again, which prints the same candidates.
//!
//! A state that holds its candidates pending (written by `drive`, by Python's `save` after
//! an `ask`, or by an ephe before this record) needs no record and is told as it always was.

use crate::error::{Error, Result};
use crate::state::{AskOutput, State};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};

/// The record's format tag.
pub const FORMAT: &str = "ephe-asked/1";

/// What an `ask` printed, as far as a `tell` must know it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AskRecord {
    /// Always [`FORMAT`].
    pub format: String,
    /// The generation asked for.
    pub generation: u64,
    /// The number of candidates.
    pub candidates: usize,
    /// SHA-256, in hex, of the candidates' parameters in id order, each value as a
    /// little-endian IEEE 754 double: in Python, `hashlib.sha256(numpy.asarray(params,
    /// "<f8").tobytes()).hexdigest()` of the `params` rows stacked.
    pub sha256: String,
}

impl AskRecord {
    /// The record of the candidates `asked`.
    pub fn of(asked: &AskOutput) -> AskRecord {
        let mut digest = Sha256::new();
        for c in &asked.candidates {
            for v in &c.params {
                digest.update(v.to_le_bytes());
            }
        }
        let sha256 = digest
            .finalize()
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect();
        AskRecord {
            format: FORMAT.into(),
            generation: asked.generation,
            candidates: asked.candidates.len(),
            sha256,
        }
    }

    /// True if `asked` are the candidates this record is of.
    pub fn matches(&self, asked: &AskOutput) -> bool {
        *self == AskRecord::of(asked)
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
    /// [`Error::File`] for a record that cannot be read (not a regular file, no
    /// permission) or is not one (another format, a key missing or unknown).
    pub fn read(state: &Path) -> Result<Option<AskRecord>> {
        let path = Self::path(state);
        let text = match crate::files::read_file_bounded(&path, 1 << 16) {
            Ok(text) => text,
            Err(Error::File {
                kind: Some(std::io::ErrorKind::NotFound),
                ..
            }) => return Ok(None),
            Err(e) => return Err(e),
        };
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
    /// Those of [`crate::files::write_atomically`].
    pub fn write(&self, state: &Path) -> Result<()> {
        let mut text = serde_json::to_string(self).map_err(|e| Error::File {
            message: format!("cannot serialise the ask record: {e}"),
            kind: None,
        })?;
        text.push('\n');
        crate::files::write_atomically(&Self::path(state), text.as_bytes(), false)
    }

    /// Removes the record beside `state` (none there is no error).
    ///
    /// # Errors
    /// [`Error::File`] when it exists and cannot be removed.
    pub fn remove(state: &Path) -> Result<()> {
        let path = Self::path(state);
        match std::fs::remove_file(&path) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(Error::File {
                message: format!("removing {}: {e}", path.display()),
                kind: Some(e.kind()),
            }),
            _ => Ok(()),
        }
    }
}

/// `state` with the candidates of a recorded ask pending again, as if the `ask` had
/// written them: when it holds none, and the record beside `path` is of its generation
/// and of the candidates it draws. Otherwise (no record, an unreadable one, a stale one)
/// `state` as it was. For the readers of a state (`ephe status`, the live page, Python's
/// `load`), which show or continue an ask in progress.
pub fn restore(state: State, path: &Path) -> State {
    use crate::Optimizer;
    if state.optimizer.pending().is_some() {
        return state;
    }
    let generation = state.optimizer.generation();
    match AskRecord::read(path) {
        Ok(Some(record)) if record.generation == generation => {
            let mut drawn = state.clone();
            let asked = drawn.ask();
            if record.matches(&asked) { drawn } else { state }
        }
        _ => state,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{EpheConfig, MethodConfig};

    /// The digest is SHA-256 of the little-endian bytes, as the doc says: checked against
    /// the digest of bytes written out by hand (1.0 is 00 .. f0 3f, -2.0 is 00 .. 00 c0).
    #[test]
    fn the_digest_is_sha256_of_the_little_endian_doubles() {
        let asked = AskOutput {
            generation: 4,
            candidates: vec![
                crate::state::CandidateOut {
                    id: 0,
                    seed: 9,
                    params: vec![1.0],
                },
                crate::state::CandidateOut {
                    id: 1,
                    seed: 8,
                    params: vec![-2.0],
                },
            ],
        };
        let bytes = [0, 0, 0, 0, 0, 0, 0xf0, 0x3f, 0, 0, 0, 0, 0, 0, 0, 0xc0u8];
        let expected: String = Sha256::digest(bytes)
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect();
        let record = AskRecord::of(&asked);
        assert_eq!(record.sha256, expected);
        assert_eq!((record.generation, record.candidates), (4, 2));
        assert!(record.matches(&asked));
        let mut other = asked.clone();
        other.candidates[1].params[0] = -2.0000000000000004;
        assert!(!record.matches(&other));
    }

    /// `restore` puts back the candidates of a recorded ask of this generation, and
    /// nothing for a stale, foreign or unreadable record.
    #[test]
    fn restore_takes_only_a_record_of_this_state() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("run.json");
        let config = || MethodConfig::Ephe(EpheConfig::new(vec![0.0; 3], 1.0));
        let fresh = State::new(config(), 1).unwrap();
        let mut asked_state = fresh.clone();
        let asked = asked_state.ask();
        AskRecord::of(&asked).write(&path).unwrap();
        assert_eq!(restore(fresh.clone(), &path), asked_state);
        // Another state at the same generation, which draws other candidates.
        let other = State::new(MethodConfig::Ephe(EpheConfig::new(vec![0.5; 3], 1.0)), 1).unwrap();
        assert_eq!(restore(other.clone(), &path), other);
        // A later generation.
        let mut later = asked_state.clone();
        let n = later.ask().candidates.len();
        later.tell(&vec![1.0; n]).unwrap();
        assert_eq!(restore(later.clone(), &path), later);
        // An unreadable record.
        std::fs::write(AskRecord::path(&path), "{}").unwrap();
        assert_eq!(restore(fresh.clone(), &path), fresh);
        assert!(
            AskRecord::read(&path)
                .unwrap_err()
                .to_string()
                .contains("ephe ask")
        );
        AskRecord::remove(&path).unwrap();
        AskRecord::remove(&path).unwrap();
        assert_eq!(AskRecord::read(&path).unwrap(), None);
    }
}
