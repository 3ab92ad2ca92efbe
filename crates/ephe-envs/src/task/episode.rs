//! One episode of a task: the environment, the task's policy and its success rule.

use super::{
    EndReason, Episode, PENDULUM_SUCCESS_ANGLE, PENDULUM_SUCCESS_WINDOW, Task, Trajectory,
};
use crate::cartpole::CartPole;
use crate::env::Env;
use crate::error::EnvError;
use crate::generic::{
    self, EpisodicEnv, ParamPolicy, Rbf, Rollout, ScalarAction, Switching, Transition, Watch,
};
use crate::pendulum::{Pendulum, wrap_angle};
use crate::policy::LinearPolicy;
use crate::robot::Robot;

/// What a task's episode watches besides the return: the success window (every pre-step
/// state x_t with t >= `window_start` satisfies `ok`) and, when asked, the trajectory.
struct TaskWatch<F> {
    window_start: usize,
    ok: F,
    window_ok: bool,
    trajectory: Option<Trajectory>,
}

impl<E, P, F> Watch<ScalarAction<E>, P> for TaskWatch<F>
where
    E: Env,
    P: ParamPolicy,
    F: Fn(&E::Obs) -> bool,
{
    #[inline]
    fn before_step(&mut self, env: &ScalarAction<E>, observation: &[f64]) {
        let state = env.0.state();
        if env.0.steps() >= self.window_start && !(self.ok)(&state) {
            self.window_ok = false;
        }
        if let Some(tr) = self.trajectory.as_mut() {
            tr.states.push(state.as_ref().to_vec());
            tr.observations.push(observation.to_vec());
        }
    }

    #[inline]
    fn after_step(&mut self, policy: &P, action: &[f64], transition: &Transition) {
        if let Some(tr) = self.trajectory.as_mut() {
            tr.actions.push(action[0]);
            tr.rewards.push(transition.reward);
            tr.modes.push(policy.mode());
        }
    }
}

/// What a task's episode gave: the rollout, whether its window held (and it was not
/// terminated), the state after the last step, and the trajectory when recorded.
struct Ran<O> {
    rollout: Rollout,
    window_ok: bool,
    final_state: O,
    trajectory: Option<Trajectory>,
}

/// Runs one episode of `policy` on `env` through the one episode loop
/// ([`generic::run_episode`]), from `start`, `seed` driving its draws; the window is the
/// last `window` of `max_steps` pre-step states, judged by `ok`.
#[allow(clippy::too_many_arguments)]
fn run_task<E, P>(
    env: E,
    mut policy: P,
    seed: u64,
    start: Start<'_>,
    max_steps: usize,
    window: usize,
    ok: impl Fn(&E::Obs) -> bool,
    record: bool,
) -> Ran<E::Obs>
where
    E: Env,
    for<'a> E::Obs: TryFrom<&'a [f64]>,
    P: ParamPolicy,
{
    let mut env = ScalarAction(env);
    let mut buffer = [0.0; 4];
    let obs = &mut buffer[..env.observation_dim()];
    match start {
        Start::Random => env.reset(seed, obs),
        Start::At(s) => env
            .reset_to(s, seed, obs)
            .expect("the start state's length was checked"),
    }
    let mut watch = TaskWatch {
        window_start: max_steps.saturating_sub(window),
        ok,
        window_ok: true,
        trajectory: record.then(Trajectory::default),
    };
    // The environment truncates at its own max_steps.
    let rollout = generic::run_episode(&mut env, &mut policy, obs, usize::MAX, &mut watch);
    let final_state = env.0.state();
    if let Some(tr) = watch.trajectory.as_mut() {
        tr.final_state = final_state.as_ref().to_vec();
    }
    Ran {
        window_ok: watch.window_ok && !rollout.terminated,
        rollout,
        final_state,
        trajectory: watch.trajectory,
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
        match self {
            Task::Pendulum(c) => {
                let ran = run_task(
                    Pendulum::new(c.clone()),
                    Rbf::with_checked(params, c.max_torque),
                    seed,
                    start,
                    c.max_steps,
                    PENDULUM_SUCCESS_WINDOW,
                    |x| wrap_angle(x[0]).abs() < PENDULUM_SUCCESS_ANGLE,
                    record,
                );
                let ok = ran.window_ok;
                ran.into_episode(ok)
            }
            Task::Cartpole(c) => {
                let ran = run_task(
                    CartPole::new(c.clone()),
                    LinearPolicy::new(params),
                    seed,
                    start,
                    c.max_steps,
                    0,
                    |_| true,
                    record,
                );
                let ok = !ran.rollout.terminated && c.in_target(&ran.final_state);
                ran.into_episode(ok)
            }
            Task::Robot(c) => {
                let limit = c.success_angle_deg.to_radians();
                let ran = run_task(
                    Robot::new(c.clone()),
                    Switching::with_checked(params, c.dt, c.max_torque),
                    seed,
                    start,
                    c.max_steps,
                    c.success_window,
                    |x| x[0].abs() < limit,
                    record,
                );
                let ok = ran.window_ok;
                ran.into_episode(ok)
            }
        }
    }
}

impl<O> Ran<O> {
    /// The episode, a success or not by the task's rule.
    fn into_episode(self, success: bool) -> Episode {
        Episode {
            ret: self.rollout.ret,
            steps: self.rollout.steps,
            end: if self.rollout.terminated {
                EndReason::Terminated
            } else {
                EndReason::Truncated
            },
            success,
            trajectory: self.trajectory,
        }
    }
}
