//! End to end: ask/tell over a state file, and `ephe drive` with the Python evaluator.

use crate::common::*;

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn json(o: &Output) -> Value {
    assert!(o.status.success(), "{}", stderr(o));
    serde_json::from_slice(&o.stdout).unwrap_or_else(|e| panic!("{e}: {:?}", o.stdout))
}

fn evaluator() -> String {
    let p: PathBuf =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/cartpole_evaluator.py");
    p.to_str().unwrap().to_owned()
}

fn vecf(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

#[test]
fn init_ask_tell_status_round_trip_with_the_hand_computed_update() {
    let tmp = tempfile::tempdir().unwrap();
    let state = tmp.path().join("run.json");
    let st = s(&state);
    let o = ephe(&[&["init", "--state", st], EPHE_N3, &["--seed", "5"]].concat());
    assert_eq!(json(&o)["generation"], 0);
    // Refuses to overwrite a run in progress.
    let o = ephe(&[
        "init",
        "--state",
        st,
        "--method",
        "ephe",
        "--initial-mean",
        "[0]",
        "--initial-std",
        "1",
    ]);
    assert!(
        !o.status.success() && stderr(&o).contains("--force"),
        "{}",
        stderr(&o)
    );

    let a1 = json(&ephe(&["ask", "--state", st]));
    let a2 = json(&ephe(&["ask", "--state", st]));
    assert_eq!(
        a1, a2,
        "asking twice without a tell gives the same candidates"
    );
    assert_eq!(a1["generation"], 0);
    let cands = a1["candidates"].as_array().unwrap();
    assert_eq!(cands.len(), 3);
    let theta: Vec<Vec<f64>> = cands.iter().map(|c| vecf(&c["params"])).collect();
    for (i, c) in cands.iter().enumerate() {
        assert_eq!(c["id"], i);
        assert!(c["seed"].is_u64());
    }

    // Returns by id, out of order: 1, 2, 3 for candidates 0, 1, 2.
    let returns = r#"{"generation": 0, "returns": [{"id": 2, "return": 3.0}, {"id": 0, "return": 1.0}, {"id": 1, "return": 2.0}]}"#;
    let report = json(&ephe_stdin(
        &["tell", "--state", st, "--returns", "-"],
        returns,
    ));
    assert_eq!(report["generation"], 0);
    // Eq. 9 by hand: the elite is candidates 2 and 1 with weights 3 and 2.
    let mut mean = [0.0; 2];
    let mut std = [0.0; 2];
    for d in 0..2 {
        mean[d] = (3.0 * theta[2][d] + 2.0 * theta[1][d]) / 5.0;
        std[d] = ((3.0 * (theta[2][d] - mean[d]).powi(2) + 2.0 * (theta[1][d] - mean[d]).powi(2))
            / 5.0)
            .sqrt();
    }
    let status = json(&ephe(&["status", "--state", st]));
    assert_eq!(status["generation"], 1);
    assert_eq!(status["pending"], false);
    for d in 0..2 {
        assert!((vecf(&status["mean"])[d] - mean[d]).abs() < 1e-12);
        assert!((vecf(&status["std"])[d] - std[d]).abs() < 1e-12);
    }
    assert_eq!(status["best"]["return"], 3.0);
    assert_eq!(vecf(&status["best"]["params"]), theta[2]);
    // The journal holds one line per told candidate, then the generation's told record.
    let journal = std::fs::read_to_string(tmp.path().join("run.json.journal.jsonl")).unwrap();
    let lines: Vec<Value> = journal
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 4);
    assert_eq!(lines[2]["return"], 3.0);
    assert_eq!(lines[3]["told"], true);
    assert_eq!(lines[3]["generation"], 0);
    // The next ask is a new generation.
    let a3 = json(&ephe(&["ask", "--state", st]));
    assert_eq!(a3["generation"], 1);
}

