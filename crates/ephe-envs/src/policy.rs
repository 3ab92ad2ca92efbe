//! Deterministic policies: observation in, action out.

use std::f64::consts::PI;

/// A deterministic controller. It may keep an internal state (an oscillator), which
/// [`reset`](Policy::reset) clears at the start of each episode.
pub trait Policy {
    /// Clears the internal state.
    fn reset(&mut self) {}
    /// The action for this observation (and advances the internal state by one step).
    fn act(&mut self, observation: &[f64]) -> f64;
    /// Which sub-controller produced the last action (0 when there is only one).
    fn mode(&self) -> u8 {
        0
    }
}

/// u = theta . x, unclipped (the cart-pole's policy, the paper's section 3.2).
#[derive(Debug, Clone, PartialEq)]
pub struct LinearPolicy {
    gains: Vec<f64>,
}

impl LinearPolicy {
    /// A policy with these gains (one per observation component).
    pub fn new(gains: &[f64]) -> Self {
        LinearPolicy {
            gains: gains.to_vec(),
        }
    }
}

impl Policy for LinearPolicy {
    #[inline]
    fn act(&mut self, observation: &[f64]) -> f64 {
        self.gains.iter().zip(observation).map(|(k, x)| k * x).sum()
    }
}

/// Number of centres per axis of the pendulum's RBF grid.
pub const RBF_GRID: usize = 16;

/// u = u_max tanh(theta . Phi(x)) with a 16x16 grid of Gaussian features on
/// (phi wrapped to [-pi, pi), phidot) (the paper's section 3.1; TASKS.md section 1).
///
/// Phi_(i,j) = exp(-(phi_w - c_i)^2 / (2 s_phi^2) - (phidot - d_j)^2 / (2 s_dot^2)), not
/// normalised; c_i = linspace(-pi, pi, 16), d_j = linspace(-2 pi, 2 pi, 16), s_phi and
/// s_dot one grid spacing; flat index i * 16 + j. The Gaussian factorises, so a step costs
/// 16 + 16 exponentials and a 16x16 bilinear form: theta . Phi = a' Theta b with
/// a_i = exp(-(phi_w - c_i)^2 / (2 s_phi^2)), b_j = exp(-(phidot - d_j)^2 / (2 s_dot^2)).
#[derive(Debug, Clone, PartialEq)]
pub struct RbfPolicy {
    theta: [[f64; RBF_GRID]; RBF_GRID],
    max_action: f64,
}

/// Centres and widths of the RBF grid.
pub struct RbfGrid;

impl RbfGrid {
    /// c_i, the angle centres.
    pub fn angle_centre(i: usize) -> f64 {
        -PI + 2.0 * PI * i as f64 / (RBF_GRID - 1) as f64
    }
    /// d_j, the velocity centres.
    pub fn velocity_centre(j: usize) -> f64 {
        -2.0 * PI + 4.0 * PI * j as f64 / (RBF_GRID - 1) as f64
    }
    /// s_phi = 2 pi / 15.
    pub const ANGLE_WIDTH: f64 = 2.0 * PI / (RBF_GRID - 1) as f64;
    /// s_dot = 4 pi / 15.
    pub const VELOCITY_WIDTH: f64 = 4.0 * PI / (RBF_GRID - 1) as f64;
}

impl RbfPolicy {
    /// A policy with these 256 weights (flat index i * 16 + j) and torque limit.
    ///
    /// Panics unless `theta.len() == 256` (the task checks lengths before building it).
    pub fn new(theta: &[f64], max_action: f64) -> Self {
        assert_eq!(
            theta.len(),
            RBF_GRID * RBF_GRID,
            "the RBF policy takes 256 weights"
        );
        let mut t = [[0.0; RBF_GRID]; RBF_GRID];
        for (i, row) in t.iter_mut().enumerate() {
            row.copy_from_slice(&theta[i * RBF_GRID..(i + 1) * RBF_GRID]);
        }
        RbfPolicy {
            theta: t,
            max_action,
        }
    }

    /// The separable factors (a, b) of the features at (phi, phidot).
    #[inline]
    pub fn factors(phi: f64, phidot: f64) -> ([f64; RBF_GRID], [f64; RBF_GRID]) {
        let phi_w = crate::pendulum::wrap_angle(phi);
        let ka = -0.5 / (RbfGrid::ANGLE_WIDTH * RbfGrid::ANGLE_WIDTH);
        let kb = -0.5 / (RbfGrid::VELOCITY_WIDTH * RbfGrid::VELOCITY_WIDTH);
        let mut a = [0.0; RBF_GRID];
        let mut b = [0.0; RBF_GRID];
        for k in 0..RBF_GRID {
            a[k] = crate::math::exp(ka * (phi_w - RbfGrid::angle_centre(k)).powi(2));
            b[k] = crate::math::exp(kb * (phidot - RbfGrid::velocity_centre(k)).powi(2));
        }
        (a, b)
    }

    /// The 256 features Phi(x), flat index i * 16 + j (from the separable factors).
    pub fn features(phi: f64, phidot: f64) -> Vec<f64> {
        let (a, b) = Self::factors(phi, phidot);
        a.iter()
            .flat_map(|ai| b.iter().map(move |bj| ai * bj))
            .collect()
    }

    /// theta . Phi(x) = a' Theta b.
    #[inline]
    pub fn activation(&self, phi: f64, phidot: f64) -> f64 {
        let (a, b) = Self::factors(phi, phidot);
        let mut total = 0.0;
        for (ai, row) in a.iter().zip(&self.theta) {
            let inner: f64 = row.iter().zip(&b).map(|(t, bj)| t * bj).sum();
            total += ai * inner;
        }
        total
    }
}

impl Policy for RbfPolicy {
    #[inline]
    fn act(&mut self, observation: &[f64]) -> f64 {
        self.max_action * crate::math::tanh(self.activation(observation[0], observation[1]))
    }
}
