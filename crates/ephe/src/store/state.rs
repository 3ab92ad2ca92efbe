//! The run state that the ask/tell protocol keeps between calls: the optimizer with its
//! config, the root of the episode seeds, the best episode so far and the last report. Its
//! JSON form is the state file of `ephe init | ask | tell | status | drive`, and of the
//! Python package's `to_json` / `from_json`, so a run moves freely between them.
//!
//! ```
//! use ephe::state::State;
//! use ephe::{EpheConfig, MethodConfig};
//! let config = MethodConfig::Ephe(EpheConfig::new(vec![0.0; 2], 1.0).population(3).elite(2));
//! let mut run = State::new(config, 7)?;
//! let asked = run.ask();
//! let returns: Vec<f64> = asked.candidates.iter().map(|c| 1.0 + c.id as f64).collect();
//! run.tell(&returns)?;
//! let text = run.to_json()?;
//! assert_eq!(State::from_json(&text)?, run);
//! # Ok::<(), ephe::Error>(())
//! ```

use crate::error::{Error, Result};
use crate::runner::Progress;
use crate::seed;
use crate::{AnyOptimizer, MethodConfig, Optimizer, Report};
use serde::{Deserialize, Serialize};
use serde_json::Value;

/// The state file's format tag. Format 2 added CMA-ES's `active` setting (default true);
/// a format-1 file is read as format 2 with `active = false` for CMA-ES, the update it was
/// written with, so an old run resumes bit for bit.
pub const FORMAT: &str = "ephe-state/2";

/// The format before CMA-ES's active update, still read (see [`FORMAT`]).
const FORMAT_1: &str = "ephe-state/1";

/// The best episode seen so far: the highest return, or with `minimize` the lowest cost,
/// as told.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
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

/// Reads a format-1 state (or a checkpoint holding one, or a CMA-ES optimizer written
/// before the `active` setting) as format 2: CMA-ES keeps the positive-only update it was
/// written with. Anything else is left as it is.
pub(crate) fn upgrade(value: &mut Value) {
    if value.get("format").and_then(Value::as_str) == Some(FORMAT_1) {
        value["format"] = Value::from(FORMAT);
        if let Some(config) = value.get_mut("config") {
            crate::cmaes::keep_positive_update(config);
        }
        if let Some(optimizer) = value.get_mut("optimizer") {
            upgrade_cmaes(optimizer);
        }
    } else if value.get("format").is_none()
        && let Some(optimizer) = value.get_mut("optimizer")
    {
        // A library checkpoint: `{optimizer, progress}`, with a state or an optimizer.
        if optimizer.get("format").is_some() {
            upgrade(optimizer);
        } else {
            upgrade_cmaes(optimizer);
        }
    }
}

/// A CMA-ES optimizer's serde form (tagged or not) is recognised by its `path_sigma`.
fn upgrade_cmaes(optimizer: &mut Value) {
    if optimizer.get("path_sigma").is_some()
        && let Some(config) = optimizer.get_mut("config")
    {
        crate::cmaes::keep_positive_update(config);
    }
}

/// How a state file is encoded. The file's name chooses it when a state is written
/// ([`Encoding::for_path`]); its first bytes tell it when one is read
/// ([`State::from_bytes`]), so a file reads whatever its name.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Encoding {
    /// Compact JSON and a newline, the matrices as base64 text: readable, the default.
    Json,
    /// CBOR (RFC 8949), the same keys and values, the matrices as raw byte strings: for
    /// the n x n states (CMA-ES, ephe_full) of many parameters, a quarter smaller and read
    /// and written without text to scan or base64 to code. It begins with CBOR's
    /// self-described tag ([`CBOR_MAGIC`]); any CBOR reader opens it (`cbor2.loads` in
    /// Python, the matrices then `numpy.frombuffer(b, "<f8")`), and `ephe status` prints it.
    Cbor,
}

/// The three bytes every CBOR state file begins with: CBOR's self-described tag 55799
/// (RFC 8949, section 3.4.6), which no JSON text can begin with.
pub const CBOR_MAGIC: [u8; 3] = [0xd9, 0xd9, 0xf7];