#[test]
fn bad_tells_leave_the_state_byte_identical() {
    let tmp = tempfile::tempdir().unwrap();
    let state = tmp.path().join("run.json");
    let st = s(&state);
    assert!(
        ephe(&[&["init", "--state", st], EPHE_N3].concat())
            .status
            .success()
    );
    // A tell before any ask.
    let o = ephe_stdin(&["tell", "--state", st, "--returns", "-"], "[1, 2, 3]");
    assert!(
        !o.status.success() && stderr(&o).contains("ephe ask"),
        "{}",
        stderr(&o)
    );
    assert!(ephe(&["ask", "--state", st]).status.success());
    // One good generation, so that generation 0 is in the past.
    assert!(
        ephe_stdin(&["tell", "--state", st, "--returns", "-"], "[1, 2, 3]")
            .status
            .success()
    );
    assert!(ephe(&["ask", "--state", st]).status.success());
    let before = std::fs::read(&state).unwrap();
    let journal_before = std::fs::read(tmp.path().join("run.json.journal.jsonl")).unwrap();
    let record_before = std::fs::read(tmp.path().join("run.json.asked.json")).unwrap();
    let cases = [
        ("[1, 2", "not valid JSON"),
        ("[1, 2]", "2 returns given for the 3 candidates"),
        (
            r#"{"generation": 1, "returns": [{"id": 0, "return": 1}, {"id": 9, "return": 1}, {"id": 1, "return": 1}]}"#,
            "unknown candidate id 9",
        ),
        (
            r#"{"generation": 1, "returns": [{"id": 0, "return": 1}, {"id": 0, "return": 1}, {"id": 1, "return": 1}]}"#,
            "id 0 is given twice",
        ),
        (r#"{"generation": 0, "returns": [1, 2, 3]}"#, "already told"),
        (r#"[1, "NaN", 3]"#, "not a finite number"),
        ("[1, 1e999, 3]", "not valid JSON"),
        ("[-1, -2, 3]", "weights = \"shifted\""),
        ("[0, 0, 0]", "weights = \"shifted\""),
    ];
    for (text, expected) in cases {
        let o = ephe_stdin(&["tell", "--state", st, "--returns", "-"], text);
        assert!(!o.status.success(), "{text} was accepted");
        assert!(stderr(&o).contains(expected), "{text}: {}", stderr(&o));
        assert_eq!(
            std::fs::read(&state).unwrap(),
            before,
            "{text} changed the state"
        );
    }
    assert_eq!(
        std::fs::read(tmp.path().join("run.json.journal.jsonl")).unwrap(),
        journal_before
    );
    assert_eq!(
        std::fs::read(tmp.path().join("run.json.asked.json")).unwrap(),
        record_before
    );
    // A state file that is not one.
    std::fs::write(tmp.path().join("junk.json"), "{\"format\": 3}").unwrap();
    let o = ephe(&["ask", "--state", s(&tmp.path().join("junk.json"))]);
    assert!(
        !o.status.success() && stderr(&o).contains("not a valid ephe state file"),
        "{}",
        stderr(&o)
    );
}

fn python_ok() -> bool {
    Command::new("python3")
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success())
}

/// Runs `ephe drive` for cart-pole EPHE from (1, 1, 10, 1), sigma 35.
fn drive(dir: &Path, name: &str, generations: &str, extra: &[&str], eval_args: &[&str]) -> Output {
    let state = dir.join(name);
    let ev = evaluator();
    let mut args = vec![
        "drive",
        "--state",
        s(&state),
        "--generations",
        generations,
        "--method",
        "ephe",
        "--initial-mean",
        "[1, 1, 10, 1]",
        "--initial-std",
        "35",
        "--seed",
        "3",
        "--episode-seed",
        "9",
    ];
    args.extend_from_slice(extra);
    args.extend_from_slice(&["--", "python3", ev.as_str()]);
    args.extend_from_slice(eval_args);
    ephe(&args)
}

fn mean_returns(o: &Output) -> Vec<f64> {
    assert!(o.status.success(), "{}", stderr(o));
    String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(|l| {
            serde_json::from_str::<Value>(l).unwrap()["mean_return"]
                .as_f64()
                .unwrap()
        })
        .collect()
}

#[test]
fn drive_learns_the_cartpole_through_the_python_evaluator() {
    if !python_ok() {
        panic!("python3 is needed for this test (CI installs it)");
    }
    let tmp = tempfile::tempdir().unwrap();
    let one = drive(tmp.path(), "w1.json", "30", &[], &[]);
    let curve = mean_returns(&one);
    assert_eq!(curve.len(), 30);
    let best = curve.iter().copied().fold(f64::MIN, f64::max);
    assert!(
        best > 900.0,
        "the best generation's mean return is {best}: {curve:?}"
    );
    // Two workers: the same numbers.
    let two = drive(tmp.path(), "w2.json", "30", &["--workers", "2"], &[]);
    assert_eq!(curve, mean_returns(&two));
    let state = |n: &str| -> Value {
        let v: Value = serde_json::from_slice(&std::fs::read(tmp.path().join(n)).unwrap()).unwrap();
        v["optimizer"].clone()
    };
    assert_eq!(state("w1.json"), state("w2.json"));
    // Every evaluation is in the journal, and each generation's told record after its
    // evaluations.
    let journal = std::fs::read_to_string(tmp.path().join("w1.json.journal.jsonl")).unwrap();
    let records: Vec<Value> = journal
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(records.len(), 30 * 21);
    for (g, chunk) in records.chunks(21).enumerate() {
        assert!(
            chunk[..20]
                .iter()
                .all(|r| r["generation"] == g && r["return"].is_f64())
        );
        assert_eq!(chunk[20]["told"], true);
        assert_eq!(chunk[20]["generation"], g);
    }
    // With a target, it stops at the first generation whose best return reaches it: the
    // same generations as before, fewer of them.
    let early = drive(tmp.path(), "t.json", "30", &["--target", "900"], &[]);
    let short = mean_returns(&early);
    assert!(short.len() < 30 && !short.is_empty(), "{short:?}");
    assert_eq!(short[..], curve[..short.len()]);
    assert!(stderr(&early).contains("reached the target"));
}

#[test]
fn the_python_cartpole_matches_the_in_process_task() {
    if !python_ok() {
        panic!("python3 is needed for this test (CI installs it)");
    }
    let tmp = tempfile::tempdir().unwrap();
    let o = drive(tmp.path(), "p.json", "1", &[], &["--protocol"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let journal = std::fs::read_to_string(tmp.path().join("p.json.journal.jsonl")).unwrap();
    let mut checked = 0;
    for line in journal.lines().take(6) {
        let rec: Value = serde_json::from_str(line).unwrap();
        let params = tmp.path().join("params.json");
        std::fs::write(&params, rec["params"].to_string()).unwrap();
        let ev = json(&ephe(&[
            "evaluate",
            "--task",
            "cartpole",
            "--params",
            s(&params),
        ]));
        let ours = ev["mean"].as_f64().unwrap();
        let python = rec["return"].as_f64().unwrap();
        assert!(
            (ours - python).abs() <= 1e-9 * ours.abs().max(1.0),
            "{ours} vs {python}"
        );
        checked += 1;
    }
    assert_eq!(checked, 6);
}

#[test]
fn drive_survives_crashes_and_invalid_episodes_and_reports_garbage_and_hangs() {
    if !python_ok() {
        panic!("python3 is needed for this test (CI installs it)");
    }
    let tmp = tempfile::tempdir().unwrap();
    let clean = mean_returns(&drive(tmp.path(), "clean.json", "2", &[], &[]));
    // A crash every 7 replies: restarted, the in-flight episode retried with the same seed.
    let crashing = drive(
        tmp.path(),
        "crash.json",
        "2",
        &["--max-restarts", "20"],
        &["--crash-after", "7"],
    );
    assert_eq!(mean_returns(&crashing), clean);
    assert!(
        stderr(&crashing).contains("exited while evaluating"),
        "{}",
        stderr(&crashing)
    );
    // Invalid episodes are retried with new seeds and never enter the update.
    let invalid = drive(tmp.path(), "inv.json", "2", &[], &["--invalid-every", "4"]);
    assert_eq!(mean_returns(&invalid).len(), 2);
    let journal = std::fs::read_to_string(tmp.path().join("inv.json.journal.jsonl")).unwrap();
    let invalids = journal
        .lines()
        .filter(|l| l.contains("\"invalid\":true"))
        .count();
    assert_eq!(invalids, 2 * 5, "ids 0, 4, 8, 12, 16 of each generation");
    // Garbage stops the run with a clear error; the state stays at its last generation.
    let g = drive(
        tmp.path(),
        "garbage.json",
        "2",
        &[],
        &["--garbage-after", "25"],
    );
    assert!(!g.status.success());
    assert!(stderr(&g).contains("this is not json"), "{}", stderr(&g));
    let st: Value =
        serde_json::from_slice(&std::fs::read(tmp.path().join("garbage.json")).unwrap()).unwrap();
    assert_eq!(
        st["optimizer"]["generation"], 1,
        "generation 0 was told, generation 1 was not"
    );
    // A hang hits the timeout.
    let h = drive(
        tmp.path(),
        "hang.json",
        "1",
        &["--timeout", "0.5", "--max-restarts", "0"],
        &["--hang-after", "3"],
    );
    assert!(!h.status.success());
    assert!(stderr(&h).contains("--timeout"), "{}", stderr(&h));
}

#[test]
fn set_reaches_any_key_of_the_method_config() {
    let tmp = tempfile::tempdir().unwrap();
    let state = tmp.path().join("run.json");
    let o = ephe(&[
        "init",
        "--state",
        s(&state),
        "--method",
        "ephe",
        "--initial-mean",
        "[0, 0]",
        "--initial-std",
        "3",
        "--set",
        "weights=rank",
        "--set",
        "std_floor=1e-6",
        "--set",
        "bounds={\"lower\": -1, \"upper\": 0.5}",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: Value = serde_json::from_slice(&std::fs::read(&state).unwrap()).unwrap();
    assert_eq!(v["config"]["weights"], "rank");
    assert_eq!(v["config"]["std_floor"], 1e-6);
    // The bounds hold: with sigma 3 some draws fall outside and are clipped.
    let asked = json(&ephe(&["ask", "--state", s(&state)]));
    for c in asked["candidates"].as_array().unwrap() {
        assert!(
            vecf(&c["params"])
                .iter()
                .all(|&x| (-1.0..=0.5).contains(&x))
        );
    }
}

/// The state file is the loop's checkpoint: it records the progress (generations and
/// episodes of the loop, invalid episodes, the best return), and a drive of 6 generations
/// interrupted after 2 and 4 ends with the same state file, byte for byte, as one of 6.
#[test]
fn drive_records_its_progress_and_resumes_to_the_same_bytes() {
    if !python_ok() {
        panic!("python3 is needed for this test (CI installs it)");
    }
    let tmp = tempfile::tempdir().unwrap();
    let invalid = ["--invalid-every", "3"];
    let whole = drive(tmp.path(), "whole.json", "6", &[], &invalid);
    assert!(whole.status.success(), "{}", stderr(&whole));
    drive(tmp.path(), "parts.json", "2", &[], &invalid);
    let state = tmp.path().join("parts.json");
    let ev = evaluator();
    for _ in 0..2 {
        let o = ephe(&[
            "drive",
            "--state",
            s(&state),
            "--generations",
            "2",
            "--",
            "python3",
            &ev,
            "--invalid-every",
            "3",
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    let read = |n: &str| std::fs::read(tmp.path().join(n)).unwrap();
    assert_eq!(read("whole.json"), read("parts.json"));
    let v: Value = serde_json::from_slice(&read("whole.json")).unwrap();
    let p = &v["progress"];
    assert_eq!(p["generations"], 6, "{p}");
    let invalid = p["invalid_episodes"].as_u64().unwrap();
    assert!(invalid > 0, "{p}");
    assert_eq!(p["episodes"].as_u64().unwrap(), 6 * 20 + invalid, "{p}");
    assert_eq!(p["best_return"], v["best"]["return"], "{p}");
}

/// Every stop rule of `drive`, cut mid-way and resumed by a second call: the run stops at
/// the generation of the uninterrupted run, with the same state file and journal, byte
/// for byte (the rules with a history, patience and tol_fun, are cut inside it; a run
/// resumed at the generation where its rule fired stops there at once).
#[test]
fn drive_resumed_by_every_stop_rule_ends_as_the_uninterrupted_run() {
    if !python_ok() {
        panic!("python3 is needed for this test (CI installs it)");
    }
    // The rule, where the uninterrupted run stops (measured once), the cut.
    let cases: [(&[&str], usize, &str); 5] = [
        (&["--max-episodes", "150"], 7, "3"),
        (&["--patience", "5"], 27, "24"),
        (&["--tol-fun", "300"], 12, "9"),
        (&["--min-std", "0.5"], 23, "10"),
        (&["--target", "900"], 4, "4"),
    ];
    let tmp = tempfile::tempdir().unwrap();
    for (k, (rule, stops_at, cut)) in cases.iter().enumerate() {
        let whole = drive(tmp.path(), &format!("whole{k}.json"), "40", rule, &[]);
        assert_eq!(mean_returns(&whole).len(), *stops_at, "{rule:?}");
        let first = drive(tmp.path(), &format!("cut{k}.json"), cut, rule, &[]);
        assert!(first.status.success(), "{}", stderr(&first));
        let state = tmp.path().join(format!("cut{k}.json"));
        let ev = evaluator();
        let mut args = vec!["drive", "--state", s(&state), "--generations", "40"];
        args.extend_from_slice(rule);
        args.extend_from_slice(&["--", "python3", ev.as_str()]);
        let rest = ephe(&args);
        assert!(rest.status.success(), "{}", stderr(&rest));
        let read = |n: String| std::fs::read(tmp.path().join(n)).unwrap();
        assert!(
            read(format!("whole{k}.json")) == read(format!("cut{k}.json")),
            "{rule:?}: the state files differ"
        );
        // The journal too, but for each episode's wall time.
        let journal = |n: String| -> Vec<Value> {
            String::from_utf8(read(n))
                .unwrap()
                .lines()
                .map(|l| {
                    let mut v: Value = serde_json::from_str(l).unwrap();
                    if let Some(o) = v.as_object_mut() {
                        o.remove("seconds");
                    }
                    v
                })
                .collect()
        };
        let (a, b) = (
            journal(format!("whole{k}.json.journal.jsonl")),
            journal(format!("cut{k}.json.journal.jsonl")),
        );
        assert!(a.len() > 20 * stops_at, "{rule:?}");
        assert!(a == b, "{rule:?}: the journals differ");
    }
}

/// A `.cbor` state runs the generations a `.json` one runs, bit for bit (the same
/// candidates, reports and status), in a smaller file that begins with CBOR's tag; either
/// encoding is read whatever the file's name, and written as the name says.
#[test]
fn a_cbor_state_runs_what_a_json_state_runs() {
    let tmp = tempfile::tempdir().unwrap();
    let method = [
        "--method",
        "cmaes",
        "--initial-mean",
        "[0.5, 0.5, 0.5, 0.5, 0.5, 0.5]",
        "--initial-std",
        "0.3",
        "--seed",
        "3",
    ];
    let paths = [tmp.path().join("run.json"), tmp.path().join("run.cbor")];
    for p in &paths {
        json(&ephe(&[&["init", "--state", s(p)], &method[..]].concat()));
    }
    for g in 0..4 {
        let asked: Vec<Value> = paths
            .iter()
            .map(|p| json(&ephe(&["ask", "--state", s(p)])))
            .collect();
        assert_eq!(asked[0], asked[1], "generation {g}");
        let n = asked[0]["candidates"].as_array().unwrap().len();
        let returns: Vec<f64> = (0..n).map(|i| ((i * 5 + g) % n) as f64).collect();
        let returns = serde_json::to_string(&returns).unwrap();
        let told: Vec<Value> = paths
            .iter()
            .map(|p| {
                json(&ephe_stdin(
                    &["tell", "--state", s(p), "--returns", "-"],
                    &returns,
                ))
            })
            .collect();
        assert_eq!(told[0], told[1], "generation {g}");
    }
    let status: Vec<Value> = paths
        .iter()
        .map(|p| json(&ephe(&["status", "--state", s(p)])))
        .collect();
    assert_eq!(status[0], status[1]);
    let (text, cbor) = (
        std::fs::read(&paths[0]).unwrap(),
        std::fs::read(&paths[1]).unwrap(),
    );
    assert_eq!(&cbor[..3], &[0xd9, 0xd9, 0xf7]);
    assert_eq!(text[0], b'{');
    assert!(cbor.len() < text.len(), "{} {}", cbor.len(), text.len());
    // JSON under a .cbor name is read, and written back as CBOR; CBOR under a .json name
    // is read, and written back as JSON.
    let swapped = [tmp.path().join("json.cbor"), tmp.path().join("cbor.json")];
    std::fs::write(&swapped[0], &text).unwrap();
    std::fs::write(&swapped[1], &cbor).unwrap();
    for p in &swapped {
        let asked = json(&ephe(&["ask", "--state", s(p)]));
        let n = asked["candidates"].as_array().unwrap().len();
        let returns = serde_json::to_string(&vec![1.0; n]).unwrap();
        json(&ephe_stdin(
            &["tell", "--state", s(p), "--returns", "-"],
            &returns,
        ));
    }
    assert_eq!(
        &std::fs::read(&swapped[0]).unwrap()[..3],
        &[0xd9, 0xd9, 0xf7]
    );
    assert_eq!(std::fs::read(&swapped[1]).unwrap()[0], b'{');
}

/// `ask` leaves the state file byte for byte as it was and records its candidates beside
/// it; `tell` draws them again, checks them against the record, tells, and removes it. A
/// tell without an ask, a second tell, a record of another state, or one that is not a
/// record is refused, with every file as it was.
#[test]
fn ask_writes_only_its_record_and_tell_checks_it() {
    let tmp = tempfile::tempdir().unwrap();
    let state = tmp.path().join("run.json");
    let record = tmp.path().join("run.json.asked.json");
    let st = s(&state);
    json(&ephe(
        &[&["init", "--state", st], EPHE_N3, &["--seed", "5"]].concat(),
    ));
    let fresh = std::fs::read(&state).unwrap();
    let a1 = json(&ephe(&["ask", "--state", st]));
    assert_eq!(std::fs::read(&state).unwrap(), fresh, "ask wrote the state");
    let recorded = std::fs::read_to_string(&record).unwrap();
    assert!(recorded.contains("\"generation\":0"), "{recorded}");
    assert_eq!(json(&ephe(&["status", "--state", st]))["pending"], true);
    assert_eq!(json(&ephe(&["ask", "--state", st])), a1);
    assert_eq!(std::fs::read_to_string(&record).unwrap(), recorded);
    let tell = |returns: &str| ephe_stdin(&["tell", "--state", st, "--returns", "-"], returns);
    let refused = |returns: &str, expected: &str| {
        let files = snapshot(tmp.path());
        let o = tell(returns);
        assert!(!o.status.success(), "{returns} was accepted");
        assert!(stderr(&o).contains(expected), "{}", stderr(&o));
        assert!(
            changed(&files, &snapshot(tmp.path())).is_empty(),
            "{expected}"
        );
    };
    json(&tell("[1, 2, 3]"));
    assert!(!record.exists(), "the told ask's record stays");
    assert_ne!(std::fs::read(&state).unwrap(), fresh);
    refused("[1, 2, 3]", "generation 1 has not been asked for");
    // A record of another run (another seed) at the same generation.
    let other = tmp.path().join("other.json");
    let o = ephe(&[&["init", "--state", s(&other)], EPHE_N3, &["--seed", "6"]].concat());
    assert!(o.status.success(), "{}", stderr(&o));
    json(&ephe(&["ask", "--state", s(&other)]));
    json(&ephe(&["ask", "--state", st]));
    let mine = std::fs::read(&record).unwrap();
    let theirs = std::fs::read_to_string(tmp.path().join("other.json.asked.json")).unwrap();
    std::fs::write(
        &record,
        theirs.replace("\"generation\":0", "\"generation\":1"),
    )
    .unwrap();
    refused("[1, 2, 3]", "was of another state file");
    std::fs::write(&record, "{\"format\": \"something else\"}").unwrap();
    refused("[1, 2, 3]", "is not a record of an ask");
    // `ask` rewrites a record that is not its own, and the tell goes through.
    json(&ephe(&["ask", "--state", st]));
    assert_eq!(std::fs::read(&record).unwrap(), mine);
    json(&tell("[3, 2, 1]"));
    // `init --force` keeps an ask in progress with the run it sets aside.
    json(&ephe(&["ask", "--state", st]));
    let o = ephe(&[&["init", "--state", st, "--force"], EPHE_N3].concat());
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(!record.exists());
    let kept = tmp.path().join("run.json.replaced-1");
    assert!(tmp.path().join("run.json.replaced-1.asked.json").exists());
    let o = ephe_stdin(
        &["tell", "--state", s(&kept), "--returns", "-"],
        "[1, 2, 3]",
    );
    assert!(o.status.success(), "{}", stderr(&o));
}

/// The generation of the decomposition a CMA-ES state file holds (JSON or CBOR).
fn decomposed_at(state: &Path) -> Option<u64> {
    match ephe::state::State::from_bytes(&std::fs::read(state).unwrap())
        .unwrap()
        .optimizer
    {
        ephe::AnyOptimizer::Cmaes(c) => c.decomposed_at(),
        other => panic!("not CMA-ES: {other:?}"),
    }
}

/// `ephe init` of a CMA-ES state of 6 parameters decomposing every third generation.
fn init_cmaes_every_third(state: &Path) {
    json(&ephe(&[
        "init",
        "--state",
        s(state),
        "--method",
        "cmaes",
        "--initial-mean",
        "[0.5, 0.5, 0.5, 0.5, 0.5, 0.5]",
        "--initial-std",
        "0.3",
        "--seed",
        "4",
        "--set",
        "decomposition_wait=3",
    ]));
}

/// A CMA-ES `ask` on a generation whose lazy schedule decomposes C (0, 3, 6 with a wait of
/// 3) saves the state with that decomposition, so that the `tell` finds it done, and leaves
/// the state byte for byte as it was on the others, in JSON and in CBOR; the candidates,
/// the reports and the final state are those of the library's run in one process, bit for
/// bit.
#[test]
fn a_cmaes_ask_that_decomposes_saves_the_decomposition() {
    use ephe::Optimizer;
    let tmp = tempfile::tempdir().unwrap();
    for name in ["run.json", "run.cbor"] {
        let state = tmp.path().join(name);
        let st = s(&state);
        init_cmaes_every_third(&state);
        let read = || std::fs::read(&state).unwrap();
        let mut twin = ephe::state::State::from_bytes(&read()).unwrap();
        for g in 0..8u64 {
            let before = read();
            let asked = json(&ephe(&["ask", "--state", st]));
            if g % 3 == 0 {
                assert_ne!(
                    read(),
                    before,
                    "{name} {g}: the decomposition was not saved"
                );
                assert_eq!(decomposed_at(&state), Some(g), "{name}");
            } else {
                assert_eq!(read(), before, "{name} {g}: ask wrote the state");
                assert_eq!(decomposed_at(&state), Some(g / 3 * 3), "{name}");
            }
            let expected = serde_json::to_value(twin.ask()).unwrap();
            assert_eq!(asked, expected, "{name} {g}");
            let n = twin.population();
            let returns: Vec<f64> = (0..n).map(|i| ((i * 5 + g as usize) % n) as f64).collect();
            let text = serde_json::to_string(&returns).unwrap();
            let told = json(&ephe_stdin(
                &["tell", "--state", st, "--returns", "-"],
                &text,
            ));
            let report = serde_json::to_value(twin.tell(&returns).unwrap()).unwrap();
            assert_eq!(told, report, "{name} {g}");
        }
        let encoding = ephe::state::Encoding::for_path(&state);
        assert_eq!(read(), twin.encode(encoding).unwrap(), "{name}");
    }
}

/// An ask that decomposes and then cannot print (a full stdout) fails, with the state
/// saved with its decomposition and the candidates recorded: the ask again prints them,
/// and they are told.
#[test]
fn a_decomposing_ask_that_cannot_print_leaves_a_run_that_goes_on() {
    let tmp = tempfile::tempdir().unwrap();
    let state = tmp.path().join("run.json");
    let st = s(&state);
    init_cmaes_every_third(&state);
    let mut twin = ephe::state::State::from_bytes(&std::fs::read(&state).unwrap()).unwrap();
    let full = std::process::Stdio::from(std::fs::File::create("/dev/full").unwrap());
    let o = bin()
        .args(["ask", "--state", st])
        .stdout(full)
        .stderr(std::process::Stdio::piped())
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("stdout"), "{}", stderr(&o));
    assert_eq!(decomposed_at(&state), Some(0));
    assert!(tmp.path().join("run.json.asked.json").exists());
    let asked = json(&ephe(&["ask", "--state", st]));
    assert_eq!(asked, serde_json::to_value(twin.ask()).unwrap());
    let n = asked["candidates"].as_array().unwrap().len();
    let returns: Vec<f64> = (0..n).map(|i| i as f64).collect();
    let text = serde_json::to_string(&returns).unwrap();
    let told = json(&ephe_stdin(
        &["tell", "--state", st, "--returns", "-"],
        &text,
    ));
    let report = serde_json::to_value(twin.tell(&returns).unwrap()).unwrap();
    assert_eq!(told, report);
}
