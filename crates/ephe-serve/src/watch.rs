//! One run watched: its files re-read when they change (the state file whenever its size,
//! time or inode changes; journals and logs by [`Tail`]), folded into a
//! [`RunView`] the pages show.
//!
//! What each file gives:
//! - the **journal** (drive, ask/tell): each told generation's mean and max return (its
//!   min from that generation's returned episodes, when the window holds them), the
//!   candidates of the generation in progress with their attempts, and the episode times;
//! - the **loop log** (Python, Ray, the gym command line): each generation's report (mean,
//!   max, min, std) and the evaluation of the mean;
//! - the **state file**: the method, the generation, the best return, the last report's
//!   std and the loop's evaluations of the mean;
//! - an **experiment**'s `curves.csv` (when finished) or its `.checkpoint/*.jsonl` job
//!   logs (while it runs), and `config.toml` for the labels and the iteration budget.
//!
//! Every file is opened read-only; no lock is taken.

use crate::discover::{Found, Kind, journal_of, lock_of, log_of};
use crate::tail::Tail;
use ephe_report::RunRecord;
use ephe_report::layout::Row;
use serde::Serialize;
use serde_json::Value;
use std::collections::{BTreeMap, VecDeque};
use std::path::{Path, PathBuf};
use std::sync::{Arc, OnceLock};
use std::time::{Instant, SystemTime};

/// A run counts as active when one of its files changed within this many seconds.
pub const ACTIVE_SECONDS: u64 = 60;

/// The most generations kept per run (the oldest are dropped first).
pub const MAX_POINTS: usize = 20_000;

/// The episode times kept per run, for the mean episode time.
const EPISODE_TIMES: usize = 500;

/// One generation of a single run's learning curve.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct Point {
    /// Iteration, from 1 (generation g is iteration g + 1, as in `curves.csv`).
    pub iteration: u64,
    /// Mean return of the generation's episodes.
    pub mean: f64,
    /// Best return of the generation.
    pub max: f64,
    /// Worst return, where known.
    pub min: Option<f64>,
    /// Mean std of the search distribution after the update, where known.
    pub std: Option<f64>,
    /// Evaluation of the mean policy after this generation, where logged.
    pub eval: Option<f64>,
    /// The spread of the parameters evaluated in this generation (the mean over
    /// coordinates of their sample std), from the journal: the search distribution's
    /// std before the update, as sampled.
    pub sample_std: Option<f64>,
}

/// One candidate of the generation in progress, from the journal.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Candidate {
    /// Its id.
    pub id: u64,
    /// `pending`, `returned`, `invalid`, `crashed` or `timed out` (the last attempt's).
    pub status: String,
    /// The return, once returned.
    #[serde(rename = "return")]
    pub ret: Option<f64>,
    /// Attempts journaled (retries = attempts - 1).
    pub attempts: u64,
    /// The last invalid attempt's reason.
    pub reason: Option<String>,
    /// The returned episode's duration in seconds.
    pub seconds: Option<f64>,
}

/// What the running `drive` was asked for (read from `/proc/<pid>/cmdline` and `stat`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct DriveBudget {
    /// Its `--generations`.
    pub generations: u64,
    /// Seconds since it started.
    pub running_seconds: f64,
}

/// The budget of the `drive` process `pid`, if it is one and was given `--generations`.
fn drive_budget(pid: u32) -> Option<DriveBudget> {
    let cmdline = std::fs::read(format!("/proc/{pid}/cmdline")).ok()?;
    let args: Vec<&[u8]> = cmdline.split(|&b| b == 0).collect();
    // Only `ephe drive ...`: the arguments up to a `--` (the evaluator's own).
    let args: Vec<String> = args
        .iter()
        .take_while(|a| *a != b"--")
        .map(|a| String::from_utf8_lossy(a).into_owned())
        .collect();
    if !args.iter().skip(1).any(|a| a == "drive") {
        return None;
    }
    let generations = args.iter().enumerate().find_map(|(i, a)| {
        a.strip_prefix("--generations=")
            .map(str::to_owned)
            .or_else(|| {
                (a == "--generations")
                    .then(|| args.get(i + 1).cloned())
                    .flatten()
            })
    })?;
    let generations = generations.parse().ok()?;
    // Field 22 of stat: the start time in clock ticks after boot (USER_HZ, 100 on Linux).
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let after_name = stat.rsplit_once(')')?.1;
    let start_ticks: f64 = after_name.split_whitespace().nth(19)?.parse().ok()?;
    let uptime: f64 = std::fs::read_to_string("/proc/uptime")
        .ok()?
        .split_whitespace()
        .next()?
        .parse()
        .ok()?;
    Some(DriveBudget {
        generations,
        running_seconds: (uptime - start_ticks / 100.0).max(0.0),
    })
}

/// Is the run going on?
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "state", rename_all = "snake_case")]
pub enum Activity {
    /// Its lock file names a live process (a `drive` or a command holding the state).
    Running {
        /// That process.
        pid: u32,
    },
    /// A file of it changed within [`ACTIVE_SECONDS`].
    Active,
    /// Neither.
    Idle,
}