impl Encoding {
    /// CBOR for a path whose extension is `cbor` (any case), JSON for any other.
    pub fn for_path(path: &std::path::Path) -> Encoding {
        match path.extension() {
            Some(e) if e.eq_ignore_ascii_case("cbor") => Encoding::Cbor,
            _ => Encoding::Json,
        }
    }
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
    /// The progress of the library's loop that wrote this state (generations and episodes
    /// used, invalid episodes, the best return, every stop rule's history), so that a run
    /// resumed from it stops where an uninterrupted one stops. None for a state that only
    /// `ask` and `tell` wrote, and in older files. It counts the loop's generations: a
    /// `tell` by hand between two loops is not in it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub progress: Option<Progress>,
    /// The objective's own state, as the front end that ran it wrote it (the gymnasium
    /// adapter's observation normaliser): opaque JSON that ephe stores and hands back.
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "crate::strict_json::optional"
    )]
    pub objective: Option<Value>,
}

impl State {
    /// A fresh state from a config, checked by building it.
    ///
    /// # Errors
    /// The method's build errors (its settings).
    pub fn new(config: MethodConfig, episode_seed: u64) -> Result<State> {
        let optimizer = config.clone().build()?;
        Ok(State {
            format: FORMAT.into(),
            config,
            episode_seed,
            optimizer,
            best: None,
            last_report: None,
            progress: None,
            objective: None,
        })
    }

    /// Parses and checks a state file's text (see [`validate`](State::validate)).
    ///
    /// # Errors
    /// [`Error::NotAStateFile`] for text that is not JSON, gives a key twice, has an
    /// unknown key or another format; [`Error::InvalidState`] for an optimizer, a config, a
    /// best episode or a progress record that do not fit together.
    pub fn from_json(text: &str) -> Result<State> {
        // A file of this format straight from the text, with no `Value` tree between (a
        // CMA-ES state of 256 parameters is a megabyte, and `ephe ask` and `tell` read it
        // every time). It is as strict as the path below: every object in it is a struct,
        // whose derived reader refuses a key given twice, or the strictly read objective.
        // Anything else (an older format, an error to word) takes the path below.
        if let Ok(state) = serde_json::from_str::<State>(text)
            && state.format == FORMAT
        {
            state.validate()?;
            return Ok(state);
        }
        Self::from_json_tree(text)
    }

    /// Parses and checks a state file's bytes, CBOR if they begin with [`CBOR_MAGIC`],
    /// JSON otherwise (see [`State::from_cbor`] and [`State::from_json`]).
    ///
    /// # Errors
    /// Those of [`State::from_cbor`] or [`State::from_json`]; [`Error::NotAStateFile`] for
    /// bytes that are neither CBOR nor UTF-8.
    pub fn from_bytes(bytes: &[u8]) -> Result<State> {
        if bytes.starts_with(&CBOR_MAGIC) {
            return Self::from_cbor(bytes);
        }
        let text = std::str::from_utf8(bytes).map_err(|e| {
            Error::NotAStateFile(format!(
                "it is neither JSON (not UTF-8: {e}) nor a CBOR state (which begins with the bytes d9 d9 f7)"
            ))
        })?;
        Self::from_json(text)
    }

    /// Parses and checks a CBOR state file ([`Encoding::Cbor`]): exactly one state of
    /// the current format after [`CBOR_MAGIC`], as strict as a JSON one (an unknown key,
    /// a key given twice, a value that is not finite where a matrix is packed), then
    /// [`State::validate`]d.
    ///
    /// # Errors
    /// [`Error::NotAStateFile`] for bytes that are not that; those of [`State::validate`].
    pub fn from_cbor(bytes: &[u8]) -> Result<State> {
        let not_state = |what: String| Error::NotAStateFile(what);
        let body = bytes.strip_prefix(&CBOR_MAGIC).ok_or_else(|| {
            not_state("it does not begin with CBOR's self-described tag (d9 d9 f7)".into())
        })?;
        check_cbor_depth(body).map_err(not_state)?;
        // Straight from the bytes: the packed matrices are decoded where they lie in them.
        let mut de = minicbor_serde::Deserializer::new(body);
        // (A file cut short was named by the depth walk, which reads the item to its end.)
        let state = State::deserialize(&mut de).map_err(|e| not_state(format!("as CBOR: {e}")))?;
        let rest = body.len() - de.decoder().position();
        if rest > 0 {
            return Err(not_state(format!(
                "{rest} bytes follow the state; a CBOR state file holds one"
            )));
        }
        state.validate()?;
        Ok(state)
    }

    /// The state in `encoding`, written to `out` as it is serialised (see
    /// [`State::write_json`] and [`State::write_cbor`]).
    ///
    /// # Errors
    /// As those two.
    pub fn write_encoded(&self, out: impl std::io::Write, encoding: Encoding) -> Result<()> {
        match encoding {
            Encoding::Json => self.write_json(out),
            Encoding::Cbor => self.write_cbor(out),
        }
    }

