//! Issue 17's reproductions that need processes, links or modes: a symlinked state, file
//! modes, leftover temporary files, a lock file that was edited, and `ephe drive` against
//! evaluators that do not read, fork children, print endless lines, reply NaN or give a
//! huge reason. Each of these failed before the fix.

use crate::common::*;

use serde_json::Value;
use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn init(state: &Path, extra: &[&str]) {
    let mut args = vec!["init", "--state", s(state)];
    args.extend_from_slice(extra);
    let o = ephe(&args);
    assert!(o.status.success(), "{}", stderr(&o));
}

fn python_ok() -> bool {
    Command::new("python3")
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success())
}

/// Runs `ephe` with `args`, killed after `limit` (a hang is a failure, not a stuck test).
fn ephe_within(args: &[&str], limit: Duration) -> (Output, Duration) {
    let start = Instant::now();
    let mut child = bin()
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed() > limit {
            let _ = child.kill();
            let o = child.wait_with_output().unwrap();
            panic!("ephe {args:?} still ran after {limit:?}: {}", stderr(&o));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    (child.wait_with_output().unwrap(), start.elapsed())
}

/// A process is gone (or a zombie that nobody reaped yet).
fn dead(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Err(_) => true,
        Ok(stat) => stat
            .rsplit_once(')')
            .is_some_and(|(_, rest)| rest.trim_start().starts_with('Z')),
    }
}

fn kill(pid: u32) {
    let _ = Command::new("kill")
        .args(["-9", &pid.to_string()])
        .stderr(Stdio::null())
        .status();
}

