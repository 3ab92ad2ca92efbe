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
//! journaled; the state file is replaced only after a whole generation is told. Because
//! seeds depend only on (generation, id, attempt), results do not depend on the number of
//! workers.

use crate::protocol::{Journal, State};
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
    /// Re-evaluations of a candidate reported invalid before giving up.
    pub max_invalid: u32,
    /// Restarts of crashed or hung evaluators, in total, before giving up.
    pub max_restarts: u32,
}

/// A line from a worker's stdout (None at end of file), tagged with the worker and the
/// incarnation of its process, so that lines of a killed process are ignored.
type Event = (usize, u64, Option<String>);

struct Worker {
    child: Child,
    stdin: ChildStdin,
    epoch: u64,
    /// (candidate id, attempt, when sent).
    busy: Option<(usize, u32, Instant)>,
}

impl Drop for Worker {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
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
        stdin,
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
    if options.command.is_empty() {
        bail!("no evaluator command; give it after `--`, e.g. `-- python3 evaluator.py`");
    }
    if options.workers == 0 {
        bail!("--workers 0: give at least 1");
    }
    let mut state = State::load(state_path)?;
    let mut journal = Journal::open(state_path)?;
    let (tx, rx) = channel::<Event>();
    let mut workers: Vec<Worker> = (0..options.workers)
        .map(|i| spawn(&options.command, i, 0, &tx))
        .collect::<Result<_>>()?;
    let mut restarts = 0u32;
    for _ in 0..options.generations {
        let returns = evaluate_generation(
            &mut state,
            options,
            &mut workers,
            &tx,
            &rx,
            &mut journal,
            &mut restarts,
        )?;
        let report = state.tell(&returns)?;
        state.save(state_path)?;
        println!(
            "{}",
            json!({
                "generation": report.generation,
                "mean_return": report.returns.mean,
                "max_return": report.returns.max,
                "min_return": report.returns.min,
                "mean_std": report.std.as_ref().map(|_| report.mean_std()),
            })
        );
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
            let sent =
                writeln!(workers[w].stdin, "{request}").and_then(|()| workers[w].stdin.flush());
            match sent {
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