    /// The state file's bytes in `encoding`: [`State::to_json`]'s text or
    /// [`State::to_cbor`]'s bytes.
    ///
    /// # Errors
    /// As those two.
    pub fn encode(&self, encoding: Encoding) -> Result<Vec<u8>> {
        let mut bytes = Vec::new();
        self.write_encoded(&mut bytes, encoding)?;
        Ok(bytes)
    }

    /// The state as a CBOR file holds it ([`Encoding::Cbor`]).
    ///
    /// # Errors
    /// As [`State::write_cbor`].
    pub fn to_cbor(&self) -> Result<Vec<u8>> {
        let mut bytes = Vec::new();
        self.write_cbor(&mut bytes)?;
        Ok(bytes)
    }

    /// Writes [`State::to_cbor`]'s bytes to `out` as they are serialised: [`CBOR_MAGIC`],
    /// then the state, its packed matrices as byte strings.
    ///
    /// # Errors
    /// [`Error::InvalidState`] for a value the serializer refuses (none that a valid state
    /// holds); a write to `out` that fails is [`Error::File`] with its kind.
    pub fn write_cbor(&self, mut out: impl std::io::Write) -> Result<()> {
        let written = |e: std::io::Error| Error::File {
            message: format!("writing the state: {e}"),
            kind: Some(e.kind()),
        };
        out.write_all(&CBOR_MAGIC).map_err(written)?;
        let mut out = crate::packed::Unflagged(out);
        let mut serializer =
            minicbor_serde::Serializer::new(minicbor::encode::write::Writer::new(&mut out));
        crate::packed::raw_bytes(|| self.serialize(&mut serializer)).map_err(|e| {
            match e.as_write().map(std::io::Error::kind) {
                Some(kind) => written(std::io::Error::new(kind, e.to_string())),
                None => Error::InvalidState(format!("cannot serialise the state: {e}")),
            }
        })
    }

    /// [`State::from_json`] through a strictly read `Value` tree, upgraded from an older
    /// format where needed.
    fn from_json_tree(text: &str) -> Result<State> {
        let mut value: Value =
            crate::strict_json::parse(text).map_err(|e| Error::NotAStateFile(e.to_string()))?;
        upgrade(&mut value);
        let state: State =
            serde_json::from_value(value).map_err(|e| Error::NotAStateFile(e.to_string()))?;
        state.validate()?;
        Ok(state)
    }

    /// Checks what deserialisation cannot: the optimizer's own invariants, a config that
    /// matches it, and a best-so-far and last report that belong to this run.
    ///
    /// # Errors
    /// [`Error::NotAStateFile`] for another format, [`Error::InvalidState`] for a config
    /// that differs from the optimizer's, a best episode or last report of another shape,
    /// or an inconsistent progress record; the optimizer's own validation errors.
    pub fn validate(&self) -> Result<()> {
        let bad = |what: String| Err(Error::InvalidState(what));
        if self.format != FORMAT {
            return Err(Error::NotAStateFile(format!(
                "its format is {:?}; this ephe reads {FORMAT:?}",
                self.format
            )));
        }
        self.optimizer.validate()?;
        if self.config.name() != self.optimizer.name() {
            return bad(format!(
                "the config is for {} but the optimizer is {}",
                self.config.name(),
                self.optimizer.name()
            ));
        }
        let own = self.optimizer.config();
        if self.config != own {
            let field = first_difference(
                &serde_json::to_value(&self.config).unwrap_or_default(),
                &serde_json::to_value(&own).unwrap_or_default(),
            );
            return bad(format!(
                "the top-level config differs from the optimizer's own config at {field}; they must be the same"
            ));
        }
        let (generation, dim) = (self.optimizer.generation(), self.optimizer.dim());
        if let Some(p) = &self.progress {
            p.validate()?;
            if p.generations > generation {
                return bad(format!(
                    "the loop's progress counts {} generations but the optimizer is at generation {generation}",
                    p.generations
                ));
            }
        }
        // Finite, as a JSON file can only hold them (a CBOR one could hold NaN or infinity).
        if let Some(b) = &self.best
            && (!b.ret.is_finite() || b.params.iter().any(|v| !v.is_finite()))
        {
            return bad("the best episode's return and parameters must be finite".into());
        }
        if let Some(r) = &self.last_report
            && let Err(e) = r.clone().check_finite(self.optimizer.name())
        {
            return bad(format!("the last report is not finite: {e}"));
        }
        if let Some(b) = &self.best
            && (b.generation >= generation
                || b.id >= self.optimizer.population()
                || b.params.len() != dim)
        {
            return bad(format!(
                "the best episode (generation {}, id {}, {} parameters) does not belong to a told generation of this run",
                b.generation,
                b.id,
                b.params.len()
            ));
        }
        match &self.last_report {
            Some(r) if r.generation + 1 != generation || r.mean.len() != dim => bad(format!(
                "the last report is of generation {} with {} parameters, but the optimizer is at generation {generation} with {dim}",
                r.generation,
                r.mean.len()
            )),
            None if generation > 0 => bad(format!(
                "the optimizer is at generation {generation} but there is no last report"
            )),
            _ => Ok(()),
        }
    }

