//! The ask/tell protocol's files: loading and saving the state file (its format is
//! [`ephe::state`]), the journal beside it, and `ephe tell`.
//!
//! Every command takes the state's lock (see [`crate::lock`]), reads the state, checks
//! everything, prints its output, and only then replaces the file atomically: a rejected
//! command, or one whose output cannot be written, leaves it byte for byte as it was.
//! Every told generation is appended to the journal beside the state
//! (`<state>.journal.jsonl`) after the state that includes it is written. See
//! `docs/protocol.md`.

use crate::io::MAX_STATE_BYTES;
use crate::lock::StateLock;
use anyhow::{Context, Result, bail};
pub use ephe::asked::AskRecord;
pub use ephe::state::{Encoding, State, parse_returns, status};
use ephe::{Optimizer, Report};
use serde_json::Value;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Reads and checks a state file, JSON or CBOR (see [`ephe::state::Encoding`]).
///
/// # Errors
/// A file that cannot be read or is larger than [`MAX_STATE_BYTES`]; bytes that
/// [`State::from_bytes`] refuses (not a state file of this version, or a state whose parts
/// do not fit together).
pub fn load(path: &Path) -> Result<State> {
    load_with_bytes(path).map(|(state, _)| state)
}

/// [`load`], with the file's bytes (what an ask record is checked against).
///
/// # Errors
/// As [`load`].
pub fn load_with_bytes(path: &Path) -> Result<(State, Vec<u8>)> {
    let bytes = ephe::files::read_file_bytes_bounded(path, MAX_STATE_BYTES)
        .with_context(|| format!("reading the state file {}", path.display()))?;
    let state = State::from_bytes(&bytes)
        .with_context(|| format!("in the state file {}", path.display()))?;
    Ok((state, bytes))
}

/// Writes the state atomically and durably (synced before it replaces the file), in the
/// encoding its name chooses (see [`Encoding::for_path`] and [`State::write_encoded`]),
/// over the state's spare (see [`ephe::files::replace_state_with`]; `lock` is the state's).
///
/// # Errors
/// A state that cannot be serialised (a non-finite number in the objective's state, see
/// [`State::to_json`]); a file that cannot be written (see
/// [`ephe::files::replace_state_with`]), which is then unchanged.
pub fn save(state: &State, path: &Path, lock: &StateLock) -> Result<()> {
    write_state(state, path, lock, true)
}

/// Writes the state atomically without the sync, for a change that can be lost without
/// harm: drawing the pending candidates of an optimizer that does not take them back from
/// an ask record (restarts), which a later ask draws again, bit for bit, from the previous
/// state on the same machine.
///
/// # Errors
/// As [`save`].
pub fn save_redrawable(state: &State, path: &Path, lock: &StateLock) -> Result<()> {
    write_state(state, path, lock, false)
}

/// Writes `bytes`, a state already encoded as its file's name chooses (see
/// [`Encoding::for_path`]), as [`save`] writes a state: atomically and durably.
///
/// # Errors
/// As [`save`].
pub fn save_encoded(bytes: &[u8], path: &Path, lock: &StateLock) -> Result<()> {
    ephe::files::replace_state_with(path, lock, true, |out| {
        out.write_all(bytes).map_err(|e| ephe::Error::File {
            message: format!("writing the state: {e}"),
            kind: Some(e.kind()),
        })
    })
    .with_context(|| format!("writing the state file {}", path.display()))
}

/// The state streamed into the file as it is serialised, in the encoding its name chooses.
fn write_state(state: &State, path: &Path, lock: &StateLock, durable: bool) -> Result<()> {
    let encoding = Encoding::for_path(path);
    ephe::files::replace_state_with(path, lock, durable, |out| {
        state.write_encoded(out, encoding)
    })
    .with_context(|| format!("writing the state file {}", path.display()))
}

/// The journal beside a state file.
pub fn journal_path(state: &Path) -> PathBuf {
    let mut name = state.file_name().unwrap_or_default().to_os_string();
    name.push(".journal.jsonl");
    state.with_file_name(name)
}

/// Appends JSON lines to the journal; each call is one write, flushed, so that a record
/// is never interleaved with another process's (appends are atomic for one write).
pub struct Journal {
    file: std::fs::File,
}

impl Journal {
    /// Opens (creating) the journal beside `state`.
    ///
    /// # Errors
    /// The journal cannot be opened or created for appending (no permission, a directory
    /// in its place).
    pub fn open(state: &Path) -> Result<Journal> {
        let path = journal_path(state);
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .with_context(|| format!("opening the journal {}", path.display()))?;
        Ok(Journal { file })
    }

