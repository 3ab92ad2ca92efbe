//! The generic environment and policy traits: the paper's tasks through the generic
//! rollout give the bits of `Task::episode`, and a user's own environment is optimised
//! through the public API by every method.

use ephe::runner::{Parallel, Runner, StopRules};
use ephe::{CmaesConfig, EpheConfig, FdConfig, MethodConfig, Optimizer, PgpeConfig, Weights};
use ephe_envs::generic::{
    EpisodicEnv, Linear, ParamPolicy, Rbf, ScalarAction, Switching, Transition, Watch,
    check_protocol, evaluate, evaluate_protocol, rollout, run_episode,
};
use ephe_envs::{
    CartPole, CartPoleConfig, EnvError, Pendulum, PendulumConfig, Protocol, ProtocolEpisode, Robot,
    RobotConfig, Task,
};

#[test]
fn the_paper_tasks_through_the_generic_rollout_give_task_episode_bits() {
    let lqr = [10.0, 11.1, 66.3, 17.2];
    let robot: Vec<f64> =
        serde_json::from_str(include_str!("fixtures/robot_standing.json")).unwrap();
    let pendulum: Vec<f64> = (0..256)
        .map(|i| ((i * 37) % 11) as f64 * 0.3 - 1.5)
        .collect();
    for seed in [0u64, 1, 42, 9_999] {
        let c = CartPoleConfig::default();
        let mut env = ScalarAction(CartPole::new(c.clone()));
        let mut policy = Linear::new(4, 1).with_bias(false);
        let g = rollout(&mut env, &mut policy, &lqr, seed, usize::MAX).unwrap();
        let e = Task::Cartpole(c).episode(&lqr, seed).unwrap();
        assert_eq!((g.ret.to_bits(), g.steps), (e.ret.to_bits(), e.steps));

        let c = RobotConfig::default();
        let mut env = ScalarAction(Robot::new(c.clone()));
        let mut policy = Switching::new(c.dt, c.max_torque);
        let g = rollout(&mut env, &mut policy, &robot, seed, usize::MAX).unwrap();
        let e = Task::Robot(c).episode(&robot, seed).unwrap();
        assert_eq!((g.ret.to_bits(), g.steps), (e.ret.to_bits(), e.steps));

        let c = PendulumConfig::default();
        let mut env = ScalarAction(Pendulum::new(c.clone()));
        let mut policy = Rbf::new(c.max_torque);
        let g = rollout(&mut env, &mut policy, &pendulum, seed, usize::MAX).unwrap();
        let e = Task::Pendulum(c).episode(&pendulum, seed).unwrap();
        assert_eq!((g.ret.to_bits(), g.steps), (e.ret.to_bits(), e.steps));
    }
    // The parameter names are the tasks'.
    assert_eq!(
        Switching::new(0.01, 1.0).param_names(),
        Task::robot().param_names()
    );
    assert_eq!(Rbf::new(5.0).dim(), Task::pendulum().dim());
}

/// A user's own task: a point mass in the plane, pushed by a 2-D force clipped to
/// [-1, 1]; reward -|x|^2 - 0.01 |u|^2 per step, 100 steps, started at a seeded point.
struct PointMass {
    x: [f64; 2],
    v: [f64; 2],
    t: usize,
}

impl EpisodicEnv for PointMass {
    fn observation_dim(&self) -> usize {
        4
    }
    fn action_dim(&self) -> usize {
        2
    }
    fn reset(&mut self, seed: u64, obs: &mut [f64]) {
        let a = (seed % 628) as f64 / 100.0;
        (self.x, self.v, self.t) = ([2.0 * a.cos(), 2.0 * a.sin()], [0.0; 2], 0);
        obs.copy_from_slice(&[self.x[0], self.x[1], 0.0, 0.0]);
    }
    fn step(&mut self, u: &[f64], obs: &mut [f64]) -> Transition {
        let dt = 0.05;
        for ((x, v), u) in self.x.iter_mut().zip(&mut self.v).zip(u) {
            *v += dt * u;
            *x += dt * *v;
        }
        self.t += 1;
        obs.copy_from_slice(&[self.x[0], self.x[1], self.v[0], self.v[1]]);
        let cost = self.x[0].powi(2) + self.x[1].powi(2) + 0.01 * (u[0].powi(2) + u[1].powi(2));
        Transition {
            reward: -cost,
            terminated: false,
            truncated: self.t == 100,
        }
    }
}

