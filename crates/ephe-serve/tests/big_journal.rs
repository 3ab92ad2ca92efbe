//! A 1 GB journal opens within a second: in a test binary of its own, so that no other
//! test (the load test) shares the machine with it while it is timed.

use ephe::state::State;
use std::io::Write;
use std::time::{Duration, Instant};

#[path = "support/runs.rs"]
mod runs;
use runs::*;

/// A 1 GB journal (sparse: a hole, then 9 MiB of records) is opened within a second:
/// only its last 8 MiB are read.
#[test]
fn a_one_gigabyte_journal_opens_within_a_second() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("big.json");
    let mut state = make_run(&path, 0);
    let mut text = String::new();
    while text.len() < 9 << 20 {
        tell_one(&mut state, &mut text);
    }
    std::fs::write(&path, state.to_json().unwrap()).unwrap();
    let mut f = std::fs::File::create(journal_path(&path)).unwrap();
    f.set_len(1 << 30).unwrap();
    use std::io::{Seek, SeekFrom};
    f.seek(SeekFrom::End(0)).unwrap();
    f.write_all(text.as_bytes()).unwrap();
    drop(f);
    let t = Instant::now();
    let server = start(dir.path(), None);
    let id = run_id(&server, "big.json");
    let view = get_json(&server, &format!("/api/run/{id}"));
    let elapsed = t.elapsed();
    eprintln!("a 1 GB journal: the server started and answered with its view in {elapsed:?}");
    assert!(
        elapsed < Duration::from_secs(1),
        "opened in {elapsed:?}, expected under 1 s"
    );
    let points = view["curve"].as_array().unwrap().len();
    assert!(points > 1000, "{points}");
    assert_eq!(
        view["generation"].as_u64().unwrap(),
        state_generation(&state)
    );
    assert!(view["skipped_bytes"].as_u64().unwrap() > 1 << 30);
    assert!(view["warnings"].to_string().contains("only its last 8 MiB"));
    server.stop();
}

fn state_generation(state: &State) -> u64 {
    use ephe::Optimizer;
    state.optimizer.generation()
}