    /// Appends one record and flushes it.
    ///
    /// # Errors
    /// As [`Journal::append_lines`].
    pub fn append(&mut self, record: &Value) -> Result<()> {
        self.append_all(std::slice::from_ref(record))
    }

    /// Appends records in one write and flushes them.
    ///
    /// # Errors
    /// As [`Journal::append_lines`] (a JSON value always serialises).
    pub fn append_all(&mut self, records: &[Value]) -> Result<()> {
        let mut text = String::new();
        for r in records {
            text.push_str(&serde_json::to_string(r)?);
            text.push('\n');
        }
        self.append_lines(&text)
    }

    /// Appends JSON lines already written (each ending in a newline) in one write, and
    /// flushes them.
    ///
    /// # Errors
    /// The write or the flush fails (a full disk, an I/O error).
    pub fn append_lines(&mut self, lines: &str) -> Result<()> {
        self.file
            .write_all(lines.as_bytes())
            .and_then(|()| self.file.flush())
            .context("appending to the journal")
    }
}

/// The journal record of one evaluated candidate: its episode seed, parameters and return.
/// The fields are in the order of their names, as the JSON objects of the other records.
#[derive(serde::Serialize)]
struct Evaluated<'a> {
    generation: u64,
    id: usize,
    params: &'a [f64],
    #[serde(rename = "return")]
    ret: f64,
    seed: u64,
}

/// The journal record that marks generation `report.generation` as told: written after
/// the state that includes it.
pub fn told_record(report: &Report) -> Value {
    serde_json::json!({
        "generation": report.generation,
        "told": true,
        "mean_return": report.returns.mean,
        "max_return": report.returns.max,
    })
}

/// True for a file that parses as JSON or CBOR with an `"ephe-state/..."` format tag: a
/// state file, of this version or an older one, valid or not.
pub fn looks_like_a_state(path: &Path) -> bool {
    ephe::files::read_file_bytes_bounded(path, MAX_STATE_BYTES)
        .ok()
        .and_then(|bytes| ephe::state::format_tag(&bytes))
        .is_some_and(|f| f.starts_with("ephe-state/"))
}

/// Checks that [`set_aside`] can move what is at `state`: a journal beside it must be a
/// regular file (never a directory or a device). Called before anything is printed.
///
/// # Errors
/// A journal path beside `state` that exists and is not a regular file (a directory, a
/// device or a symbolic link).
pub fn check_set_aside(state: &Path) -> Result<()> {
    let journal = journal_path(state);
    if std::fs::symlink_metadata(&journal).is_ok_and(|m| !m.is_file()) {
        bail!(
            "{} is not a journal file (a directory, a device or a link); move it yourself",
            journal.display()
        );
    }
    Ok(())
}

/// Moves a state file and its journal out of the way under the first free name
/// `<state>.replaced-<k>` (and `<state>.replaced-<k>.journal.jsonl`), so that
/// `init --force` starts a fresh run without deleting the old one. Returns the new name of
/// the state, if there was one.
///
/// # Errors
/// Those of [`check_set_aside`]; a rename of the journal or of the state that fails (e.g.
/// a directory without write permission). The journal is moved first, so a failed rename
/// of the state can leave the journal already moved.
pub fn set_aside(state: &Path) -> Result<Option<PathBuf>> {
    let journal = journal_path(state);
    if !state.exists() && !journal.exists() {
        return Ok(None);
    }
    check_set_aside(state)?;
    let name = state.file_name().unwrap_or_default().to_string_lossy();
    let target = (1u32..)
        .map(|k| state.with_file_name(format!("{name}.replaced-{k}")))
        .find(|p| !p.exists() && !journal_path(p).exists() && !AskRecord::path(p).exists())
        .context("no free name to keep the old state under")?;
    if journal.exists() {
        std::fs::rename(&journal, journal_path(&target)).with_context(|| {
            format!(
                "keeping the old journal as {}",
                journal_path(&target).display()
            )
        })?;
    }
    if state.exists() {
        std::fs::rename(state, &target)
            .with_context(|| format!("keeping the old state as {}", target.display()))?;
    }
    // The spare is scratch (ephe::files::replace_state_with): removed with the run it
    // belonged to, so that the new run's first save makes its own.
    let spare = ephe::files::spare_path(state);
    if std::fs::symlink_metadata(&spare).is_ok_and(|m| m.is_file()) {
        let _ = std::fs::remove_file(&spare);
    }
    // An ask in progress goes with its state; left behind, it would only be refused (its
    // candidates are not the new state's), so a failure to move it is not an error.
    let record = AskRecord::path(state);
    if std::fs::symlink_metadata(&record).is_ok_and(|m| m.is_file())
        && let Err(e) = std::fs::rename(&record, AskRecord::path(&target))
    {
        eprintln!(
            "warning: the old ask record {} stays: {e}",
            record.display()
        );
    }
    Ok(Some(target))
}

