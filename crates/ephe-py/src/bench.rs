//! The Rust loops that `bench/bench.py` compares the Python calls with, timed in the same
//! process: ask + tell on the optimizer alone, and batched episodes without Python.

use crate::error;
use crate::tasks::{PyTask, run_batched};
use ephe::{CmaesConfig, EpheConfig, FdConfig, MethodConfig, Optimizer, PgpeConfig};
use numpy::{PyReadonlyArray1, PyReadonlyArray2};
use pyo3::prelude::*;
use std::hint::black_box;
use std::time::Instant;

/// Seconds per ask + tell of `method` at `dim` parameters, averaged over `iterations` after
/// as many warm-up generations, with the settings of `cargo bench -p ephe --bench ask_tell`
/// (N = 20; CMA-ES with lambda = 20) and its returns.
///
/// # Errors
/// `ephe.EpheError` for a method other than ephe, ephe_full, pgpe, fd and cmaes; the
/// library's error, as its `ephe.EpheError` subclass, for a `dim` the method cannot be
/// built with (`SettingError`: 0, or too large) or a tell it refuses.
#[pyfunction]
#[pyo3(name = "_bench_ask_tell")]
pub fn bench_ask_tell(py: Python<'_>, method: &str, dim: usize, iterations: u32) -> PyResult<f64> {
    let mean = vec![0.0; dim];
    let config = match method {
        "ephe" => MethodConfig::Ephe(EpheConfig::new(mean, 1.0)),
        "ephe_full" => MethodConfig::EpheFull(EpheConfig::new(mean, 1.0)),
        "pgpe" => MethodConfig::Pgpe(
            PgpeConfig::new(mean, 1.0)
                .learning_rate_mean(1e-3)
                .learning_rate_std(1e-4),
        ),
        "fd" => MethodConfig::Fd(FdConfig::new(mean, 3.46, 0.1)),
        "cmaes" => MethodConfig::Cmaes(CmaesConfig::new(mean, 1.0).population(20)),
        other => return Err(error(format!("unknown method {other:?}"))),
    };
    let mut opt = config.build().map_err(error)?;
    let returns: Vec<f64> = (0..20).map(|i| 1.0 + ((i * 7) % 20) as f64).collect();
    py.detach(|| {
        let mut step = || -> PyResult<()> {
            black_box(opt.ask());
            black_box(opt.tell(&returns).map_err(error)?);
            Ok(())
        };
        for _ in 0..iterations {
            step()?;
        }
        let start = Instant::now();
        for _ in 0..iterations {
            step()?;
        }
        Ok(start.elapsed().as_secs_f64() / f64::from(iterations.max(1)))
    })
}

/// Seconds per run of `task`'s batched episodes on `params` (M, dim) and `seeds` (M,), as
/// `Task.episodes` runs them (parallel chunks on rayon) but without Python, averaged over
/// `repeats` runs after one warm-up run.
///
/// # Errors
/// `ephe.EpheError` for `params` or `seeds` that are not contiguous arrays, and those of
/// `run_batched`: a row count other than the seed count, or rows that are not parameter
/// vectors of the task (their length, a value that is not finite).
#[pyfunction]
#[pyo3(name = "_bench_episodes")]
pub fn bench_episodes(
    py: Python<'_>,
    task: &PyTask,
    params: PyReadonlyArray2<'_, f64>,
    seeds: PyReadonlyArray1<'_, u64>,
    repeats: u32,
) -> PyResult<f64> {
    let dim = params.as_array().ncols();
    let p = params.as_slice().map_err(error)?.to_vec();
    let s = seeds.as_slice().map_err(error)?.to_vec();
    let task = task.task();
    py.detach(|| {
        black_box(run_batched(task, &p, dim, &s)?);
        let start = Instant::now();
        for _ in 0..repeats {
            black_box(run_batched(task, &p, dim, &s)?);
        }
        Ok(start.elapsed().as_secs_f64() / f64::from(repeats.max(1)))
    })
}
