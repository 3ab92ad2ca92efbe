//! Your own task: an episodic environment with vector observations and actions
//! ([`EpisodicEnv`]), a policy built from a parameter vector ([`ParamPolicy`]), and the
//! episode between them ([`rollout`]). The paper's tasks are environments of this kind
//! ([`ScalarAction`] adapts them), and their policies are policies of this kind, so the
//! same rollout runs them, bit for bit as [`Task::episode`](crate::Task::episode).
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

use crate::controller::{PARAM_NAMES, SwitchingController};
use crate::env::Env;
use crate::error::EnvError;
use crate::policy::{Policy, RBF_GRID, RbfPolicy};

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
/// it), then [`step`](EpisodicEnv::step) until terminated or truncated.
pub trait EpisodicEnv {
    /// Length of an observation.
    fn observation_dim(&self) -> usize;
    /// Length of an action.
    fn action_dim(&self) -> usize;
    /// Starts an episode from `seed`; writes the first observation.
    fn reset(&mut self, seed: u64, observation: &mut [f64]);
    /// Applies `action` for one step; writes the next observation.
    fn step(&mut self, action: &[f64], observation: &mut [f64]) -> Transition;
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
    policy.reset();
    let mut obs = vec![0.0; env.observation_dim()];
    let mut action = vec![0.0; env.action_dim()];
    env.reset(seed, &mut obs);
    let mut ret = 0.0;
    for steps in 1..=max_steps {
        policy.act(&obs, &mut action);
        let t = env.step(&action, &mut obs);
        ret += t.reward;
        if t.terminated || t.truncated {
            return Ok(Rollout {
                ret,
                steps,
                terminated: t.terminated,
            });
        }
    }
    Ok(Rollout {
        ret,
        steps: max_steps,
        terminated: false,
    })
}

/// The mean return of `params` over one episode per seed (an evaluation protocol: fixed
/// seeds give a deterministic score).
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

/// a = clip(W o + b): a linear policy with optional bias and action clipping. Its
/// parameters are W row by row (`w[a][o]`), then b (`b[a]`) when there is a bias.
#[derive(Debug, Clone, PartialEq)]
pub struct Linear {
    observations: usize,
    actions: usize,
    bias: bool,
    clip: Option<(f64, f64)>,
    params: Vec<f64>,
}

impl Linear {
    /// A policy from `observations` inputs to `actions` outputs, with a bias and no clipping
    /// (parameters all 0 until set).
    pub fn new(observations: usize, actions: usize) -> Self {
        let mut l = Linear {
            observations,
            actions,
            bias: true,
            clip: None,
            params: Vec::new(),
        };
        l.params = vec![0.0; l.dim()];
        l
    }

    /// With or without the bias b.
    pub fn with_bias(mut self, bias: bool) -> Self {
        self.bias = bias;
        self.params = vec![0.0; self.dim()];
        self
    }

    /// Clips every action to [lo, hi].
    pub fn with_clip(mut self, lo: f64, hi: f64) -> Self {
        self.clip = Some((lo, hi));
        self
    }
}

impl ParamPolicy for Linear {
    fn dim(&self) -> usize {
        self.actions * (self.observations + usize::from(self.bias))
    }

    fn param_names(&self) -> Vec<String> {
        let mut names: Vec<String> = (0..self.actions)
            .flat_map(|a| (0..self.observations).map(move |o| format!("w[{a}][{o}]")))
            .collect();
        if self.bias {
            names.extend((0..self.actions).map(|a| format!("b[{a}]")));
        }
        names
    }

    fn set_params(&mut self, params: &[f64]) -> Result<(), EnvError> {
        check(params, self.dim(), "linear policy parameters")?;
        self.params.copy_from_slice(params);
        Ok(())
    }

    fn act(&mut self, observation: &[f64], action: &mut [f64]) {
        let n = self.observations;
        for (a, out) in action.iter_mut().enumerate().take(self.actions) {
            let w = &self.params[a * n..(a + 1) * n];
            let mut u: f64 = w.iter().zip(observation).map(|(w, o)| w * o).sum();
            if self.bias {
                u += self.params[self.actions * n + a];
            }
            if let Some((lo, hi)) = self.clip {
                u = u.clamp(lo, hi);
            }
            *out = u;
        }
    }
}

/// The pendulum's policy, u = u_max tanh(theta . Phi(x)) over the 16 x 16 RBF grid
/// ([`RbfPolicy`]), as a [`ParamPolicy`] of 256 parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct Rbf {
    max_action: f64,
    inner: RbfPolicy,
}

impl Rbf {
    /// With torque limit `max_action` (the paper's pendulum: 5).
    pub fn new(max_action: f64) -> Self {
        Rbf {
            max_action,
            inner: RbfPolicy::new(&[0.0; RBF_GRID * RBF_GRID], max_action),
        }
    }
}

impl ParamPolicy for Rbf {
    fn dim(&self) -> usize {
        RBF_GRID * RBF_GRID
    }
    fn param_names(&self) -> Vec<String> {
        (0..RBF_GRID)
            .flat_map(|i| (0..RBF_GRID).map(move |j| format!("theta[{i}][{j}]")))
            .collect()
    }
    fn set_params(&mut self, params: &[f64]) -> Result<(), EnvError> {
        check(params, self.dim(), "RBF policy parameters")?;
        self.inner = RbfPolicy::new(params, self.max_action);
        Ok(())
    }
    fn act(&mut self, observation: &[f64], action: &mut [f64]) {
        action[0] = self.inner.act(observation);
    }
}

/// The robot's switching controller (linear stabilizer + CPG destabilizer,
/// [`SwitchingController`]) as a [`ParamPolicy`] of 7 parameters.
#[derive(Debug, Clone)]
pub struct Switching {
    dt: f64,
    max_action: f64,
    inner: SwitchingController,
}

impl Switching {
    /// With control period `dt` and torque limit `max_action` (the robot's config).
    pub fn new(dt: f64, max_action: f64) -> Self {
        Switching {
            dt,
            max_action,
            inner: SwitchingController::new(&[0.0; 7], dt, max_action),
        }
    }
}

impl ParamPolicy for Switching {
    fn dim(&self) -> usize {
        PARAM_NAMES.len()
    }
    fn param_names(&self) -> Vec<String> {
        PARAM_NAMES.iter().map(|s| s.to_string()).collect()
    }
    fn set_params(&mut self, params: &[f64]) -> Result<(), EnvError> {
        check(params, self.dim(), "switching controller parameters")?;
        self.inner = SwitchingController::new(params, self.dt, self.max_action);
        Ok(())
    }
    fn reset(&mut self) {
        self.inner.reset();
    }
    fn act(&mut self, observation: &[f64], action: &mut [f64]) {
        action[0] = self.inner.act(observation);
    }
}

/// One of the paper's scalar-action environments ([`Env`]) as an [`EpisodicEnv`] with
/// one action.
#[derive(Debug, Clone)]
pub struct ScalarAction<E>(pub E);

impl<E: Env> EpisodicEnv for ScalarAction<E> {
    fn observation_dim(&self) -> usize {
        self.0.state().as_ref().len()
    }
    fn action_dim(&self) -> usize {
        1
    }
    fn reset(&mut self, seed: u64, observation: &mut [f64]) {
        observation.copy_from_slice(self.0.reset(seed).as_ref());
    }
    fn step(&mut self, action: &[f64], observation: &mut [f64]) -> Transition {
        let s = self.0.step(action[0]);
        observation.copy_from_slice(s.observation.as_ref());
        Transition {
            reward: s.reward,
            terminated: s.terminated,
            truncated: s.truncated,
        }
    }
}