/// `ephe tell` (the caller holds the state's lock): reads the returns, updates the state in
/// memory, prints the report (a closed stdout fails here, before anything is written),
/// writes the state, then journals the generation's returns and its told record in one
/// append. A retried tell after a failure before the state was written journals once; a
/// tell after the state was written is rejected (the generation is no longer pending).
///
/// # Errors
/// Those of [`load`]; a state with no generation asked for; returns that [`parse_returns`]
/// refuses; returns the optimizer refuses ([`State::tell`], e.g. a non-positive elite
/// return with raw weights, or an update that diverged); a closed stdout; a state that
/// cannot be saved (see [`save`]). Until then the state file is unchanged. After the save,
/// a journal that cannot be opened or appended to (the message says the generation was
/// told and saved).
pub fn tell_command(state_path: &Path, lock: &StateLock, returns_text: &str) -> Result<Report> {
    crate::heap::prepare_for_state_file(state_path);
    let (mut state, bytes) = load_with_bytes(state_path)?;
    let generation = state.optimizer.generation();
    if state.optimizer.pending().is_none() {
        take_back_asked(&mut state, &bytes, state_path)?;
    }
    drop(bytes);
    let Some(pending) = state.optimizer.pending() else {
        bail!("generation {generation} has no candidates pending after its ask was taken back");
    };
    let returns = parse_returns(returns_text, generation, pending.len())?;
    // The candidates' records, written while they are still pending (no copy of them).
    let mut lines = String::new();
    for (id, (params, &ret)) in pending.iter().zip(&returns).enumerate() {
        let record = Evaluated {
            generation,
            id,
            params,
            ret,
            seed: state.episode_seed(generation, id, 0),
        };
        lines.push_str(&serde_json::to_string(&record)?);
        lines.push('\n');
    }
    let report = state.tell(&returns)?;
    lines.push_str(&serde_json::to_string(&told_record(&report))?);
    lines.push('\n');
    crate::io::print_line(&serde_json::to_string_pretty(&report)?)?;
    save(&state, state_path, lock)?;
    Journal::open(state_path)
        .and_then(|mut j| j.append_lines(&lines))
        .with_context(|| {
            format!(
                "generation {generation} was told and saved in {}, but its journal records could not be written",
                state_path.display()
            )
        })?;
    // The record is stale now (a later tell would refuse it anyway); a failure to remove
    // it changes nothing that was told.
    if let Err(e) = AskRecord::remove(state_path) {
        eprintln!("warning: {e}");
    }
    Ok(report)
}

/// Makes the candidates of the state's generation pending again from the record `ephe
/// ask` left beside it (see [`ephe::asked`]), refusing unless the record says they were
/// asked for, of this generation of these very bytes.
///
/// # Errors
/// No record (the generation was not asked for, or was told already); a record that cannot
/// be read; a record of another generation or of other bytes (the state was replaced or
/// told since that ask); recorded candidates that do not fit the state.
fn take_back_asked(state: &mut State, bytes: &[u8], state_path: &Path) -> Result<()> {
    let generation = state.optimizer.generation();
    let ask_first = format!("run `ephe ask --state {}` first", state_path.display());
    let record_path = AskRecord::path(state_path);
    let Some(record) = AskRecord::read(state_path)? else {
        bail!("generation {generation} has not been asked for; {ask_first}");
    };
    if record.generation != generation {
        bail!(
            "generation {generation} has not been asked for (the ask on record, {}, is of generation {}); {ask_first}",
            record_path.display(),
            record.generation
        );
    }
    if !record.is_of(bytes, generation) {
        bail!(
            "the ask recorded in {} was of another state file (this one was replaced since); {ask_first} and evaluate the candidates it prints",
            record_path.display()
        );
    }
    record.put_back(state).with_context(|| {
        format!(
            "the candidates recorded in {} do not fit the state; {ask_first}",
            record_path.display()
        )
    })
}
