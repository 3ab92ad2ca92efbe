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

use crate::protocol::{Journal, State, told_record};
use anyhow::{Context, Result, bail};
use ephe::Report;
use ephe::runner::{
    Control, EvalContext, Objective, Outcome, Progress, Runner, StopReason, StopRules,
};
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
    pub fn check(&self) -> Result<()> {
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

/// A line from a worker's stdout (None at end of file), tagged with the worker and the
/// incarnation of its process, so that lines of a killed process are ignored.
type Event = (usize, u64, Option<String>);

struct Worker {
    child: Child,
    /// None once closed (at shutdown).
    stdin: Option<ChildStdin>,
    epoch: u64,
    /// (request index, when sent).
    busy: Option<(usize, Instant)>,
}

impl Worker {
    /// Sends one request line.
    fn send(&mut self, line: &str) -> std::io::Result<()> {
        let stdin = self
            .stdin
            .as_mut()
            .ok_or_else(|| std::io::Error::other("stdin closed"))?;
        writeln!(stdin, "{line}").and_then(|()| stdin.flush())
    }
}

/// Asks a process to terminate (SIGTERM on Unix; elsewhere there is no such request, and
/// the kill that follows the grace period ends it).
fn terminate(child: &Child) {
    #[cfg(unix)]
    if let Ok(pid) = i32::try_from(child.id()) {
        let _ = nix::sys::signal::kill(
            nix::unistd::Pid::from_raw(pid),
            nix::sys::signal::Signal::SIGTERM,
        );
    }
    #[cfg(not(unix))]
    let _ = child;
}

/// Waits until every child has exited or `deadline` passes; true when all have exited.
fn wait_all(children: &mut [&mut Child], deadline: Instant) -> bool {
    loop {
        let mut running = 0;
        for c in children.iter_mut() {
            if matches!(c.try_wait(), Ok(None)) {
                running += 1;
            }
        }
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
/// ones still running, wait `grace`; SIGKILL the rest. Reaps every one.
fn shut_down(workers: &mut [Worker], grace: Duration, close_stdin: bool) {
    if close_stdin {
        workers.iter_mut().for_each(|w| drop(w.stdin.take()));
        let mut children: Vec<&mut Child> = workers.iter_mut().map(|w| &mut w.child).collect();
        if wait_all(&mut children, Instant::now() + grace) {
            return;
        }
    }
    for w in workers.iter_mut() {
        if matches!(w.child.try_wait(), Ok(None)) {
            terminate(&w.child);
        }
    }
    let mut children: Vec<&mut Child> = workers.iter_mut().map(|w| &mut w.child).collect();
    if !wait_all(&mut children, Instant::now() + grace) {
        for c in children.iter_mut() {
            let _ = c.kill();
        }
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
    let mut child = Command::new(&command[0])
        .args(&command[1..])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .with_context(|| format!("starting the evaluator {:?}", command.join(" ")))?;
    let stdin = child.stdin.take().context("the evaluator's stdin")?;
    let stdout = child.stdout.take().context("the evaluator's stdout")?;
    let tx = events.clone();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines() {
            match line {
                Ok(l) => {
                    if tx.send((index, epoch, Some(l))).is_err() {
                        return;
                    }
                }
                Err(_) => break,
            }
        }
        let _ = tx.send((index, epoch, None));
    });
    Ok(Worker {
        child,
        stdin: Some(stdin),
        epoch,
        busy: None,
    })
}

/// A parsed reply.
#[derive(Debug, Clone, PartialEq)]
pub enum Reply {
    /// `{"id": i, "return": r}` with a finite r.
    Return(f64),
    /// `{"id": i, "invalid": true, "reason": "..."}`.
    Invalid(String),
}

/// Parses an evaluator's reply line to candidate `id`; anything else is an error quoting
/// the line and the expected forms.
pub fn parse_reply(line: &str, id: usize) -> Result<Reply> {
    let what = || {
        format!(
            "the evaluator replied {line:?} to candidate {id}; expected {{\"id\": {id}, \"return\": <finite number>}} or {{\"id\": {id}, \"invalid\": true, \"reason\": \"...\"}}"
        )
    };
    let v: Value = serde_json::from_str(line).with_context(what)?;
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
        return Ok(Reply::Invalid(reason.to_string()));
    }
    match obj.get("return").and_then(Value::as_f64) {
        Some(r) if r.is_finite() => Ok(Reply::Return(r)),
        _ => bail!(what()),
    }
}

/// Runs `options.generations` generations on the state file with the library's loop
/// (`ephe::runner`), evaluating with the evaluator processes; the state is saved after
/// each generation, then its told record is journaled.
pub fn drive(state_path: &Path, options: &DriveOptions) -> Result<()> {
    options.check()?;
    let mut state = crate::protocol::load(state_path)?;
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
    };
    for i in 0..options.workers {
        let worker = spawn(&options.command, i, 0, &evaluators.tx)?;
        evaluators.pool.workers.push(worker);
    }
    let mut told = Journal::open(state_path)?;
    let rules = StopRules {
        max_generations: Some(options.generations),
        target_return: options.target,
        ..StopRules::default()
    };
    let episode_seed = state.episode_seed;
    let outcome = Runner::new(&mut state)
        .episode_seed(episode_seed)
        .max_invalid(options.max_invalid)
        .stop(rules)
        .observe(|report: &Report, state: &State, _: &Progress| {
            commit(state_path, report, state, &mut told)
                .map(|()| Control::Continue)
                .map_err(|e| ephe::Error::Observer(format!("{e:#}")))
        })
        .run(&mut evaluators)
        .map_err(|e| match e {
            // The evaluators' own errors keep their wording.
            ephe::Error::Objective(m) | ephe::Error::Observer(m) => anyhow::anyhow!(m),
            ephe::Error::TooManyInvalid { .. } => {
                anyhow::anyhow!("{e}").context("raise --max-invalid or fix the evaluator")
            }
            other => other.into(),
        })?;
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
fn commit(state_path: &Path, report: &Report, state: &State, told: &mut Journal) -> Result<()> {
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
    crate::protocol::save(state, state_path)?;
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
}

impl Objective for Evaluators<'_> {
    fn evaluate(
        &mut self,
        params: &[&[f64]],
        contexts: &[EvalContext],
    ) -> ephe::Result<Vec<Outcome>> {
        self.evaluate_all(params, contexts)
            .map_err(|e| ephe::Error::Objective(format!("{e:#}")))
    }
}

impl Evaluators<'_> {
    /// Replaces evaluator `w`, counting the restart against `--max-restarts`.
    fn restart(&mut self, w: usize, why: String) -> Result<()> {
        self.restarts += 1;
        if self.restarts > self.options.max_restarts {
            bail!(
                "{why}; the evaluators were restarted {} times, the limit (--max-restarts)",
                self.options.max_restarts
            );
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
                match self.pool.workers[w].send(&request.to_string()) {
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
            match self.rx.recv_timeout(wait) {
                Ok((w, epoch, line)) => {
                    if epoch != self.pool.workers[w].epoch {
                        continue; // a line from a process already replaced
                    }
                    let Some((k, sent)) = self.pool.workers[w].busy else {
                        match line {
                            Some(l) => bail!("evaluator {w} printed {l:?} without being asked"),
                            None => {
                                self.restart(w, format!("evaluator {w} exited while idle"))?;
                                continue;
                            }
                        }
                    };
                    let id = contexts[k].sample;
                    let Some(line) = line else {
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
                Err(RecvTimeoutError::Disconnected) => bail!("every evaluator is gone"),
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
