//! Cart-pole balancing (the EPHE paper's section 3.2; TASKS.md section 2).

use crate::env::{Env, Step, quadratic_reward};
use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};
use serde::{Deserialize, Serialize};

/// Constants of the cart-pole; the defaults are TASKS.md section 2's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CartPoleConfig {
    /// Gravity g \[m/s^2\]; 9.8 \[S: Barto et al. 1983\].
    pub gravity: f64,
    /// Cart mass m_c \[kg\]; 1.0 \[S\].
    pub cart_mass: f64,
    /// Pole mass m_p \[kg\]; 0.1 \[S\].
    pub pole_mass: f64,
    /// Half pole length l \[m\]; 0.5 \[S\].
    pub half_length: f64,
    /// Control period dt \[s\]; 0.02 \[P\].
    pub dt: f64,
    /// Step limit; 1000 \[P\].
    pub max_steps: usize,
    /// Std of the noise added to xdot after each step \[m/s\]; 0.01 \[P\].
    pub noise_xdot: f64,
    /// Std of the noise added to thetadot after each step \[rad/s\]; 0.001 \[P\].
    pub noise_thetadot: f64,
    /// Termination at |x| >= this \[m\]; 2.4 \[P\].
    pub x_limit: f64,
    /// Termination at |theta| >= this \[rad\]; 0.7 \[P\].
    pub theta_limit: f64,
    /// Start: x0 ~ U\[-a, a\] \[m\]; 0.5 \[P\].
    pub start_x: f64,
    /// Start: theta0 ~ U\[-a, a\] \[rad\]; 0.2 \[P\].
    pub start_theta: f64,
    /// Success: the final |x| and |theta| within this; 0.05 \[P\].
    pub target: f64,
    /// Optional force limit |u| <= this \[N\]; none by default \[P: unclipped\].
    pub max_force: Option<f64>,
    /// Q on (x, xdot, theta, thetadot); (1, 0.1, 1, 0.1) \[C\].
    pub q: [f64; 4],
    /// R on u; 0.01 \[C\].
    pub r: f64,
}

impl Default for CartPoleConfig {
    fn default() -> Self {
        CartPoleConfig {
            gravity: 9.8,
            cart_mass: 1.0,
            pole_mass: 0.1,
            half_length: 0.5,
            dt: 0.02,
            max_steps: 1000,
            noise_xdot: 0.01,
            noise_thetadot: 0.001,
            x_limit: 2.4,
            theta_limit: 0.7,
            start_x: 0.5,
            start_theta: 0.2,
            target: 0.05,
            max_force: None,
            q: [1.0, 0.1, 1.0, 0.1],
            r: 0.01,
        }
    }
}

/// The cart-pole: state (x, xdot, theta, thetadot); theta > 0 leans toward +x, u > 0 pushes
/// toward +x. The observation is the true state.
#[derive(Debug, Clone)]
pub struct CartPole {
    config: CartPoleConfig,
    state: [f64; 4],
    steps: usize,
    rng: Xoshiro256PlusPlus,
}

impl CartPole {
    /// A cart-pole with the given constants, at rest until reset.
    pub fn new(config: CartPoleConfig) -> Self {
        CartPole {
            config,
            state: [0.0; 4],
            steps: 0,
            rng: Xoshiro256PlusPlus::seed_from_u64(0),
        }
    }

    /// Its constants.
    pub fn config(&self) -> &CartPoleConfig {
        &self.config
    }

    /// The noise-free Euler step of `state` under force `u` (Gymnasium's order).
    pub fn euler_step(&self, s: [f64; 4], u: f64) -> [f64; 4] {
        let c = &self.config;
        let [x, xdot, theta, thetadot] = s;
        let total = c.cart_mass + c.pole_mass;
        let (sin, cos) = crate::math::sin_cos(theta);
        let temp = (u + c.pole_mass * c.half_length * thetadot * thetadot * sin) / total;
        let theta_acc = (c.gravity * sin - cos * temp)
            / (c.half_length * (4.0 / 3.0 - c.pole_mass * cos * cos / total));
        let x_acc = temp - c.pole_mass * c.half_length * theta_acc * cos / total;
        [
            x + c.dt * xdot,
            xdot + c.dt * x_acc,
            theta + c.dt * thetadot,
            thetadot + c.dt * theta_acc,
        ]
    }