fn point_return(params: &[f64], seed: u64) -> f64 {
    let mut env = PointMass {
        x: [0.0; 2],
        v: [0.0; 2],
        t: 0,
    };
    let mut policy = Linear::new(4, 2).with_clip(-1.0, 1.0);
    rollout(&mut env, &mut policy, params, seed, 1000)
        .unwrap()
        .ret
}

#[test]
fn a_users_environment_is_optimised_by_every_method() {
    let dim = Linear::new(4, 2).dim();
    assert_eq!(dim, 10);
    let start = vec![0.0; dim];
    let seeds: Vec<u64> = (0..10).map(|k| 100 + 61 * k).collect();
    let score = |p: &[f64]| {
        let mut env = PointMass {
            x: [0.0; 2],
            v: [0.0; 2],
            t: 0,
        };
        let mut policy = Linear::new(4, 2).with_clip(-1.0, 1.0);
        evaluate(&mut env, &mut policy, p, &seeds, 1000).unwrap()
    };
    let idle = score(&start);
    let methods = [
        MethodConfig::Ephe(EpheConfig::new(start.clone(), 1.0).weights(Weights::Rank)),
        MethodConfig::EpheFull(
            EpheConfig::new(start.clone(), 1.0)
                .population(40)
                .elite(20)
                .weights(Weights::Rank),
        ),
        MethodConfig::Pgpe(
            PgpeConfig::new(start.clone(), 1.0)
                .learning_rate_mean(1e-3)
                .learning_rate_std(1e-4),
        ),
        MethodConfig::Fd(FdConfig::new(start.clone(), 0.5, 1e-3)),
        MethodConfig::Cmaes(CmaesConfig::new(start.clone(), 1.0)),
    ];
    for config in methods {
        let name = config.name();
        let mut opt = config.with_seed(3).build().unwrap();
        Runner::new(&mut opt)
            .stop(StopRules::generations(40))
            .run(&mut Parallel(|p: &[f64], c: ephe::EvalContext| {
                point_return(p, c.seed)
            }))
            .unwrap();
        let learned = score(opt.mean());
        // Idle, the mass stays 2 away: -400. Measured after 40 generations: EPHE -87.5,
        // full-covariance EPHE -104.5, PGPE -84.7, FD -96.9, CMA-ES -78.7; each must cut
        // the cost to below 35 % of idle.
        assert!(idle < -350.0, "{idle}");
        assert!(learned > 0.35 * idle, "{name}: {learned} vs idle {idle}");
    }
}

/// A drifting point on a line that declares what a protocol may ask: a start state, a
/// quiet mode (no drift noise) and a success rule (ending within 0.1 of the origin).
struct Drift {
    x: f64,
    t: usize,
    noisy: bool,
    noise: u64,
}

impl Drift {
    fn new() -> Self {
        Drift {
            x: 0.0,
            t: 0,
            noisy: true,
            noise: 0,
        }
    }
}

impl EpisodicEnv for Drift {
    fn observation_dim(&self) -> usize {
        1
    }
    fn action_dim(&self) -> usize {
        1
    }
    fn reset(&mut self, seed: u64, obs: &mut [f64]) {
        let start = [0.5 + (seed % 4) as f64];
        self.reset_to(&start, seed, obs).unwrap();
    }
    fn step(&mut self, u: &[f64], obs: &mut [f64]) -> Transition {
        // The noise: +-0.01 by the seed's bits, one per step.
        let kick = if self.noisy {
            if (self.noise >> (self.t % 64)) & 1 == 1 {
                0.01
            } else {
                -0.01
            }
        } else {
            0.0
        };
        self.x += 0.2 * u[0].clamp(-1.0, 1.0) + kick;
        self.t += 1;
        obs[0] = self.x;
        Transition {
            reward: -self.x.abs(),
            terminated: false,
            truncated: self.t == 30,
        }
    }
    fn state_dim(&self) -> usize {
        1
    }
    fn reset_to(&mut self, state: &[f64], seed: u64, obs: &mut [f64]) -> Result<(), EnvError> {
        (self.x, self.t, self.noise) = (state[0], 0, seed.wrapping_mul(0x9E37_79B9_7F4A_7C15));
        obs[0] = self.x;
        Ok(())
    }
    fn set_quiet(&mut self, quiet: bool) -> Result<(), EnvError> {
        self.noisy = !quiet;
        Ok(())
    }
    fn success(&self) -> Option<bool> {
        Some(self.x.abs() < 0.1)
    }
}

