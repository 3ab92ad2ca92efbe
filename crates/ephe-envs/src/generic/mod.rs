//! Your own task: an episodic environment with vector observations and actions
//! ([`EpisodicEnv`]), a policy built from a parameter vector ([`ParamPolicy`]), and the
//! episode between them ([`rollout`]), evaluated by seeds ([`evaluate`]) or by a
//! [`Protocol`](crate::Protocol) of start states, seeds and a success count
//! ([`evaluate_protocol`]). The paper's tasks are environments of this kind
//! ([`ScalarAction`] adapts them) and their policies are policies of this kind: the one
//! episode loop here ([`run_episode`]) is the one [`Task::episode`](crate::Task::episode)
//! runs, its success windows and recorded trajectories being [`Watch`]es of it.
//!
//! ```
//! use ephe_envs::generic::{EpisodicEnv, Linear, Transition, rollout};
//! /// A point on a line, pushed by the action; reward -x^2 per step, 50 steps.
//! struct Point { x: f64, t: usize }
//! impl EpisodicEnv for Point {
//!     fn observation_dim(&self) -> usize { 1 }
//!     fn action_dim(&self) -> usize { 1 }
//!     fn reset(&mut self, seed: u64, obs: &mut [f64]) {
//!         (self.x, self.t) = (1.0 + (seed % 3) as f64, 0);
//!         obs[0] = self.x;
//!     }
//!     fn step(&mut self, action: &[f64], obs: &mut [f64]) -> Transition {
//!         self.x += 0.1 * action[0];
//!         self.t += 1;
//!         obs[0] = self.x;
//!         Transition { reward: -self.x * self.x, terminated: false, truncated: self.t == 50 }
//!     }
//! }
//! let mut policy = Linear::new(1, 1).with_bias(false).with_clip(-1.0, 1.0);
//! let pushed_back = rollout(&mut Point { x: 0.0, t: 0 }, &mut policy, &[-2.0], 4, 1000)?;
//! let idle = rollout(&mut Point { x: 0.0, t: 0 }, &mut policy, &[0.0], 4, 1000)?;
//! assert!(pushed_back.ret > idle.ret && pushed_back.steps == 50);
//! # Ok::<(), ephe_envs::EnvError>(())
//! ```

mod policies;
mod protocol;

pub use policies::{Linear, Rbf, Switching};
pub use protocol::{check_protocol, evaluate_protocol};

use crate::env::Env;
use crate::error::EnvError;

/// What one step gives besides the next observation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transition {
    /// The step's reward.
    pub reward: f64,
    /// The episode ended by the task's own rule (a fall, a goal).
    pub terminated: bool,
    /// The episode ended at a time limit.
    pub truncated: bool,
}

/// An episodic environment with vector observations and actions, gymnasium's meaning:
/// [`reset`](EpisodicEnv::reset) from a seed (every random draw of the episode comes from
/// it), then [`step`](EpisodicEnv::step) until terminated or truncated. The methods with a
/// default are what an evaluation [`Protocol`](crate::Protocol) may ask of it: a start state,
/// the noise off, and a success rule.
pub trait EpisodicEnv {
    /// Length of an observation.
    fn observation_dim(&self) -> usize;
    /// Length of an action.
    fn action_dim(&self) -> usize;
    /// Starts an episode from `seed`; writes the first observation.
    fn reset(&mut self, seed: u64, observation: &mut [f64]);
    /// Applies `action` for one step; writes the next observation.
    fn step(&mut self, action: &[f64], observation: &mut [f64]) -> Transition;
    /// Length of the state a protocol's episode may start from (0, the default: it takes
    /// no start state).
    fn state_dim(&self) -> usize {
        0
    }
    /// Starts an episode from the given state (of [`state_dim`](EpisodicEnv::state_dim)
    /// values), `seed` driving the noise; writes the first observation.
    ///
    /// # Errors
    /// [`EnvError::InvalidProtocol`] by default: the environment cannot start from a given
    /// state.
    fn reset_to(
        &mut self,
        _state: &[f64],
        _seed: u64,
        _observation: &mut [f64],
    ) -> Result<(), EnvError> {
        Err(EnvError::InvalidProtocol(
            "an episode gives a start state, and this environment cannot start from one (it does not implement EpisodicEnv::reset_to); give start = None".into(),
        ))
    }
    /// Turns the environment's noise off (`quiet`) or on, for a protocol's `quiet`.
    ///
    /// # Errors
    /// [`EnvError::InvalidProtocol`] by default for `quiet = true`: the environment has no
    /// noise it can turn off.
    fn set_quiet(&mut self, quiet: bool) -> Result<(), EnvError> {
        if quiet {
            Err(EnvError::InvalidProtocol(
                "it asks for quiet episodes, and this environment cannot turn its noise off (it does not implement EpisodicEnv::set_quiet); set quiet = false".into(),
            ))
        } else {
            Ok(())
        }
    }
    /// Whether the episode that just ended succeeded by the environment's own rule; None
    /// (the default) when it has none, which a protocol counts as a failure.
    fn success(&self) -> Option<bool> {
        None
    }
}

