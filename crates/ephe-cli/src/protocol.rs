//! Stateful ask/tell over a JSON state file (`ephe init | ask | tell | status`), so that
//! an evaluator in any language, or a person at a robot, can drive the optimizer.
//!
//! Every command takes the state's lock (see [`crate::lock`]), reads the state, checks
//! everything, prints its output, and only then replaces the file atomically: a rejected
//! command, or one whose output cannot be written, leaves it byte for byte as it was.
//! Every told generation is appended to the journal beside the state
//! (`<state>.journal.jsonl`) after the state that includes it is written. See
//! `docs/protocol.md`.

use crate::io::{MAX_STATE_BYTES, atomic_write, atomic_write_fast, read_file_bounded};
use anyhow::{Context, Result, bail};
use ephe::seed::{self, Stream};
use ephe::{AnyOptimizer, MethodConfig, Optimizer, Report};
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::io::Write;
use std::path::{Path, PathBuf};

/// The state file's format tag.
pub const FORMAT: &str = "ephe-state/1";

/// The best episode seen so far.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Best {
    /// Its return.
    #[serde(rename = "return")]
    pub ret: f64,
    /// Its generation.
    pub generation: u64,
    /// Its candidate id.
    pub id: usize,
    /// Its parameters.
    pub params: Vec<f64>,
}

/// Everything `ask`, `tell` and `status` need between calls.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct State {
    /// Always [`FORMAT`].
    pub format: String,
    /// The config the optimizer was built from.
    pub config: MethodConfig,
    /// Root of the episode seeds handed to evaluators.
    pub episode_seed: u64,
    /// The optimizer, with its generation counter and pending candidates.
    pub optimizer: AnyOptimizer,
    /// The best episode so far.
    pub best: Option<Best>,
    /// The report of the last generation told.
    pub last_report: Option<Report>,
}

impl State {
    /// A fresh state from a checked config.
    pub fn new(config: MethodConfig, episode_seed: u64) -> Result<State> {
        let optimizer = config.clone().build()?;
        Ok(State {
            format: FORMAT.into(),
            config,
            episode_seed,
            optimizer,
            best: None,
            last_report: None,
        })
    }

    /// Reads and checks a state file.
    pub fn load(path: &Path) -> Result<State> {
        let text = read_file_bounded(path, MAX_STATE_BYTES)
            .with_context(|| format!("reading the state file {}", path.display()))?;
        let state: State = serde_json::from_str(&text).with_context(|| {
            format!(
                "{} is not a valid ephe state file (create one with `ephe init`)",
                path.display()
            )
        })?;
        if state.format != FORMAT {
            bail!(
                "{} has format {:?}; this ephe reads {FORMAT:?}",
                path.display(),
                state.format
            );
        }
        state
            .validate()
            .with_context(|| format!("the state in {} is inconsistent", path.display()))?;
        Ok(state)
    }

    /// Checks what deserialisation cannot: the optimizer's own invariants, a config that
    /// matches it, and a best-so-far and last report that belong to this run.
    pub fn validate(&self) -> Result<()> {
        self.optimizer.validate()?;
        if self.config.name() != self.optimizer.name() {
            bail!(
                "the config is for {} but the optimizer is {}",
                self.config.name(),
                self.optimizer.name()
            );
        }
        let (generation, dim) = (self.optimizer.generation(), self.optimizer.dim());
        if let Some(b) = &self.best
            && (b.generation >= generation
                || b.id >= self.optimizer.population()
                || b.params.len() != dim)
        {
            bail!(
                "the best episode (generation {}, id {}, {} parameters) does not belong to a told generation of this run",
                b.generation,
                b.id,
                b.params.len()
            );
        }
        match &self.last_report {
            Some(r) if r.generation + 1 != generation || r.mean.len() != dim => bail!(
                "the last report is of generation {} with {} parameters, but the optimizer is at generation {generation} with {dim}",
                r.generation,
                r.mean.len()
            ),
            None if generation > 0 => {
                bail!("the optimizer is at generation {generation} but there is no last report")
            }
            _ => Ok(()),
        }
    }

