//! A load generator for `ephe serve` (shared by the test suite and `examples/load.rs`):
//! `clients` threads, each with its own connection, request in turn the index's data, a
//! run's view and its learning-curve chart, as a page open on that run does, with no
//! pause, for `duration`.

use std::fmt;
use std::time::{Duration, Instant};

/// What the clients saw.
#[derive(Debug, Clone)]
pub struct Report {
    /// Requests answered.
    pub requests: u64,
    /// Requests that failed or were not 200.
    pub errors: u64,
    /// Wall time.
    pub seconds: f64,
    /// Latencies, sorted (seconds).
    pub latencies: Vec<f64>,
}

impl Report {
    /// The `q` quantile of the latencies, in milliseconds.
    pub fn quantile_ms(&self, q: f64) -> f64 {
        if self.latencies.is_empty() {
            return f64::NAN;
        }
        let k = ((self.latencies.len() - 1) as f64 * q).round() as usize;
        self.latencies[k] * 1e3
    }
}

impl fmt::Display for Report {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} requests in {:.1} s ({:.0} requests/s), {} errors; latency p50 {:.2} ms, p95 {:.2} ms, p99 {:.2} ms, max {:.2} ms",
            self.requests,
            self.seconds,
            self.requests as f64 / self.seconds,
            self.errors,
            self.quantile_ms(0.5),
            self.quantile_ms(0.95),
            self.quantile_ms(0.99),
            self.quantile_ms(1.0),
        )
    }
}

/// Runs the clients against `base` (`http://127.0.0.1:PORT`, with `?token=` handled by
/// `token`) on run `id`.
pub fn run(base: &str, id: &str, clients: usize, duration: Duration) -> Report {
    run_with_token(base, id, None, clients, duration)
}

/// [`run`] with a bearer token.
pub fn run_with_token(
    base: &str,
    id: &str,
    token: Option<&str>,
    clients: usize,
    duration: Duration,
) -> Report {
    let paths = [
        "/api/runs".to_string(),
        format!("/api/run/{id}"),
        format!("/api/run/{id}/chart/curve"),
    ];
    let start = Instant::now();
    let threads: Vec<_> = (0..clients)
        .map(|k| {
            let base = base.to_string();
            let paths = paths.clone();
            let token = token.map(str::to_owned);
            std::thread::spawn(move || {
                let agent: ureq::Agent = ureq::Agent::config_builder()
                    .http_status_as_error(false)
                    .timeout_global(Some(Duration::from_secs(10)))
                    .build()
                    .into();
                let (mut lat, mut errors) = (Vec::new(), 0u64);
                let mut i = k;
                while start.elapsed() < duration {
                    let url = format!("{base}{}", paths[i % paths.len()]);
                    i += 1;
                    let t = Instant::now();
                    let mut req = agent.get(&url);
                    if let Some(t) = &token {
                        req = req.header("Authorization", &format!("Bearer {t}"));
                    }
                    let ok = match req.call() {
                        Ok(mut r) => {
                            r.status().as_u16() == 200 && r.body_mut().read_to_vec().is_ok()
                        }
                        Err(_) => false,
                    };
                    lat.push(t.elapsed().as_secs_f64());
                    errors += u64::from(!ok);
                }
                (lat, errors)
            })
        })
        .collect();
    let mut latencies = Vec::new();
    let mut errors = 0;
    for t in threads {
        match t.join() {
            Ok((l, e)) => {
                latencies.extend(l);
                errors += e;
            }
            Err(_) => errors += 1,
        }
    }
    latencies.sort_by(f64::total_cmp);
    Report {
        requests: latencies.len() as u64,
        errors,
        seconds: start.elapsed().as_secs_f64(),
        latencies,
    }
}
