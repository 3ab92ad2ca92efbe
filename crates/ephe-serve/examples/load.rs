//! The load test of docs/serve.md: 20 clients on loopback for 60 s against a running
//! `ephe serve`, then the figures (requests/s, latency percentiles). Memory is read from
//! the server's `/proc/<pid>/status` when its pid is given.
//!
//! ```sh
//! cargo run --release -p ephe-serve --example load -- http://127.0.0.1:8765 RUN_ID [SECONDS] [PID] [CLIENTS]
//! ```
//! `scripts/serve_load.sh` sets up a run, starts the server and runs this.

use std::time::Duration;

#[path = "../tests/support/load.rs"]
mod load;

fn rss(pid: &str) -> String {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .map(|s| {
            s.lines()
                .filter(|l| l.starts_with("VmRSS") || l.starts_with("VmHWM"))
                .map(|l| l.split_whitespace().collect::<Vec<_>>().join(" "))
                .collect::<Vec<_>>()
                .join(", ")
        })
        .unwrap_or_else(|e| format!("(no /proc/{pid}/status: {e})"))
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 2 {
        eprintln!("usage: load BASE_URL RUN_ID [SECONDS=60] [SERVER_PID] [CLIENTS=20]");
        std::process::exit(2);
    }
    let seconds: u64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(60);
    let pid = args.get(3).cloned();
    let clients: usize = args.get(4).and_then(|s| s.parse().ok()).unwrap_or(20);
    if let Some(p) = &pid {
        println!("server memory before: {}", rss(p));
    }
    let report = load::run(&args[0], &args[1], clients, Duration::from_secs(seconds));
    println!("{clients} clients: {report}");
    if let Some(p) = &pid {
        println!("server memory after: {}", rss(p));
    }
    if report.errors > 0 {
        std::process::exit(1);
    }
}