    /// The state as the file holds it: compact JSON and a newline (`ephe status` and
    /// [`status`] are the readable views).
    ///
    /// # Errors
    /// [`Error::InvalidState`] if a value cannot be written as JSON (a non-finite number in
    /// the objective's state).
    pub fn to_json(&self) -> Result<String> {
        let mut text = Vec::new();
        self.write_json(&mut text)?;
        String::from_utf8(text)
            .map_err(|e| Error::InvalidState(format!("cannot serialise the state: {e}")))
    }

    /// Writes [`State::to_json`]'s text to `out` as it is serialised, with no copy of the
    /// whole text in memory (each packed matrix's base64 is made as one string first: see
    /// `crate::packed::json_strings_raw`).
    ///
    /// # Errors
    /// As [`State::to_json`]; a write to `out` that fails is [`Error::File`] with its kind.
    pub fn write_json(&self, mut out: impl std::io::Write) -> Result<()> {
        let written = |message: String, kind| Error::File {
            message: format!("writing the state: {message}"),
            kind: Some(kind),
        };
        let mut unflagged = crate::packed::Unflagged(&mut out);
        crate::packed::json_strings_raw(|| serde_json::to_writer(&mut unflagged, self)).map_err(
            |e| match e.io_error_kind() {
                Some(kind) => written(e.to_string(), kind),
                None => Error::InvalidState(format!("cannot serialise the state: {e}")),
            },
        )?;
        out.write_all(b"\n")
            .map_err(|e| written(e.to_string(), e.kind()))
    }

    /// The episode seed of candidate `id` of `generation`, attempt `attempt` (0 first; an
    /// episode reported invalid is retried with the next attempt's seed):
    /// `derive(episode_seed, [Episode, generation, id])` for attempt 0, with `attempt`
    /// appended to the path after that.
    pub fn episode_seed(&self, generation: u64, id: usize, attempt: u32) -> u64 {
        seed::episode(self.episode_seed, generation, id, attempt)
    }