    /// The state as the file holds it: compact JSON (`ephe status` is the readable view)
    /// and a newline.
    pub fn to_text(&self) -> Result<String> {
        let mut text = serde_json::to_string(self)?;
        text.push('\n');
        Ok(text)
    }

    /// Writes the state atomically and durably (synced before the rename).
    pub fn save(&self, path: &Path) -> Result<()> {
        atomic_write(path, self.to_text()?.as_bytes())
    }

    /// Writes the state atomically without the sync, for a change that can be lost
    /// without harm: drawing the pending candidates, which a later ask draws again, bit
    /// for bit, from the previous state.
    pub fn save_redrawable(&self, path: &Path) -> Result<()> {
        atomic_write_fast(path, self.to_text()?.as_bytes())
    }

    /// The episode seed of candidate `id` of `generation`, attempt `attempt` (0 first; an
    /// episode reported invalid is retried with the next attempt's seed):
    /// `derive(episode_seed, [Episode, generation, id])` for attempt 0, with `attempt`
    /// appended to the path after that.
    pub fn episode_seed(&self, generation: u64, id: usize, attempt: u32) -> u64 {
        let base = [Stream::Episode as u64, generation, id as u64];
        if attempt == 0 {
            seed::derive(self.episode_seed, &base)
        } else {
            seed::derive(
                self.episode_seed,
                &[base[0], base[1], base[2], u64::from(attempt)],
            )
        }
    }

    /// The pending candidates, drawing them when there are none.
    pub fn ask(&mut self) -> AskOutput {
        let generation = self.optimizer.generation();
        let candidates = self.optimizer.ask().to_vecs();
        AskOutput {
            generation,
            candidates: candidates
                .into_iter()
                .enumerate()
                .map(|(id, params)| CandidateOut {
                    id,
                    seed: self.episode_seed(generation, id, 0),
                    params,
                })
                .collect(),
        }
    }

    /// Tells the returns, in candidate order; updates the best-so-far.
    pub fn tell(&mut self, returns: &[f64]) -> Result<Report> {
        let generation = self.optimizer.generation();
        let report = self.optimizer.tell(returns)?;
        if let Some((id, &ret)) = returns
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1).then(b.0.cmp(&a.0)))
            && self.best.as_ref().is_none_or(|b| ret > b.ret)
        {
            self.best = Some(Best {
                ret,
                generation,
                id,
                // The report's best candidate is this one: the highest return, ties to the
                // lowest id (the optimizers' ranking).
                params: report.best_candidate.clone(),
            });
        }
        self.last_report = Some(report.clone());
        Ok(report)
    }
}

/// One candidate as `ask` prints it.
#[derive(Debug, Clone, Serialize)]
pub struct CandidateOut {
    /// Its id within the generation (0..N).
    pub id: usize,
    /// The episode seed to use for its randomness.
    pub seed: u64,
    /// The parameters.
    pub params: Vec<f64>,
}

/// What `ask` prints.
#[derive(Debug, Clone, Serialize)]
pub struct AskOutput {
    /// The generation the candidates belong to.
    pub generation: u64,
    /// The candidates.
    pub candidates: Vec<CandidateOut>,
}

