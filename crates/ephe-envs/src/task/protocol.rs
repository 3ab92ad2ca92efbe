//! Each task's deterministic evaluation protocol (TASKS.md).

use super::episode::Start;
use super::{Episode, Evaluation, Task};
use crate::cartpole::CartPoleConfig;
use crate::error::EnvError;
use std::f64::consts::PI;

/// Start k of the pendulum's evaluation: phi0_k = -pi + (k + 0.5) 2 pi / 10, at rest.
pub(crate) fn pendulum_eval_start(k: usize) -> [f64; 2] {
    [
        -PI + (k as f64 + 0.5) * 2.0 * PI / EVAL_EPISODES as f64,
        0.0,
    ]
}

/// Start k of the cart-pole's evaluation: x0_k = -0.45 + 0.1 k,
/// theta0_k = -0.18 + 0.04 ((3k) mod 10), at rest.
pub(crate) fn cartpole_eval_start(k: usize) -> [f64; 4] {
    let x0 = -0.45 + 0.1 * k as f64;
    let theta0 = -0.18 + 0.04 * ((3 * k) % 10) as f64;
    [x0, 0.0, theta0, 0.0]
}

/// Number of episodes of each evaluation protocol.
pub const EVAL_EPISODES: usize = 10;
/// Episodes that must succeed for the policy to count as a success.
pub const EVAL_SUCCESS_MIN: usize = 9;
/// The robot's evaluation episodes use the noise seeds `ROBOT_EVAL_SEED + k`, fixed so that
/// the same parameters always get the same evaluation \[C\].
pub const ROBOT_EVAL_SEED: u64 = 0x0E7A_1000;
/// The pendulum's success rule \[C\]: not terminated, and |phi| below this \[rad\] in each of
/// the last [`PENDULUM_SUCCESS_WINDOW`] pre-step states (upright at the end).
pub const PENDULUM_SUCCESS_ANGLE: f64 = 0.2;
/// See [`PENDULUM_SUCCESS_ANGLE`].
pub const PENDULUM_SUCCESS_WINDOW: usize = 100;

impl Task {
    /// The task's deterministic evaluation protocol (TASKS.md):
    /// pendulum, the 10 starts phi0_k = -pi + (k + 0.5) 2 pi / 10 at rest;
    /// cart-pole, noise off, x0_k = -0.45 + 0.1 k, theta0_k = -0.18 + 0.04 ((3k) mod 10);
    /// robot, 10 noisy episodes from the rest state with the fixed noise seeds
    /// `ROBOT_EVAL_SEED + k`.
    ///
    /// # Errors
    /// Those of [`Task::check_params`].
    pub fn evaluate(&self, params: &[f64]) -> Result<Evaluation, EnvError> {
        self.check_params(params)?;
        let episodes: Vec<Episode> = match self {
            Task::Pendulum(_) => (0..EVAL_EPISODES)
                .map(|k| self.run(params, 0, Start::At(&pendulum_eval_start(k)), false))
                .collect(),
            Task::Cartpole(c) => {
                let quiet = Task::Cartpole(CartPoleConfig {
                    noise_xdot: 0.0,
                    noise_thetadot: 0.0,
                    ..c.clone()
                });
                (0..EVAL_EPISODES)
                    .map(|k| quiet.run(params, 0, Start::At(&cartpole_eval_start(k)), false))
                    .collect()
            }
            Task::Robot(_) => (0..EVAL_EPISODES as u64)
                .map(|k| self.run(params, ROBOT_EVAL_SEED + k, Start::Random, false))
                .collect(),
        };
        Ok(Evaluation::of(&episodes))
    }
}
