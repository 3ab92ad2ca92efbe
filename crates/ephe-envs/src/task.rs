//! A task: environment + policy + horizon as one black box, and its evaluation protocol.

use crate::cartpole::{CartPole, CartPoleConfig};
use crate::controller::{PARAM_NAMES, SwitchingController};
use crate::env::Env;
use crate::error::EnvError;
use crate::pendulum::{Pendulum, PendulumConfig, wrap_angle};
use crate::policy::{LinearPolicy, Policy, RBF_GRID, RbfPolicy};
use crate::robot::{Robot, RobotConfig};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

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
/// the other keys being the environment's config.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "task", rename_all = "lowercase")]
pub enum Task {
    /// Pendulum swing-up with the 16x16 RBF policy (256 parameters).
    Pendulum(PendulumConfig),
    /// Cart-pole with the linear policy (4 parameters).
    Cartpole(CartPoleConfig),
    /// The smartphone robot with the switching controller (7 parameters).
    Robot(RobotConfig),
}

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
    /// Success by the task's rule (see [`Task::episode`]).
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
    /// At least 9 of the 10 episodes succeeded (the robot's Table 1 rule, used for all).
    pub success: bool,
}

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

impl Evaluation {
    /// The evaluation made of these episodes: their returns, mean and successes.
    pub fn of(episodes: &[Episode]) -> Evaluation {
        let returns: Vec<f64> = episodes.iter().map(|e| e.ret).collect();
        let successes = episodes.iter().filter(|e| e.success).count();
        Evaluation {
            mean: returns.iter().sum::<f64>() / returns.len() as f64,
            returns,
            successes,
            success: successes >= EVAL_SUCCESS_MIN,
        }
    }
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

/// Running statistics of one rollout.
struct Rollout {
    ret: f64,
    steps: usize,
    end: EndReason,
    /// Every pre-step state in the final window satisfied the task's predicate.
    window_ok: bool,
    final_state: Vec<f64>,
}

/// Runs one episode from observation `obs` until termination or truncation.
///
/// `window` and `ok` define the success window: `window_ok` is true when every pre-step
/// state x_t with t >= max_steps - window satisfies `ok` and the episode reached max_steps.
fn rollout<E: Env, P: Policy>(
    env: &mut E,
    policy: &mut P,
    mut obs: E::Obs,
    max_steps: usize,
    window: usize,
    ok: impl Fn(&E::Obs) -> bool,
    mut record: Option<&mut Trajectory>,
) -> Rollout {
    policy.reset();
    let window_start = max_steps.saturating_sub(window);
    let mut ret = 0.0;
    let mut window_ok = true;
    loop {
        let t = env.steps();
        let state = env.state();
        if t >= window_start && !ok(&state) {
            window_ok = false;
        }
        let u = policy.act(obs.as_ref());
        let step = env.step(u);
        ret += step.reward;
        if let Some(tr) = record.as_deref_mut() {
            tr.states.push(state.as_ref().to_vec());
            tr.observations.push(obs.as_ref().to_vec());
            tr.actions.push(u);
            tr.rewards.push(step.reward);
            tr.modes.push(policy.mode());
        }
        obs = step.observation;
        if step.terminated || step.truncated {
            let final_state = env.state().as_ref().to_vec();
            if let Some(tr) = record.as_deref_mut() {
                tr.final_state = final_state.clone();
            }
            return Rollout {
                ret,
                steps: env.steps(),
                end: if step.terminated {
                    EndReason::Terminated
                } else {
                    EndReason::Truncated
                },
                window_ok: window_ok && !step.terminated,
                final_state,
            };
        }
    }
}

/// How an episode starts.
#[derive(Debug, Clone, Copy)]
enum Start<'a> {
    /// Draw the start from the seed.
    Random,
    /// Start from this true state.
    At(&'a [f64]),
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

    /// Checks a parameter vector's length and finiteness.
    pub fn check_params(&self, params: &[f64]) -> Result<(), EnvError> {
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

    /// One training episode: every random draw (start state, dynamics noise, observation
    /// noise) comes from `seed` alone.
    ///
    /// Success rules: pendulum \[C\], upright (|phi| < 0.2 rad) in each of the last 100
    /// pre-step states and not terminated; cart-pole \[P\], all steps run and the final state
    /// in the target region |x|, |theta| <= 0.05; robot \[C\], |phi| < 10 deg in each of the
    /// states x_900 ... x_999.
    pub fn episode(&self, params: &[f64], seed: u64) -> Result<Episode, EnvError> {
        self.check_params(params)?;
        Ok(self.run(params, seed, Start::Random, false))
    }

    /// Like [`episode`](Task::episode), with the trajectory recorded.
    pub fn episode_recorded(&self, params: &[f64], seed: u64) -> Result<Episode, EnvError> {
        self.check_params(params)?;
        Ok(self.run(params, seed, Start::Random, true))
    }

    /// An episode from a given true state (its length must be the state's), recorded or
    /// not; `seed` drives the noise.
    pub fn episode_from(
        &self,
        params: &[f64],
        state: &[f64],
        seed: u64,
        record: bool,
    ) -> Result<Episode, EnvError> {
        self.check_params(params)?;
        if state.len() != self.state_names().len() {
            return Err(EnvError::LengthMismatch {
                what: "start state components (one per state variable)",
                expected: self.state_names().len(),
                found: state.len(),
            });
        }
        Ok(self.run(params, seed, Start::At(state), record))
    }

    fn run(&self, params: &[f64], seed: u64, start: Start<'_>, record: bool) -> Episode {
        let mut traj = record.then(Trajectory::default);
        let (r, success) = match self {
            Task::Pendulum(c) => {
                let mut env = Pendulum::new(c.clone());
                let obs = match start {
                    Start::Random => env.reset(seed),
                    Start::At(s) => env.reset_to([s[0], s[1]], seed),
                };
                let mut policy = RbfPolicy::new(params, c.max_torque);
                let r = rollout(
                    &mut env,
                    &mut policy,
                    obs,
                    c.max_steps,
                    PENDULUM_SUCCESS_WINDOW,
                    |x| wrap_angle(x[0]).abs() < PENDULUM_SUCCESS_ANGLE,
                    traj.as_mut(),
                );
                let ok = r.window_ok && r.end == EndReason::Truncated;
                (r, ok)
            }
            Task::Cartpole(c) => {
                let mut env = CartPole::new(c.clone());
                let obs = match start {
                    Start::Random => env.reset(seed),
                    Start::At(s) => env.reset_to([s[0], s[1], s[2], s[3]], seed),
                };
                let mut policy = LinearPolicy::new(params);
                let r = rollout(
                    &mut env,
                    &mut policy,
                    obs,
                    c.max_steps,
                    0,
                    |_| true,
                    traj.as_mut(),
                );
                let fs = [
                    r.final_state[0],
                    r.final_state[1],
                    r.final_state[2],
                    r.final_state[3],
                ];
                let ok = r.end == EndReason::Truncated && env.in_target(&fs);
                (r, ok)
            }
            Task::Robot(c) => {
                let mut env = Robot::new(c.clone());
                let obs = match start {
                    Start::Random => env.reset(seed),
                    Start::At(s) => env.reset_to([s[0], s[1], s[2], s[3]], seed),
                };
                let mut policy = SwitchingController::new(params, c.dt, c.max_torque);
                let limit = c.success_angle_deg.to_radians();
                let r = rollout(
                    &mut env,
                    &mut policy,
                    obs,
                    c.max_steps,
                    c.success_window,
                    |x| x[0].abs() < limit,
                    traj.as_mut(),
                );
                let ok = r.window_ok;
                (r, ok)
            }
        };
        Episode {
            ret: r.ret,
            steps: r.steps,
            end: r.end,
            success,
            trajectory: traj,
        }
    }

    /// The task's deterministic evaluation protocol (TASKS.md):
    /// pendulum, the 10 starts phi0_k = -pi + (k + 0.5) 2 pi / 10 at rest;
    /// cart-pole, noise off, x0_k = -0.45 + 0.1 k, theta0_k = -0.18 + 0.04 ((3k) mod 10);
    /// robot, 10 noisy episodes from the rest state with the fixed noise seeds
    /// `ROBOT_EVAL_SEED + k`.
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