/// A deterministic policy whose behaviour is set by a parameter vector: what the optimizer
/// searches over.
pub trait ParamPolicy {
    /// Number of parameters.
    fn dim(&self) -> usize;
    /// The parameters' names, in order (default `p0`, `p1`, ...).
    fn param_names(&self) -> Vec<String> {
        (0..self.dim()).map(|i| format!("p{i}")).collect()
    }
    /// Sets the parameters for the following episodes.
    ///
    /// # Errors
    /// A parameter vector of the wrong length or with a value that is not finite.
    fn set_params(&mut self, params: &[f64]) -> Result<(), EnvError>;
    /// Clears any internal state at the start of an episode.
    fn reset(&mut self) {}
    /// Writes the action for this observation (and advances the internal state).
    fn act(&mut self, observation: &[f64], action: &mut [f64]);
    /// Which sub-controller produced the last action (0, the default, when there is one).
    fn mode(&self) -> u8 {
        0
    }
}

/// Checks a parameter vector's length and values.
fn check(params: &[f64], expected: usize, what: &'static str) -> Result<(), EnvError> {
    if params.len() != expected {
        return Err(EnvError::LengthMismatch {
            what,
            expected,
            found: params.len(),
        });
    }
    if let Some((index, &value)) = params.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(EnvError::NonFiniteParam {
            task: what,
            index,
            value,
        });
    }
    Ok(())
}

/// The outcome of one [`rollout`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rollout {
    /// The sum of the rewards, in step order.
    pub ret: f64,
    /// Steps taken.
    pub steps: usize,
    /// The episode ended by the environment's own rule.
    pub terminated: bool,
}

/// Sees an episode step by step, for what the return alone does not say: the paper's
/// success windows and recorded trajectories are watches; `()` sees nothing.
pub trait Watch<E: ?Sized, P: ?Sized> {
    /// Before a step: the environment (its state, its step count) and the observation the
    /// policy is about to act on.
    fn before_step(&mut self, _env: &E, _observation: &[f64]) {}
    /// After the step: the policy (its mode), the action applied and what the step gave.
    fn after_step(&mut self, _policy: &P, _action: &[f64], _transition: &Transition) {}
}

impl<E: ?Sized, P: ?Sized> Watch<E, P> for () {}

/// The one episode loop, from an environment already reset (`observation` holds its first
/// observation): at most `max_steps` steps of `policy` on `env` (the environment's own
/// truncation may end it earlier), the return summed in step order, `watch` told of each
/// step. [`rollout`], [`evaluate_protocol`] and every scalar episode of the paper's tasks
/// run it.
#[inline]
pub fn run_episode<E, P, W>(
    env: &mut E,
    policy: &mut P,
    observation: &mut [f64],
    max_steps: usize,
    watch: &mut W,
) -> Rollout
where
    E: EpisodicEnv + ?Sized,
    P: ParamPolicy + ?Sized,
    W: Watch<E, P> + ?Sized,
{
    policy.reset();
    // A small stack buffer for the actions of the usual sizes, a vector beyond.
    let mut small = [0.0; 8];
    let mut large = Vec::new();
    let action: &mut [f64] = match env.action_dim() {
        d if d <= small.len() => &mut small[..d],
        d => {
            large.resize(d, 0.0);
            &mut large
        }
    };
    let (mut ret, mut steps) = (0.0, 0);
    // A plain counter (an inclusive range costs a check more per step).
    while steps < max_steps {
        watch.before_step(env, observation);
        policy.act(observation, action);
        let t = env.step(action, observation);
        ret += t.reward;
        steps += 1;
        watch.after_step(policy, action, &t);
        if t.terminated || t.truncated {
            return Rollout {
                ret,
                steps,
                terminated: t.terminated,
            };
        }
    }
    Rollout {
        ret,
        steps,
        terminated: false,
    }
}

