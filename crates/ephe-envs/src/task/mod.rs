//! A task: environment + policy + horizon as one black box, and its evaluation protocol.
//!
//! - this file: which task, its names, dimensions and parameter box;
//! - [`outcome`]: what an episode or an evaluation gives;
//! - `episode`: one episode, rolled out (training episodes, recorded episodes);
//! - `protocol`: evaluation protocols as values ([`Protocol`]), and each task's own.

mod config_check;
mod episode;
pub mod outcome;
mod protocol;

pub use outcome::{EndReason, Episode, Evaluation, Trajectory};
pub use protocol::{
    EVAL_EPISODES, EVAL_SUCCESS_MIN, PENDULUM_SUCCESS_ANGLE, PENDULUM_SUCCESS_WINDOW, Protocol,
    ProtocolEpisode, ROBOT_EVAL_SEED,
};

use crate::cartpole::CartPoleConfig;
use crate::controller::PARAM_NAMES;
use crate::error::EnvError;
use crate::pendulum::PendulumConfig;
use crate::policy::RBF_GRID;
use crate::robot::RobotConfig;
use serde::{Deserialize, Serialize};

/// Which of the three tasks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TaskKind {
    /// Pendulum swing-up.
    Pendulum,
    /// Cart-pole balancing.
    Cartpole,
    /// The smartphone robot.
    Robot,
}

impl std::str::FromStr for TaskKind {
    type Err = EnvError;
    fn from_str(s: &str) -> Result<Self, EnvError> {
        match s {
            "pendulum" => Ok(TaskKind::Pendulum),
            "cartpole" => Ok(TaskKind::Cartpole),
            "robot" => Ok(TaskKind::Robot),
            other => Err(EnvError::UnknownTask(other.to_string())),
        }
    }
}

/// A task with its constants: `task = "pendulum" | "cartpole" | "robot"` in TOML and JSON,
/// the other keys being the environment's config; read, its constants are checked
/// ([`Task::check_config`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "task", rename_all = "lowercase", try_from = "TaskSpec")]
pub enum Task {
    /// Pendulum swing-up with the 16x16 RBF policy (256 parameters).
    Pendulum(PendulumConfig),
    /// Cart-pole with the linear policy (4 parameters).
    Cartpole(CartPoleConfig),
    /// The smartphone robot with the switching controller (7 parameters).
    Robot(RobotConfig),
}

/// [`Task`] as it is read, before its constants are checked.
#[derive(Deserialize)]
#[serde(tag = "task", rename_all = "lowercase")]
enum TaskSpec {
    Pendulum(PendulumConfig),
    Cartpole(CartPoleConfig),
    Robot(RobotConfig),
}

impl TryFrom<TaskSpec> for Task {
    type Error = EnvError;
    fn try_from(spec: TaskSpec) -> Result<Task, EnvError> {
        let task = match spec {
            TaskSpec::Pendulum(c) => Task::Pendulum(c),
            TaskSpec::Cartpole(c) => Task::Cartpole(c),
            TaskSpec::Robot(c) => Task::Robot(c),
        };
        task.check_config()?;
        Ok(task)
    }
}

impl Task {
    /// The pendulum with TASKS.md's constants.
    pub fn pendulum() -> Self {
        Task::Pendulum(PendulumConfig::default())
    }

    /// The cart-pole with TASKS.md's constants.
    pub fn cartpole() -> Self {
        Task::Cartpole(CartPoleConfig::default())
    }

    /// The robot with TASKS.md's constants.
    pub fn robot() -> Self {
        Task::Robot(RobotConfig::default())
    }

    /// The task with default constants for this kind.
    pub fn of_kind(kind: TaskKind) -> Self {
        match kind {
            TaskKind::Pendulum => Self::pendulum(),
            TaskKind::Cartpole => Self::cartpole(),
            TaskKind::Robot => Self::robot(),
        }
    }

    /// Which task.
    pub fn kind(&self) -> TaskKind {
        match self {
            Task::Pendulum(_) => TaskKind::Pendulum,
            Task::Cartpole(_) => TaskKind::Cartpole,
            Task::Robot(_) => TaskKind::Robot,
        }
    }

    /// The task's name.
    pub fn name(&self) -> &'static str {
        match self {
            Task::Pendulum(_) => "pendulum",
            Task::Cartpole(_) => "cartpole",
            Task::Robot(_) => "robot",
        }
    }

    /// Number of policy parameters.
    pub fn dim(&self) -> usize {
        match self {
            Task::Pendulum(_) => RBF_GRID * RBF_GRID,
            Task::Cartpole(_) => 4,
            Task::Robot(_) => 7,
        }
    }

    /// The names of the policy parameters, in order.
    pub fn param_names(&self) -> Vec<String> {
        match self {
            Task::Pendulum(_) => (0..RBF_GRID * RBF_GRID)
                .map(|k| format!("w_{}_{}", k / RBF_GRID, k % RBF_GRID))
                .collect(),
            Task::Cartpole(_) => ["k_x", "k_xdot", "k_theta", "k_thetadot"]
                .map(String::from)
                .to_vec(),
            Task::Robot(_) => PARAM_NAMES.map(String::from).to_vec(),
        }
    }

    /// The order of the parameters, spelled out for error messages.
    pub fn param_order(&self) -> String {
        match self {
            Task::Pendulum(_) => {
                "256 RBF weights w_i_j at flat index i*16 + j, i over the 16 angle centres, j over the 16 velocity centres".into()
            }
            _ => self.param_names().join(", "),
        }
    }

    /// The names of the state components.
    pub fn state_names(&self) -> &'static [&'static str] {
        match self {
            Task::Pendulum(_) => &["phi", "phidot"],
            Task::Cartpole(_) => &["x", "xdot", "theta", "thetadot"],
            Task::Robot(_) => &["phi", "phidot", "vartheta", "varthetadot"],
        }
    }

    /// Checks the task's constants ([`Task::check_config`]) and a parameter vector's length
    /// and finiteness.
    ///
    /// # Errors
    /// [`EnvError::InvalidConfig`] for a constant out of its range; [`EnvError::ParamCount`]
    /// or [`EnvError::NonFiniteParam`] for a parameter vector of the wrong length or with a
    /// value that is not finite.
    pub fn check_params(&self, params: &[f64]) -> Result<(), EnvError> {
        self.check_config()?;
        if params.len() != self.dim() {
            return Err(EnvError::ParamCount {
                task: self.name(),
                expected: self.dim(),
                found: params.len(),
                order: self.param_order(),
            });
        }
        if let Some((index, &value)) = params.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(EnvError::NonFiniteParam {
                task: self.name(),
                index,
                value,
            });
        }
        Ok(())
    }

    /// The box from which the robot's initial parameters are drawn, U(lo, hi)
    /// (TASKS.md section 3); None for the other tasks.
    pub fn parameter_box(&self) -> Option<(Vec<f64>, Vec<f64>)> {
        match self {
            Task::Robot(_) => Some((
                vec![0.0, 0.0, 0.0, 0.0, 20.0, 5.0, 0.0],
                vec![2.0, 0.3, 0.05, 0.1, 60.0, 20.0, 20.0],
            )),
            _ => None,
        }
    }
}
