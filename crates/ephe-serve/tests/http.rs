//! A real server on an ephemeral loopback port, read through HTTP: the index, a run's
//! view and charts, torn and garbage journal lines, a malformed state, a deleted run, 50
//! runs in one directory, traversal attempts, the token, and a short load
//! test (20 clients for 5 s, no error).

use ephe_serve::Options;
use serde_json::json;
use std::io::Write;
use std::time::{Duration, Instant};

#[path = "support/runs.rs"]
mod runs;
use runs::*;

/// Polls `f` until it returns Some, for at most 10 s (the refresh is every 0.4 s, the
/// rescan every 2 s).
fn eventually<T>(mut f: impl FnMut() -> Option<T>) -> T {
    let t = Instant::now();
    loop {
        if let Some(v) = f() {
            return v;
        }
        assert!(t.elapsed() < Duration::from_secs(10), "timed out");
        std::thread::sleep(Duration::from_millis(100));
    }
}

#[test]
fn index_run_view_charts_and_live_generations() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.json");
    let mut state = make_run(&path, 3);
    let server = start(dir.path(), None);
    let (status, html) = get(&server, "/");
    assert_eq!(status, 200);
    assert!(html.contains("ephe runs") && !html.contains("http://") && !html.contains("https://"));
    let id = run_id(&server, "run.json");
    let view = get_json(&server, &format!("/api/run/{id}"));
    assert_eq!(view["generation"], 3);
    assert_eq!(view["method"], "ephe");
    assert_eq!(view["curve"].as_array().unwrap().len(), 3);
    assert_eq!(view["episode_seconds"], 0.25);
    assert!(view["curve"][2]["sample_std"].as_f64().unwrap() > 0.0);
    assert!(view["error"].is_null() && view["warnings"].as_array().unwrap().is_empty());
    for chart in ["curve", "std"] {
        let (status, svg) = get(&server, &format!("/api/run/{id}/chart/{chart}"));
        assert_eq!(status, 200);
        assert!(
            svg.starts_with("<svg") && svg.contains("mean"),
            "{chart}: {}",
            &svg[..svg.len().min(300)]
        );
    }
    let (status, page) = get(&server, &format!("/run/{id}"));
    assert_eq!(status, 200);
    assert!(page.contains("/assets/app.js"));
    // The page's own files are embedded.
    assert_eq!(get(&server, "/assets/app.js").0, 200);
    assert_eq!(get(&server, "/assets/style.css").0, 200);

    // A generation in progress: two candidates returned, one invalid, the rest pending.
    let asked = state.ask();
    let mut j = std::fs::OpenOptions::new()
        .append(true)
        .open(journal_path(&path))
        .unwrap();
    for (k, c) in asked.candidates.iter().take(2).enumerate() {
        let rec = json!({"attempt": 0, "generation": 3, "id": c.id, "params": c.params,
            "return": 10.0 + k as f64, "seconds": 0.5, "seed": 1});
        writeln!(j, "{rec}").unwrap();
    }
    let rec = json!({"attempt": 0, "generation": 3, "id": 2, "params": asked.candidates[2].params,
        "invalid": true, "reason": "the robot fell", "seconds": 0.1, "seed": 2});
    writeln!(j, "{rec}").unwrap();
    std::fs::write(&path, state.to_json().unwrap()).unwrap();
    let view = eventually(|| {
        let v = get_json(&server, &format!("/api/run/{id}"));
        (v["candidates"][2]["status"] == "invalid").then_some(v)
    });
    let c = view["candidates"].as_array().unwrap();
    assert_eq!(view["pending_generation"], 3);
    assert_eq!(c.len(), 6);
    assert_eq!(c[0]["status"], "returned");
    assert_eq!(c[1]["return"], 11.0);
    assert_eq!(c[2]["reason"], "the robot fell");
    assert!(c[3..].iter().all(|c| c["status"] == "pending"));

    // The generation is told: a fourth point appears, the version moves on.
    let version = view["version"].as_u64().unwrap();
    let mut rest = String::new();
    let mut fresh = state.clone();
    tell_one(&mut fresh, &mut rest);
    // Keep only the told record and the remaining evaluations (ids 2..6 of generation 3).
    j.write_all(rest.as_bytes()).unwrap();
    std::fs::write(&path, fresh.to_json().unwrap()).unwrap();
    let view = eventually(|| {
        let v = get_json(&server, &format!("/api/run/{id}"));
        (v["generation"] == 4 && v["curve"].as_array().unwrap().len() == 4).then_some(v)
    });
    assert!(view["version"].as_u64().unwrap() > version);
    server.stop();
}

