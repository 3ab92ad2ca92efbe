//! How `tests/fixtures/robot_standing.json` was found: EPHE with TASKS.md's robot settings
//! (eta0 ~ U(lo, hi), sigma0 = (hi - lo) / 4, N = 20, K = 10), 40 generations, seed 1;
//! it prints the final mean and its noisy evaluation.
//!
//! `cargo run --release -p ephe-envs --example find_robot_fixture [seed]`

use ephe::{EpheConfig, Optimizer, RunOptions, run};
use ephe_envs::Task;
use rand::{RngExt, SeedableRng};

fn main() {
    let seed: u64 = std::env::args()
        .nth(1)
        .map_or(1, |s| s.parse().expect("a seed"));
    let task = Task::robot();
    let (lo, hi) = task.parameter_box().expect("the robot has a box");
    let mut rng = rand::rngs::Xoshiro256PlusPlus::seed_from_u64(seed);
    let eta0: Vec<f64> = lo
        .iter()
        .zip(&hi)
        .map(|(l, h)| l + (h - l) * rng.random::<f64>())
        .collect();
    let sigma0: Vec<f64> = lo.iter().zip(&hi).map(|(l, h)| (h - l) / 4.0).collect();
    let mut opt = EpheConfig::new(eta0, sigma0)
        .seed(seed)
        .build()
        .expect("valid");
    let options = RunOptions {
        max_generations: 40,
        target_return: None,
        episode_seed: seed,
    };
    run(
        &mut opt,
        |p, ctx| task.episode(p, ctx.seed).expect("7 params").ret,
        &options,
        |r, _| {
            eprintln!(
                "gen {:>3} mean {:>7.1} max {:>7.1}",
                r.generation, r.returns.mean, r.returns.max
            );
        },
    )
    .expect("positive returns");
    let ev = task.evaluate(opt.mean()).expect("valid");
    println!("{}", serde_json::to_string(opt.mean()).expect("json"));
    eprintln!(
        "evaluation: mean {:.1}, {} of 10 succeed",
        ev.mean, ev.successes
    );
}
