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
    /// (candidate id, attempt, when sent).
    busy: Option<(usize, u32, Instant)>,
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
enum Reply {
    Return(f64),
    Invalid(String),
}

fn parse_reply(line: &str, id: usize) -> Result<Reply> {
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

/// Runs `options.generations` generations on the state file, evaluating with the
/// evaluator; the state is saved after each generation.
pub fn drive(state_path: &Path, options: &DriveOptions) -> Result<()> {
    options.check()?;
    let mut state = crate::protocol::load(state_path)?;
    let mut journal = Journal::open(state_path)?;
    let (tx, rx) = channel::<Event>();
    let mut pool = Pool {
        workers: Vec::with_capacity(options.workers),
        grace: options.grace,
    };
    for i in 0..options.workers {
        pool.workers.push(spawn(&options.command, i, 0, &tx)?);
    }
    let mut restarts = 0u32;
    for _ in 0..options.generations {
        let returns = evaluate_generation(
            &mut state,
            options,
            &mut pool.workers,
            &tx,
            &rx,
            &mut journal,
            &mut restarts,
        )?;
        let report = state.tell(&returns)?;
        // Printed before the state is written, so a closed stdout stops the run before it
        // commits a generation that nobody saw.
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
        crate::protocol::save(&state, state_path)?;
        journal.append(&told_record(&report)).with_context(|| {
            format!(
                "generation {} was told and saved in {}, but its told record could not be journaled",
                report.generation,
                state_path.display()
            )
        })?;
        if options.target.is_some_and(|t| report.returns.max >= t) {
            eprintln!(
                "generation {}: best return {} reached the target",
                report.generation, report.returns.max
            );
            break;
        }
    }
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn evaluate_generation(
    state: &mut State,
    options: &DriveOptions,
    workers: &mut [Worker],
    tx: &Sender<Event>,
    rx: &Receiver<Event>,
    journal: &mut Journal,
    restarts: &mut u32,
) -> Result<Vec<f64>> {
    let asked = state.ask();
    let generation = asked.generation;
    let params: Vec<Vec<f64>> = asked.candidates.into_iter().map(|c| c.params).collect();
    let mut queue: VecDeque<(usize, u32)> = (0..params.len()).map(|i| (i, 0)).collect();
    let mut results: Vec<Option<f64>> = vec![None; params.len()];
    let mut restart = |workers: &mut [Worker], w: usize, why: String| -> Result<()> {
        *restarts += 1;
        if *restarts > options.max_restarts {
            bail!(
                "{why}; the evaluators were restarted {} times, the limit (--max-restarts)",
                options.max_restarts
            );
        }
        eprintln!("warning: {why}; restarting it");
        let epoch = workers[w].epoch + 1;
        // A crashed or hung evaluator: no request will reach it, so skip closing stdin.
        shut_down(std::slice::from_mut(&mut workers[w]), options.grace, false);
        workers[w] = spawn(&options.command, w, epoch, tx)?;
        Ok(())
    };
    while results.iter().any(Option::is_none) {
        // Hand out work to idle evaluators.
        for w in 0..workers.len() {
            if workers[w].busy.is_some() {
                continue;
            }
            let Some((id, attempt)) = queue.pop_front() else {
                break;
            };
            let request = json!({
                "id": id,
                "generation": generation,
                "attempt": attempt,
                "seed": state.episode_seed(generation, id, attempt),
                "params": params[id],
            });
            match workers[w].send(&request.to_string()) {
                Ok(()) => workers[w].busy = Some((id, attempt, Instant::now())),
                Err(e) => {
                    queue.push_front((id, attempt));
                    restart(
                        workers,
                        w,
                        format!("evaluator {w} does not take requests ({e})"),
                    )?;
                }
            }
        }
        let deadline = workers
            .iter()
            .filter_map(|w| w.busy.map(|b| b.2 + options.timeout))
            .min();
        let wait = deadline.map_or(options.timeout, |d| {
            d.saturating_duration_since(Instant::now())
        });
        match rx.recv_timeout(wait) {
            Ok((w, epoch, line)) => {
                if epoch != workers[w].epoch {
                    continue; // a line from a process already replaced
                }
                let Some((id, attempt, sent)) = workers[w].busy else {
                    match line {
                        Some(l) => bail!("evaluator {w} printed {l:?} without being asked"),
                        None => {
                            restart(workers, w, format!("evaluator {w} exited while idle"))?;
                            continue;
                        }
                    }
                };
                let seed = state.episode_seed(generation, id, attempt);
                let Some(line) = line else {
                    journal.append(
                        &json!({"generation": generation, "id": id, "attempt": attempt,
                        "seed": seed, "params": params[id], "crashed": true}),
                    )?;
                    queue.push_front((id, attempt));
                    workers[w].busy = None;
                    restart(
                        workers,
                        w,
                        format!("evaluator {w} exited while evaluating candidate {id}"),
                    )?;
                    continue;
                };
                let seconds = sent.elapsed().as_secs_f64();
                workers[w].busy = None;
                match parse_reply(&line, id)? {
                    Reply::Return(r) => {
                        journal.append(
                            &json!({"generation": generation, "id": id, "attempt": attempt,
                            "seed": seed, "params": params[id], "return": r, "seconds": seconds}),
                        )?;
                        results[id] = Some(r);
                    }
                    Reply::Invalid(reason) => {
                        journal.append(
                            &json!({"generation": generation, "id": id, "attempt": attempt,
                            "seed": seed, "params": params[id], "invalid": true, "reason": reason,
                            "seconds": seconds}),
                        )?;
                        if attempt >= options.max_invalid {
                            bail!(
                                "candidate {id} of generation {generation} was invalid {} times (last: {reason}); raise --max-invalid or fix the evaluator",
                                attempt + 1
                            );
                        }
                        queue.push_front((id, attempt + 1));
                    }
                }
            }
            Err(RecvTimeoutError::Timeout) => {
                let now = Instant::now();
                for w in 0..workers.len() {
                    if let Some((id, attempt, sent)) = workers[w].busy
                        && now >= sent + options.timeout
                    {
                        journal.append(&json!({"generation": generation, "id": id, "attempt": attempt,
                            "seed": state.episode_seed(generation, id, attempt), "params": params[id],
                            "timed_out": true, "seconds": sent.elapsed().as_secs_f64()}))?;
                        queue.push_front((id, attempt));
                        workers[w].busy = None;
                        restart(
                            workers,
                            w,
                            format!(
                                "evaluator {w} gave no reply to candidate {id} within {:?} (--timeout)",
                                options.timeout
                            ),
                        )?;
                    }
                }
            }
            Err(RecvTimeoutError::Disconnected) => bail!("every evaluator is gone"),
        }
    }
    // Every slot is filled: the loop ends only then.
    Ok(results.into_iter().map(|r| r.unwrap_or(f64::NAN)).collect())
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