#[test]
fn torn_and_garbage_lines_are_warnings_and_a_bad_state_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.json");
    make_run(&path, 2);
    let mut j = std::fs::OpenOptions::new()
        .append(true)
        .open(journal_path(&path))
        .unwrap();
    j.write_all(b"this is not json\n{\"generation\": 2, \"id\": 0, \"ret")
        .unwrap();
    let bad = dir.path().join("bad.json");
    std::fs::write(&bad, "{\"format\":\"ephe-state/2\", \"config\": 12}").unwrap();
    let server = start(dir.path(), None);
    let id = run_id(&server, "run.json");
    let view = get_json(&server, &format!("/api/run/{id}"));
    assert_eq!(
        view["curve"].as_array().unwrap().len(),
        2,
        "what parses is shown"
    );
    let warnings = view["warnings"].to_string();
    assert!(
        warnings.contains("1 line(s) that are not JSON"),
        "{warnings}"
    );
    assert!(warnings.contains("incomplete"), "{warnings}");
    let bad_id = run_id(&server, "bad.json");
    let view = get_json(&server, &format!("/api/run/{bad_id}"));
    assert!(
        view["error"]
            .as_str()
            .unwrap()
            .contains("state file cannot be read")
    );
    assert_eq!(
        get(&server, &format!("/api/run/{bad_id}/chart/curve")).0,
        200
    );
    assert_eq!(get(&server, &format!("/run/{bad_id}")).0, 200);
    // The torn line completes: it is read, the warning goes.
    j.write_all(b"urn\": 5.0, \"seconds\": 1.0}\n").unwrap();
    eventually(|| {
        let v = get_json(&server, &format!("/api/run/{id}"));
        (v["candidates"][0]["status"] == "returned").then_some(())
    });
    let v = get_json(&server, &format!("/api/run/{id}"));
    assert!(!v["warnings"].to_string().contains("incomplete"));
    server.stop();
}

#[test]
fn replaced_and_deleted_runs() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.json");
    make_run(&path, 2);
    let server = start(dir.path(), None);
    let id = run_id(&server, "run.json");
    // Replaced atomically (a new inode), shorter journal: re-read from the start.
    let tmp = dir.path().join(".tmp");
    let other = dir.path().join("other.json");
    make_run(&other, 1);
    std::fs::rename(journal_path(&other), &tmp).unwrap();
    std::fs::rename(&tmp, journal_path(&path)).unwrap();
    std::fs::rename(&other, &path).unwrap();
    eventually(|| {
        let v = get_json(&server, &format!("/api/run/{id}"));
        (v["generation"] == 1 && v["curve"].as_array().unwrap().len() == 1).then_some(())
    });
    // Deleted: gone from the index, its pages are 404, never a 500.
    std::fs::remove_file(&path).unwrap();
    std::fs::remove_file(journal_path(&path)).unwrap();
    eventually(|| {
        let runs = get_json(&server, "/api/runs");
        runs["runs"].as_array().unwrap().is_empty().then_some(())
    });
    assert_eq!(get(&server, &format!("/api/run/{id}")).0, 404);
    assert_eq!(get(&server, &format!("/run/{id}")).0, 404);
    server.stop();
}

