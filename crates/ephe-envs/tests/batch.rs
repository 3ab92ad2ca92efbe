//! The batched rollouts against the scalar reference path.

use ephe_envs::Task;
use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};
use rand_distr::{Distribution, StandardNormal};

fn normal(rng: &mut Xoshiro256PlusPlus) -> f64 {
    StandardNormal.sample(rng)
}

/// The batched path promises the scalar path's bits, not merely close numbers.
fn close(a: f64, b: f64) -> bool {
    a.to_bits() == b.to_bits()
}

/// Parameter vectors of every kind for `task`: random around typical scales, plus fixed ones.
fn parameter_sets(task: &Task, rng: &mut Xoshiro256PlusPlus) -> Vec<Vec<f64>> {
    let mut sets = Vec::new();
    match task {
        Task::Pendulum(_) => {
            for scale in [0.5, 1.0, 2.0, 5.0, 20.0] {
                for _ in 0..4 {
                    sets.push((0..256).map(|_| scale * normal(rng)).collect());
                }
            }
            sets.push(vec![0.0; 256]);
        }
        Task::Cartpole(_) => {
            sets.push(vec![10.0, 11.1, 66.3, 17.2]);
            sets.push(vec![0.0; 4]);
            sets.push(vec![1.0, 1.0, 10.0, 1.0]);
            sets.push(vec![1e6, -1e6, 1e7, 1e5]);
            for _ in 0..20 {
                sets.push((0..4).map(|_| 35.0 * normal(rng)).collect());
            }
        }
        Task::Robot(_) => {
            let text = std::fs::read_to_string(concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/tests/fixtures/robot_standing.json"
            ))
            .unwrap();
            sets.push(serde_json::from_str(&text).unwrap());
            sets.push(vec![0.0; 7]);
            let (lo, hi) = task.parameter_box().unwrap();
            for _ in 0..20 {
                sets.push(
                    lo.iter()
                        .zip(&hi)
                        .map(|(l, h)| rng.random_range(*l..*h))
                        .collect(),
                );
            }
        }
    }
    sets
}

fn tasks() -> [Task; 3] {
    [Task::pendulum(), Task::cartpole(), Task::robot()]
}

#[test]
fn batched_evaluation_protocols_equal_the_scalar_ones() {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(11);
    for task in tasks() {
        let mut successes = 0;
        for p in parameter_sets(&task, &mut rng) {
            let scalar = task.evaluate(&p).unwrap();
            let batch = task.evaluate_batch(&p).unwrap();
            for (a, b) in scalar.returns.iter().zip(&batch.returns) {
                assert!(close(*a, *b), "{}: {a} vs {b} for {p:?}", task.name());
            }
            assert_eq!(scalar.successes, batch.successes, "{}", task.name());
            successes += scalar.successes;
        }
        // The fixed sets include successful policies, so the success logic is exercised.
        if !matches!(task, Task::Pendulum(_)) {
            assert!(successes > 0, "{}", task.name());
        }
    }
}

#[test]
fn batched_random_episodes_equal_the_scalar_ones() {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(12);
    for task in tasks() {
        // 21 to 24 vectors: full chunks and a partial one.
        let sets = parameter_sets(&task, &mut rng);
        let seeds: Vec<u64> = (0..sets.len() as u64).map(|i| 1000 + 7 * i).collect();
        let refs: Vec<&[f64]> = sets.iter().map(Vec::as_slice).collect();
        let batch = task.episodes_batch(&refs, &seeds).unwrap();
        assert_eq!(batch.len(), sets.len());
        for ((p, s), b) in sets.iter().zip(&seeds).zip(&batch) {
            let e = task.episode(p, *s).unwrap();
            assert!(
                close(e.ret, b.ret),
                "{}: {} vs {}",
                task.name(),
                e.ret,
                b.ret
            );
            assert_eq!(
                (e.steps, e.end, e.success),
                (b.steps, b.end, b.success),
                "{}",
                task.name()
            );
        }
    }
}

#[test]
fn batched_episodes_do_not_depend_on_their_chunk() {
    // A vector's episode is the same whether it runs alone or with seven others.
    let task = Task::robot();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(13);
    let sets = parameter_sets(&task, &mut rng);
    let refs: Vec<&[f64]> = sets.iter().map(Vec::as_slice).collect();
    let seeds: Vec<u64> = (0..refs.len() as u64).collect();
    let together = task.episodes_batch(&refs, &seeds).unwrap();
    for i in [0, 5, 9] {
        let alone = task.episodes_batch(&refs[i..=i], &seeds[i..=i]).unwrap();
        assert_eq!(alone[0].ret.to_bits(), together[i].ret.to_bits());
    }
}

#[test]
fn batched_paths_reject_bad_parameters() {
    let task = Task::cartpole();
    assert!(task.evaluate_batch(&[1.0, 2.0]).is_err());
    assert!(
        task.episodes_batch(&[&[1.0, f64::NAN, 0.0, 0.0]], &[0])
            .is_err()
    );
}

#[test]
fn mismatched_lengths_are_errors_not_panics() {
    let task = Task::cartpole();
    let gains = [10.0, 11.1, 66.3, 17.2];
    let e = task.episodes_batch(&[&gains, &gains], &[1]).unwrap_err();
    assert!(e.to_string().contains("one per parameter vector"), "{e}");
    let e = task
        .episode_from(&gains, &[0.0, 0.0], 1, false)
        .unwrap_err();
    assert!(e.to_string().contains("expected 4, got 2"), "{e}");
}