    /// The state with the loop's `progress` recorded: what a loop's checkpoint writes.
    pub fn with_progress(&self, progress: &Progress) -> State {
        State {
            progress: Some(progress.clone()),
            ..self.clone()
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
    ///
    /// # Errors
    /// Those of [`Optimizer::tell`]; the state is then unchanged.
    pub fn tell(&mut self, returns: &[f64]) -> Result<Report> {
        self.tell_recorded(returns).cloned()
    }

    /// [`State::tell`], returning the report as the state now records it
    /// (`last_report`), without a copy.
    ///
    /// # Errors
    /// As [`State::tell`].
    pub fn tell_recorded(&mut self, returns: &[f64]) -> Result<&Report> {
        let generation = self.optimizer.generation();
        let report = self.optimizer.tell(returns)?;
        // The best candidate as the method ranks them (the report's returns are oriented:
        // with `minimize` the lowest cost), recorded with the value the user told.
        let id = report.returns.best;
        let ret = returns[id];
        let minimize = self.config.minimizes();
        let better = |old: f64| if minimize { ret < old } else { ret > old };
        if self.best.as_ref().is_none_or(|b| better(b.ret)) {
            self.best = Some(Best {
                ret,
                generation,
                id,
                // The report's best candidate is this one: the highest (oriented) return,
                // ties to the lowest id (the optimizers' ranking).
                params: report.best_candidate.clone(),
            });
        }
        Ok(self.last_report.insert(report))
    }
}

/// The path (`config.elite`, `config.bounds.lower[2]`) of the first place where two JSON
/// values differ, for a message.
fn first_difference(a: &Value, b: &Value) -> String {
    fn walk(a: &Value, b: &Value, path: &mut String) -> bool {
        match (a, b) {
            (Value::Object(x), Value::Object(y)) => {
                let keys: std::collections::BTreeSet<&String> = x.keys().chain(y.keys()).collect();
                keys.into_iter().any(|k| {
                    let len = path.len();
                    path.push('.');
                    path.push_str(k);
                    let null = Value::Null;
                    let differs = walk(x.get(k).unwrap_or(&null), y.get(k).unwrap_or(&null), path);
                    if !differs {
                        path.truncate(len);
                    }
                    differs
                })
            }
            (Value::Array(x), Value::Array(y)) if x.len() == y.len() => {
                x.iter().zip(y).enumerate().any(|(i, (u, v))| {
                    let len = path.len();
                    path.push_str(&format!("[{i}]"));
                    let differs = walk(u, v, path);
                    if !differs {
                        path.truncate(len);
                    }
                    differs
                })
            }
            _ => a != b,
        }
    }
    let mut path = String::from("config");
    walk(a, b, &mut path);
    path
}

/// A state is an optimizer: its tell also keeps the best episode and the last report, so
/// the library's loop can run on it and checkpoint it as a state file.
impl Optimizer for State {
    fn dim(&self) -> usize {
        self.optimizer.dim()
    }
    fn population(&self) -> usize {
        self.optimizer.population()
    }
    fn generation(&self) -> u64 {
        self.optimizer.generation()
    }
    fn mean(&self) -> &[f64] {
        self.optimizer.mean()
    }
    fn std(&self) -> Option<&[f64]> {
        self.optimizer.std()
    }
    fn ask(&mut self) -> &crate::Candidates {
        self.optimizer.ask()
    }
    fn pending(&self) -> Option<&crate::Candidates> {
        self.optimizer.pending()
    }
    fn tell(&mut self, returns: &[f64]) -> Result<Report> {
        State::tell(self, returns)
    }
    fn step_scales(&self) -> Option<Vec<f64>> {
        self.optimizer.step_scales()
    }
    fn condition_number(&self) -> Option<f64> {
        self.optimizer.condition_number()
    }
}

/// One candidate as `ask` prints it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CandidateOut {
    /// Its id within the generation (0..N).
    pub id: usize,
    /// The episode seed to use for its randomness.
    pub seed: u64,
    /// The parameters.
    pub params: Vec<f64>,
}

/// What `ask` prints.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AskOutput {
    /// The generation the candidates belong to.
    pub generation: u64,
    /// The candidates.
    pub candidates: Vec<CandidateOut>,
}

/// Returns early with [`Error::BadReturns`] and a formatted message.
macro_rules! bad {
    ($($arg:tt)*) => {
        return Err(Error::BadReturns(format!($($arg)*)))
    };
}