#[test]
fn fifty_runs_in_one_directory() {
    let dir = tempfile::tempdir().unwrap();
    for k in 0..50 {
        make_run(&dir.path().join(format!("run{k:02}.json")), 1 + k % 3);
    }
    let server = start(dir.path(), None);
    let runs = get_json(&server, "/api/runs");
    let runs = runs["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 50);
    assert!(runs.iter().all(|r| r["error"].is_null()));
    assert_eq!(runs[49]["name"], "run49.json");
    assert_eq!(runs[49]["generation"], 2);
    server.stop();
}

#[test]
fn traversal_and_unknown_ids_are_404() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("root");
    std::fs::create_dir(&root).unwrap();
    make_run(&root.join("run.json"), 1);
    // A state outside the root, reachable by a link: not served.
    make_run(&dir.path().join("secret.json"), 1);
    #[cfg(unix)]
    std::os::unix::fs::symlink(dir.path().join("secret.json"), root.join("link.json")).unwrap();
    let server = start(&root, None);
    let runs = get_json(&server, "/api/runs");
    assert_eq!(runs["runs"].as_array().unwrap().len(), 1, "{runs}");
    let id = run_id(&server, "run.json");
    let secret = ephe_serve::discover::run_id(
        ephe_serve::discover::Kind::State,
        &std::fs::canonicalize(dir.path().join("secret.json")).unwrap(),
    );
    for path in [
        "/run/..%2Fsecret.json".to_string(),
        "/run/../secret.json".into(),
        "/api/run/..%2f..%2fetc%2fpasswd".into(),
        "/api/run/%2e%2e%2f%2e%2e%2fetc%2fpasswd".into(),
        "/api/run//etc/passwd".into(),
        format!("/api/run/{}", dir.path().join("secret.json").display()),
        format!("/api/run/{secret}"),
        format!("/run/{secret}"),
        format!("/api/run/{id}/chart/..%2f..%2fsecret.json"),
        format!("/api/run/{id}/chart/curve.svg"),
        "/assets/..%2f..%2fCargo.toml".into(),
        "/assets/%2e%2e/src/lib.rs".into(),
        "/etc/passwd".into(),
        "/..%2f..%2fetc%2fpasswd".into(),
    ] {
        let (status, body) = get(&server, &path);
        assert_eq!(status, 404, "{path}: {body}");
        assert!(!body.contains("ephe-state"), "{path}");
    }
    server.stop();
}

#[test]
fn the_token_guards_every_request() {
    let dir = tempfile::tempdir().unwrap();
    make_run(&dir.path().join("run.json"), 1);
    let server = start(dir.path(), Some("s3cret"));
    assert!(server.url().ends_with("/?token=s3cret"));
    for path in [
        "/",
        "/api/runs",
        "/assets/app.js",
        "/nothing",
        "/?token=wrong",
    ] {
        assert_eq!(get(&server, path).0, 401, "{path}");
    }
    let url = format!("http://{}/?token=s3cret", server.addr);
    let r = agent().get(&url).call().unwrap();
    assert_eq!(r.status().as_u16(), 200);
    let cookie = r.headers().get("set-cookie").unwrap().to_str().unwrap();
    let name = format!("ephe_token_{}=s3cret", server.addr.port());
    assert!(
        cookie.starts_with(&name) && cookie.contains("HttpOnly"),
        "{cookie}"
    );
    let api = format!("http://{}/api/runs", server.addr);
    let r = agent()
        .get(&api)
        .header("Cookie", "ephe_token=s3cret")
        .call()
        .unwrap();
    assert_eq!(r.status().as_u16(), 200);
    let r = agent()
        .get(&api)
        .header("Authorization", "Bearer s3cret")
        .call()
        .unwrap();
    assert_eq!(r.status().as_u16(), 200);
    server.stop();
    // Off loopback a random token is made, and required.
    let open = ephe_serve::start(Options {
        roots: vec![dir.path().to_path_buf()],
        bind: "0.0.0.0:0".parse().unwrap(),
        token: None,
    })
    .unwrap();
    let token = open.token.clone().expect("a token off loopback");
    assert_eq!(token.len(), 32);
    let base = format!("http://127.0.0.1:{}", open.addr.port());
    let r = agent().get(&format!("{base}/api/runs")).call().unwrap();
    assert_eq!(r.status().as_u16(), 401);
    let r = agent()
        .get(&format!("{base}/api/runs?token={token}"))
        .call()
        .unwrap();
    assert_eq!(r.status().as_u16(), 200);
    open.stop();
}

#[test]
fn a_foreign_host_header_is_refused_without_a_token() {
    let dir = tempfile::tempdir().unwrap();
    let server = start(dir.path(), None);
    let url = format!("http://{}/api/runs", server.addr);
    let r = agent()
        .get(&url)
        .header("Host", "attacker.example")
        .call()
        .unwrap();
    assert_eq!(r.status().as_u16(), 403);
    server.stop();
}

/// 20 clients on loopback for 5 s: every request answered 200 (the 60 s version with
/// figures is `examples/load.rs`; this asserts no errors, never a speed).
#[test]
fn twenty_clients_for_five_seconds_without_an_error() {
    let dir = tempfile::tempdir().unwrap();
    make_run(&dir.path().join("run.json"), 30);
    let server = start(dir.path(), None);
    let id = run_id(&server, "run.json");
    let base = format!("http://{}", server.addr);
    let report = ephe_serve_load::run(&base, &id, 20, Duration::from_secs(5));
    eprintln!("{report}");
    assert_eq!(report.errors, 0, "{report}");
    assert!(report.requests > 20);
    server.stop();
}

#[path = "support/load.rs"]
mod ephe_serve_load;
