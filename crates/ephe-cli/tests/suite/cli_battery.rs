//! A battery of bad inputs, as a new user or a broken script would give them: every one is
//! a clean failure (exit code 1, or clap's 2 for a malformed command line; never a panic or
//! a signal), with a message, and leaves every file of the run byte-identical.

use crate::common::*;

use serde_json::{Value, json};
use std::path::PathBuf;
use std::process::{Command, Output, Stdio};

fn run(args: &[String], stdin: Option<&str>) -> Output {
    use std::io::Write;
    let mut child = Command::new(env!("CARGO_BIN_EXE_ephe"))
        .args(args)
        .stdin(if stdin.is_some() {
            Stdio::piped()
        } else {
            Stdio::null()
        })
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    if let Some(text) = stdin {
        let _ = child.stdin.take().unwrap().write_all(text.as_bytes());
    }
    child.wait_with_output().unwrap()
}

struct Battery {
    dir: PathBuf,
    count: usize,
}

impl Battery {
    fn s(&self, name: &str) -> String {
        self.dir.join(name).to_str().unwrap().to_owned()
    }

    /// Runs one bad input and checks the contract.
    fn fails(&mut self, args: &[String], stdin: Option<&str>) {
        let before = snapshot(&self.dir);
        let o = run(args, stdin);
        let err = String::from_utf8_lossy(&o.stderr).into_owned();
        let code = o.status.code();
        assert!(
            matches!(code, Some(1) | Some(2)),
            "{args:?} (stdin {stdin:?}): exit {code:?}: {err}"
        );
        assert!(!err.trim().is_empty(), "{args:?}: no message");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
        let diff = changed(&before, &snapshot(&self.dir));
        assert!(diff.is_empty(), "{args:?} changed {diff:?}: {err}");
        self.count += 1;
    }
}

fn strs(v: &[&str]) -> Vec<String> {
    v.iter().map(|s| s.to_string()).collect()
}