#[test]
fn a_users_environment_runs_a_protocol_of_starts_seeds_quiet_and_successes() {
    let mut policy = Linear::new(1, 1).with_bias(false);
    let protocol = |starts: &[Option<f64>], quiet: bool, success_min: usize| Protocol {
        episodes: starts
            .iter()
            .enumerate()
            .map(|(k, s)| ProtocolEpisode {
                start: s.map(|x| vec![x]),
                seed: 7 + k as u64,
            })
            .collect(),
        quiet,
        success_min,
    };
    let starts = [Some(0.05), Some(3.0), None, Some(-0.5)];
    // The gain -5 drives every start to 0 within 30 steps; the gain 0 leaves it in place.
    let good = evaluate_protocol(
        &mut Drift::new(),
        &mut policy,
        &[-5.0],
        &protocol(&starts, true, 4),
        1000,
    )
    .unwrap();
    assert_eq!((good.successes, good.success), (4, true));
    let idle = evaluate_protocol(
        &mut Drift::new(),
        &mut policy,
        &[0.0],
        &protocol(&starts, true, 1),
        1000,
    )
    .unwrap();
    // Quiet and idle: only the start at 0.05 ends near 0, and each return is -30 |x0|.
    assert_eq!((idle.successes, idle.success), (1, true));
    for (r, x0) in idle
        .returns
        .iter()
        .zip([0.05, 3.0, 0.5 + (9 % 4) as f64, -0.5])
    {
        assert!((r + 30.0 * f64::abs(x0)).abs() < 1e-9, "{r} from {x0}");
    }
    // The episodes are those of the one loop, started as the protocol says.
    let mut env = Drift::new();
    let mut obs = [0.0];
    env.set_quiet(true).unwrap();
    env.reset_to(&[3.0], 8, &mut obs).unwrap();
    policy.set_params(&[-5.0]).unwrap();
    let by_hand = run_episode(&mut env, &mut policy, &mut obs, 1000, &mut ());
    assert_eq!(good.returns[1].to_bits(), by_hand.ret.to_bits());
    // Noisy episodes differ from quiet ones, and the quiet protocol left the noise on after.
    let mut env = Drift::new();
    let noisy = evaluate_protocol(
        &mut env,
        &mut policy,
        &[0.0],
        &protocol(&starts, false, 0),
        1000,
    )
    .unwrap();
    assert_ne!(noisy.returns, idle.returns);
    evaluate_protocol(
        &mut env,
        &mut policy,
        &[0.0],
        &protocol(&starts, true, 0),
        1000,
    )
    .unwrap();
    assert!(env.noisy);
}

#[test]
fn a_protocol_an_environment_cannot_run_is_refused_before_any_episode() {
    let mut policy = Linear::new(4, 2).with_clip(-1.0, 1.0);
    let mut env = PointMass {
        x: [0.0; 2],
        v: [0.0; 2],
        t: 0,
    };
    let at = |start: Option<Vec<f64>>| ProtocolEpisode { start, seed: 1 };
    let mut refused = |p: Protocol| {
        let e = evaluate_protocol(&mut env, &mut policy, &[0.0; 10], &p, 100).unwrap_err();
        assert!(matches!(e, EnvError::InvalidProtocol(_)), "{e}");
        e.to_string()
    };
    // PointMass takes no start state and has no quiet mode.
    let e = refused(Protocol {
        episodes: vec![at(None), at(Some(vec![1.0]))],
        quiet: false,
        success_min: 0,
    });
    assert!(e.contains("episode 1") && e.contains("start = None"), "{e}");
    let e = refused(Protocol {
        episodes: vec![at(None)],
        quiet: true,
        success_min: 0,
    });
    assert!(e.contains("quiet = false"), "{e}");
    let e = refused(Protocol {
        episodes: vec![],
        quiet: false,
        success_min: 0,
    });
    assert!(e.contains("no episodes"), "{e}");
    let e = refused(Protocol {
        episodes: vec![at(None)],
        quiet: false,
        success_min: 2,
    });
    assert!(e.contains("success_min = 2"), "{e}");
    assert_eq!(env.t, 0, "an episode ran");
    // A start of the wrong length, or not finite, for an environment that takes starts.
    let drift = Drift::new();
    for bad in [vec![1.0, 2.0], vec![f64::NAN]] {
        let p = Protocol {
            episodes: vec![at(Some(bad))],
            quiet: false,
            success_min: 0,
        };
        assert!(matches!(
            check_protocol(&drift, &p),
            Err(EnvError::InvalidProtocol(_))
        ));
    }
    // Without a success rule, no episode counts as a success.
    let p = Protocol {
        episodes: vec![at(None), at(None)],
        quiet: false,
        success_min: 0,
    };
    let e = evaluate_protocol(&mut env, &mut policy, &[0.0; 10], &p, 100).unwrap();
    assert_eq!((e.successes, e.success), (0, true));
}

