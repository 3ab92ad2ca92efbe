//! `ephe drive`: the optimizer runs the user's evaluator as child processes and talks to
//! each in JSON lines over its stdin and stdout.
//!
//! Request, one line per candidate: `{"id": 3, "generation": 0, "attempt": 0, "seed": 123,
//! "params": [...]}`. Reply, one line: `{"id": 3, "return": 41.5}` or
//! `{"id": 3, "invalid": true, "reason": "fell off the table"}`.
//! An invalid episode is evaluated again with the seed of the next attempt, up to
//! `max_invalid` times; it never enters the update. A crashed or hung (timeout) evaluator is
//! restarted and loses only its in-flight episode, which is retried with the same seed; a
//! reply that is not of this form stops the run with an error. Every evaluation is
//! journaled as it happens; the state file is replaced only after a whole generation is
//! told, and a `told` record follows it in the journal. Because seeds depend only on
//! (generation, id, attempt), results do not depend on the number of workers.
//!
//! Shutdown: when the run ends (or fails), every evaluator's stdin is closed, so that it
//! can see end of file and exit on its own (running its `finally` and `atexit` handlers);
//! one still running after the grace period gets SIGTERM, and after another grace period
//! SIGKILL. A hung evaluator that is being replaced gets SIGTERM, then SIGKILL.
//!
//! Each evaluator runs in a process group of its own, and the signals go to the whole
//! group, so the processes it started (a simulator, a `sh -c` pipeline) end with it, at
//! every shutdown and at every timeout restart. A process that leaves the group on purpose
//! (`setsid`, a daemon) escapes; that is documented in docs/protocol.md.
//!
//! Nothing blocks the loop: requests are written by a thread per evaluator, so an evaluator
//! that does not read its stdin is caught by `--timeout` however large the request, and
//! replies are read by a thread per evaluator, a line at most [`MAX_REPLY_BYTES`] long.

mod error;

use crate::lock::StateLock;
use crate::protocol::{Journal, State, told_record};
use anyhow::{Context, Result, bail};
use ephe::Report;
use ephe::runner::{
    Control, EvalContext, Objective, Outcome, Progress, Runner, StopReason, StopRules,
};
pub use error::{DriveError, exit_code};
use serde_json::{Value, json};
use std::collections::VecDeque;
use std::io::{BufRead, BufReader, Write};
use std::path::Path;
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc::{Receiver, RecvTimeoutError, Sender, channel};
use std::time::{Duration, Instant};

/// Settings of `ephe drive`.
#[derive(Debug, Clone)]
pub struct DriveOptions {
    /// The evaluator command and its arguments.
    pub command: Vec<String>,
    /// Evaluator processes run at once.
    pub workers: usize,
    /// Generations to run in this call.
    pub generations: u64,
    /// Stop after the first generation whose best return reaches this.
    pub target: Option<f64>,
    /// The other stop rules of the run (`max_episodes`, `patience`, `tol_fun`, `min_std`),
    /// counted over the whole run as its progress counts them; their generation and
    /// target fields are ignored (`generations` and `target` above set those).
    pub rules: StopRules,
    /// Longest wait for one reply.
    pub timeout: Duration,
    /// How long an evaluator has to exit after its stdin is closed, and after SIGTERM.
    pub grace: Duration,
    /// Re-evaluations of a candidate reported invalid before giving up.
    pub max_invalid: u32,
    /// Restarts of crashed or hung evaluators, in total, before giving up.
    pub max_restarts: u32,
}

/// The most evaluator processes `drive` runs at once.
pub const MAX_WORKERS: usize = 1024;

impl DriveOptions {
    /// Checks the options that need no state: an evaluator command, 1..=MAX_WORKERS
    /// workers.
    ///
    /// # Errors
    /// A stop rule out of its range (see [`StopRules::validate`]: a tolerance that is not
    /// finite and positive, a target that is not finite); an empty evaluator command; a
    /// number of workers outside 1..=[`MAX_WORKERS`].
    pub fn check(&self) -> Result<()> {
        self.rules.validate()?;
        if self.command.is_empty() {
            bail!("no evaluator command; give it after `--`, e.g. `-- python3 evaluator.py`");
        }
        if !(1..=MAX_WORKERS).contains(&self.workers) {
            bail!(
                "--workers {}: give 1..={MAX_WORKERS} evaluator processes",
                self.workers
            );
        }
        Ok(())
    }
}

