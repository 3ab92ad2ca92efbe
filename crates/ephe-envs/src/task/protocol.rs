//! Evaluation protocols as values ([`Protocol`]), and each task's own (TASKS.md).

use super::episode::Start;
use super::{Episode, Evaluation, Task};
use crate::cartpole::CartPoleConfig;
use crate::error::EnvError;
use serde::{Deserialize, Serialize};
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

/// One episode of an evaluation protocol: where it starts, and the seed of its noise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProtocolEpisode {
    /// The true start state (one value per state variable, see [`Task::state_names`]), or
    /// None to draw it from `seed` as a training episode does.
    #[serde(default)]
    pub start: Option<Vec<f64>>,
    /// The episode's seed: its noise, and its start when `start` is None.
    pub seed: u64,
}

/// A deterministic evaluation protocol as a value: the episodes, whether the task's noise is
/// on, and how many episodes must succeed. [`Task::protocol`] gives each task's (TASKS.md);
/// [`Task::evaluate_with`] and [`Task::evaluate_batch_with`] run any protocol, the paper's or
/// a user's (more episodes, other starts, the robot without its sensor noise), the batched
/// path bit for bit as the scalar one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Protocol {
    /// The episodes, in order.
    pub episodes: Vec<ProtocolEpisode>,
    /// Run with the task's noise off: the cart-pole's dynamics noise, the robot's
    /// observation noise (the pendulum has none).
    #[serde(default)]
    pub quiet: bool,
    /// Episodes that must succeed for the evaluation to be a success (0: every evaluation
    /// is one).
    pub success_min: usize,
}

impl Protocol {
    /// The checks of a protocol against a state of `len` values (`state` words it for the
    /// messages, `names` names its values where it can): at least one episode,
    /// `success_min` at most their number, each start state of `len` finite values.
    pub(crate) fn check_shape(
        &self,
        len: usize,
        names: &[&str],
        state: impl Fn() -> String,
    ) -> Result<(), EnvError> {
        let bad = |what: String| Err(EnvError::InvalidProtocol(what));
        let n = self.episodes.len();
        if n == 0 {
            return bad("it has no episodes; give at least one".into());
        }
        if self.success_min > n {
            return bad(format!(
                "success_min = {} is more than its {n} episodes; lower it",
                self.success_min
            ));
        }
        for (k, e) in self.episodes.iter().enumerate() {
            if let Some(s) = &e.start {
                if s.len() != len {
                    return bad(format!(
                        "episode {k} starts from {} values; {}",
                        s.len(),
                        state()
                    ));
                }
                if let Some(i) = s.iter().position(|v| !v.is_finite()) {
                    let name = names.get(i).map_or(format!("value {i}"), |n| n.to_string());
                    return bad(format!(
                        "episode {k}'s start {name} is {}; every value must be finite",
                        s[i]
                    ));
                }
            }
        }
        Ok(())
    }
}

impl Task {
    /// The task's deterministic evaluation protocol (TASKS.md):
    /// pendulum, the 10 starts phi0_k = -pi + (k + 0.5) 2 pi / 10 at rest;
    /// cart-pole, noise off, x0_k = -0.45 + 0.1 k, theta0_k = -0.18 + 0.04 ((3k) mod 10);
    /// robot, 10 noisy episodes from the rest state with the fixed noise seeds
    /// `ROBOT_EVAL_SEED + k`. At least 9 of the 10 must succeed.
    pub fn protocol(&self) -> Protocol {
        let at = |state: Vec<f64>| ProtocolEpisode {
            start: Some(state),
            seed: 0,
        };
        let (episodes, quiet) = match self {
            Task::Pendulum(_) => (
                (0..EVAL_EPISODES)
                    .map(|k| at(pendulum_eval_start(k).to_vec()))
                    .collect(),
                false,
            ),
            Task::Cartpole(_) => (
                (0..EVAL_EPISODES)
                    .map(|k| at(cartpole_eval_start(k).to_vec()))
                    .collect(),
                true,
            ),
            Task::Robot(_) => (
                (0..EVAL_EPISODES as u64)
                    .map(|k| ProtocolEpisode {
                        start: None,
                        seed: ROBOT_EVAL_SEED + k,
                    })
                    .collect(),
                false,
            ),
        };
        Protocol {
            episodes,
            quiet,
            success_min: EVAL_SUCCESS_MIN,
        }
    }

    /// The task with its noise off (see [`Protocol::quiet`]).
    pub fn quiet(&self) -> Task {
        match self {
            Task::Pendulum(_) => self.clone(),
            Task::Cartpole(c) => Task::Cartpole(CartPoleConfig {
                noise_xdot: 0.0,
                noise_thetadot: 0.0,
                ..c.clone()
            }),
            Task::Robot(c) => Task::Robot(crate::robot::RobotConfig {
                observation_noise: 0.0,
                ..c.clone()
            }),
        }
    }

    /// Checks a protocol against this task: at least one episode, `success_min` at most
    /// their number, each start state of the task's length and finite.
    ///
    /// # Errors
    /// [`EnvError::InvalidProtocol`] saying what to change.
    pub fn check_protocol(&self, protocol: &Protocol) -> Result<(), EnvError> {
        let names = self.state_names();
        protocol.check_shape(names.len(), names, || {
            format!(
                "the {} task's state has {} ({})",
                self.name(),
                names.len(),
                names.join(", ")
            )
        })
    }

    /// The task that runs `protocol` on `params` (quiet or not), once both are checked: the
    /// scalar and the batched evaluation start here.
    pub(crate) fn for_protocol(
        &self,
        params: &[f64],
        protocol: &Protocol,
    ) -> Result<Task, EnvError> {
        self.check_params(params)?;
        self.check_protocol(protocol)?;
        Ok(if protocol.quiet {
            self.quiet()
        } else {
            self.clone()
        })
    }

    /// The task's own evaluation protocol ([`Task::protocol`]).
    ///
    /// # Errors
    /// Those of [`Task::check_params`].
    pub fn evaluate(&self, params: &[f64]) -> Result<Evaluation, EnvError> {
        self.evaluate_with(params, &self.protocol())
    }

    /// An evaluation by `protocol`, one episode after the other.
    ///
    /// # Errors
    /// Those of [`Task::check_params`] and [`Task::check_protocol`]; nothing is run then.
    pub fn evaluate_with(
        &self,
        params: &[f64],
        protocol: &Protocol,
    ) -> Result<Evaluation, EnvError> {
        let task = self.for_protocol(params, protocol)?;
        let episodes: Vec<Episode> = protocol
            .episodes
            .iter()
            .map(|e| match &e.start {
                Some(s) => task.run(params, e.seed, Start::At(s), false),
                None => task.run(params, e.seed, Start::Random, false),
            })
            .collect();
        Ok(Evaluation::with_threshold(&episodes, protocol.success_min))
    }
}
