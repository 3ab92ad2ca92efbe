//! Ready-made [`ParamPolicy`]s: a linear map with bias and clipping ([`Linear`]), and the
//! paper's two policies ([`Rbf`], [`Switching`]).

use super::{ParamPolicy, check};
use crate::controller::{PARAM_NAMES, SwitchingController};
use crate::error::EnvError;
use crate::policy::{LinearPolicy, Policy, RBF_GRID, RbfPolicy};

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

    /// With parameters the caller has checked (the task's episode).
    pub(crate) fn with_checked(params: &[f64], max_action: f64) -> Self {
        Rbf {
            max_action,
            inner: RbfPolicy::new(params, max_action),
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

    /// With parameters the caller has checked (the task's episode).
    pub(crate) fn with_checked(params: &[f64], dt: f64, max_action: f64) -> Self {
        Switching {
            dt,
            max_action,
            inner: SwitchingController::new(params, dt, max_action),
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
    fn mode(&self) -> u8 {
        self.inner.mode()
    }
}

/// The cart-pole's policy u = k . x (unclipped, no bias) as a [`ParamPolicy`] with one
/// parameter per observation; [`Linear`] without bias is the same map for any sizes.
impl ParamPolicy for LinearPolicy {
    fn dim(&self) -> usize {
        self.gains().len()
    }
    fn set_params(&mut self, params: &[f64]) -> Result<(), EnvError> {
        check(params, self.dim(), "linear policy gains")?;
        *self = LinearPolicy::new(params);
        Ok(())
    }
    #[inline]
    fn act(&mut self, observation: &[f64], action: &mut [f64]) {
        action[0] = Policy::act(self, observation);
    }
}