/// A user's protocol (issue 19: a task's protocol is a value): 13 episodes, starts given and
/// drawn mixed, its own success threshold, with and without the noise. The batched path runs
/// it bit for bit as the scalar one; the task's own protocol is `Task::protocol()`.
#[test]
fn any_protocol_runs_batched_as_scalar() {
    use ephe_envs::task::{Protocol, ProtocolEpisode};
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(5);
    for task in tasks() {
        let len = task.state_names().len();
        let episodes: Vec<ProtocolEpisode> = (0..13u64)
            .map(|k| ProtocolEpisode {
                start: (k % 3 != 0).then(|| (0..len).map(|_| 0.05 * normal(&mut rng)).collect()),
                seed: 100 + k,
            })
            .collect();
        for quiet in [false, true] {
            let protocol = Protocol {
                episodes: episodes.clone(),
                quiet,
                success_min: 4,
            };
            for p in parameter_sets(&task, &mut rng).into_iter().take(6) {
                let scalar = task.evaluate_with(&p, &protocol).unwrap();
                let batch = task.evaluate_batch_with(&p, &protocol).unwrap();
                assert_eq!(scalar.returns.len(), 13);
                for (a, b) in scalar.returns.iter().zip(&batch.returns) {
                    assert!(close(*a, *b), "{} quiet {quiet}: {a} vs {b}", task.name());
                }
                assert_eq!(scalar.successes, batch.successes);
                assert_eq!(scalar.success, scalar.successes >= 4);
            }
        }
        // The task's own protocol is the one `evaluate` runs.
        let p = parameter_sets(&task, &mut rng).pop().unwrap();
        assert_eq!(
            task.evaluate(&p).unwrap(),
            task.evaluate_with(&p, &task.protocol()).unwrap()
        );
    }
}

/// The robot's sensor noise is what makes its evaluation episodes differ: quiet, every
/// episode from the rest state is the same episode; a protocol reads back from JSON.
#[test]
fn a_quiet_protocol_turns_the_noise_off() {
    use ephe_envs::task::Protocol;
    let task = Task::robot();
    let params: Vec<f64> =
        serde_json::from_str(include_str!("fixtures/robot_standing.json")).unwrap();
    let noisy = task.protocol();
    let quiet = Protocol {
        quiet: true,
        ..noisy.clone()
    };
    let a = task.evaluate_with(&params, &noisy).unwrap();
    let b = task.evaluate_batch_with(&params, &quiet).unwrap();
    assert!(
        a.returns.iter().any(|r| *r != a.returns[0]),
        "{:?}",
        a.returns
    );
    assert!(
        b.returns.iter().all(|r| *r == b.returns[0]),
        "{:?}",
        b.returns
    );
    let text = serde_json::to_string(&quiet).unwrap();
    let back: Protocol = serde_json::from_str(&text).unwrap();
    assert_eq!(back, quiet);
}

/// A protocol that cannot run is refused, saying what to change, before any episode.
#[test]
fn bad_protocols_are_refused() {
    use ephe_envs::task::{Protocol, ProtocolEpisode};
    let task = Task::cartpole();
    let p = [10.0, 11.1, 66.3, 17.2];
    let one = |start: Option<Vec<f64>>| ProtocolEpisode { start, seed: 0 };
    let cases = [
        (Vec::new(), 0, "no episodes"),
        (vec![one(None)], 2, "success_min = 2"),
        (vec![one(Some(vec![0.0; 3]))], 1, "starts from 3 values"),
        (
            vec![one(Some(vec![0.0, f64::NAN, 0.0, 0.0]))],
            1,
            "must be finite",
        ),
    ];
    for (episodes, success_min, says) in cases {
        let protocol = Protocol {
            episodes,
            quiet: false,
            success_min,
        };
        for e in [
            task.evaluate_with(&p, &protocol).unwrap_err(),
            task.evaluate_batch_with(&p, &protocol).unwrap_err(),
        ] {
            assert!(e.to_string().contains(says), "{e}");
        }
    }
}

/// Each task's own protocol as a value, pinned to TASKS.md: the pendulum's 10 starts at
/// rest, the cart-pole's 10 starts without noise, the robot's 10 noisy episodes from rest
/// with the seeds ROBOT_EVAL_SEED + k; 9 of 10 to succeed.
#[test]
fn each_tasks_own_protocol_is_tasks_md() {
    use ephe_envs::task::{EVAL_SUCCESS_MIN, ROBOT_EVAL_SEED};
    use std::f64::consts::PI;
    let pendulum = Task::pendulum().protocol();
    let cartpole = Task::cartpole().protocol();
    let robot = Task::robot().protocol();
    for p in [&pendulum, &cartpole, &robot] {
        assert_eq!((p.episodes.len(), p.success_min), (10, EVAL_SUCCESS_MIN));
    }
    assert!(!pendulum.quiet && cartpole.quiet && !robot.quiet);
    for k in 0..10 {
        let phi0 = -PI + (k as f64 + 0.5) * 2.0 * PI / 10.0;
        assert_eq!(pendulum.episodes[k].start, Some(vec![phi0, 0.0]));
        assert_eq!(pendulum.episodes[k].seed, 0);
        let (x0, theta0) = (-0.45 + 0.1 * k as f64, -0.18 + 0.04 * ((3 * k) % 10) as f64);
        assert_eq!(cartpole.episodes[k].start, Some(vec![x0, 0.0, theta0, 0.0]));
        assert_eq!(cartpole.episodes[k].seed, 0);
        assert_eq!(robot.episodes[k].start, None);
        assert_eq!(robot.episodes[k].seed, ROBOT_EVAL_SEED + k as u64);
    }
}