/// One episode of `policy` with `params` on `env` from `seed`: at most `max_steps` steps
/// (an environment's own truncation may end it earlier). The return is the sum of the
/// rewards in step order.
///
/// # Errors
/// What the policy's [`set_params`](ParamPolicy::set_params) refuses (the wrong number of
/// parameters, a value that is not finite); the episode is not started.
pub fn rollout<E, P>(
    env: &mut E,
    policy: &mut P,
    params: &[f64],
    seed: u64,
    max_steps: usize,
) -> Result<Rollout, EnvError>
where
    E: EpisodicEnv + ?Sized,
    P: ParamPolicy + ?Sized,
{
    policy.set_params(params)?;
    let mut obs = vec![0.0; env.observation_dim()];
    env.reset(seed, &mut obs);
    Ok(run_episode(env, policy, &mut obs, max_steps, &mut ()))
}

/// The mean return of `params` over one episode per seed (an evaluation protocol: fixed
/// seeds give a deterministic score; [`evaluate_protocol`] takes start states and a success
/// count too).
///
/// # Errors
/// Those of [`rollout`], before the first episode.
pub fn evaluate<E, P>(
    env: &mut E,
    policy: &mut P,
    params: &[f64],
    seeds: &[u64],
    max_steps: usize,
) -> Result<f64, EnvError>
where
    E: EpisodicEnv + ?Sized,
    P: ParamPolicy + ?Sized,
{
    let mut total = 0.0;
    for &seed in seeds {
        total += rollout(env, policy, params, seed, max_steps)?.ret;
    }
    Ok(total / seeds.len().max(1) as f64)
}

/// One of the paper's scalar-action environments ([`Env`]) as an [`EpisodicEnv`] with
/// one action; it starts from a given state ([`Env::reset_to`]). Its noise and success rule
/// are the task's: [`Task`](crate::Task) runs them through it.
#[derive(Debug, Clone)]
pub struct ScalarAction<E>(pub E);

impl<E: Env> EpisodicEnv for ScalarAction<E>
where
    for<'a> E::Obs: TryFrom<&'a [f64]>,
{
    #[inline]
    fn observation_dim(&self) -> usize {
        self.0.state().as_ref().len()
    }
    #[inline]
    fn action_dim(&self) -> usize {
        1
    }
    #[inline]
    fn reset(&mut self, seed: u64, observation: &mut [f64]) {
        observation.copy_from_slice(self.0.reset(seed).as_ref());
    }
    #[inline]
    fn step(&mut self, action: &[f64], observation: &mut [f64]) -> Transition {
        let s = self.0.step(action[0]);
        // Element by element over the fixed-size observation: a copy the compiler unrolls,
        // where `copy_from_slice` of a slice of unknown length calls memcpy every step.
        for (o, &v) in observation.iter_mut().zip(s.observation.as_ref()) {
            *o = v;
        }
        Transition {
            reward: s.reward,
            terminated: s.terminated,
            truncated: s.truncated,
        }
    }
    fn state_dim(&self) -> usize {
        self.0.state().as_ref().len()
    }
    fn reset_to(
        &mut self,
        state: &[f64],
        seed: u64,
        observation: &mut [f64],
    ) -> Result<(), EnvError> {
        let Ok(start) = E::Obs::try_from(state) else {
            return Err(EnvError::LengthMismatch {
                what: "start state components (one per state variable)",
                expected: self.state_dim(),
                found: state.len(),
            });
        };
        observation.copy_from_slice(self.0.reset_to(start, seed).as_ref());
        Ok(())
    }
}