/// The longest reply line read from an evaluator (as other inputs): a longer one is a
/// protocol error, so a reply without a newline cannot exhaust the memory.
pub const MAX_REPLY_BYTES: usize = 64 << 20;

/// The longest `reason` of an invalid episode kept in the journal and in messages.
pub const MAX_REASON_BYTES: usize = 4096;

/// What a worker's reader thread saw on its stdout.
#[derive(Debug)]
enum Received {
    /// A whole line, without its newline.
    Line(String),
    /// A line longer than [`MAX_REPLY_BYTES`]; the reader stops.
    TooLong,
    /// End of file (the process closed its stdout or exited).
    End,
}

/// A worker's stdout event, tagged with the worker and the incarnation of its process, so
/// that lines of a killed process are ignored.
type Event = (usize, u64, Received);

struct Worker {
    child: Child,
    /// The writer thread's queue of request lines; None once closed (at shutdown), which
    /// closes the evaluator's stdin when the thread has written what it holds.
    requests: Option<Sender<String>>,
    epoch: u64,
    /// (request index, when sent).
    busy: Option<(usize, Instant)>,
    /// True once the process group was seen empty: it is never signalled again (its id
    /// may then belong to another process).
    group_gone: bool,
}

impl Worker {
    /// Queues one request line for the writer thread (never blocks).
    fn send(&mut self, line: String) -> std::io::Result<()> {
        self.requests
            .as_ref()
            .ok_or_else(|| std::io::Error::other("stdin closed"))?
            .send(line)
            .map_err(|_| std::io::Error::other("its stdin is closed"))
    }

    /// True while the evaluator's process group has a member (the evaluator or a process
    /// it started); without process groups, while the evaluator runs.
    fn group_alive(&mut self) -> bool {
        let leader_running = matches!(self.child.try_wait(), Ok(None));
        #[cfg(unix)]
        {
            if !self.group_gone && !leader_running && !signal_group(&self.child, None) {
                self.group_gone = true;
            }
            leader_running || !self.group_gone
        }
        #[cfg(not(unix))]
        leader_running
    }
}

/// Sends `signal` (None: only checks) to the process group led by `child`; true when the
/// group still has a member. The group's id is the evaluator's pid, which stays reserved
/// while any member lives.
#[cfg(unix)]
fn signal_group(child: &Child, signal: Option<nix::sys::signal::Signal>) -> bool {
    match i32::try_from(child.id()) {
        Ok(pid) => nix::sys::signal::killpg(nix::unistd::Pid::from_raw(pid), signal).is_ok(),
        Err(_) => false,
    }
}

/// Asks an evaluator and its group to terminate (SIGTERM on Unix; elsewhere there is no
/// such request, and the kill that follows the grace period ends it).
fn terminate(worker: &mut Worker) {
    #[cfg(unix)]
    if !worker.group_gone {
        signal_group(&worker.child, Some(nix::sys::signal::Signal::SIGTERM));
    }
    #[cfg(not(unix))]
    let _ = worker;
}

/// Kills an evaluator and its group.
fn kill(worker: &mut Worker) {
    #[cfg(unix)]
    if worker.group_alive() {
        signal_group(&worker.child, Some(nix::sys::signal::Signal::SIGKILL));
    }
    let _ = worker.child.kill();
}

