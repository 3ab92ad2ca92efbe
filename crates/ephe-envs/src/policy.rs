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

    /// The gains.
    pub fn gains(&self) -> &[f64] {
        &self.gains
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
/// a 16x16 bilinear form: theta . Phi = a' Theta b with
/// a_i = exp(-(phi_w - c_i)^2 / (2 s_phi^2)), b_j = exp(-(phidot - d_j)^2 / (2 s_dot^2));
/// and the centres are evenly spaced, so each factor is four exponentials and a recurrence
/// ([`RbfAxis::features`]) instead of sixteen exponentials.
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

    /// The angle's and the velocity's axis.
    pub fn axes() -> &'static (RbfAxis, RbfAxis) {
        static AXES: std::sync::LazyLock<(RbfAxis, RbfAxis)> = std::sync::LazyLock::new(|| {
            (
                RbfAxis::new(
                    RbfGrid::angle_centre(0),
                    RbfGrid::angle_centre(RBF_GRID - 1),
                    RbfGrid::ANGLE_WIDTH,
                ),
                RbfAxis::new(
                    RbfGrid::velocity_centre(0),
                    RbfGrid::velocity_centre(RBF_GRID - 1),
                    RbfGrid::VELOCITY_WIDTH,
                ),
            )
        });
        &AXES
    }
}

/// One axis of the grid: 16 centres x_k = x_0 + k s, one spacing s apart, and the features
/// g_k(x) = exp(-(x - x_k)^2 / (2 s^2)) on it.
///
/// Since (x - x_(k+1))^2 = (x - x_k)^2 - 2 s (x - x_0) + (2k + 1) s^2, consecutive features
/// differ by a factor: with d = x - x_0, g_(k+1) = g_k exp(d / s) exp(-(k + 1/2)), and from
/// the other end, with d' = x - x_15, g_(14-j) = g_(15-j) exp(-d' / s) exp(-(j + 1/2)).
/// So g_0 ... g_7 come from g_0 and the first factor, g_15 ... g_8 from g_15 and the second:
/// four exponentials instead of sixteen. Starting from both ends keeps every feature that
/// matters within eight steps of an exponential of a moderate argument: within 2e-14 of one
/// exponential per feature where a feature is above 0.1, 3e-13 wherever an episode goes
/// (tested; x is clamped 20 spacings beyond the end centres, see `OUTSIDE`), where
/// sixteen exponentials were within a few ulp (but carry their own arguments' rounding, 3e-14
/// at the far features). The scalar path and the batched kernel compute it with the same
/// operations in the same order.
#[derive(Debug, Clone, PartialEq)]
pub struct RbfAxis {
    /// x_0, the first centre.
    pub(crate) first: f64,
    /// x_15, the last centre.
    pub(crate) last: f64,
    /// -1 / (2 s^2).
    pub(crate) curvature: f64,
    /// 1 / s.
    pub(crate) slope: f64,
    /// exp(-(k + 1/2)) for k = 0..7.
    pub(crate) ratios: [f64; HALF_GRID - 1],
    /// x is clamped to [low, high], `OUTSIDE` spacings beyond the end centres.
    pub(crate) low: f64,
    /// See `low`.
    pub(crate) high: f64,
}

/// How far beyond its end centres (in spacings) an axis follows x. Farther out the features
/// are those at this distance (below exp(-200)): exp's argument for g_0 or g_15 would
/// otherwise pass its lower clamp (-708, at 37.6 spacings from that end) while the
/// recurrence's factors keep growing, and the far features would overflow. An episode
/// never gets there (the pendulum ends at |phidot| = 4 pi, 7.5 spacings beyond the grid);
/// a start given by hand can.
pub(crate) const OUTSIDE: f64 = 20.0;

/// Features computed from each end of an axis.
const HALF_GRID: usize = RBF_GRID / 2;

impl RbfAxis {
    /// The axis of 16 centres from `first` to `last`, `spacing` apart (`last` = `first` +
    /// 15 `spacing`), each feature as wide as the spacing.
    pub(crate) fn new(first: f64, last: f64, spacing: f64) -> RbfAxis {
        RbfAxis {
            first,
            last,
            low: first - OUTSIDE * spacing,
            high: last + OUTSIDE * spacing,
            curvature: -0.5 / (spacing * spacing),
            slope: 1.0 / spacing,
            ratios: std::array::from_fn(|k| crate::math::exp(-(k as f64 + 0.5))),
        }
    }

    /// g_0(x) ... g_15(x).
    #[inline(always)]
    pub fn features(&self, x: f64) -> [f64; RBF_GRID] {
        let x = x.clamp(self.low, self.high);
        let (d, e) = (x - self.first, x - self.last);
        let mut g = [0.0; RBF_GRID];
        g[0] = crate::math::exp(self.curvature * (d * d));
        g[RBF_GRID - 1] = crate::math::exp(self.curvature * (e * e));
        let up = crate::math::exp(self.slope * d);
        let down = crate::math::exp(-(self.slope * e));
        for k in 0..HALF_GRID - 1 {
            g[k + 1] = (g[k] * up) * self.ratios[k];
            g[RBF_GRID - 2 - k] = (g[RBF_GRID - 1 - k] * down) * self.ratios[k];
        }
        g
    }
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
        let (angle, velocity) = RbfGrid::axes();
        let phi_w = crate::pendulum::wrap_angle(phi);
        (angle.features(phi_w), velocity.features(phidot))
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