/// Everything a page shows of one run, at one moment. A new view is made only when a file
/// changed, so its charts, drawn on first request, are cached with it.
#[derive(Debug, Serialize)]
pub struct RunView {
    /// The opaque id.
    pub id: String,
    /// State or experiment.
    pub kind: Kind,
    /// What wrote it: `ask/tell`, `drive`, `loop`, `experiment`, ...
    pub source: String,
    /// The name shown (its path under the root).
    pub name: String,
    /// The method (several for an experiment, joined).
    pub method: String,
    /// The task, where recorded.
    pub task: String,
    /// Generations told (the sum over jobs for an experiment).
    pub generation: u64,
    /// The last iteration shown (the furthest job's, for an experiment).
    pub iteration: u64,
    /// An experiment whose results are written (`curves.csv`): nothing more will come.
    pub finished: bool,
    /// The title of the charts (an experiment's `title`, else the run's name).
    pub title: String,
    /// Runs per method (an experiment; the figures' "(n runs)").
    pub runs_per_method: usize,
    /// Best return so far, where known.
    pub best: Option<f64>,
    /// Last change of any of its files, seconds since the Unix epoch.
    pub updated: f64,
    /// Running, active or idle.
    pub activity: Activity,
    /// Bumped whenever the view changed: the page fetches the charts again.
    pub version: u64,
    /// Problems to show (garbage lines, a torn line, an unreadable state, ...).
    pub warnings: Vec<String>,
    /// An error that leaves the run without data (the state cannot be read).
    pub error: Option<String>,
    /// The learning curve of a single run.
    pub curve: Vec<Point>,
    /// The candidates of the generation in progress (drive, ask/tell).
    pub candidates: Vec<Candidate>,
    /// The generation those candidates belong to.
    pub pending_generation: Option<u64>,
    /// Population size, where known.
    pub population: Option<u64>,
    /// Mean episode time over the last episodes journaled, seconds.
    pub episode_seconds: Option<f64>,
    /// Seconds per generation, as measured while serving (or from episode times).
    pub generation_seconds: Option<f64>,
    /// The generation budget, where recorded (an experiment's iterations x runs).
    pub budget: Option<u64>,
    /// The time left at [`generation_seconds`](RunView::generation_seconds), where the
    /// budget is known.
    pub seconds_left: Option<f64>,
    /// The running `drive`'s own budget, from its command line (`--generations N`) and
    /// its age, where the lock holder is a drive (Linux `/proc`).
    pub drive: Option<DriveBudget>,
    /// The generations before the first shown were not read (a journal's head).
    pub skipped_bytes: u64,
    /// An experiment's runs (labels, rows).
    #[serde(skip)]
    pub records: Vec<RunRecord>,
    /// Charts drawn so far, by name.
    #[serde(skip)]
    pub charts: OnceLock<std::sync::Mutex<BTreeMap<String, Arc<String>>>>,
}

/// The file identity and change marks that decide whether to read a file again.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Stamp {
    len: u64,
    modified: Option<SystemTime>,
    ino: u64,
}

fn stamp(path: &Path) -> Option<Stamp> {
    let meta = std::fs::metadata(path).ok()?;
    #[cfg(unix)]
    let ino = std::os::unix::fs::MetadataExt::ino(&meta);
    #[cfg(not(unix))]
    let ino = 0;
    Some(Stamp {
        len: meta.len(),
        modified: meta.modified().ok(),
        ino,
    })
}

fn unix_seconds(t: Option<SystemTime>) -> f64 {
    t.and_then(|t| t.duration_since(SystemTime::UNIX_EPOCH).ok())
        .map_or(0.0, |d| d.as_secs_f64())
}

/// What the state file says.
#[derive(Debug, Clone, Default)]
struct StateInfo {
    method: String,
    generation: u64,
    population: u64,
    best: Option<f64>,
    last_std: Option<(u64, f64)>,
    last_report: Option<(u64, f64, f64, f64)>,
    evaluations: Vec<(u64, f64)>,
    looped: bool,
    asked: bool,
}

fn read_state(path: &Path) -> Result<StateInfo, String> {
    let bytes = ephe::files::read_file_bytes_bounded(path, ephe::files::MAX_STATE_BYTES)
        .map_err(|e| e.to_string())?;
    let state = ephe::state::State::from_bytes(&bytes).map_err(|e| e.to_string())?;
    // An ask in progress shows as asked, whether the state or its record holds it.
    let state = ephe::asked::restore(state, &bytes, path);
    use ephe::Optimizer;
    let mut info = StateInfo {
        method: state.config.name().to_string(),
        generation: state.optimizer.generation(),
        population: state.optimizer.population() as u64,
        best: state.best.as_ref().map(|b| b.ret),
        asked: state.optimizer.pending().is_some(),
        ..StateInfo::default()
    };
    if let Some(r) = &state.last_report {
        if r.std.is_some() {
            info.last_std = Some((r.generation, r.mean_std()));
        }
        info.last_report = Some((r.generation, r.returns.mean, r.returns.max, r.returns.min));
    }
    if let Some(p) = &state.progress {
        info.looped = true;
        info.evaluations = p
            .evaluations
            .iter()
            .filter_map(|e| e.mean_return.map(|m| (e.generation, m)))
            .collect();
        if info.best.is_none() {
            info.best = p.best_return;
        }
    }
    Ok(info)
}

