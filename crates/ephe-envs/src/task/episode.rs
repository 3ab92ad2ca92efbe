//! One episode of a task: the environment, the task's policy and its success rule.

use super::{
    EndReason, Episode, PENDULUM_SUCCESS_ANGLE, PENDULUM_SUCCESS_WINDOW, Task, Trajectory,
};
use crate::cartpole::CartPole;
use crate::controller::SwitchingController;
use crate::env::Env;
use crate::error::EnvError;
use crate::pendulum::{Pendulum, wrap_angle};
use crate::policy::{LinearPolicy, Policy, RbfPolicy};
use crate::robot::Robot;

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
pub(super) enum Start<'a> {
    /// Draw the start from the seed.
    Random,
    /// Start from this true state.
    At(&'a [f64]),
}

impl Task {
    /// One training episode: every random draw (start state, dynamics noise, observation
    /// noise) comes from `seed` alone.
    ///
    /// Success rules: pendulum \[C\], upright (|phi| < 0.2 rad) in each of the last 100
    /// pre-step states and not terminated; cart-pole \[P\], all steps run and the final state
    /// in the target region |x|, |theta| <= 0.05; robot \[C\], |phi| < 10 deg in each of the
    /// states x_900 ... x_999.
    ///
    /// # Errors
    /// [`EnvError::ParamCount`] or [`EnvError::NonFiniteParam`] for a parameter vector of the wrong
    /// length or with a value that is not finite.
    pub fn episode(&self, params: &[f64], seed: u64) -> Result<Episode, EnvError> {
        self.check_params(params)?;
        Ok(self.run(params, seed, Start::Random, false))
    }

    /// Like [`episode`](Task::episode), with the trajectory recorded.
    ///
    /// # Errors
    /// Those of [`episode`](Task::episode).
    pub fn episode_recorded(&self, params: &[f64], seed: u64) -> Result<Episode, EnvError> {
        self.check_params(params)?;
        Ok(self.run(params, seed, Start::Random, true))
    }

    /// An episode from a given true state (its length must be the state's), recorded or
    /// not; `seed` drives the noise.
    ///
    /// # Errors
    /// Those of [`episode`](Task::episode); [`EnvError::LengthMismatch`] for a start state
    /// that does not have one value per state variable.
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

    pub(super) fn run(&self, params: &[f64], seed: u64, start: Start<'_>, record: bool) -> Episode {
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
}
