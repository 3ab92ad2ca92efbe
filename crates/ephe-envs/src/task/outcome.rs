//! What an episode and an evaluation give.

use super::EVAL_SUCCESS_MIN;
use serde::{Deserialize, Serialize};

/// Why an episode ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EndReason {
    /// The task's termination rule fired.
    Terminated,
    /// The step limit was reached.
    Truncated,
}

/// One row per step: the state before the step, what the controller saw, what it did.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Trajectory {
    /// x_t, the true state before step t.
    pub states: Vec<Vec<f64>>,
    /// The observation from which the action of step t was computed.
    pub observations: Vec<Vec<f64>>,
    /// u_t as applied (after saturation by the policy).
    pub actions: Vec<f64>,
    /// r_t.
    pub rewards: Vec<f64>,
    /// The controller's mode at step t (robot: 0 stabilizer, 1 CPG).
    pub modes: Vec<u8>,
    /// The state after the last step.
    pub final_state: Vec<f64>,
}

/// The outcome of one episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Episode {
    /// R = sum of the rewards, in (0, max_steps].
    pub ret: f64,
    /// Steps taken.
    pub steps: usize,
    /// Why it ended.
    pub end: EndReason,
    /// Success by the task's rule (see [`Task::episode`](crate::Task::episode)).
    pub success: bool,
    /// The trajectory, when requested.
    pub trajectory: Option<Trajectory>,
}

/// The outcome of a task's evaluation protocol.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    /// The return of each evaluation episode.
    pub returns: Vec<f64>,
    /// Their mean.
    pub mean: f64,
    /// How many episodes succeeded.
    pub successes: usize,
    /// At least the protocol's `success_min` episodes succeeded (9 of the 10 of each task's
    /// own protocol: the robot's Table 1 rule, used for all).
    pub success: bool,
}

impl Evaluation {
    /// The evaluation made of these episodes: their returns, mean and successes, a success
    /// when at least 9 of them succeeded.
    pub fn of(episodes: &[Episode]) -> Evaluation {
        Evaluation::with_threshold(episodes, EVAL_SUCCESS_MIN)
    }

    /// [`Evaluation::of`] with a success when at least `success_min` episodes succeeded. Of
    /// no episodes at all the mean is NaN ([`Task::check_protocol`](crate::Task::check_protocol)
    /// refuses a protocol without episodes).
    pub fn with_threshold(episodes: &[Episode], success_min: usize) -> Evaluation {
        let returns: Vec<f64> = episodes.iter().map(|e| e.ret).collect();
        let successes = episodes.iter().filter(|e| e.success).count();
        Evaluation {
            mean: returns.iter().sum::<f64>() / returns.len() as f64,
            returns,
            successes,
            success: successes >= success_min,
        }
    }
}