/// Waits until every worker's group is empty or `deadline` passes (reaping the
/// evaluators, whose exit frees their group); true when all are.
fn wait_all(workers: &mut [Worker], deadline: Instant) -> bool {
    loop {
        let running = workers
            .iter_mut()
            .map(|w| w.group_alive())
            .filter(|&a| a)
            .count();
        if running == 0 {
            return true;
        }
        if Instant::now() >= deadline {
            return false;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// Ends evaluators politely: close their stdin (end of file), wait `grace`; SIGTERM the
/// groups still running, wait `grace`; SIGKILL the rest. Reaps every evaluator.
fn shut_down(workers: &mut [Worker], grace: Duration, close_stdin: bool) {
    if close_stdin {
        workers.iter_mut().for_each(|w| drop(w.requests.take()));
        if wait_all(workers, Instant::now() + grace) {
            return;
        }
    }
    for w in workers.iter_mut() {
        if w.group_alive() {
            terminate(w);
        }
    }
    if !wait_all(workers, Instant::now() + grace) {
        workers.iter_mut().for_each(kill);
    }
    for w in workers.iter_mut() {
        let _ = w.child.wait();
    }
}

/// The evaluators of one `drive`, shut down politely however the run ends.
struct Pool {
    workers: Vec<Worker>,
    grace: Duration,
}

impl Drop for Pool {
    fn drop(&mut self) {
        shut_down(&mut self.workers, self.grace, true);
    }
}

fn spawn(command: &[String], index: usize, epoch: u64, events: &Sender<Event>) -> Result<Worker> {
    let mut cmd = Command::new(&command[0]);
    cmd.args(&command[1..])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit());
    // A group of its own, so that signals reach what the evaluator starts.
    #[cfg(unix)]
    std::os::unix::process::CommandExt::process_group(&mut cmd, 0);
    let mut child = cmd
        .spawn()
        .with_context(|| format!("starting the evaluator {:?}", command.join(" ")))?;
    let stdin = child.stdin.take().context("the evaluator's stdin")?;
    let stdout = child.stdout.take().context("the evaluator's stdout")?;
    let (requests, queued) = channel::<String>();
    std::thread::spawn(move || write_requests(stdin, &queued));
    let tx = events.clone();
    std::thread::spawn(move || read_replies(stdout, index, epoch, &tx));
    Ok(Worker {
        child,
        requests: Some(requests),
        epoch,
        busy: None,
        group_gone: false,
    })
}

/// The writer thread: writes each queued request line; ends (closing the evaluator's
/// stdin) when the queue closes or a write fails (the evaluator is gone).
fn write_requests(mut stdin: ChildStdin, queued: &Receiver<String>) {
    for line in queued {
        let written = stdin
            .write_all(line.as_bytes())
            .and_then(|()| stdin.write_all(b"\n"))
            .and_then(|()| stdin.flush());
        if written.is_err() {
            return;
        }
    }
}

/// The reader thread: sends each line of the evaluator's stdout, at most
/// [`MAX_REPLY_BYTES`] long (bytes that are not UTF-8 are replaced, and the reply then
/// fails to parse), then [`Received::End`].
fn read_replies(stdout: impl std::io::Read, index: usize, epoch: u64, tx: &Sender<Event>) {
    let mut reader = BufReader::with_capacity(1 << 16, stdout);
    loop {
        let mut line = Vec::new();
        let limit = MAX_REPLY_BYTES as u64 + 1;
        let event = match std::io::Read::take(&mut reader, limit).read_until(b'\n', &mut line) {
            Ok(0) | Err(_) => Received::End,
            Ok(_) if line.last() == Some(&b'\n') => {
                line.pop();
                if line.last() == Some(&b'\r') {
                    line.pop();
                }
                Received::Line(String::from_utf8_lossy(&line).into_owned())
            }
            Ok(n) if n as u64 == limit => Received::TooLong,
            // The last line, without a newline, at end of file.
            Ok(_) => Received::Line(String::from_utf8_lossy(&line).into_owned()),
        };
        let last = !matches!(event, Received::Line(_));
        if tx.send((index, epoch, event)).is_err() || last {
            return;
        }
    }
}

/// `reason` cut to [`MAX_REASON_BYTES`] (at a character boundary), saying how long it was.
pub fn truncate_reason(reason: &str) -> String {
    if reason.len() <= MAX_REASON_BYTES {
        return reason.to_string();
    }
    let mut end = MAX_REASON_BYTES;
    while !reason.is_char_boundary(end) {
        end -= 1;
    }
    format!("{}... (cut; {} bytes in all)", &reason[..end], reason.len())
}

/// A parsed reply.
#[derive(Debug, Clone, PartialEq)]
pub enum Reply {
    /// `{"id": i, "return": r}` with a finite r.
    Return(f64),
    /// `{"id": i, "invalid": true, "reason": "..."}`.
    Invalid(String),
}

/// `line` with the bare words `NaN`, `Infinity` and `-Infinity` outside JSON strings
/// replaced by `null` (inside a string, such as a reason, they stay as they are).
fn non_finite_as_null(line: &str) -> String {
    let mut out = String::with_capacity(line.len());
    let (mut in_string, mut escaped) = (false, false);
    let mut rest = line;
    while let Some(c) = rest.chars().next() {
        if in_string {
            match (escaped, c) {
                (true, _) => escaped = false,
                (false, '\\') => escaped = true,
                (false, '"') => in_string = false,
                _ => {}
            }
        } else if c == '"' {
            in_string = true;
        } else if let Some(word) = ["-Infinity", "Infinity", "NaN"]
            .into_iter()
            .find(|w| rest.starts_with(w))
        {
            out.push_str("null");
            rest = &rest[word.len()..];
            continue;
        }
        out.push(c);
        rest = &rest[c.len_utf8()..];
    }
    out
}

/// Parses an evaluator's reply line to candidate `id`; anything else is an error quoting
/// the line and the expected forms. A return that is not a finite number (`NaN`,
/// `Infinity` or `-Infinity` as Python's `json` writes them, or `null`) is an invalid
/// episode, as in every front end's loop.
///
/// # Errors
/// A line that is not JSON (even with those bare words read as `null`) or not an object,
/// a missing `id` or one other than `id`, or neither `"invalid": true` nor a `return` that is a number or
/// `null` (a string, a number beyond f64's range).
pub fn parse_reply(line: &str, id: usize) -> Result<Reply> {
    let what = || {
        format!(
            "the evaluator replied {:?} to candidate {id}; expected {{\"id\": {id}, \"return\": <finite number>}} or {{\"id\": {id}, \"invalid\": true, \"reason\": \"...\"}}",
            truncate_reason(line)
        )
    };
    let v: Value = match serde_json::from_str(line) {
        Ok(v) => v,
        Err(e) => {
            // Python's json writes NaN and the infinities as bare words.
            let patched = non_finite_as_null(line);
            match serde_json::from_str(&patched) {
                Ok(v) if patched != line => v,
                _ => return Err(e).with_context(what),
            }
        }
    };
    let Some(obj) = v.as_object() else {
        bail!(what())
    };
    if obj.get("id").and_then(Value::as_u64) != Some(id as u64) {
        bail!(what());
    }
    if obj.get("invalid").and_then(Value::as_bool) == Some(true) {
        let reason = obj
            .get("reason")
            .and_then(Value::as_str)
            .unwrap_or("no reason given");
        return Ok(Reply::Invalid(truncate_reason(reason)));
    }
    match obj.get("return") {
        Some(Value::Null) => Ok(Reply::Invalid(
            "the return is not a finite number (NaN, an infinity or null)".into(),
        )),
        Some(v) => match v.as_f64() {
            Some(r) if r.is_finite() => Ok(Reply::Return(r)),
            _ => bail!(what()),
        },
        None => bail!(what()),
    }
}

/// Runs `options.generations` generations on the state file with the library's loop
/// (`ephe::runner`), evaluating with the evaluator processes; the state is saved after
/// each generation, then its told record is journaled. `new_run` is a run that starts
/// here (the file does not exist yet): it is written with its first generation, and a
/// drive that fails before that removes the journal it started, so it leaves no file.
///
/// # Errors
/// Those of [`DriveOptions::check`]; a state file that [`load`](crate::protocol::load)
/// refuses (a run that is not new); signal handlers that cannot be installed; a journal
/// that cannot be opened or appended to; an evaluator command that cannot be started; an
/// evaluator that prints a reply [`parse_reply`] refuses, a line longer than
/// [`MAX_REPLY_BYTES`] or a line nobody asked for; crashed, exited or hung (`timeout`)
/// evaluators restarted more than `max_restarts` times in all; a candidate invalid on every
/// one of its attempts (`max_invalid`); returns the optimizer refuses and the other errors
/// of [`Runner::run`]; a SIGINT, SIGTERM or SIGHUP; a closed stdout or a state that cannot
/// be saved after a generation. The state file then keeps the last generation completed.
pub fn drive(
    state_path: &Path,
    lock: &StateLock,
    new_run: Option<State>,
    options: &DriveOptions,
) -> Result<()> {
    let journal = crate::protocol::journal_path(state_path);
    let new_files = new_run.is_some() && !journal.exists();
    let committed = std::cell::Cell::new(0u64);
    let result = drive_generations(state_path, lock, new_run, options, &committed);
    if result.is_err() && new_files && committed.get() == 0 {
        let _ = std::fs::remove_file(&journal);
    }
    result
}

fn drive_generations(
    state_path: &Path,
    lock: &StateLock,
    new_run: Option<State>,
    options: &DriveOptions,
    committed: &std::cell::Cell<u64>,
) -> Result<()> {
    options.check()?;
    let is_new = new_run.is_some();
    let mut state = match new_run {
        Some(state) => state,
        None => crate::protocol::load(state_path)?,
    };
    // Ctrl-C, SIGTERM and SIGHUP end the run through the same shutdown as an error: the
    // evaluators' groups (which the terminal's SIGINT no longer reaches) are shut down.
    let interrupted = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    #[cfg(unix)]
    for signal in [
        signal_hook::consts::SIGINT,
        signal_hook::consts::SIGTERM,
        signal_hook::consts::SIGHUP,
    ] {
        signal_hook::flag::register(signal, std::sync::Arc::clone(&interrupted))
            .context("installing the signal handlers")?;
    }
    let (tx, rx) = channel::<Event>();
    let mut evaluators = Evaluators {
        pool: Pool {
            workers: Vec::with_capacity(options.workers),
            grace: options.grace,
        },
        tx,
        rx,
        journal: Journal::open(state_path)?,
        restarts: 0,
        options,
        interrupted: std::sync::Arc::clone(&interrupted),
        failure: None,
    };
    for i in 0..options.workers {
        let worker = spawn(&options.command, i, 0, &evaluators.tx)?;
        evaluators.pool.workers.push(worker);
    }
    let mut told = Journal::open(state_path)?;
    // The loop resumes from the state's progress (its episodes, invalid episodes and best
    // return go on); `--generations` counts the generations of this call.
    let resumed = state.progress.clone().unwrap_or_default();
    let rules = StopRules {
        max_generations: Some(resumed.generations.saturating_add(options.generations)),
        target_return: options.target,
        ..options.rules.clone()
    };
    let episode_seed = state.episode_seed;
    // A commit's error, kept typed while the runner unwinds (see `Evaluators::failure`).
    let mut commit_failure: Option<anyhow::Error> = None;
    let result = Runner::new(&mut state)
        .episode_seed(episode_seed)
        .max_invalid(options.max_invalid)
        .stop(rules)
        .resume(resumed)
        .observe(|report: &Report, state: &State, progress: &Progress| {
            let state = state.with_progress(progress);
            commit(state_path, lock, report, &state, &mut told, committed)
                .map(|()| Control::Continue)
                .map_err(|e| {
                    let text = format!("{e:#}");
                    commit_failure = Some(e);
                    ephe::Error::Observer(text)
                })
        })
        .run(&mut evaluators);
    let outcome = result.map_err(|e| match e {
        // The evaluators' and the commit's own errors, as they were raised (typed, with
        // their context), not a string of them.
        ephe::Error::Objective(m) => evaluators
            .failure
            .take()
            .unwrap_or_else(|| anyhow::anyhow!(m)),
        ephe::Error::Observer(m) => commit_failure.take().unwrap_or_else(|| anyhow::anyhow!(m)),
        ephe::Error::TooManyInvalid { .. } => {
            anyhow::anyhow!("{e}").context("raise --max-invalid or fix the evaluator")
        }
        other => other.into(),
    })?;
    // A new run that ran no generation (--generations 0) is still created, as asked.
    if is_new && committed.get() == 0 {
        crate::protocol::save(&state, state_path, lock)?;
    }
    if outcome.stop == StopReason::TargetReached
        && let Some(r) = outcome.reports.last()
    {
        eprintln!(
            "generation {}: best return {} reached the target",
            r.generation, r.returns.max
        );
    }
    Ok(())
}

/// After a told generation: print its line (before the state is written, so a closed
/// stdout stops the run before it commits a generation that nobody saw), write the state,
/// journal the told record.
fn commit(
    state_path: &Path,
    lock: &StateLock,
    report: &Report,
    state: &State,
    told: &mut Journal,
    committed: &std::cell::Cell<u64>,
) -> Result<()> {
    crate::io::print_line(
        &json!({
            "generation": report.generation,
            "mean_return": report.returns.mean,
            "max_return": report.returns.max,
            "min_return": report.returns.min,
            "mean_std": report.std.as_ref().map(|_| report.mean_std()),
        })
        .to_string(),
    )?;
    crate::protocol::save(state, state_path, lock)?;
    committed.set(committed.get() + 1);
    told.append(&told_record(report)).with_context(|| {
        format!(
            "generation {} was told and saved in {}, but its told record could not be journaled",
            report.generation,
            state_path.display()
        )
    })
}

/// The evaluator processes as the loop's objective: each request goes to an idle
/// evaluator; a crashed or hung one is replaced and its request sent again with the same
/// seed; every evaluation is journaled when its reply arrives.
struct Evaluators<'a> {
    pool: Pool,
    tx: Sender<Event>,
    rx: Receiver<Event>,
    journal: Journal,
    restarts: u32,
    options: &'a DriveOptions,
    /// Set by SIGINT, SIGTERM or SIGHUP.
    interrupted: std::sync::Arc<std::sync::atomic::AtomicBool>,
    /// The error that ended the evaluation, kept typed while the runner unwinds.
    failure: Option<anyhow::Error>,
}

impl Objective for Evaluators<'_> {
    fn evaluate(
        &mut self,
        params: &[&[f64]],
        contexts: &[EvalContext],
    ) -> ephe::Result<Vec<Outcome>> {
        self.evaluate_all(params, contexts).map_err(|e| {
            // The runner carries the wording; the error itself, typed, waits here for
            // `drive` to return it as it is.
            let text = format!("{e:#}");
            self.failure = Some(e);
            ephe::Error::Objective(text)
        })
    }
}