#[test]
fn at_least_250_bad_inputs_fail_cleanly_and_change_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let mut b = Battery {
        dir: tmp.path().to_path_buf(),
        count: 0,
    };
    let state = b.s("run.json");
    // A valid run with one told generation and a pending one, for the edits below.
    let init = |extra: &[&str], path: &str| {
        let mut a = strs(&["init", "--state", path]);
        a.extend(strs(extra));
        let o = run(&a, None);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    init(EPHE_N3, &state);
    assert!(
        run(&strs(&["ask", "--state", &state]), None)
            .status
            .success()
    );
    assert!(
        run(
            &strs(&["tell", "--state", &state, "--returns", "-"]),
            Some("[1, 2, 3]")
        )
        .status
        .success()
    );
    assert!(
        run(&strs(&["ask", "--state", &state]), None)
            .status
            .success()
    );
    // `ask` records its candidates beside the state; `drive` and Python's `save` keep them
    // pending in the state itself, which the edits below reach into.
    let mut held =
        ephe::state::State::from_json(&std::fs::read_to_string(&state).unwrap()).unwrap();
    held.ask();
    std::fs::write(&state, held.to_json().unwrap()).unwrap();

    // 1. init: bad flags and values (the state file exists, so also --force variants).
    let fresh = b.s("fresh.json");
    let bad_inits: Vec<Vec<&str>> = vec![
        vec![
            "--method",
            "nope",
            "--initial-mean",
            "[0]",
            "--initial-std",
            "1",
        ],
        vec!["--method", "ephe", "--initial-std", "1"],
        vec![
            "--method",
            "ephe",
            "--initial-mean",
            "[]",
            "--initial-std",
            "1",
        ],
        vec![
            "--method",
            "ephe",
            "--initial-mean",
            "[1, \"a\"]",
            "--initial-std",
            "1",
        ],
        vec![
            "--method",
            "ephe",
            "--initial-mean",
            "[1, null]",
            "--initial-std",
            "1",
        ],
        vec![
            "--method",
            "ephe",
            "--initial-mean",
            "[1e999]",
            "--initial-std",
            "1",
        ],
        vec![
            "--method",
            "ephe",
            "--initial-mean",
            "0",
            "--initial-std",
            "1",
        ],
        vec![
            "--method",
            "ephe",
            "--initial-mean",
            "[0",
            "--initial-std",
            "1",
        ],
        vec![
            "--method",
            "ephe",
            "--initial-mean",
            "[0]",
            "--initial-std",
            "0",
        ],
        vec![
            "--method",
            "ephe",
            "--initial-mean",
            "[0]",
            "--initial-std",
            "-1",
        ],
        vec![
            "--method",
            "ephe",
            "--initial-mean",
            "[0]",
            "--initial-std",
            "[1, 2]",
        ],
        vec![
            "--method",
            "ephe",
            "--initial-mean",
            "[0]",
            "--initial-std",
            "1",
            "--elite",
            "0",
        ],
        vec![
            "--method",
            "ephe",
            "--initial-mean",
            "[0]",
            "--initial-std",
            "1",
            "--elite",
            "21",
        ],
        vec![
            "--method",
            "ephe",
            "--initial-mean",
            "[0]",
            "--initial-std",
            "1",
            "--population",
            "0",
        ],
        vec![
            "--method",
            "ephe",
            "--initial-mean",
            "[0]",
            "--initial-std",
            "1",
            "--population",
            "-3",
        ],
        vec![
            "--method",
            "ephe",
            "--initial-mean",
            "[0]",
            "--initial-std",
            "1",
            "--population",
            "abc",
        ],
        vec![
            "--method",
            "ephe",
            "--initial-mean",
            "[0]",
            "--initial-std",
            "1",
            "--population",
            "99999999999999999999",
        ],
        vec![
            "--method",
            "ephe",
            "--initial-mean",
            "[0]",
            "--initial-std",
            "1",
            "--population",
            "2000000",
            "--elite",
            "1",
        ],
        vec![
            "--method",
            "ephe",
            "--initial-mean",
            "[0]",
            "--initial-std",
            "1",
            "--weights",
            "cubic",
        ],
        vec![
            "--method",
            "ephe",
            "--initial-mean",
            "[0]",
            "--initial-std",
            "1",
            "--learning-rate",
            "1",
        ],
        vec![
            "--method",
            "pgpe",
            "--initial-mean",
            "[0]",
            "--initial-std",
            "1",
        ],
        vec![
            "--method",
            "pgpe",
            "--initial-mean",
            "[0]",
            "--initial-std",
            "1",
            "--learning-rate-mean",
            "0",
            "--learning-rate-std",
            "1",
        ],
        vec![
            "--method",
            "pgpe",
            "--initial-mean",
            "[0]",
            "--initial-std",
            "1",
            "--learning-rate-mean",
            "1",
            "--learning-rate-std",
            "1",
            "--symmetric",
            "--population",
            "3",
        ],
        vec![
            "--method",
            "pgpe",
            "--initial-mean",
            "[0]",
            "--initial-std",
            "1",
            "--learning-rate-mean",
            "1",
            "--learning-rate-std",
            "1",
            "--elite",
            "2",
        ],
        vec![
            "--method",
            "fd",
            "--initial-mean",
            "[0]",
            "--perturbation",
            "1",
        ],
        vec![
            "--method",
            "fd",
            "--initial-mean",
            "[0]",
            "--perturbation",
            "0",
            "--learning-rate",
            "1",
        ],
        vec![
            "--method",
            "fd",
            "--initial-mean",
            "[0]",
            "--perturbation",
            "1",
            "--learning-rate",
            "1",
            "--initial-std",
            "1",
        ],
        vec![
            "--method",
            "cmaes",
            "--initial-mean",
            "[0, 0]",
            "--initial-std",
            "1",
            "--population",
            "1",
        ],
        vec!["--method", "cmaes", "--initial-mean", "[0, 0]"],
        vec![
            "--method",
            "ephe_full",
            "--initial-mean",
            "[0]",
            "--initial-std",
            "nan",
        ],
        vec![
            "--method",
            "ephe_full",
            "--initial-mean",
            "[0]",
            "--initial-std",
            "1",
            "--elite",
            "30",
        ],
        vec!["--config", "/nonexistent.toml"],
        vec!["--config", "/dev/null", "--method", "ephe"],
        vec!["--bogus-flag"],
        vec![],
    ];
    for extra in &bad_inits {
        for target in [&fresh, &state] {
            let mut a = strs(&["init", "--state", target]);
            a.extend(strs(extra));
            b.fails(&a, None);
        }
    }
    // An existing state is never replaced without --force.
    b.fails(
        &strs(&[
            "init",
            "--state",
            &state,
            "--method",
            "ephe",
            "--initial-mean",
            "[0]",
            "--initial-std",
            "1",
        ]),
        None,
    );
    // Config files that are not configs.
    for (name, text) in [
        ("c1.toml", "method = \"ephe\"\n"),
        (
            "c2.toml",
            "method = \"ephe\"\ninitial_mean = [0]\ninitial_std = 1\nbogus = 3\n",
        ),
        ("c3.toml", "this is not toml"),
        (
            "c4.toml",
            "method = \"ephe\"\ninitial_mean = [0]\ninitial_std = 1\nstd_floor = 0\n",
        ),
        (
            "c5.toml",
            "method = \"ephe\"\ninitial_mean = [0]\ninitial_std = 1\nbounds = { lower = 1, upper = 0 }\n",
        ),
        (
            "c6.toml",
            "method = \"cmaes\"\ninitial_mean = [5]\ninitial_std = 1\nbounds = { lower = -1, upper = 1 }\n",
        ),
        (
            "c7.toml",
            "method = \"pgpe\"\ninitial_mean = [0]\ninitial_std = 1\nlearning_rate_mean = 1\nlearning_rate_std = 1\nstd_floor = -1\n",
        ),
    ] {
        let p = b.dir.join("configs").join(name);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(&p, text).unwrap();
        b.fails(
            &strs(&["init", "--state", &fresh, "--config", p.to_str().unwrap()]),
            None,
        );
    }

    // 2. tell: returns that are not N finite numbers for the pending generation.
    let bad_returns = [
        "",
        " ",
        "[",
        "]",
        "[1, 2",
        "[1, 2]",
        "[1, 2, 3, 4]",
        "[]",
        "[[1, 2, 3]]",
        "[1, \"2\", 3]",
        "[1, null, 3]",
        "[1, true, 3]",
        "[1, 2, 1e999]",
        "[1, 2, -1e999]",
        "[1, 2, NaN]",
        "[1, 2, Infinity]",
        "{}",
        "{\"returns\": [1, 2, 3]}",
        "{\"generation\": 1}",
        "{\"generation\": 0, \"returns\": [1, 2, 3]}",
        "{\"generation\": 2, \"returns\": [1, 2, 3]}",
        "{\"generation\": -1, \"returns\": [1, 2, 3]}",
        "{\"generation\": \"1\", \"returns\": [1, 2, 3]}",
        "{\"generation\": 1, \"returns\": 3}",
        "{\"generation\": 1, \"returns\": [1, 2]}",
        "{\"generation\": 1, \"returns\": [1, 2, 3], \"extra\": 1}",
        "{\"generation\": 1, \"returns\": [{\"id\": 0, \"return\": 1}, {\"id\": 0, \"return\": 2}, {\"id\": 1, \"return\": 3}]}",
        "{\"generation\": 1, \"returns\": [{\"id\": 0, \"return\": 1}, {\"id\": 1, \"return\": 2}, {\"id\": 9, \"return\": 3}]}",
        "{\"generation\": 1, \"returns\": [{\"id\": 0, \"return\": 1}, {\"id\": 1, \"return\": 2}, {\"id\": 2}]}",
        "{\"generation\": 1, \"returns\": [{\"id\": 0, \"return\": 1}, {\"id\": 1, \"return\": 2}, {\"return\": 3}]}",
        "{\"generation\": 1, \"returns\": [{\"id\": -1, \"return\": 1}, {\"id\": 1, \"return\": 2}, {\"id\": 2, \"return\": 3}]}",
        "{\"generation\": 1, \"returns\": [{\"id\": 0, \"return\": \"x\"}, {\"id\": 1, \"return\": 2}, {\"id\": 2, \"return\": 3}]}",
        "{\"generation\": 1, \"returns\": [1, {\"id\": 1, \"return\": 2}, 3]}",
        "[0, 0, 0]",
        "[-1, -2, -3]",
        "[1, -2, 0]",
        "\u{0}\u{1}\u{2}",
        "null",
        "42",
        "\"[1, 2, 3]\"",
    ];
    for text in bad_returns {
        b.fails(
            &strs(&["tell", "--state", &state, "--returns", "-"]),
            Some(text),
        );
        let f = b.dir.join("returns").join(format!("r{}.json", b.count));
        std::fs::create_dir_all(f.parent().unwrap()).unwrap();
        std::fs::write(&f, text).unwrap();
        b.fails(
            &strs(&["tell", "--state", &state, "--returns", f.to_str().unwrap()]),
            None,
        );
    }
    b.fails(
        &strs(&["tell", "--state", &state, "--returns", "/nonexistent"]),
        None,
    );
    b.fails(
        &strs(&["tell", "--state", &state, "--returns", "/dev/zero"]),
        None,
    );
    b.fails(&strs(&["tell", "--state", &state]), None);

    // 3. State files that are not (or no longer) valid: every command refuses them.
    let good: Value = serde_json::from_slice(&std::fs::read(&state).unwrap()).unwrap();
    let edits: Vec<(&str, Value)> = vec![
        ("/format", json!("ephe-state/0")),
        ("/format", json!(3)),
        ("/optimizer/method", json!("pgpe")),
        ("/optimizer/mean", json!([0.0])),
        ("/optimizer/mean", json!([0.0, "x"])),
        ("/optimizer/mean", json!([1.7e308, 0.0, 0.0])),
        ("/optimizer/std", json!([1.0, -1.0])),
        ("/optimizer/std", json!([1.0, 0.0])),
        ("/optimizer/std", json!([1e307, 1.0])),
        ("/optimizer/generation", json!(-1)),
        ("/optimizer/generation", json!(u64::MAX)),
        ("/optimizer/generation", json!(0)),
        ("/optimizer/pending/dim", json!(3)),
        ("/optimizer/pending/dim", json!(0)),
        ("/optimizer/pending/data", json!([1.0])),
        ("/optimizer/config/elite", json!(9)),
        ("/optimizer/config/population", json!(0)),
        ("/optimizer/config/std_floor", json!(0.0)),
        ("/config/method", json!("cmaes")),
        ("/best/params", json!([1.0])),
        ("/best/generation", json!(5)),
        ("/best/id", json!(7)),
        ("/last_report", json!(null)),
        ("/last_report/generation", json!(4)),
        ("/episode_seed", json!(-4)),
        ("/episode_seed", json!("x")),
    ];
    let bad_state = b.s("bad.json");
    let mut bad_states: Vec<String> = edits
        .iter()
        .map(|(pointer, value)| {
            let mut v = good.clone();
            *v.pointer_mut(pointer)
                .unwrap_or_else(|| panic!("{pointer}")) = value.clone();
            v.to_string()
        })
        .collect();
    bad_states.extend(
        [
            "",
            "{",
            "[]",
            "null",
            "{\"format\": \"ephe-state/1\"}",
            "\u{0}\u{0}",
        ]
        .map(String::from),
    );
    let text = good.to_string();
    bad_states.push(text[..text.len() / 2].to_string());
    for body in &bad_states {
        std::fs::write(&bad_state, body).unwrap();
        for cmd in ["ask", "status"] {
            b.fails(&strs(&[cmd, "--state", &bad_state]), None);
        }
        b.fails(
            &strs(&["tell", "--state", &bad_state, "--returns", "-"]),
            Some("[1, 2, 3]"),
        );
    }
    std::fs::remove_file(&bad_state).unwrap();
    for cmd in ["ask", "status"] {
        b.fails(&strs(&[cmd, "--state", &b.s("missing.json")]), None);
        b.fails(&strs(&[cmd, "--state", b.dir.to_str().unwrap()]), None);
        b.fails(&strs(&[cmd, "--state", "/nonexistent/dir/run.json"]), None);
        b.fails(&strs(&[cmd]), None);
    }

    // 4. evaluate and simulate: tasks and parameter files.
    let params = |name: &str, text: &str| {
        let p = b.dir.join("params").join(name);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(&p, text).unwrap();
        p.to_str().unwrap().to_owned()
    };
    let files = [
        params("p1.json", "[1, 2, 3]"),
        params("p2.json", "[1, 2, 3, \"x\"]"),
        params("p3.json", "{\"params\": [1, 2, 3, 4]}"),
        params("p4.json", ""),
        params("p5.json", "[1, 2, 3, 4, 5]"),
        params("p6.json", "[1e308, 1e308, 1e308, 1e308]"),
        "/nonexistent.json".to_owned(),
        "/dev/zero".to_owned(),
    ];
    for f in &files {
        b.fails(
            &strs(&["evaluate", "--task", "cartpole", "--params", f]),
            None,
        );
        b.fails(&strs(&["evaluate", "--task", "robot", "--params", f]), None);
    }
    b.fails(
        &strs(&["evaluate", "--task", "moon", "--params", &files[0]]),
        None,
    );
    b.fails(&strs(&["evaluate", "--params", &files[0]]), None);
    let out = b.s("sim");
    for f in &files {
        b.fails(
            &strs(&[
                "simulate", "--task", "cartpole", "--params", f, "--out", &out,
            ]),
            None,
        );
    }
    b.fails(
        &strs(&[
            "simulate", "--task", "cartpole", "--params", &files[0], "--seed", "-1", "--out", &out,
        ]),
        None,
    );

    // 5. drive: flags out of range, no evaluator, method flags on an existing state.
    let evaluator = ["--", "python3", "-c", "pass"];
    let bad_drives: Vec<Vec<&str>> = vec![
        vec!["--workers", "0"],
        vec!["--workers", "100000"],
        vec!["--timeout=0"],
        vec!["--timeout=-5"],
        vec!["--timeout=1e19"],
        vec!["--timeout=nan"],
        vec!["--grace=-1"],
        vec!["--grace=1e30"],
        vec!["--target=nan"],
        vec!["--generations", "-1"],
        vec!["--max-invalid", "-1"],
        vec![
            "--method",
            "ephe",
            "--initial-mean",
            "[0, 0]",
            "--initial-std",
            "1",
        ],
    ];
    for extra in &bad_drives {
        let mut a = strs(&["drive", "--state", &state]);
        a.extend(strs(extra));
        a.extend(strs(&evaluator));
        b.fails(&a, None);
    }
    b.fails(&strs(&["drive", "--state", &state]), None);
    b.fails(
        &strs(&[
            "drive",
            "--state",
            &b.s("new.json"),
            "--",
            "python3",
            "-c",
            "pass",
        ]),
        None,
    );

    // 6. Experiment files and run/reproduce flags.
    let base = "name = \"x\"\ntitle = \"x\"\nruns = 2\niterations = 2\nseed = 1\n[task]\ntask = \"cartpole\"\n";
    let method = "[[methods]]\nlabel = \"E\"\nmethod = \"ephe\"\ninitial_mean = [1.0, 1.0, 10.0, 1.0]\ninitial_std = 35.0\n";
    let bodies = [
        String::new(),
        "garbage".into(),
        base.into(),
        method.to_string(),
        format!("{base}{method}bogus = 1\n"),
        format!("{}{method}", base.replace("runs = 2", "runs = 0")),
        format!("{}{method}", base.replace("runs = 2", "runs = 1000000000")),
        format!("{}{method}", base.replace("runs = 2", "runs = -1")),
        format!(
            "{}{method}",
            base.replace("iterations = 2", "iterations = 0")
        ),
        format!(
            "{}{method}",
            base.replace("iterations = 2", "iterations = 100000000000")
        ),
        format!("{}{method}", base.replace("cartpole", "moon")),
        format!(
            "{}{method}",
            base.replace("name = \"x\"", "name = \"../x\"")
        ),
        format!("{}{method}", base.replace("seed = 1\n", "")),
        format!("{base}{method}{method}"),
        format!("{base}{}", method.replace("ephe\"", "nope\"")),
        format!("{base}{}", method.replace("[1.0, 1.0, 10.0, 1.0]", "[1.0]")),
        format!("{base}{}", method.replace("35.0", "-35.0")),
        format!("{base}{method}population = 0\n"),
        format!("{base}{method}population = 1000000000000\n"),
        format!("{base}{method}elite = 50\n"),
        format!("{base}{method}learning_rate = 1\n"),
        // Claims that could never fail, and a restarted method's own seed.
        format!(
            "{base}{method}[[claims]]\nkind = \"eval_at_least\"\ntext = \"t\"\nmethod = \"E\"\nothers = [\"E\"]\niterations = []\n"
        ),
        format!(
            "{base}{method}[[claims]]\nkind = \"eval_at_least\"\ntext = \"t\"\nmethod = \"E\"\nothers = []\niterations = [1]\n"
        ),
        format!(
            "{base}{method}[[claims]]\nkind = \"eval_at_least\"\ntext = \"t\"\nmethod = \"E\"\nothers = [\"E\"]\niterations = [1]\ntolerance = nan\n"
        ),
        format!(
            "{base}{method}[[claims]]\nkind = \"successes_at_least\"\ntext = \"t\"\nmethod = \"E\"\nruns = 0\n"
        ),
        format!(
            "{base}[[methods]]\nlabel = \"R\"\nmethod = \"restarts\"\nbase = {{ method = \"ephe\", seed = 3, initial_mean = [1.0, 1.0, 10.0, 1.0], initial_std = 35.0 }}\n"
        ),
        format!(
            "{base}[[methods]]\nlabel = \"R\"\nmethod = \"restarts\"\npopulation_factor = 0\nbase = {{ method = \"ephe\", initial_mean = [1.0, 1.0, 10.0, 1.0], initial_std = 35.0 }}\n"
        ),
    ];
    let results = b.s("results");
    for (k, body) in bodies.iter().enumerate() {
        let p = b.dir.join("exp").join(format!("e{k}.toml"));
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(&p, body).unwrap();
        b.fails(
            &strs(&["run", p.to_str().unwrap(), "--out", &results]),
            None,
        );
    }
    let good_exp = b.dir.join("exp").join("good.toml");
    std::fs::write(&good_exp, format!("{base}{method}")).unwrap();
    let g = good_exp.to_str().unwrap();
    for extra in [
        vec!["--threads", "0"],
        vec!["--threads", "5000"],
        vec!["--runs", "0"],
        vec!["--runs", "18446744073709551615"],
        vec!["--iterations", "0"],
        vec!["--resume"],
        vec!["--stop-after", "x"],
    ] {
        let mut a = strs(&["run", g, "--out", &results]);
        a.extend(strs(&extra));
        b.fails(&a, None);
    }
    b.fails(&strs(&["run", "/nonexistent.toml"]), None);
    b.fails(
        &strs(&[
            "reproduce",
            "--experiments",
            "/nonexistent",
            "--out",
            &results,
        ]),
        None,
    );
    b.fails(
        &strs(&[
            "reproduce",
            "--experiments",
            b.dir.join("exp").to_str().unwrap(),
            "--out",
            &results,
        ]),
        None,
    );
    b.fails(
        &strs(&["reproduce", "--threads", "0", "--out", &results]),
        None,
    );
    b.fails(&strs(&["frobnicate"]), None);

    assert!(b.count >= 250, "only {} bad inputs", b.count);
    eprintln!("{} bad inputs failed cleanly", b.count);
}