/// Parses what `tell` reads: either a JSON array of returns in candidate order, or
/// `{"generation": g, "returns": [...]}` where the returns are numbers in order or
/// `{"id": i, "return": r}` objects in any order. Returns the returns in candidate order.
pub fn parse_returns(text: &str, generation: u64, count: usize) -> Result<Vec<f64>> {
    let value: Value = serde_json::from_str(text).context(
        "the returns are not valid JSON; give an array of numbers or {\"generation\": g, \"returns\": [...]}",
    )?;
    let list = match &value {
        Value::Array(a) => a,
        Value::Object(o) => {
            for key in o.keys() {
                if key != "generation" && key != "returns" {
                    bail!(
                        "unknown key {key:?} in the returns; the keys are generation and returns"
                    );
                }
            }
            let g = o
                .get("generation")
                .context("the returns object needs \"generation\"")?;
            let Some(g) = g.as_u64() else {
                bail!("\"generation\" is {g}, not a generation number");
            };
            if g != generation {
                bail!(
                    "these returns are for generation {g}, but the pending generation is {generation}{}",
                    if g < generation {
                        "; that generation was already told"
                    } else {
                        ""
                    }
                );
            }
            match o.get("returns") {
                Some(Value::Array(a)) => a,
                _ => bail!("\"returns\" must be an array"),
            }
        }
        _ => bail!("the returns must be an array of numbers or an object"),
    };
    if list.len() != count {
        bail!(
            "{} returns given for the {count} candidates of generation {generation}; give exactly one per candidate",
            list.len()
        );
    }
    let number = |v: &Value, what: &str| -> Result<f64> {
        match v.as_f64() {
            Some(x) if x.is_finite() => Ok(x),
            _ => bail!("{what} is {v}, not a finite number"),
        }
    };
    if list.iter().all(Value::is_object) {
        let mut out: Vec<Option<f64>> = vec![None; count];
        for item in list {
            let id = item
                .get("id")
                .and_then(Value::as_u64)
                .with_context(|| format!("{item} has no candidate \"id\""))?
                as usize;
            if id >= count {
                bail!("unknown candidate id {id}; generation {generation} has ids 0..{count}");
            }
            if out[id].is_some() {
                bail!("candidate id {id} is given twice");
            }
            let r = item
                .get("return")
                .with_context(|| format!("candidate {id} has no \"return\""))?;
            out[id] = Some(number(r, &format!("the return of candidate {id}"))?);
        }
        // Every id is present: there are `count` distinct ids below `count`.
        Ok(out.into_iter().map(|r| r.unwrap_or(f64::NAN)).collect())
    } else {
        list.iter()
            .enumerate()
            .map(|(i, v)| number(v, &format!("return {i}")))
            .collect()
    }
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
    pub fn append(&mut self, record: &Value) -> Result<()> {
        self.append_all(std::slice::from_ref(record))
    }

    /// Appends records in one write and flushes them.
    pub fn append_all(&mut self, records: &[Value]) -> Result<()> {
        let mut text = String::new();
        for r in records {
            text.push_str(&serde_json::to_string(r)?);
            text.push('\n');
        }
        self.file
            .write_all(text.as_bytes())
            .and_then(|()| self.file.flush())
            .context("appending to the journal")
    }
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

/// Moves a state file and its journal out of the way under the first free name
/// `<state>.replaced-<k>` (and `<state>.replaced-<k>.journal.jsonl`), so that
/// `init --force` starts a fresh run without deleting the old one. Returns the new name of
/// the state, if there was one.
pub fn set_aside(state: &Path) -> Result<Option<PathBuf>> {
    let journal = journal_path(state);
    if !state.exists() && !journal.exists() {
        return Ok(None);
    }
    let name = state.file_name().unwrap_or_default().to_string_lossy();
    let target = (1u32..)
        .map(|k| state.with_file_name(format!("{name}.replaced-{k}")))
        .find(|p| !p.exists() && !journal_path(p).exists())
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
    Ok(Some(target))
}

/// `ephe tell` (the caller holds the state's lock): reads the returns, updates the state in
/// memory, prints the report (a closed stdout fails here, before anything is written),
/// writes the state, then journals the generation's returns and its told record in one
/// append. A retried tell after a failure before the state was written journals once; a
/// tell after the state was written is rejected (the generation is no longer pending).
pub fn tell_command(state_path: &Path, returns_text: &str) -> Result<Report> {
    let mut state = State::load(state_path)?;
    let generation = state.optimizer.generation();
    let Some(pending) = state.optimizer.pending() else {
        bail!(
            "generation {generation} has not been asked for; run `ephe ask --state {}` first",
            state_path.display()
        );
    };
    let params = pending.to_vecs();
    let returns = parse_returns(returns_text, generation, params.len())?;
    let report = state.tell(&returns)?;
    let mut records: Vec<Value> = returns
        .iter()
        .zip(&params)
        .enumerate()
        .map(|(id, (ret, p))| {
            serde_json::json!({
                "generation": generation,
                "id": id,
                "seed": state.episode_seed(generation, id, 0),
                "params": p,
                "return": ret,
            })
        })
        .collect();
    records.push(told_record(&report));
    crate::io::print_line(&serde_json::to_string_pretty(&report)?)?;
    state.save(state_path)?;
    Journal::open(state_path)
        .and_then(|mut j| j.append_all(&records))
        .with_context(|| {
            format!(
                "generation {generation} was told and saved in {}, but its journal records could not be written",
                state_path.display()
            )
        })?;
    Ok(report)
}

/// What `ephe status` prints.
pub fn status(state: &State) -> Value {
    serde_json::json!({
        "method": state.optimizer.name(),
        "generation": state.optimizer.generation(),
        "pending": state.optimizer.pending().is_some(),
        "mean": state.optimizer.mean(),
        "std": state.optimizer.std(),
        "best": state.best,
        "last_report": state.last_report,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn returns_in_order_by_id_and_with_generation() {
        assert_eq!(parse_returns("[1, 2.5, 3]", 0, 3).unwrap(), [1.0, 2.5, 3.0]);
        let by_id = r#"{"generation": 4, "returns": [{"id": 2, "return": 3}, {"id": 0, "return": 1}, {"id": 1, "return": 2}]}"#;
        assert_eq!(parse_returns(by_id, 4, 3).unwrap(), [1.0, 2.0, 3.0]);
    }

    #[test]
    fn bad_returns_are_named() {
        let cases = [
            ("[1, 2", "not valid JSON"),
            ("[1, 2]", "2 returns given for the 3 candidates"),
            ("[1, \"x\", 3]", "return 1 is \"x\""),
            ("[1, null, 3]", "return 1 is null"),
            (r#"{"generation": 3, "returns": [1, 2, 3]}"#, "already told"),
            (
                r#"{"generation": 5, "returns": [1, 2, 3]}"#,
                "pending generation is 4",
            ),
            (
                r#"{"generation": 4, "returns": [{"id": 0, "return": 1}, {"id": 0, "return": 1}, {"id": 1, "return": 1}]}"#,
                "id 0 is given twice",
            ),
            (
                r#"{"generation": 4, "returns": [{"id": 0, "return": 1}, {"id": 7, "return": 1}, {"id": 1, "return": 1}]}"#,
                "unknown candidate id 7",
            ),
            (
                r#"{"generation": 4, "return": [1, 2, 3]}"#,
                "unknown key \"return\"",
            ),
        ];
        for (text, expected) in cases {
            let e = format!("{:#}", parse_returns(text, 4, 3).unwrap_err());
            assert!(e.contains(expected), "{text}: {e}");
        }
    }

    proptest! {
        #[test]
        fn the_parser_never_panics_on_bytes(bytes in proptest::collection::vec(any::<u8>(), 0..200)) {
            let text = String::from_utf8_lossy(&bytes);
            let _ = parse_returns(&text, 2, 3);
        }

        #[test]
        fn the_parser_never_panics_on_json(
            ids in proptest::collection::vec(-3i64..6, 0..6),
            vals in proptest::collection::vec(prop_oneof![Just(f64::NAN), -1e300..1e300f64], 0..6),
            g in 0u64..5,
            as_objects in any::<bool>(),
        ) {
            let items: Vec<Value> = ids.iter().zip(&vals).map(|(i, v)| {
                if as_objects { serde_json::json!({"id": i, "return": v}) } else { serde_json::json!(v) }
            }).collect();
            let text = serde_json::json!({"generation": g, "returns": items}).to_string();
            if let Ok(r) = parse_returns(&text, 2, 3) {
                prop_assert_eq!(r.len(), 3);
                prop_assert!(r.iter().all(|x| x.is_finite()));
            }
        }
    }
}