/// Parses what `tell` reads: either a JSON array of returns in candidate order, or
/// `{"generation": g, "returns": [...]}` where the returns are numbers in order or
/// `{"id": i, "return": r}` objects in any order. Returns the returns in candidate order.
///
/// # Errors
/// [`Error::BadReturns`] for all it refuses, each said in its message: text that is not
/// one of these forms, a generation other than `generation`, a count other than `count`, a
/// value that is not a finite number, an unknown, missing or repeated candidate id.
pub fn parse_returns(text: &str, generation: u64, count: usize) -> Result<Vec<f64>> {
    let value: Value = crate::strict_json::parse(text).map_err(|e| {
        Error::BadReturns(format!(
            "the returns are not valid JSON ({e}); give an array of numbers or {{\"generation\": g, \"returns\": [...]}}"
        ))
    })?;
    let list = match &value {
        Value::Array(a) => a,
        Value::Object(o) => {
            for key in o.keys() {
                if key != "generation" && key != "returns" {
                    bad!("unknown key {key:?} in the returns; the keys are generation and returns");
                }
            }
            let Some(g) = o.get("generation") else {
                bad!("the returns object needs \"generation\"");
            };
            let Some(g) = g.as_u64() else {
                bad!("\"generation\" is {g}, not a generation number");
            };
            if g != generation {
                bad!(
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
                _ => bad!("\"returns\" must be an array"),
            }
        }
        _ => bad!("the returns must be an array of numbers or an object"),
    };
    if list.len() != count {
        bad!(
            "{} returns given for the {count} candidates of generation {generation}; give exactly one per candidate",
            list.len()
        );
    }
    let number = |v: &Value, what: &str| -> Result<f64> {
        match v.as_f64() {
            Some(x) if x.is_finite() => Ok(x),
            _ => bad!("{what} is {v}, not a finite number"),
        }
    };
    if list.iter().all(Value::is_object) {
        let mut out: Vec<Option<f64>> = vec![None; count];
        for item in list {
            if let Some(key) = item
                .as_object()
                .and_then(|o| o.keys().find(|k| *k != "id" && *k != "return"))
            {
                bad!(
                    "unknown key {key:?} in {item}; a return by id is {{\"id\": i, \"return\": r}}"
                );
            }
            let Some(id) = item.get("id").and_then(Value::as_u64) else {
                bad!("{item} has no candidate \"id\"");
            };
            let id = usize::try_from(id).unwrap_or(usize::MAX);
            if id >= count {
                bad!("unknown candidate id {id}; generation {generation} has ids 0..{count}");
            }
            if out[id].is_some() {
                bad!("candidate id {id} is given twice");
            }
            let Some(r) = item.get("return") else {
                bad!("candidate {id} has no \"return\"");
            };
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

/// Nesting allowed in a CBOR state, as serde_json allows in a JSON one: a state nests a
/// dozen levels, and the readers below recurse once per level (a file of nested arrays
/// would otherwise overflow the stack).
const MAX_CBOR_DEPTH: usize = 128;

/// Refuses CBOR nested deeper than [`MAX_CBOR_DEPTH`], walking its one item with a stack of
/// its own (no recursion), before anything recursive reads it.
fn check_cbor_depth(body: &[u8]) -> std::result::Result<(), String> {
    use minicbor::data::Type;
    let mut d = minicbor::Decoder::new(body);
    let bad = |e: minicbor::decode::Error| {
        let hint = if e.is_end_of_input() {
            " (the file ends early: cut short?)"
        } else {
            ""
        };
        format!("as CBOR: {e}{hint}")
    };
    // Items left to read in each open array or map (a map's keys and values), None for
    // one of indefinite length, which ends at a break.
    let mut open: Vec<Option<u64>> = Vec::new();
    loop {
        // An item has ended: count it, closing each container it completes.
        let ended = |open: &mut Vec<Option<u64>>| {
            if let Some(Some(left)) = open.last_mut() {
                *left -= 1;
            }
        };
        match open.last() {
            Some(Some(0)) => {
                open.pop();
                if open.is_empty() {
                    return Ok(());
                }
                ended(&mut open);
                continue;
            }
            Some(None) if d.datatype().map_err(bad)? == Type::Break => {
                d.set_position(d.position() + 1);
                open.pop();
                if open.is_empty() {
                    return Ok(());
                }
                ended(&mut open);
                continue;
            }
            _ => {}
        }
        match d.datatype().map_err(bad)? {
            Type::Array | Type::ArrayIndef => open.push(d.array().map_err(bad)?),
            Type::Map | Type::MapIndef => {
                let pairs = d.map().map_err(bad)?;
                open.push(pairs.map(|n| n.saturating_mul(2)));
            }
            Type::Tag => {
                // A tag belongs to the item after it.
                d.tag().map_err(bad)?;
                continue;
            }
            _ => {
                d.skip().map_err(bad)?;
                if open.is_empty() {
                    return Ok(());
                }
                ended(&mut open);
            }
        }
        if open.len() > MAX_CBOR_DEPTH {
            return Err(format!(
                "it is nested deeper than {MAX_CBOR_DEPTH} levels; a state nests a dozen"
            ));
        }
    }
}

/// The format tag (`"ephe-state/2"`) of a state file's bytes, JSON or CBOR, of this
/// version or an older one, valid or not; None for bytes that are neither or hold no tag.
pub fn format_tag(bytes: &[u8]) -> Option<String> {
    #[derive(Deserialize)]
    struct Tagged {
        format: String,
    }
    let tagged: Tagged = match bytes.strip_prefix(&CBOR_MAGIC) {
        Some(body) => {
            check_cbor_depth(body).ok()?;
            minicbor_serde::from_slice(body).ok()?
        }
        None => serde_json::from_slice(bytes).ok()?,
    };
    Some(tagged.format)
}

/// The readable view of a state: what `ephe status` prints.
pub fn status(state: &State) -> Value {
    serde_json::json!({
        "method": state.optimizer.name(),
        "generation": state.optimizer.generation(),
        "pending": state.optimizer.pending().is_some(),
        "mean": state.optimizer.mean(),
        "std": state.optimizer.std(),
        "best": state.best,
        "last_report": state.last_report,
        "progress": state.progress,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// With `minimize` the best episode is the lowest cost, recorded as told, with the
    /// parameters that gave it (it used to be the highest cost with another's parameters).
    #[test]
    fn the_best_episode_of_a_minimising_run_is_its_lowest_cost() {
        for method in [
            MethodConfig::Cmaes(crate::CmaesConfig::new(vec![1.0, 1.0], 0.5).minimize(true)),
            MethodConfig::Ephe(
                crate::EpheConfig::new(vec![1.0, 1.0], 0.5)
                    .weights(crate::Weights::Rank)
                    .minimize(true),
            ),
        ] {
            let mut run = State::new(method, 3).unwrap();
            let mut lowest = f64::INFINITY;
            for _ in 0..4 {
                let asked = run.ask();
                let costs: Vec<f64> = asked
                    .candidates
                    .iter()
                    .map(|c| c.params.iter().map(|v| v * v).sum())
                    .collect();
                lowest = costs.iter().fold(lowest, |l, &c| l.min(c));
                run.tell(&costs).unwrap();
            }
            let best = run.best.as_ref().unwrap();
            assert_eq!(best.ret, lowest);
            assert_eq!(best.params.iter().map(|v| v * v).sum::<f64>(), best.ret);
        }
    }

    /// The direct read of a current state file gives the state the strict tree gives, for
    /// every method, a pending ask and an objective's state included; and what the tree
    /// refuses (a key given twice, in a struct or in the objective's opaque JSON), the
    /// direct read refuses too.
    #[test]
    fn the_direct_read_is_the_strict_tree_read() {
        let mean = || vec![0.5; 6];
        let ephe = || MethodConfig::Ephe(crate::EpheConfig::new(mean(), 0.3));
        let configs = [
            ephe(),
            MethodConfig::EpheFull(crate::EpheConfig::new(mean(), 0.3)),
            MethodConfig::Pgpe(
                crate::PgpeConfig::new(mean(), 0.3)
                    .learning_rate_mean(0.1)
                    .learning_rate_std(0.05),
            ),
            MethodConfig::Fd(crate::FdConfig::new(mean(), 0.3, 0.01)),
            MethodConfig::Cmaes(crate::CmaesConfig::new(mean(), 0.3)),
            MethodConfig::Ars(crate::ars::ArsConfig::new(mean())),
            MethodConfig::Restarts(crate::restart::RestartsConfig::plain(ephe())),
        ];
        assert_eq!(configs.len(), crate::methods().len(), "every method");
        for (k, config) in configs.into_iter().enumerate() {
            let name = config.name();
            let mut run = State::new(config, 5).unwrap();
            for g in 0..3 {
                let n = run.ask().candidates.len();
                let returns: Vec<f64> = (0..n).map(|i| 1.0 + ((i * 7 + g) % n) as f64).collect();
                run.tell(&returns).unwrap();
            }
            run.ask();
            run.objective = Some(serde_json::json!({"normaliser": {"mean": [k, 0.5]}}));
            let text = run.to_json().unwrap();
            // Written with the base64 as raw JSON strings: the same text as without.
            assert_eq!(serde_json::to_string(&run).unwrap() + "\n", text, "{name}");
            let direct = State::from_json(&text).unwrap();
            assert_eq!(direct, State::from_json_tree(&text).unwrap(), "{name}");
            assert_eq!(direct, run, "{name}");
            assert_eq!(direct.to_json().unwrap(), text, "{name}");
            // The CBOR form holds the same state, and transcodes to the same JSON bytes.
            let cbor = run.to_cbor().unwrap();
            let from_cbor = State::from_bytes(&cbor).unwrap();
            assert_eq!(from_cbor, run, "{name}");
            assert_eq!(from_cbor.to_json().unwrap(), text, "{name}");
            assert_eq!(State::from_bytes(text.as_bytes()).unwrap(), run, "{name}");
            let cbor_text = String::from_utf8_lossy(&cbor);
            assert!(!cbor_text.contains("base64"), "{name}: raw bytes in CBOR");
            for twice in [
                text.replacen(
                    "\"episode_seed\":5",
                    "\"episode_seed\":5,\"episode_seed\":5",
                    1,
                ),
                text.replacen("\"mean\":[", "\"mean\":[0],\"mean\":[", 1),
                text.replacen("\"normaliser\":{", "\"normaliser\":{\"mean\":[],", 1),
            ] {
                assert_ne!(twice, text);
                let e = State::from_json(&twice).unwrap_err().to_string();
                assert!(e.contains("given twice"), "{name}: {e}");
            }
        }
    }

    /// A CBOR state is refused, with what is wrong, when it is cut short, followed by more
    /// bytes, holds a packed value that is not finite, or is not of the current format;
    /// its matrices are raw byte strings, so a CMA-ES state is a quarter smaller.
    #[test]
    fn bad_cbor_states_are_refused() {
        let mut run = State::new(
            MethodConfig::Cmaes(crate::CmaesConfig::new(vec![0.5; 12], 0.3)),
            5,
        )
        .unwrap();
        for _ in 0..2 {
            let n = run.ask().candidates.len();
            run.tell(&(0..n).map(|i| i as f64).collect::<Vec<_>>())
                .unwrap();
        }
        let cbor = run.to_cbor().unwrap();
        let json = run.to_json().unwrap();
        assert!(
            cbor.len() * 10 < json.len() * 8,
            "{} {}",
            cbor.len(),
            json.len()
        );
        let refused = |bytes: &[u8]| State::from_bytes(bytes).unwrap_err().to_string();
        let e = refused(&cbor[..cbor.len() - 5]);
        assert!(e.contains("as CBOR") && e.contains("ends early"), "{e}");
        let e = refused(&[cbor.as_slice(), &[0xf6]].concat());
        assert!(e.contains("1 bytes follow the state"), "{e}");
        let e = refused(&[0xd9, 0xd9, 0xf7, 0x01]);
        assert!(e.contains("CBOR"), "{e}");
        let e = refused(&[0xff, 0xfe, b'{']);
        assert!(e.contains("neither JSON"), "{e}");
        // A NaN in the covariance's bytes (its first value: the byte string's data follow
        // the key and a header of 1 + 2 bytes, 78 values being 624 bytes) is refused where
        // the bytes are read.
        let key = b"\x6blower_f64le";
        let at = cbor.windows(key.len()).position(|w| w == key).unwrap() + key.len();
        assert_eq!(cbor[at..at + 3], [0x59, 0x02, 0x70]);
        let mut bad = cbor.clone();
        bad[at + 3..at + 11].copy_from_slice(&f64::NAN.to_le_bytes());
        let e = refused(&bad);
        assert!(e.contains("hold NaN"), "{e}");
        // Nesting that would overflow a recursive reader's stack is refused first.
        let deep = [CBOR_MAGIC.to_vec(), vec![0x81; 200_000], vec![0x00]].concat();
        let e = refused(&deep);
        assert!(e.contains("nested deeper than 128"), "{e}");
        assert_eq!(format_tag(&deep), None);
        let mut deep_map = CBOR_MAGIC.to_vec();
        for _ in 0..1000 {
            deep_map.extend([0xbf, 0x61, b'k']); // {_ "k": ... (indefinite maps)
        }
        assert!(
            refused(&deep_map).contains("nested deeper"),
            "{}",
            refused(&deep_map)
        );
        // Another format is refused as in JSON.
        let tag = b"ephe-state/2";
        let at = cbor.windows(tag.len()).position(|w| w == tag).unwrap();
        let mut other = cbor.clone();
        other[at + tag.len() - 1] = b'9';
        let e = refused(&other);
        assert!(e.contains("ephe-state/9"), "{e}");
    }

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
            let e = parse_returns(text, 4, 3).unwrap_err().to_string();
            assert!(e.contains(expected), "{text}: {e}");
        }
    }

    proptest! {
        /// A CBOR state with one byte changed, or cut short, is read or refused: never a
        /// panic nor a huge allocation from a length field that lies.
        #[test]
        fn a_changed_cbor_state_is_read_or_refused(at in 0usize..100_000, byte in any::<u8>(), cut in any::<bool>()) {
            let mut run = State::new(
                MethodConfig::EpheFull(crate::EpheConfig::new(vec![0.5; 4], 0.3)),
                2,
            )
            .unwrap();
            let n = run.ask().candidates.len();
            run.tell(&(0..n).map(|i| i as f64).collect::<Vec<_>>()).unwrap();
            run.ask();
            let mut bytes = run.to_cbor().unwrap();
            let at = at % bytes.len();
            if cut {
                bytes.truncate(at);
            } else {
                bytes[at] = byte;
            }
            if let Ok(state) = State::from_bytes(&bytes) {
                // What is read is a state that writes and reads back.
                prop_assert_eq!(State::from_bytes(&state.to_cbor().unwrap()).unwrap(), state);
            }
        }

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
