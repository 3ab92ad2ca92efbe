//! Helpers of the HTTP tests: drive-like runs written with the library, a server on an
//! ephemeral loopback port, and a client.
#![allow(dead_code)]

use ephe::state::State;
use ephe::{EpheConfig, MethodConfig};
use ephe_serve::{Options, Running};
use serde_json::{Value, json};
use std::path::Path;
use std::time::Duration;

/// Writes a drive-like run: the state after `generations` told generations (N = 6) and
/// its journal (every evaluation, then the told record), as `ephe drive` writes them.
pub fn make_run(path: &Path, generations: u64) -> State {
    let config = MethodConfig::Ephe(
        EpheConfig::new(vec![1.0, 2.0, 3.0], 2.0)
            .population(6)
            .elite(3),
    );
    let mut state = State::new(config, 11).unwrap();
    let mut journal = String::new();
    for _ in 0..generations {
        tell_one(&mut state, &mut journal);
    }
    std::fs::write(path, state.to_json().unwrap()).unwrap();
    std::fs::write(journal_path(path), journal).unwrap();
    state
}

pub fn journal_path(state: &Path) -> std::path::PathBuf {
    ephe_serve::discover::journal_of(state)
}

/// Asks and tells one generation of `state`, journaling it like drive.
pub fn tell_one(state: &mut State, journal: &mut String) {
    let asked = state.ask();
    let returns: Vec<f64> = asked
        .candidates
        .iter()
        .map(|c| 100.0 - c.params.iter().map(|p| p * p).sum::<f64>())
        .collect();
    for (c, r) in asked.candidates.iter().zip(&returns) {
        let rec = json!({"attempt": 0, "generation": asked.generation, "id": c.id,
            "params": c.params, "return": r, "seconds": 0.25, "seed": c.seed});
        journal.push_str(&format!("{rec}\n"));
    }
    let report = state.tell(&returns).unwrap();
    let told = json!({"generation": report.generation, "told": true,
        "mean_return": report.returns.mean, "max_return": report.returns.max});
    journal.push_str(&format!("{told}\n"));
}

pub fn start(root: &Path, token: Option<&str>) -> Running {
    ephe_serve::start(Options {
        roots: vec![root.to_path_buf()],
        bind: "127.0.0.1:0".parse().unwrap(),
        token: token.map(str::to_owned),
    })
    .unwrap()
}

pub fn agent() -> ureq::Agent {
    ureq::Agent::config_builder()
        .http_status_as_error(false)
        .timeout_global(Some(Duration::from_secs(10)))
        .build()
        .into()
}

pub fn get(s: &Running, path: &str) -> (u16, String) {
    let url = format!("http://{}{path}", s.addr);
    let mut r = agent().get(&url).call().unwrap();
    let status = r.status().as_u16();
    (status, r.body_mut().read_to_string().unwrap_or_default())
}

pub fn get_json(s: &Running, path: &str) -> Value {
    let (status, body) = get(s, path);
    assert_eq!(status, 200, "{path}: {body}");
    serde_json::from_str(&body).unwrap()
}

pub fn run_id(s: &Running, name: &str) -> String {
    let runs = get_json(s, "/api/runs");
    runs["runs"]
        .as_array()
        .unwrap()
        .iter()
        .find(|r| r["name"] == name)
        .unwrap_or_else(|| panic!("no run {name} in {runs}"))["id"]
        .as_str()
        .unwrap()
        .to_owned()
}