#[test]
fn the_generic_loop_runs_the_papers_protocols_with_the_tasks_returns() {
    // The pendulum's own protocol (ten start states) and the robot's (ten seeds), through
    // the generic evaluation of the paper's environments: the same returns, bit for bit.
    let robot: Vec<f64> =
        serde_json::from_str(include_str!("fixtures/robot_standing.json")).unwrap();
    let pendulum: Vec<f64> = (0..256)
        .map(|i| ((i * 37) % 11) as f64 * 0.3 - 1.5)
        .collect();
    let task = Task::pendulum();
    let c = PendulumConfig::default();
    let g = evaluate_protocol(
        &mut ScalarAction(Pendulum::new(c.clone())),
        &mut Rbf::new(c.max_torque),
        &pendulum,
        &task.protocol(),
        usize::MAX,
    )
    .unwrap();
    let e = task.evaluate(&pendulum).unwrap();
    assert_eq!(bits(&g.returns), bits(&e.returns));
    let task = Task::robot();
    let c = RobotConfig::default();
    let g = evaluate_protocol(
        &mut ScalarAction(Robot::new(c.clone())),
        &mut Switching::new(c.dt, c.max_torque),
        &robot,
        &task.protocol(),
        usize::MAX,
    )
    .unwrap();
    let e = task.evaluate(&robot).unwrap();
    assert_eq!(bits(&g.returns), bits(&e.returns));
    // A cart-pole episode from a given start, as the task's.
    let start = [0.1, 0.0, -0.05, 0.0];
    let lqr = [10.0, 11.1, 66.3, 17.2];
    let c = CartPoleConfig::default();
    let p = Protocol {
        episodes: vec![ProtocolEpisode {
            start: Some(start.to_vec()),
            seed: 5,
        }],
        quiet: false,
        success_min: 0,
    };
    let g = evaluate_protocol(
        &mut ScalarAction(CartPole::new(c.clone())),
        &mut Linear::new(4, 1).with_bias(false),
        &lqr,
        &p,
        usize::MAX,
    )
    .unwrap();
    let e = Task::Cartpole(c)
        .episode_from(&lqr, &start, 5, false)
        .unwrap();
    assert_eq!(g.returns[0].to_bits(), e.ret.to_bits());
}

#[test]
fn a_watch_sees_every_step_of_the_one_loop() {
    // Counting the steps and summing the rewards a watch sees gives the rollout's own.
    struct Tally(usize, f64, usize);
    impl<E: ?Sized, P: ParamPolicy + ?Sized> Watch<E, P> for Tally {
        fn before_step(&mut self, _env: &E, _observation: &[f64]) {
            self.2 += 1;
        }
        fn after_step(&mut self, _policy: &P, _action: &[f64], t: &Transition) {
            self.0 += 1;
            self.1 += t.reward;
        }
    }
    let mut env = ScalarAction(CartPole::new(CartPoleConfig::default()));
    let mut policy = Linear::new(4, 1).with_bias(false);
    policy.set_params(&[10.0, 11.1, 66.3, 17.2]).unwrap();
    let mut obs = [0.0; 4];
    env.reset(3, &mut obs);
    let mut tally = Tally(0, 0.0, 0);
    let r = run_episode(&mut env, &mut policy, &mut obs, 250, &mut tally);
    assert_eq!((r.steps, tally.0, tally.2), (250, 250, 250));
    assert_eq!(r.ret.to_bits(), tally.1.to_bits());
}

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}