/// Runs `ephe` through `sh -c` (for a closed stdout or a pipe), returning its output.
fn shell(script: &str) -> Output {
    Command::new("sh")
        .arg("-c")
        .arg(script)
        .env("EPHE", env!("CARGO_BIN_EXE_ephe"))
        .output()
        .unwrap()
}

/// Issue 17's clean failures: what was accepted and could not be read back, or changed a
/// file, or read without a bound, now fails cleanly and changes nothing.
#[test]
fn round_two_bad_inputs_fail_cleanly_and_change_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let mut b = Battery {
        dir: tmp.path().to_path_buf(),
        count: 0,
    };
    let state = b.s("run.json");
    let fresh = b.s("fresh.json");
    let ok = |args: &[&str]| {
        let o = run(&strs(args), None);
        assert!(
            o.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    };
    let mut init = strs(&["init", "--state", &state]);
    init.extend(strs(EPHE_N3));
    assert!(run(&init, None).status.success());
    ok(&["ask", "--state", &state]);

    // 1. A std or perturbation with which sampling overflows: init writes nothing.
    for extra in [
        vec![
            "--method",
            "ephe",
            "--initial-mean",
            "[0, 0]",
            "--initial-std",
            "1e308",
        ],
        vec![
            "--method",
            "ephe",
            "--initial-mean",
            "[0, 0]",
            "--initial-std",
            "2e307",
        ],
        vec![
            "--method",
            "ephe_full",
            "--initial-mean",
            "[0, 0]",
            "--initial-std",
            "1e308",
        ],
        vec![
            "--method",
            "pgpe",
            "--initial-mean",
            "[0, 0]",
            "--initial-std",
            "1e308",
            "--learning-rate-mean",
            "0.1",
            "--learning-rate-std",
            "0.1",
        ],
        vec![
            "--method",
            "fd",
            "--initial-mean",
            "[0, 0]",
            "--perturbation",
            "1e308",
            "--learning-rate",
            "0.1",
        ],
        vec![
            "--method",
            "cmaes",
            "--initial-mean",
            "[0, 0]",
            "--initial-std",
            "1e308",
        ],
    ] {
        let mut a = strs(&["init", "--state", &fresh]);
        a.extend(strs(&extra));
        b.fails(&a, None);
        let mut d = strs(&["drive", "--state", &fresh, "--generations", "1"]);
        d.extend(strs(&extra));
        d.extend(strs(&["--", "true"]));
        b.fails(&d, None);
    }

    // 7. Strictness: edited states and returns that say two things, or unknown fields.
    let text = std::fs::read_to_string(&state).unwrap();
    let v: Value = serde_json::from_str(&text).unwrap();
    let edits: Vec<(&str, Value)> = vec![
        ("config disagrees", {
            let mut e = v.clone();
            e["config"]["elite"] = json!(1);
            e
        }),
        ("config seed disagrees", {
            let mut e = v.clone();
            e["config"]["seed"] = json!(99);
            e
        }),
        ("unknown optimizer field", {
            let mut e = v.clone();
            e["optimizer"]["sigma_boost"] = json!(2.0);
            e
        }),
        ("unknown best field", {
            let mut e = v.clone();
            e["best"]["note"] = json!("x");
            e
        }),
    ];
    for (i, (_, edited)) in edits.iter().enumerate() {
        let p = b.s(&format!("edit{i}.json"));
        std::fs::write(&p, edited.to_string()).unwrap();
        for cmd in ["ask", "status"] {
            b.fails(&strs(&[cmd, "--state", &p]), None);
        }
        b.fails(
            &strs(&["tell", "--state", &p, "--returns", "-"]),
            Some("[1, 2, 3]"),
        );
    }
    // A key given twice in the state file: the text is edited, not the value.
    let twice = text.replacen(
        "\"episode_seed\":0",
        "\"episode_seed\":0,\"episode_seed\":5",
        1,
    );
    assert_ne!(twice, text);
    let p = b.s("twice.json");
    std::fs::write(&p, &twice).unwrap();
    b.fails(&strs(&["status", "--state", &p]), None);
    b.fails(&strs(&["ask", "--state", &p]), None);
    for returns in [
        r#"{"generation": 1, "returns": [{"id": 0, "return": 1, "weight": 2}, {"id": 1, "return": 1}, {"id": 2, "return": 1}]}"#,
        r#"{"generation": 1, "generation": 1, "returns": [1, 2, 3]}"#,
        r#"{"generation": 1, "returns": [{"id": 0, "return": 1, "return": 5}, {"id": 1, "return": 1}, {"id": 2, "return": 1}]}"#,
    ] {
        b.fails(
            &strs(&["tell", "--state", &state, "--returns", "-"]),
            Some(returns),
        );
    }

    // 5. init --force moves only a state file: not a directory, nor another file.
    let dir = b.s("a-directory");
    std::fs::create_dir(&dir).unwrap();
    std::fs::write(b.dir.join("a-directory/keep"), "x").unwrap();
    let notes = b.s("notes.txt");
    std::fs::write(&notes, "my notes").unwrap();
    for target in [&dir, &notes] {
        let mut a = strs(&["init", "--state", target, "--force"]);
        a.extend(strs(EPHE_N3));
        b.fails(&a, None);
    }
    let journal_dir = b.s("run2.json");
    std::fs::copy(&state, &journal_dir).unwrap();
    std::fs::create_dir(b.s("run2.json.journal.jsonl")).unwrap();
    std::fs::write(b.dir.join("run2.json.journal.jsonl/keep"), "x").unwrap();
    let mut a = strs(&["init", "--state", &journal_dir, "--force"]);
    a.extend(strs(EPHE_N3));
    b.fails(&a, None);

    // 13. Read-only and existing-state commands on a non-state path create nothing.
    for cmd in ["status", "ask"] {
        b.fails(&strs(&[cmd, "--state", &dir]), None);
        b.fails(&strs(&[cmd, "--state", &b.s("missing.json")]), None);
    }
    b.fails(
        &strs(&["tell", "--state", &dir, "--returns", "-"]),
        Some("[1, 2, 3]"),
    );
    let dev_lock = std::path::Path::new("/dev/null.lock");
    let had_dev_lock = dev_lock.exists();
    b.fails(&strs(&["status", "--state", "/dev/null"]), None);
    b.fails(&strs(&["ask", "--state", "/dev/null"]), None);
    assert!(had_dev_lock || !dev_lock.exists(), "created /dev/null.lock");

    // 4. drive that fails before its first generation leaves no new file.
    let script = b.s("not-executable.sh");
    std::fs::write(&script, "#!/bin/sh\n").unwrap();
    for evaluator in ["/nonexistent/evaluator", dir.as_str(), script.as_str()] {
        let mut d = strs(&["drive", "--state", &fresh, "--generations", "1"]);
        d.extend(strs(EPHE_N3));
        d.extend(strs(&["--max-restarts", "0", "--", evaluator]));
        b.fails(&d, None);
    }
    // An evaluator that exits at once (every restart used up) also leaves nothing.
    let mut d = strs(&[
        "drive",
        "--state",
        &fresh,
        "--generations",
        "1",
        "--max-restarts",
        "1",
    ]);
    d.extend(strs(EPHE_N3));
    d.extend(strs(&["--", "true"]));
    b.fails(&d, None);

    // 11. A resume marker that is not a hash is read with a bound.
    let results = b.s("results");
    let exp = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../experiments/fig2_cartpole.toml");
    let marker_dir = b.dir.join("results/fig2_cartpole/.checkpoint");
    std::fs::create_dir_all(&marker_dir).unwrap();
    std::fs::write(marker_dir.join("config-sha256"), "0".repeat(10 << 20)).unwrap();
    b.fails(
        &strs(&["run", exp.to_str().unwrap(), "--out", &results, "--resume"]),
        None,
    );
    let o = run(
        &strs(&["run", exp.to_str().unwrap(), "--out", &results, "--resume"]),
        None,
    );
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("larger than 4096 bytes"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );

    // 12. A closed stdout: exit 1, nothing committed; demo never panics on its output.
    let before = snapshot(&b.dir);
    for script in [
        format!("\"$EPHE\" tell --state {state} --returns - >&- <<EOF\n[1, 2, 3]\nEOF"),
        format!("\"$EPHE\" ask --state {state} >&-"),
        format!("\"$EPHE\" status --state {state} >&-"),
    ] {
        let o = shell(&script);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{script}: {err}");
        assert!(err.contains("stdout is closed"), "{err}");
        b.count += 1;
    }
    assert!(changed(&before, &snapshot(&b.dir)).is_empty());
    for script in [
        "\"$EPHE\" demo > /dev/full",
        "\"$EPHE\" demo --generations 20000 | head -1",
    ] {
        let o = shell(&format!("{script}; echo \"exit $?\" >&2"));
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!err.contains("panicked"), "{script}: {err}");
        b.count += 1;
    }
    // A read-write /dev/null (Python's subprocess.DEVNULL) is not a closed stdout.
    let o = shell(&format!("\"$EPHE\" status --state {state} 1<>/dev/null"));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = shell("\"$EPHE\" demo > /dev/full");
    assert_eq!(
        o.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );

    assert!(b.count >= 49, "only {} bad inputs", b.count);
    eprintln!("{} round-two bad inputs failed cleanly", b.count);
}