/// Waits up to `limit` for a file to appear and hold a pid.
fn read_pid(path: &Path, limit: Duration) -> u32 {
    let start = Instant::now();
    loop {
        if let Some(pid) = std::fs::read_to_string(path)
            .ok()
            .and_then(|t| t.trim().parse().ok())
        {
            return pid;
        }
        assert!(start.elapsed() < limit, "{} never appeared", path.display());
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn a_symlinked_state_is_written_through_and_locked_as_its_target() {
    let tmp = tempfile::tempdir().unwrap();
    let real = tmp.path().join("real.json");
    let link = tmp.path().join("link.json");
    init(&real, EPHE_N3);
    std::os::unix::fs::symlink("real.json", &link).unwrap();
    for (state, returns) in [(&link, "[1, 2, 3]"), (&real, "[3, 2, 1]")] {
        let o = ephe(&["ask", "--state", s(state)]);
        assert!(o.status.success(), "{}", stderr(&o));
        let o = ephe_stdin(&["tell", "--state", s(state), "--returns", "-"], returns);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    assert!(
        std::fs::symlink_metadata(&link)
            .unwrap()
            .file_type()
            .is_symlink(),
        "the link was replaced by a file"
    );
    let v: Value = serde_json::from_slice(&std::fs::read(&real).unwrap()).unwrap();
    assert_eq!(
        v["optimizer"]["generation"], 2,
        "both tells reached one run"
    );
    // One lock for both names: while it is held through the target, the link is in use.
    let _held = ephe::files::StateLock::acquire(&real, false).unwrap();
    let o = ephe(&["ask", "--state", s(&link)]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("in use"), "{}", stderr(&o));
}

#[test]
fn a_huge_lock_file_does_not_flood_the_in_use_message() {
    let tmp = tempfile::tempdir().unwrap();
    let state = tmp.path().join("run.json");
    init(&state, EPHE_N3);
    let _held = ephe::files::StateLock::acquire(&state, false).unwrap();
    let lock = tmp.path().join("run.json.lock");
    let mut text = std::fs::read_to_string(&lock).unwrap();
    text.push_str(&"9".repeat(50 << 20));
    std::fs::write(&lock, text).unwrap();
    let o = ephe(&["ask", "--state", s(&state)]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("in use"), "{}", stderr(&o));
    assert!(
        stderr(&o).len() < 2000,
        "{} bytes of message",
        stderr(&o).len()
    );
}

#[test]
fn state_files_keep_their_mode_or_follow_the_umask() {
    use std::os::unix::fs::PermissionsExt;
    let tmp = tempfile::tempdir().unwrap();
    let state = tmp.path().join("run.json");
    let sh = |script: &str| {
        let o = Command::new("sh")
            .arg("-c")
            .arg(script)
            .env("EPHE", env!("CARGO_BIN_EXE_ephe"))
            .env("STATE", &state)
            .output()
            .unwrap();
        assert!(o.status.success(), "{script}: {}", stderr(&o));
    };
    let mode = || std::fs::metadata(&state).unwrap().permissions().mode() & 0o777;
    sh(
        "umask 077; \"$EPHE\" init --state \"$STATE\" --method ephe --initial-mean '[0, 0]' --initial-std 1 --population 3 --elite 2",
    );
    assert_eq!(mode(), 0o600, "a new state under umask 077");
    std::fs::set_permissions(&state, std::fs::Permissions::from_mode(0o640)).unwrap();
    sh(
        "umask 022; \"$EPHE\" ask --state \"$STATE\" && echo '[1, 2, 3]' | \"$EPHE\" tell --state \"$STATE\" --returns -",
    );
    assert_eq!(mode(), 0o640, "an existing state keeps its mode");
}

#[test]
fn a_temporary_file_of_a_killed_write_is_cleaned_by_the_next_write() {
    let tmp = tempfile::tempdir().unwrap();
    let state = tmp.path().join("run.json");
    init(&state, EPHE_N3);
    // A pid that has exited: a process started and reaped here.
    let mut gone = Command::new("true").spawn().unwrap();
    let gone_pid = gone.id();
    gone.wait().unwrap();
    let stale = tmp
        .path()
        .join(format!(".run.json.ephe-tmp.{gone_pid}.abc123"));
    let live = tmp
        .path()
        .join(format!(".run.json.ephe-tmp.{}.def456", std::process::id()));
    let other = tmp
        .path()
        .join(format!(".other.json.ephe-tmp.{gone_pid}.xyz"));
    for p in [&stale, &live, &other] {
        std::fs::write(p, "half a state").unwrap();
    }
    // `ask` writes only its record beside the state; `tell` writes the state.
    let o = ephe(&["ask", "--state", s(&state)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = ephe_stdin(
        &["tell", "--state", s(&state), "--returns", "-"],
        "[1, 2, 3]",
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(!stale.exists(), "the dead writer's temporary file stays");
    assert!(live.exists(), "a live writer's temporary file was removed");
    assert!(other.exists(), "another file's temporary was removed");
}

/// A request larger than the pipe buffer to an evaluator that never reads: the write
/// used to block for ever; now `--timeout` fires.
#[test]
fn drive_times_out_an_evaluator_that_does_not_read_a_large_request() {
    let tmp = tempfile::tempdir().unwrap();
    let state = tmp.path().join("run.json");
    let mean = format!("[{}]", vec!["0"; 20_000].join(","));
    init(
        &state,
        &[
            "--method",
            "ephe",
            "--initial-mean",
            &mean,
            "--initial-std",
            "1",
            "--population",
            "3",
            "--elite",
            "2",
        ],
    );
    let (o, took) = ephe_within(
        &[
            "drive",
            "--state",
            s(&state),
            "--generations",
            "1",
            "--timeout",
            "1",
            "--grace",
            "0.2",
            "--max-restarts",
            "1",
            "--",
            "sleep",
            "60",
        ],
        Duration::from_secs(60),
    );
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("--timeout"), "{}", stderr(&o));
    assert!(took < Duration::from_secs(30), "{took:?}");
}

/// An evaluator that starts a child: the child ends with the evaluator's group at
/// shutdown. A child that leaves the group on purpose (`setsid`) escapes, as documented.
#[test]
fn drive_ends_the_processes_an_evaluator_started() {
    if !python_ok() {
        eprintln!("skipped: python3 is not installed");
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    for (setsid, name) in [(false, "child"), (true, "daemon")] {
        let pidfile = tmp.path().join(format!("{name}.pid"));
        // The child's output goes nowhere: an inherited stderr would keep this test's
        // pipe open for as long as the escaped daemon lives.
        let spawn = if setsid {
            "['setsid', 'sleep', '60'], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL"
        } else {
            "['sleep', '60'], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL"
        };
        let script = format!(
            "import json, subprocess, sys\n\
             p = subprocess.Popen({spawn})\n\
             open({pidfile:?}, 'w').write(str(p.pid))\n\
             for line in sys.stdin:\n    \
                 print(json.dumps({{'id': json.loads(line)['id'], 'return': 1.0}}), flush=True)\n",
            pidfile = s(&pidfile)
        );
        let state = tmp.path().join(format!("{name}.json"));
        let mut args = vec!["drive", "--state", s(&state), "--generations", "2"];
        args.extend_from_slice(EPHE_N3);
        args.extend_from_slice(&["--grace", "1", "--", "python3", "-c", &script]);
        let (o, _) = ephe_within(&args, Duration::from_secs(60));
        assert!(o.status.success(), "{}", stderr(&o));
        let pid = read_pid(&pidfile, Duration::from_secs(5));
        if setsid {
            assert!(!dead(pid), "the setsid daemon is documented to escape");
            kill(pid);
        } else {
            let start = Instant::now();
            while !dead(pid) && start.elapsed() < Duration::from_secs(5) {
                std::thread::sleep(Duration::from_millis(20));
            }
            let alive = !dead(pid);
            kill(pid);
            assert!(!alive, "the evaluator's child outlived drive");
        }
    }
}

/// The same at a timeout restart: the hung evaluator's child goes with it.
#[test]
fn a_timeout_restart_ends_the_hung_evaluators_children() {
    if !python_ok() {
        eprintln!("skipped: python3 is not installed");
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let pids = tmp.path().join("pids");
    let script = format!(
        "import json, subprocess, sys, time\n\
         p = subprocess.Popen(['sleep', '60'], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)\n\
         open({pids:?}, 'a').write(str(p.pid) + '\\n')\n\
         for line in sys.stdin:\n    \
             r = json.loads(line)\n    \
             if r['attempt'] == 0 and r['id'] == 1 and r['generation'] == 0 and len(open({pids:?}).read().split()) == 1:\n        \
                 time.sleep(60)\n    \
             print(json.dumps({{'id': r['id'], 'return': 1.0}}), flush=True)\n",
        pids = s(&pids)
    );
    let state = tmp.path().join("run.json");
    let mut args = vec!["drive", "--state", s(&state), "--generations", "1"];
    args.extend_from_slice(EPHE_N3);
    args.extend_from_slice(&[
        "--timeout",
        "10",
        "--grace",
        "0.5",
        "--",
        "python3",
        "-c",
        &script,
    ]);
    let (o, _) = ephe_within(&args, Duration::from_secs(60));
    assert!(o.status.success(), "{}", stderr(&o));
    let all: Vec<u32> = std::fs::read_to_string(&pids)
        .unwrap()
        .split_whitespace()
        .map(|p| p.parse().unwrap())
        .collect();
    assert_eq!(all.len(), 2, "one restart: {all:?}");
    std::thread::sleep(Duration::from_millis(300));
    let alive: Vec<u32> = all.iter().copied().filter(|&p| !dead(p)).collect();
    all.iter().for_each(|&p| kill(p));
    assert!(alive.is_empty(), "children left: {alive:?}");
}

/// A reply line without a newline is cut at 64 MiB and is a protocol error (it used to be
/// buffered whole, 1.5 GB); a huge reason is cut in the journal; NaN is an invalid
/// episode, retried with the next seed.
#[test]
fn drive_bounds_reply_lines_cuts_reasons_and_retries_nan() {
    if !python_ok() {
        eprintln!("skipped: python3 is not installed");
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let endless = "import sys\nsys.stdin.readline()\nchunk = 'x' * (1 << 20)\nwhile True:\n    sys.stdout.write(chunk)\n";
    let state = tmp.path().join("endless.json");
    let mut args = vec!["drive", "--state", s(&state), "--generations", "1"];
    args.extend_from_slice(EPHE_N3);
    args.extend_from_slice(&["--grace", "0.5", "--", "python3", "-c", endless]);
    let (o, _) = ephe_within(&args, Duration::from_secs(120));
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("longer than"), "{}", stderr(&o));
    assert!(
        stderr(&o).len() < 10_000,
        "{} bytes of message",
        stderr(&o).len()
    );
    assert!(!state.exists(), "a failed new run left its state");

    // Attempt 0: candidate 0 replies NaN (as Python's json writes it), candidate 1 gives a
    // reason of 100 kB; attempt 1: returns.
    let script = "import json, sys\n\
        for line in sys.stdin:\n    \
            r = json.loads(line)\n    \
            if r['attempt'] == 0 and r['id'] == 0:\n        \
                print(json.dumps({'id': 0, 'return': float('nan')}), flush=True)\n    \
            elif r['attempt'] == 0 and r['id'] == 1:\n        \
                print(json.dumps({'id': 1, 'invalid': True, 'reason': 'r' * 100000}), flush=True)\n    \
            else:\n        \
                print(json.dumps({'id': r['id'], 'return': 1.0 + r['id']}), flush=True)\n";
    let state = tmp.path().join("nan.json");
    let mut args = vec!["drive", "--state", s(&state), "--generations", "2"];
    args.extend_from_slice(EPHE_N3);
    args.extend_from_slice(&["--", "python3", "-c", script]);
    let (o, _) = ephe_within(&args, Duration::from_secs(60));
    assert!(o.status.success(), "{}", stderr(&o));
    let journal = std::fs::read_to_string(tmp.path().join("nan.json.journal.jsonl")).unwrap();
    let records: Vec<Value> = journal
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let invalid: Vec<&Value> = records.iter().filter(|r| r["invalid"] == true).collect();
    assert_eq!(invalid.len(), 4, "two per generation: {journal}");
    for r in &invalid {
        let reason = r["reason"].as_str().unwrap();
        assert!(reason.len() < 5000, "a reason of {} bytes", reason.len());
    }
    assert!(
        invalid.iter().any(|r| r["reason"]
            .as_str()
            .unwrap()
            .contains("not a finite number")),
        "{journal}"
    );
}

/// Ctrl-C (SIGINT to ephe alone: the evaluators are in their own groups) shuts the
/// evaluators and what they started down, as an error does, and exits with 130.
#[test]
fn an_interrupted_drive_shuts_its_evaluators_down() {
    if !python_ok() {
        eprintln!("skipped: python3 is not installed");
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let pidfile = tmp.path().join("child.pid");
    let script = format!(
        "import subprocess, sys, time\n\
         p = subprocess.Popen(['sleep', '60'], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)\n\
         open({pidfile:?}, 'w').write(str(p.pid))\n\
         sys.stdin.readline()\n\
         time.sleep(60)\n",
        pidfile = s(&pidfile)
    );
    let state = tmp.path().join("run.json");
    let mut args = vec!["drive", "--state", s(&state), "--generations", "1"];
    args.extend_from_slice(EPHE_N3);
    args.extend_from_slice(&["--grace", "0.5", "--", "python3", "-c", &script]);
    let mut child = bin()
        .args(&args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pid = read_pid(&pidfile, Duration::from_secs(20));
    let _ = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status();
    let start = Instant::now();
    while child.try_wait().unwrap().is_none() && start.elapsed() < Duration::from_secs(20) {
        std::thread::sleep(Duration::from_millis(20));
    }
    let exited = child.try_wait().unwrap();
    if exited.is_none() {
        let _ = child.kill();
    }
    let o = child.wait_with_output().unwrap();
    let child_alive = !dead(pid);
    kill(pid);
    // 130, as a shell reports an interrupted command (every other error exits with 1).
    assert_eq!(exited.and_then(|s| s.code()), Some(130), "{}", stderr(&o));
    assert!(stderr(&o).contains("interrupted"), "{}", stderr(&o));
    assert!(
        !child_alive,
        "the evaluator's child outlived the interrupted drive"
    );
    assert!(!state.exists(), "an interrupted new run left a state");
}

/// `drive --wait` on a new path, while another command creates the run there, refuses to
/// start a second run over it (the path is checked again under the lock).
#[test]
fn a_waiting_drive_does_not_overwrite_a_run_created_meanwhile() {
    let tmp = tempfile::tempdir().unwrap();
    let state = tmp.path().join("run.json");
    let held = ephe::files::StateLock::acquire(&state, false).unwrap();
    let mut args = vec![
        "drive",
        "--wait",
        "--state",
        s(&state),
        "--generations",
        "1",
    ];
    args.extend_from_slice(EPHE_N3);
    args.extend_from_slice(&["--", "true"]);
    let child = bin()
        .args(&args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Wait until the drive is blocked on the lock (the kernel lists it as a waiter).
    let start = Instant::now();
    while !std::fs::read_to_string("/proc/locks").is_ok_and(|l| l.contains("->"))
        && start.elapsed() < Duration::from_secs(10)
    {
        std::thread::sleep(Duration::from_millis(20));
    }
    let config: ephe::MethodConfig = serde_json::from_value(serde_json::json!({
        "method": "ephe", "initial_mean": [5.0, 5.0], "initial_std": 1.0
    }))
    .unwrap();
    let run = ephe::state::State::new(config, 0).unwrap();
    std::fs::write(&state, run.to_json().unwrap()).unwrap();
    let before = std::fs::read(&state).unwrap();
    drop(held);
    let o = child.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("created by another command"),
        "{}",
        stderr(&o)
    );
    assert_eq!(std::fs::read(&state).unwrap(), before);
}
