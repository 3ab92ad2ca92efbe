//! The generic environment and policy traits: the paper's tasks through the generic
//! rollout give the bits of `Task::episode`, and a user's own environment is optimised
//! through the public API by every method.

use ephe::runner::{Parallel, Runner, StopRules};
use ephe::{CmaesConfig, EpheConfig, FdConfig, MethodConfig, Optimizer, PgpeConfig, Weights};
use ephe_envs::generic::{
    EpisodicEnv, Linear, ParamPolicy, Rbf, ScalarAction, Switching, Transition, evaluate, rollout,
};
use ephe_envs::{CartPole, CartPoleConfig, Pendulum, PendulumConfig, Robot, RobotConfig, Task};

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