impl Evaluators<'_> {
    /// Replaces evaluator `w`, counting the restart against `--max-restarts`.
    fn restart(&mut self, w: usize, why: String) -> Result<()> {
        self.restarts += 1;
        if self.restarts > self.options.max_restarts {
            return Err(DriveError::RestartLimit {
                why,
                limit: self.options.max_restarts,
            }
            .into());
        }
        eprintln!("warning: {why}; restarting it");
        let workers = &mut self.pool.workers;
        let epoch = workers[w].epoch + 1;
        // A crashed or hung evaluator: no request will reach it, so skip closing stdin.
        shut_down(
            std::slice::from_mut(&mut workers[w]),
            self.options.grace,
            false,
        );
        workers[w] = spawn(&self.options.command, w, epoch, &self.tx)?;
        Ok(())
    }

    /// One outcome per request; request k is `params[k]` under `contexts[k]`.
    fn evaluate_all(
        &mut self,
        params: &[&[f64]],
        contexts: &[EvalContext],
    ) -> Result<Vec<Outcome>> {
        let timeout = self.options.timeout;
        let mut queue: VecDeque<usize> = (0..params.len()).collect();
        let mut results: Vec<Option<Outcome>> = vec![None; params.len()];
        let record = |k: usize, extra: Value| {
            let c = &contexts[k];
            let mut r = json!({"generation": c.generation, "id": c.sample,
                "attempt": c.attempt, "seed": c.seed, "params": params[k]});
            if let (Some(r), Value::Object(extra)) = (r.as_object_mut(), extra) {
                r.extend(extra);
            }
            r
        };
        while results.iter().any(Option::is_none) {
            // Hand out work to idle evaluators.
            for w in 0..self.pool.workers.len() {
                if self.pool.workers[w].busy.is_some() {
                    continue;
                }
                let Some(k) = queue.pop_front() else {
                    break;
                };
                let c = &contexts[k];
                let request = json!({
                    "id": c.sample,
                    "generation": c.generation,
                    "attempt": c.attempt,
                    "seed": c.seed,
                    "params": params[k],
                });
                match self.pool.workers[w].send(request.to_string()) {
                    Ok(()) => self.pool.workers[w].busy = Some((k, Instant::now())),
                    Err(e) => {
                        queue.push_front(k);
                        self.restart(w, format!("evaluator {w} does not take requests ({e})"))?;
                    }
                }
            }
            let deadline = self
                .pool
                .workers
                .iter()
                .filter_map(|w| w.busy.map(|b| b.1 + timeout))
                .min();
            let wait = deadline.map_or(timeout, |d| d.saturating_duration_since(Instant::now()));
            // Woken at least every 100 ms to see a signal.
            if self.interrupted.load(std::sync::atomic::Ordering::Relaxed) {
                return Err(DriveError::Interrupted.into());
            }
            match self.rx.recv_timeout(wait.min(Duration::from_millis(100))) {
                Ok((w, epoch, line)) => {
                    if epoch != self.pool.workers[w].epoch {
                        continue; // a line from a process already replaced
                    }
                    if matches!(line, Received::TooLong) {
                        return Err(DriveError::ReplyTooLong { worker: w }.into());
                    }
                    let Some((k, sent)) = self.pool.workers[w].busy else {
                        match line {
                            Received::Line(l) => {
                                return Err(DriveError::Unasked {
                                    worker: w,
                                    line: truncate_reason(&l).to_string(),
                                }
                                .into());
                            }
                            _ => {
                                self.restart(w, format!("evaluator {w} exited while idle"))?;
                                continue;
                            }
                        }
                    };
                    let id = contexts[k].sample;
                    let Received::Line(line) = line else {
                        self.journal.append(&record(k, json!({"crashed": true})))?;
                        queue.push_front(k);
                        self.pool.workers[w].busy = None;
                        self.restart(
                            w,
                            format!("evaluator {w} exited while evaluating candidate {id}"),
                        )?;
                        continue;
                    };
                    let seconds = sent.elapsed().as_secs_f64();
                    self.pool.workers[w].busy = None;
                    match parse_reply(&line, id)? {
                        Reply::Return(r) => {
                            self.journal
                                .append(&record(k, json!({"return": r, "seconds": seconds})))?;
                            results[k] = Some(Outcome::Return(r));
                        }
                        Reply::Invalid(reason) => {
                            self.journal.append(&record(
                                k,
                                json!({"invalid": true, "reason": reason, "seconds": seconds}),
                            ))?;
                            results[k] = Some(Outcome::Invalid(reason));
                        }
                    }
                }
                Err(RecvTimeoutError::Timeout) => {
                    let now = Instant::now();
                    for w in 0..self.pool.workers.len() {
                        if let Some((k, sent)) = self.pool.workers[w].busy
                            && now >= sent + timeout
                        {
                            let seconds = sent.elapsed().as_secs_f64();
                            self.journal.append(&record(
                                k,
                                json!({"timed_out": true, "seconds": seconds}),
                            ))?;
                            queue.push_front(k);
                            self.pool.workers[w].busy = None;
                            self.restart(
                                w,
                                format!(
                                    "evaluator {w} gave no reply to candidate {} within {timeout:?} (--timeout)",
                                    contexts[k].sample
                                ),
                            )?;
                        }
                    }
                }
                Err(RecvTimeoutError::Disconnected) => return Err(DriveError::AllGone.into()),
            }
        }
        // Every slot is filled: the loop ends only then.
        Ok(results.into_iter().flatten().collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn replies_are_parsed_or_named() {
        assert!(
            matches!(parse_reply(r#"{"id": 2, "return": 4.5}"#, 2), Ok(Reply::Return(r)) if r == 4.5)
        );
        assert!(matches!(
            parse_reply(r#"{"id": 2, "invalid": true, "reason": "fell"}"#, 2),
            Ok(Reply::Invalid(r)) if r == "fell"
        ));
        for bad in [
            r#"{"id": 3, "return": 4.5}"#,
            r#"{"id": 2, "return": "x"}"#,
            r#"{"id": 2}"#,
            "[1]",
            "garbage",
            r#"{"id": 2, "return": 1e999}"#,
        ] {
            let e = format!("{:#}", parse_reply(bad, 2).err().unwrap());
            assert!(e.contains("candidate 2"), "{bad}: {e}");
        }
    }

    #[test]
    fn python_non_finite_words_are_invalid_episodes_and_strings_stay() {
        assert!(matches!(
            parse_reply(r#"{"id": 1, "return": NaN}"#, 1),
            Ok(Reply::Invalid(r)) if r.contains("not a finite number")
        ));
        assert!(matches!(
            parse_reply(r#"{"id": 1, "return": -Infinity}"#, 1),
            Ok(Reply::Invalid(_))
        ));
        let reply =
            r#"{"id": 1, "invalid": true, "reason": "NaN in \"obs\" Infinity", "return": NaN}"#;
        assert!(matches!(
            parse_reply(reply, 1),
            Ok(Reply::Invalid(r)) if r == "NaN in \"obs\" Infinity"
        ));
        assert!(parse_reply(r#"{"id": 1, "return": NaNx}"#, 1).is_err());
    }

    proptest! {
        #[test]
        fn the_reply_parser_never_panics(bytes in proptest::collection::vec(any::<u8>(), 0..120), id in 0usize..5) {
            let _ = parse_reply(&String::from_utf8_lossy(&bytes), id);
        }

        #[test]
        fn the_reply_parser_never_panics_on_json(id in -2i64..6, r in prop_oneof![Just(f64::NAN), any::<f64>()], invalid in any::<bool>()) {
            let text = serde_json::json!({"id": id, "return": r, "invalid": invalid}).to_string();
            if let Ok(Reply::Return(x)) = parse_reply(&text, 2) {
                prop_assert!(x.is_finite());
            }
        }
    }
}
