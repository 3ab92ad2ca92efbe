//! A method on a real task: EPHE learns to balance the cart-pole.
//!
//! The settings are those of `experiments/fig2_cartpole.toml` (TASKS.md section 2: a linear
//! policy of 4 gains, eta0 = (1, 1, 10, 1), sigma0 = 35, N = 20, K = 10, raw-return weights)
//! and the seeds are the ones `ephe run` derives for that experiment's runs 0..9 (experiment
//! seed 2): the sampling seed derive(2, [Run, r]) and the episode root
//! derive(2, [Episode, r]). So this test checks, in CI and in under a second, what the
//! figure shows.

use ephe::seed::{self, Stream};
use ephe::{EpheConfig, RunOptions, run};
use ephe_envs::Task;

/// The experiment file's seed.
const EXPERIMENT_SEED: u64 = 2;

/// Training return (the mean return of an iteration's N episodes, the paper's curves) that a
/// run must reach at iteration 30. Measured on runs 0..19 of this code: runs that balance
/// the pole score 903 to 990 at iteration 30 (955 to 989 on runs 0..9), while the runs that
/// converge prematurely, as fig2_cartpole's discussion describes, stay at 448 (run 1) and
/// 50 (run 14). 9 of runs 0..9 pass today (run 1 fails), so one more failure is tolerated.
/// TASKS.md's prototype had 964 +- 9 at iteration 30.
const THRESHOLD: f64 = 900.0;

/// The training mean returns of iterations 1..=30 of run `r`.
fn training_curve(task: &Task, r: u64) -> Vec<f64> {
    let mut opt = EpheConfig::new(vec![1.0, 1.0, 10.0, 1.0], 35.0)
        .population(20)
        .elite(10)
        .seed(seed::derive(EXPERIMENT_SEED, &[Stream::Run as u64, r]))
        .build()
        .unwrap();
    let options = RunOptions {
        max_generations: 30,
        target_return: None,
        episode_seed: seed::derive(EXPERIMENT_SEED, &[Stream::Episode as u64, r]),
    };
    let out = run(
        &mut opt,
        // Episodes with the dynamics noise on, each from its own seed; a NaN (parameters
        // gone non-finite) would make tell fail, which the unwrap turns into a test failure.
        |theta, ctx| task.episode(theta, ctx.seed).map_or(f64::NAN, |e| e.ret),
        &options,
        |_, _| {},
    )
    .unwrap();
    out.reports.iter().map(|rep| rep.returns.mean).collect()
}

#[test]
fn ephe_balances_the_cartpole_by_iteration_30_in_8_of_10_runs() {
    let task = Task::cartpole();
    let curves: Vec<Vec<f64>> = (0..10).map(|r| training_curve(&task, r)).collect();
    for (r, c) in curves.iter().enumerate() {
        eprintln!(
            "run {r}: iteration 1 {:.1}, 10 {:.1}, 30 {:.1}",
            c[0], c[9], c[29]
        );
    }
    let passed = curves.iter().filter(|c| c[29] >= THRESHOLD).count();
    assert!(
        passed >= 8,
        "{passed} of 10 runs reached a training return of {THRESHOLD} at iteration 30"
    );
    // It is learning, not a start that already balances: the first iteration of every run
    // scores below 100 (measured: 8 to 59).
    for (r, c) in curves.iter().enumerate() {
        assert!(c[0] < 100.0, "run {r} starts at {}", c[0]);
    }
}