/// An evaluation of the generation in progress.
#[derive(Debug, Clone, Default)]
struct Attempts {
    attempts: u64,
    status: String,
    ret: Option<f64>,
    reason: Option<String>,
    seconds: Option<f64>,
    params: Vec<f64>,
}

/// The mean over coordinates of the sample std of `params` (None for fewer than 2).
fn sample_std(params: &[&[f64]]) -> Option<f64> {
    let n = params.len();
    let dim = params.first()?.len();
    if n < 2 || dim == 0 || params.iter().any(|p| p.len() != dim) {
        return None;
    }
    let mut total = 0.0;
    for k in 0..dim {
        let mean = params.iter().map(|p| p[k]).sum::<f64>() / n as f64;
        let var = params.iter().map(|p| (p[k] - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
        total += var.sqrt();
    }
    let s = total / dim as f64;
    s.is_finite().then_some(s)
}

/// A run and what was read of it so far.
#[derive(Debug)]
pub struct Watch {
    found: Found,
    version: u64,
    /// The state file's stamp and its ask record's (an `ask` writes only the record).
    state_stamp: Option<(Option<Stamp>, Option<Stamp>)>,
    state: Result<StateInfo, String>,
    journal: Option<Tail>,
    log: Option<Tail>,
    jobs: BTreeMap<PathBuf, (Tail, Vec<Row>)>,
    csv_stamp: Option<Option<Stamp>>,
    csv: Option<Vec<RunRecord>>,
    csv_error: Option<String>,
    config_stamp: Option<Option<Stamp>>,
    config: Option<toml::Table>,
    points: BTreeMap<u64, Point>,
    stds: BTreeMap<u64, f64>,
    pending: BTreeMap<u64, BTreeMap<u64, Attempts>>,
    episode_times: VecDeque<f64>,
    told_marks: VecDeque<(Instant, u64)>,
    baseline: u64,
    baseline_set: bool,
    journaled: bool,
    read_error: Option<String>,
    view: Option<Arc<RunView>>,
}

impl Watch {
    /// A watch of `found`; nothing is read until [`refresh`](Watch::refresh).
    pub fn new(found: Found) -> Watch {
        Watch {
            found,
            version: 0,
            state_stamp: None,
            state: Err("not read yet".into()),
            journal: None,
            log: None,
            jobs: BTreeMap::new(),
            csv_stamp: None,
            csv: None,
            csv_error: None,
            config_stamp: None,
            config: None,
            points: BTreeMap::new(),
            stds: BTreeMap::new(),
            pending: BTreeMap::new(),
            episode_times: VecDeque::new(),
            told_marks: VecDeque::new(),
            baseline: 0,
            baseline_set: false,
            journaled: false,
            read_error: None,
            view: None,
        }
    }

    /// Reads what changed and returns the current view (the same `Arc` when nothing did).
    pub fn refresh(&mut self) -> Arc<RunView> {
        let changed = match self.found.kind {
            Kind::State => self.refresh_state(),
            Kind::Experiment => self.refresh_experiment(),
        };
        match &self.view {
            Some(v) if !changed && !activity_changed(v, &self.activity()) => v.clone(),
            _ => {
                self.version += 1;
                let v = Arc::new(self.build());
                self.view = Some(v.clone());
                v
            }
        }
    }

    /// Notes the generation count after a poll: the time per generation is measured
    /// between changes seen while serving (the first read only sets the baseline, and the
    /// first change starts the clock, since the generation before it began unseen).
    fn mark(&mut self, count: u64) {
        if !self.baseline_set {
            self.baseline_set = true;
            self.baseline = count;
            return;
        }
        let last = self.told_marks.back().map_or(self.baseline, |m| m.1);
        if count > last {
            self.told_marks.push_back((Instant::now(), count));
            if self.told_marks.len() > 20 {
                self.told_marks.pop_front();
            }
        } else if count < last {
            self.told_marks.clear();
            self.baseline = count;
        }
    }

    fn refresh_state(&mut self) -> bool {
        let changed = self.poll_state() | self.refresh_config();
        let count = match &self.state {
            Ok(info) => info.generation,
            Err(_) => self.points.keys().next_back().copied().unwrap_or(0),
        };
        self.mark(count);
        changed
    }

    fn poll_state(&mut self) -> bool {
        let path = self.found.path.clone();
        let mut changed = false;
        let s = (stamp(&path), stamp(&ephe::asked::AskRecord::path(&path)));
        if self.state_stamp != Some(s) {
            self.state_stamp = Some(s);
            self.state = read_state(&path);
            if let Ok(info) = &self.state {
                if let Some((g, std)) = info.last_std {
                    self.stds.insert(g, std);
                }
                if let Some(p) = self.points.get_mut(&info.generation)
                    && let Some((_, std)) = info.last_std
                {
                    p.std = Some(std);
                }
            }
            changed = true;
        }
        let journal = journal_of(&path);
        if self.journal.is_none() && journal.is_file() {
            self.journal = Some(Tail::new(journal));
        }
        if let Some(tail) = &mut self.journal {
            match tail.poll() {
                Ok(polled) => {
                    if polled.reset {
                        self.points.clear();
                        self.pending.clear();
                        self.episode_times.clear();
                        changed = true;
                    }
                    if !polled.records.is_empty() {
                        changed = true;
                        self.journaled = true;
                    }
                    for r in polled.records {
                        self.journal_record(&r);
                    }
                    self.read_error = None;
                }
                Err(e) => {
                    changed |= self.read_error.is_none();
                    self.read_error = Some(format!("the journal cannot be read: {e}"));
                }
            }
        }
        if self.log.is_none()
            && let Some(log) = log_of(&path)
        {
            self.log = Some(Tail::new(log));
        }
        if let Some(tail) = &mut self.log
            && let Ok(polled) = tail.poll()
        {
            if polled.reset {
                self.points.clear();
                changed = true;
            }
            changed |= !polled.records.is_empty();
            for r in polled.records {
                if let Some(row) = log_row(&r) {
                    self.insert_point(point_of(&row));
                }
            }
        }
        changed
    }

    fn insert_point(&mut self, p: Point) {
        self.points.insert(p.iteration, p);
        while self.points.len() > MAX_POINTS {
            self.points.pop_first();
        }
    }

    fn journal_record(&mut self, r: &Value) {
        let Some(generation) = r.get("generation").and_then(Value::as_u64) else {
            return;
        };
        if r.get("told").and_then(Value::as_bool) == Some(true) {
            let cands = self.pending.remove(&generation);
            let min = cands.as_ref().and_then(|c| {
                c.values()
                    .filter_map(|a| a.ret)
                    .fold(None, |m: Option<f64>, v| Some(m.map_or(v, |m| m.min(v))))
            });
            let spread = cands.as_ref().and_then(|c| {
                let params: Vec<&[f64]> = c
                    .values()
                    .filter(|a| a.ret.is_some())
                    .map(|a| a.params.as_slice())
                    .collect();
                sample_std(&params)
            });
            let f = |k: &str| r.get(k).and_then(Value::as_f64).unwrap_or(f64::NAN);
            let p = Point {
                iteration: generation + 1,
                mean: f("mean_return"),
                max: f("max_return"),
                min,
                std: self.stds.get(&generation).copied(),
                eval: None,
                sample_std: spread,
            };
            self.insert_point(p);
            // Older pending generations were attempts that did not enter the update.
            self.pending.retain(|&g, _| g > generation);
            return;
        }
        let Some(id) = r.get("id").and_then(Value::as_u64) else {
            return;
        };
        let a = self
            .pending
            .entry(generation)
            .or_default()
            .entry(id)
            .or_default();
        a.attempts += 1;
        if let Some(p) = r.get("params").and_then(Value::as_array) {
            a.params = p.iter().filter_map(Value::as_f64).collect();
        }
        if let Some(ret) = r.get("return").and_then(Value::as_f64) {
            a.status = "returned".into();
            a.ret = Some(ret);
            a.seconds = r.get("seconds").and_then(Value::as_f64);
            if let Some(s) = a.seconds {
                self.episode_times.push_back(s);
                if self.episode_times.len() > EPISODE_TIMES {
                    self.episode_times.pop_front();
                }
            }
        } else if r.get("invalid").and_then(Value::as_bool) == Some(true) {
            a.status = "invalid".into();
            a.reason = r
                .get("reason")
                .and_then(Value::as_str)
                .map(|s| s.chars().take(300).collect());
        } else if r.get("crashed").is_some() {
            a.status = "crashed".into();
        } else if r.get("timed_out").is_some() {
            a.status = "timed out".into();
        }
        // Keep the in-progress map small: only the newest few generations.
        while self.pending.len() > 4 {
            self.pending.pop_first();
        }
    }

    /// `config.toml` of an experiment directory, or beside a state (a gym run directory).
    fn config_path(&self) -> PathBuf {
        match self.found.kind {
            Kind::Experiment => self.found.path.join("config.toml"),
            Kind::State => self.found.path.with_file_name("config.toml"),
        }
    }

    fn refresh_config(&mut self) -> bool {
        let path = self.config_path();
        let s = stamp(&path);
        if self.config_stamp == Some(s) {
            return false;
        }
        self.config_stamp = Some(s);
        self.config = ephe::files::read_file_bounded(&path, 4 << 20)
            .ok()
            .and_then(|t| t.parse::<toml::Table>().ok());
        true
    }

    fn refresh_experiment(&mut self) -> bool {
        let dir = self.found.path.clone();
        let mut changed = self.refresh_config();
        let csv = dir.join("curves.csv");
        let s = stamp(&csv);
        if self.csv_stamp != Some(s) {
            self.csv_stamp = Some(s);
            changed = true;
            match s {
                None => self.csv = None,
                Some(_) => match read_curves(&csv) {
                    Ok(runs) => {
                        self.csv = Some(runs);
                        self.csv_error = None;
                    }
                    Err(e) => {
                        self.csv = None;
                        self.csv_error = Some(e);
                    }
                },
            }
        }
        // Job logs of a run in progress: `.checkpoint/method<m>-run<r>.jsonl`.
        let checkpoint = dir.join(".checkpoint");
        let mut present = Vec::new();
        if let Ok(entries) = std::fs::read_dir(&checkpoint) {
            for e in entries.flatten().take(10_000) {
                let p = e.path();
                let is_log = e.file_type().is_ok_and(|t| t.is_file())
                    && p.extension().is_some_and(|x| x == "jsonl")
                    && job_of(&p).is_some();
                if is_log {
                    present.push(p);
                }
            }
        }
        let before = self.jobs.len();
        self.jobs.retain(|p, _| present.contains(p));
        changed |= self.jobs.len() != before;
        for p in present {
            let (tail, rows) = self
                .jobs
                .entry(p.clone())
                .or_insert_with(|| (Tail::new(&p), Vec::new()));
            if let Ok(polled) = tail.poll() {
                if polled.reset {
                    rows.clear();
                }
                changed |= polled.reset || !polled.records.is_empty();
                for r in polled.records {
                    if let Some(row) = log_row(&r) {
                        rows.retain(|x| x.iteration < row.iteration);
                        rows.push(row);
                    }
                }
            }
        }
        let total: u64 = self.jobs.values().map(|(_, r)| r.len() as u64).sum();
        let total = if self.csv.is_some() { 0 } else { total };
        self.mark(total);
        changed
    }

    fn activity(&self) -> Activity {
        if self.found.kind == Kind::State
            && let Some(pid) = lock_holder(&lock_of(&self.found.path))
        {
            return Activity::Running { pid };
        }
        let updated = self.updated();
        let now = unix_seconds(Some(SystemTime::now()));
        if updated > 0.0 && now - updated < ACTIVE_SECONDS as f64 {
            Activity::Active
        } else {
            Activity::Idle
        }
    }

    fn files(&self) -> Vec<PathBuf> {
        let mut files = vec![self.found.path.clone()];
        match self.found.kind {
            Kind::State => {
                files.extend(self.journal.iter().map(|t| t.path().to_path_buf()));
                files.extend(self.log.iter().map(|t| t.path().to_path_buf()));
            }
            Kind::Experiment => {
                files.push(self.found.path.join("curves.csv"));
                files.extend(self.jobs.keys().cloned());
            }
        }
        files
    }

    fn updated(&self) -> f64 {
        self.files()
            .iter()
            .filter_map(|p| std::fs::metadata(p).ok()?.modified().ok())
            .map(|t| unix_seconds(Some(t)))
            .fold(0.0, f64::max)
    }

    fn generation_seconds(&self) -> Option<f64> {
        let (first, last) = (self.told_marks.front()?, self.told_marks.back()?);
        let gens = last.1.checked_sub(first.1)?;
        (gens > 0).then(|| last.0.duration_since(first.0).as_secs_f64() / gens as f64)
    }

    fn build(&self) -> RunView {
        let mut warnings = Vec::new();
        let mut skipped_bytes = 0;
        let tails = self
            .journal
            .iter()
            .chain(self.log.iter())
            .chain(self.jobs.values().map(|(t, _)| t));
        for t in tails {
            let name = t.path().file_name().unwrap_or_default().to_string_lossy();
            if t.garbage > 0 {
                warnings.push(format!(
                    "{name}: {} line(s) that are not JSON objects were skipped (the first: {:?})",
                    t.garbage,
                    t.first_garbage.as_deref().unwrap_or("")
                ));
            }
            if t.held_back() > 0 {
                warnings.push(format!(
                    "{name}: its last line is incomplete ({} bytes without a newline: being written, or torn)",
                    t.held_back()
                ));
            }
            if t.skipped_bytes > 0 {
                skipped_bytes = skipped_bytes.max(t.skipped_bytes);
                warnings.push(format!(
                    "{name}: only its last {} MiB were read (the first {} bytes are not shown)",
                    crate::tail::INITIAL_WINDOW >> 20,
                    t.skipped_bytes
                ));
            }
        }
        warnings.extend(self.read_error.clone());
        let mut view = RunView {
            id: self.found.id.clone(),
            kind: self.found.kind,
            source: String::new(),
            name: self.found.name.clone(),
            method: String::new(),
            task: String::new(),
            generation: 0,
            iteration: 0,
            finished: false,
            title: self.found.name.clone(),
            runs_per_method: 1,
            best: None,
            updated: self.updated(),
            activity: self.activity(),
            version: self.version,
            warnings,
            error: None,
            curve: Vec::new(),
            candidates: Vec::new(),
            pending_generation: None,
            population: None,
            episode_seconds: None,
            generation_seconds: self.generation_seconds(),
            budget: None,
            seconds_left: None,
            drive: None,
            skipped_bytes,
            records: Vec::new(),
            charts: OnceLock::new(),
        };
        match self.found.kind {
            Kind::State => self.build_state(&mut view),
            Kind::Experiment => self.build_experiment(&mut view),
        }
        if let (Some(b), Some(s)) = (view.budget, view.generation_seconds) {
            view.seconds_left = Some(b.saturating_sub(view.generation) as f64 * s);
        }
        if let Activity::Running { pid } = view.activity {
            view.drive = drive_budget(pid);
            // Its N generations at the measured pace, less the time it has run.
            if let (Some(d), Some(s)) = (view.drive, view.generation_seconds) {
                view.seconds_left = Some((d.generations as f64 * s - d.running_seconds).max(0.0));
            }
        }
        view
    }

    fn build_state(&self, view: &mut RunView) {
        view.source = if self.journaled {
            "drive / ask-tell".into()
        } else if self.log.is_some() {
            "loop (Python, Ray)".into()
        } else if matches!(&self.state, Ok(s) if s.looped) {
            "loop".into()
        } else {
            "ask-tell".into()
        };
        view.task = if let Some(task) = self.config.as_ref().and_then(config_task) {
            task
        } else if self.journaled {
            "external (evaluator)".into()
        } else {
            String::new()
        };
        let mut points = self.points.clone();
        match &self.state {
            Ok(info) => {
                view.method = info.method.clone();
                view.generation = info.generation;
                view.best = info.best;
                view.population = Some(info.population);
                for &(g, m) in &info.evaluations {
                    if let Some(p) = points.get_mut(&g) {
                        p.eval = Some(m);
                    }
                }
                // A state without journal or log still has its last generation.
                if points.is_empty()
                    && let Some((g, mean, max, min)) = info.last_report
                {
                    points.insert(
                        g + 1,
                        Point {
                            iteration: g + 1,
                            mean,
                            max,
                            min: Some(min),
                            std: info.last_std.map(|s| s.1),
                            eval: None,
                            sample_std: None,
                        },
                    );
                }
                if let Some(p) = points.get_mut(&info.generation)
                    && p.std.is_none()
                {
                    p.std = info.last_std.map(|s| s.1);
                }
                // The generation in progress: its journaled candidates.
                let g = info.generation;
                let cands = self.pending.get(&g);
                if info.asked || cands.is_some() {
                    view.pending_generation = Some(g);
                    view.candidates = (0..info.population)
                        .map(|id| match cands.and_then(|c| c.get(&id)) {
                            Some(a) => Candidate {
                                id,
                                status: a.status.clone(),
                                ret: a.ret,
                                attempts: a.attempts,
                                reason: a.reason.clone(),
                                seconds: a.seconds,
                            },
                            None => Candidate {
                                id,
                                status: "pending".into(),
                                ret: None,
                                attempts: 0,
                                reason: None,
                                seconds: None,
                            },
                        })
                        .collect();
                }
            }
            Err(e) => {
                view.error = Some(format!("the state file cannot be read: {e}"));
                view.generation = points.keys().next_back().copied().unwrap_or(0);
            }
        }
        view.curve = points.into_values().collect();
        view.iteration = view.curve.last().map_or(0, |p| p.iteration);
        if !self.episode_times.is_empty() {
            let n = self.episode_times.len() as f64;
            view.episode_seconds = Some(self.episode_times.iter().sum::<f64>() / n);
        }
    }

    fn build_experiment(&self, view: &mut RunView) {
        let config = self.config.as_ref();
        let labels = config.map(method_labels).unwrap_or_default();
        view.task = config.and_then(config_task).unwrap_or_default();
        let iterations = config
            .and_then(|c| find_key(c, "iterations"))
            .and_then(toml::Value::as_integer);
        let runs = config
            .and_then(|c| find_key(c, "runs"))
            .and_then(toml::Value::as_integer);
        if let Some(title) = config
            .and_then(|c| c.get("title"))
            .and_then(toml::Value::as_str)
        {
            view.title = title.to_string();
        }
        if let Some(records) = &self.csv {
            view.source = "results (finished)".into();
            view.finished = true;
            view.records = records.clone();
        } else {
            view.source = "experiment (in progress)".into();
            view.records = self
                .jobs
                .iter()
                .filter_map(|(p, (_, rows))| {
                    let (m, r) = job_of(p)?;
                    let label = labels.get(m).cloned().unwrap_or_else(|| {
                        // Before config.toml is written: the job's own state names its method.
                        let name = job_method(&p.with_extension("json"));
                        format!("method {m} ({})", name.as_deref().unwrap_or("?"))
                    });
                    Some(RunRecord {
                        label,
                        run: r,
                        rows: rows.clone(),
                        final_params: Vec::new(),
                        evaluation: None,
                        diverged_at: None,
                    })
                })
                .collect();
            view.records.sort_by_key(|r| {
                let m = labels
                    .iter()
                    .position(|l| *l == r.label)
                    .unwrap_or(usize::MAX);
                (m, r.label.clone(), r.run)
            });
            if let (Some(i), Some(n)) = (iterations, runs) {
                let methods = labels.len().max(1) as u64;
                view.budget = Some(i.max(0) as u64 * n.max(0) as u64 * methods);
            }
        }
        if let Some(e) = &self.csv_error {
            view.error = Some(format!("curves.csv cannot be read: {e}"));
        }
        let mut methods: Vec<&str> = Vec::new();
        for r in &view.records {
            if !methods.contains(&r.label.as_str()) {
                methods.push(&r.label);
            }
        }
        view.method = methods.join(", ");
        view.runs_per_method = methods
            .iter()
            .map(|m| view.records.iter().filter(|r| r.label == *m).count())
            .max()
            .unwrap_or(0);
        view.iteration = view
            .records
            .iter()
            .map(|r| r.rows.len() as u64)
            .max()
            .unwrap_or(0);
        view.generation = view.records.iter().map(|r| r.rows.len() as u64).sum();
        view.best = view
            .records
            .iter()
            .flat_map(|r| r.rows.iter().map(|x| x.max_return))
            .filter(|v| v.is_finite())
            .reduce(f64::max);
    }
}

fn activity_changed(v: &RunView, now: &Activity) -> bool {
    v.activity != *now
}

/// The pid in a lock file, when that process lives (Linux: `/proc/<pid>`). The lock file
/// is read, never locked.
fn lock_holder(lock: &Path) -> Option<u32> {
    let text = std::fs::read_to_string(lock).ok()?;
    let pid: u32 = text.trim().parse().ok()?;
    Path::new(&format!("/proc/{pid}")).exists().then_some(pid)
}

/// The method of a job's state file, from its first 512 bytes (`"config":{"method":"X"`).
fn job_method(state: &Path) -> Option<String> {
    use std::io::Read;
    let mut head = Vec::new();
    std::fs::File::open(state)
        .ok()?
        .take(512)
        .read_to_end(&mut head)
        .ok()?;
    let head = String::from_utf8_lossy(&head);
    let rest = &head[head.find("\"method\":\"")? + 10..];
    let name = &rest[..rest.find('"')?];
    (name.len() <= 40 && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_'))
        .then(|| name.to_string())
}

/// `(method, run)` of a job log `method<m>-run<r>.jsonl`.
fn job_of(path: &Path) -> Option<(usize, usize)> {
    let stem = path.file_stem()?.to_str()?;
    let rest = stem.strip_prefix("method")?;
    let (m, r) = rest.split_once("-run")?;
    Some((m.parse().ok()?, r.parse().ok()?))
}

/// A row of a loop log line (`ephe::runner::JsonLines`): `{generation, report: {returns:
/// {mean, max, min}, std}, evaluation?: {mean_return}}`.
fn log_row(r: &Value) -> Option<Row> {
    let report = r.get("report")?;
    let generation = report
        .get("generation")
        .or_else(|| r.get("generation"))?
        .as_u64()?;
    let returns = report.get("returns")?;
    let f = |k: &str| returns.get(k).and_then(Value::as_f64);
    let std = report.get("std").and_then(Value::as_array).and_then(|s| {
        let v: Vec<f64> = s.iter().filter_map(Value::as_f64).collect();
        (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
    });
    Some(Row {
        iteration: generation + 1,
        mean_return: f("mean")?,
        max_return: f("max").unwrap_or(f64::NAN),
        min_return: f("min").unwrap_or(f64::NAN),
        eval_return: r
            .get("evaluation")
            .and_then(|e| e.get("mean_return"))
            .and_then(Value::as_f64),
        mean_std: std,
        diverged: false,
    })
}

fn point_of(row: &Row) -> Point {
    Point {
        iteration: row.iteration,
        mean: row.mean_return,
        max: row.max_return,
        min: Some(row.min_return),
        std: row.mean_std,
        eval: row.eval_return,
        sample_std: None,
    }
}

/// The runs of a `curves.csv` (after its `# config sha256` line).
fn read_curves(path: &Path) -> Result<Vec<RunRecord>, String> {
    let text = ephe::files::read_file_bounded(path, 256 << 20).map_err(|e| e.to_string())?;
    let mut reader = csv::ReaderBuilder::new()
        .comment(Some(b'#'))
        .from_reader(text.as_bytes());
    let mut runs: Vec<RunRecord> = Vec::new();
    #[derive(serde::Deserialize)]
    struct Line {
        method: String,
        run: usize,
        iteration: u64,
        mean_return: f64,
        max_return: f64,
        min_return: f64,
        eval_return: Option<f64>,
        mean_std: Option<f64>,
        diverged: Option<u8>,
    }
    for line in reader.deserialize::<Line>() {
        let l = line.map_err(|e| e.to_string())?;
        let row = Row {
            iteration: l.iteration,
            mean_return: l.mean_return,
            max_return: l.max_return,
            min_return: l.min_return,
            eval_return: l.eval_return,
            mean_std: l.mean_std,
            diverged: l.diverged == Some(1),
        };
        match runs.last_mut() {
            Some(r) if r.label == l.method && r.run == l.run => r.rows.push(row),
            _ => runs.push(RunRecord {
                label: l.method,
                run: l.run,
                rows: vec![row],
                final_params: Vec::new(),
                evaluation: None,
                diverged_at: None,
            }),
        }
    }
    Ok(runs)
}

/// The task of a `config.toml`: `task = "..."`, or `[task]`'s `task`.
fn config_task(config: &toml::Table) -> Option<String> {
    let v = config.get("task")?;
    v.as_str()
        .or_else(|| v.get("task")?.as_str())
        .map(str::to_owned)
}

/// The first value of `key` anywhere in `table` (breadth first).
fn find_key<'a>(table: &'a toml::Table, key: &str) -> Option<&'a toml::Value> {
    if let Some(v) = table.get(key) {
        return Some(v);
    }
    table.values().find_map(|v| match v {
        toml::Value::Table(t) => find_key(t, key),
        _ => None,
    })
}

/// The method labels of an experiment's `config.toml` (`[[methods]]` with `label` or
/// `method`), in order.
fn method_labels(config: &toml::Table) -> Vec<String> {
    let Some(toml::Value::Array(methods)) = find_key(config, "methods") else {
        return Vec::new();
    };
    methods
        .iter()
        .enumerate()
        .map(|(i, m)| {
            ["label", "name", "method"]
                .iter()
                .find_map(|k| m.get(k).and_then(toml::Value::as_str))
                .map_or_else(|| format!("method {i}"), str::to_owned)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_loop_log_line_is_a_row() {
        let line = serde_json::json!({"generation": 4, "episodes": 100, "best_return": 9.0,
            "report": {"generation": 4, "returns": {"mean": 1.5, "max": 3.0, "min": -1.0},
                       "std": [1.0, 3.0]},
            "evaluation": {"generation": 5, "mean_return": 2.5}});
        let row = log_row(&line).unwrap();
        assert_eq!(row.iteration, 5);
        assert_eq!(
            (row.mean_return, row.max_return, row.min_return),
            (1.5, 3.0, -1.0)
        );
        assert_eq!((row.mean_std, row.eval_return), (Some(2.0), Some(2.5)));
        assert!(log_row(&serde_json::json!({"generation": 1})).is_none());
        assert!(log_row(&serde_json::json!({"report": {"returns": {}}})).is_none());
    }

    #[test]
    fn job_names_labels_and_spread() {
        assert_eq!(job_of(Path::new("x/method2-run13.jsonl")), Some((2, 13)));
        assert_eq!(job_of(Path::new("x/method-run1.jsonl")), None);
        assert_eq!(job_of(Path::new("x/config-sha256")), None);
        let config: toml::Table =
            "[[methods]]\nlabel = \"EPHE\"\n[[methods]]\nmethod = \"pgpe\"\n[[methods]]\nx = 1"
                .parse()
                .unwrap();
        assert_eq!(method_labels(&config), ["EPHE", "pgpe", "method 2"]);
        let (a, b) = ([0.0, 10.0], [2.0, 10.0]);
        assert_eq!(sample_std(&[&a, &b]), Some((2f64.sqrt() + 0.0) / 2.0));
        assert_eq!(sample_std(&[&a]), None);
        assert_eq!(sample_std(&[&a, &[1.0]]), None);
    }

    #[test]
    fn curves_csv_is_read_back_into_runs_and_garbage_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("curves.csv");
        std::fs::write(
            &path,
            "# config sha256 abc\nmethod,run,iteration,mean_return,max_return,min_return,eval_return,mean_std,diverged\n\
             EPHE,0,1,1.0,2.0,0.5,,3.0,0\nEPHE,0,2,1.5,2.5,0.5,4.0,2.0,0\nEPHE,1,1,0.0,1.0,-1.0,,,1\n",
        )
        .unwrap();
        let runs = read_curves(&path).unwrap();
        assert_eq!(runs.len(), 2);
        assert_eq!(runs[0].rows.len(), 2);
        assert_eq!(runs[0].rows[1].eval_return, Some(4.0));
        assert!(runs[1].rows[0].diverged && runs[1].rows[0].mean_std.is_none());
        std::fs::write(&path, "method,run\nx,not a number\n").unwrap();
        assert!(read_curves(&path).is_err());
    }
}