    /// True when the state lies in the target region |x|, |theta| <= target.
    pub fn in_target(&self, s: &[f64; 4]) -> bool {
        self.config.in_target(s)
    }
}

impl CartPoleConfig {
    /// True when the state lies in the target region |x|, |theta| <= target.
    pub fn in_target(&self, s: &[f64; 4]) -> bool {
        s[0].abs() <= self.target && s[2].abs() <= self.target
    }
}

/// The two uniforms of one step's noise, u1 in (0, 1] and u2 in [0, 1), drawn in this order.
#[inline]
pub(crate) fn noise_uniforms(rng: &mut Xoshiro256PlusPlus) -> (f64, f64) {
    let u1 = 1.0 - rng.random::<f64>();
    (u1, rng.random::<f64>())
}

/// One step's noise: two N(0, 1) draws (for xdot and thetadot) by Box-Muller
/// ([`crate::math::normal_pair`]), the transform the batched path vectorises \[C\].
#[inline]
fn noise_pair(rng: &mut Xoshiro256PlusPlus) -> (f64, f64) {
    let (u1, u2) = noise_uniforms(rng);
    crate::math::normal_pair(u1, u2)
}

/// The start drawn from `seed` and the generator, left where the noise continues from.
pub(crate) fn random_start(c: &CartPoleConfig, seed: u64) -> ([f64; 4], Xoshiro256PlusPlus) {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let x = c.start_x * (2.0 * rng.random::<f64>() - 1.0);
    let theta = c.start_theta * (2.0 * rng.random::<f64>() - 1.0);
    ([x, 0.0, theta, 0.0], rng)
}

impl Env for CartPole {
    type Obs = [f64; 4];

    /// x0 ~ U\[-0.5, 0.5\], theta0 ~ U\[-0.2, 0.2\], zero velocities \[P\]; the same stream then
    /// drives the dynamics noise.
    fn reset(&mut self, seed: u64) -> [f64; 4] {
        let (state, rng) = random_start(&self.config, seed);
        self.state = state;
        self.steps = 0;
        self.rng = rng;
        self.state
    }

    fn reset_to(&mut self, state: [f64; 4], seed: u64) -> [f64; 4] {
        self.state = state;
        self.steps = 0;
        self.rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        state
    }

    /// Euler step, then xdot += N(0, noise_xdot^2), thetadot += N(0, noise_thetadot^2)
    /// \[P for the stds, C for where they enter\]. A zero std draws nothing.
    fn step(&mut self, action: f64) -> Step<[f64; 4]> {
        let u = match self.config.max_force {
            Some(m) => action.clamp(-m, m),
            None => action,
        };
        let reward = quadratic_reward(&self.state, &self.config.q, u, self.config.r);
        let mut s = self.euler_step(self.state, u);
        if self.config.noise_xdot > 0.0 || self.config.noise_thetadot > 0.0 {
            let (z1, z2) = noise_pair(&mut self.rng);
            if self.config.noise_xdot > 0.0 {
                s[1] += self.config.noise_xdot * z1;
            }
            if self.config.noise_thetadot > 0.0 {
                s[3] += self.config.noise_thetadot * z2;
            }
        }
        self.state = s;
        self.steps += 1;
        // A non-finite state (an absurd gain) ends the episode too, so returns stay finite.
        let terminated = !(s[0].abs() < self.config.x_limit
            && s[2].abs() < self.config.theta_limit
            && s[1].is_finite()
            && s[3].is_finite());
        Step {
            observation: s,
            reward,
            terminated,
            truncated: !terminated && self.steps >= self.config.max_steps,
        }
    }

    fn state(&self) -> [f64; 4] {
        self.state
    }

    fn steps(&self) -> usize {
        self.steps
    }
}
