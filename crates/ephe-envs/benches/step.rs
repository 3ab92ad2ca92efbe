//! One control step of each task with its policy, and one full 1000-step episode.
use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use ephe_envs::*;
use std::hint::black_box;

fn pendulum_params() -> Vec<f64> {
    (0..256)
        .map(|k| 0.01 * (((k * 37) % 19) as f64 - 9.0))
        .collect()
}

fn fixture() -> Vec<f64> {
    serde_json::from_str(include_str!("../tests/fixtures/robot_standing.json")).unwrap()
}

fn steps(c: &mut Criterion) {
    let mut g = c.benchmark_group("step");
    g.throughput(Throughput::Elements(1));
    let mut env = Pendulum::new(PendulumConfig {
        max_speed: f64::INFINITY,
        max_steps: usize::MAX,
        ..Default::default()
    });
    let mut policy = RbfPolicy::new(&pendulum_params(), 5.0);
    let mut obs = env.reset(1);
    g.bench_function("pendulum_rbf", |b| {
        b.iter(|| {
            let u = policy.act(black_box(&obs));
            obs = env.step(u).observation;
        })
    });
    let mut env = CartPole::new(CartPoleConfig {
        x_limit: f64::INFINITY,
        theta_limit: f64::INFINITY,
        max_steps: usize::MAX,
        ..Default::default()
    });
    let mut policy = LinearPolicy::new(&[10.0, 11.1, 66.3, 17.2]);
    let mut obs = env.reset(1);
    g.bench_function("cartpole_linear", |b| {
        b.iter(|| {
            let u = policy.act(black_box(&obs));
            obs = env.step(u).observation;
        })
    });
    let mut env = Robot::new(RobotConfig {
        max_steps: usize::MAX,
        ..Default::default()
    });
    let mut policy = SwitchingController::new(&fixture(), 0.02, 0.07);
    let mut obs = env.reset(1);
    g.bench_function("robot_switching", |b| {
        b.iter(|| {
            let u = policy.act(black_box(&obs));
            obs = env.step(u).observation;
        })
    });
    g.finish();
}

fn episodes(c: &mut Criterion) {
    let mut g = c.benchmark_group("episode_1000_steps");
    g.throughput(Throughput::Elements(1000));
    g.sample_size(30);
    let cases = [
        (Task::pendulum(), vec![0.0; 256]),
        (Task::cartpole(), vec![10.0, 11.1, 66.3, 17.2]),
        (Task::robot(), fixture()),
    ];
    for (task, params) in cases {
        // Sanity: these episodes run all 1000 steps.
        assert_eq!(task.episode(&params, 3).unwrap().steps, 1000);
        g.bench_function(task.name(), |b| {
            b.iter(|| black_box(task.episode(&params, 3).unwrap().ret))
        });
    }
    g.finish();
}

/// The same episodes, one chunk of `Task::batch_lanes` at a time in SIMD lanes
/// (`Task::episodes_batch`); throughput in steps.
fn batched(c: &mut Criterion) {
    let mut g = c.benchmark_group("episodes_batched_1000_steps");
    g.sample_size(30);
    let cases = [
        (Task::pendulum(), vec![0.0; 256]),
        (Task::cartpole(), vec![10.0, 11.1, 66.3, 17.2]),
        (Task::robot(), fixture()),
    ];
    for (task, params) in cases {
        let lanes = task.batch_lanes();
        g.throughput(Throughput::Elements(1000 * lanes as u64));
        let refs: Vec<&[f64]> = vec![params.as_slice(); lanes];
        let seeds: Vec<u64> = (0..lanes as u64).collect();
        let eps = task.episodes_batch(&refs, &seeds).unwrap();
        assert!(eps.iter().all(|e| e.steps == 1000));
        g.bench_function(task.name(), |b| {
            b.iter(|| black_box(task.episodes_batch(&refs, &seeds).unwrap()[0].ret))
        });
    }
    // The cart-pole without its dynamics noise: what the Gaussian draws cost.
    let quiet = Task::Cartpole(CartPoleConfig {
        noise_xdot: 0.0,
        noise_thetadot: 0.0,
        ..Default::default()
    });
    let gains = [10.0, 11.1, 66.3, 17.2];
    let lanes = quiet.batch_lanes();
    g.throughput(Throughput::Elements(1000 * lanes as u64));
    let refs: Vec<&[f64]> = vec![&gains; lanes];
    let seeds: Vec<u64> = (0..lanes as u64).collect();
    g.bench_function("cartpole_without_noise", |b| {
        b.iter(|| black_box(quiet.episodes_batch(&refs, &seeds).unwrap()[0].ret))
    });
    g.finish();
}

/// One EPHE generation on each task as the experiments run it: ask (N = 20), the 20 episodes
/// batched, tell, and the evaluation protocol of the new mean (10 episodes, batched).
fn generation(c: &mut Criterion) {
    use ephe::{EpheConfig, Optimizer};
    let mut g = c.benchmark_group("generation_ephe_n20");
    g.sample_size(20);
    let cases = [
        (Task::pendulum(), vec![0.0; 256], 1.0),
        (Task::cartpole(), vec![1.0, 1.0, 10.0, 1.0], 35.0),
        (Task::robot(), fixture(), 0.05),
    ];
    for (task, mean, std) in cases {
        let mut opt = EpheConfig::new(mean, std).seed(1).build().unwrap();
        let objective = |ps: &[&[f64]], cs: &[ephe::EvalContext]| -> Vec<f64> {
            let seeds: Vec<u64> = cs.iter().map(|c| c.seed).collect();
            task.episodes_batch(ps, &seeds)
                .unwrap()
                .iter()
                .map(|e| e.ret)
                .collect()
        };
        g.bench_function(task.name(), |b| {
            b.iter(|| {
                ephe::generation_batched(&mut opt, task.batch_lanes(), &objective, 7).unwrap();
                black_box(task.evaluate_batch(opt.mean()).unwrap().mean)
            })
        });
    }
    g.finish();
}

criterion_group!(benches, steps, episodes, batched, generation);
criterion_main!(benches);
