//! Pendulum swing-up with limited torque (the EPHE paper's section 3.1; TASKS.md section 1).

use crate::env::{Env, Step, quadratic_reward, rk4};
use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// Constants of the pendulum; the defaults are TASKS.md section 1's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PendulumConfig {
    /// Mass m \[kg\]; 1 \[S: Doya 2000\].
    pub mass: f64,
    /// Length l \[m\]; 1 \[S: Doya 2000\].
    pub length: f64,
    /// Gravity g \[m/s^2\]; 9.8 \[S: Doya 2000\].
    pub gravity: f64,
    /// Viscous friction mu \[N m s\]; 0.01 \[S: Doya 2000\].
    pub friction: f64,
    /// Torque limit |u| <= u_max \[N m\]; 5 \[P\].
    pub max_torque: f64,
    /// Control period dt \[s\]; 0.02 \[P\].
    pub dt: f64,
    /// RK4 substeps per control period; 4 \[C\].
    pub substeps: usize,
    /// Step limit; 1000 \[P\].
    pub max_steps: usize,
    /// Termination when |phidot| >= this \[rad/s\]; 4 pi \[P\].
    pub max_speed: f64,
    /// Q on (phi wrapped, phidot); (1, 0.1) \[C\].
    pub q: [f64; 2],
    /// R on u; 0.01 \[C\].
    pub r: f64,
}

impl Default for PendulumConfig {
    fn default() -> Self {
        PendulumConfig {
            mass: 1.0,
            length: 1.0,
            gravity: 9.8,
            friction: 0.01,
            max_torque: 5.0,
            dt: 0.02,
            substeps: 4,
            max_steps: 1000,
            max_speed: 4.0 * PI,
            q: [1.0, 0.1],
            r: 0.01,
        }
    }
}

/// phi wrapped to [-pi, pi).
#[inline]
pub fn wrap_angle(phi: f64) -> f64 {
    let two_pi = 2.0 * PI;
    phi - two_pi * ((phi + PI) / two_pi).floor()
}

/// The pendulum: state (phi, phidot), phi = 0 upright; the observation is the true state.
#[derive(Debug, Clone)]
pub struct Pendulum {
    config: PendulumConfig,
    state: [f64; 2],
    steps: usize,
}

impl Pendulum {
    /// A pendulum with the given constants, hanging at rest until reset.
    pub fn new(config: PendulumConfig) -> Self {
        Pendulum {
            config,
            state: [PI, 0.0],
            steps: 0,
        }
    }

    /// Its constants.
    pub fn config(&self) -> &PendulumConfig {
        &self.config
    }

    /// Total energy 1/2 m l^2 phidot^2 + m g l cos(phi) (zero potential at the pivot).
    pub fn energy(&self) -> f64 {
        let c = &self.config;
        let ml2 = c.mass * c.length * c.length;
        0.5 * ml2 * self.state[1].powi(2) + c.mass * c.gravity * c.length * self.state[0].cos()
    }

    /// The reward of state `x` and action `u`: exp(-x'Qx - R u^2) on (phi wrapped, phidot).
    #[inline]
    pub fn reward(&self, x: &[f64; 2], u: f64) -> f64 {
        quadratic_reward(&[wrap_angle(x[0]), x[1]], &self.config.q, u, self.config.r)
    }
}

impl Env for Pendulum {
    type Obs = [f64; 2];

    /// phi0 ~ U\[-pi, pi), phidot0 = 0 [P\].
    fn reset(&mut self, seed: u64) -> [f64; 2] {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        let u: f64 = rng.random();
        self.reset_to([-PI + 2.0 * PI * u, 0.0], seed)
    }

    fn reset_to(&mut self, state: [f64; 2], _seed: u64) -> [f64; 2] {
        self.state = state;
        self.steps = 0;
        state
    }

    /// m l^2 phi'' = -mu phi' + m g l sin(phi) + u, RK4 over `substeps` substeps.
    fn step(&mut self, action: f64) -> Step<[f64; 2]> {
        let c = &self.config;
        let u = action.clamp(-c.max_torque, c.max_torque);
        let reward = self.reward(&self.state, u);
        let ml2 = c.mass * c.length * c.length;
        let (a_fric, a_grav, a_u) = (c.friction / ml2, c.gravity / c.length, u / ml2);
        let f = |x: &[f64; 2]| {
            [
                x[1],
                -a_fric * x[1] + a_grav * crate::math::sin_cos(x[0]).0 + a_u,
            ]
        };
        let h = c.dt / c.substeps as f64;
        for _ in 0..c.substeps {
            self.state = rk4(self.state, h, f);
        }
        self.steps += 1;
        // `!(< max)` also ends an episode whose state turned non-finite.
        let terminated = !(self.state[1].abs() < c.max_speed && self.state[0].is_finite());
        Step {
            observation: self.state,
            reward,
            terminated,
            truncated: !terminated && self.steps >= c.max_steps,
        }
    }

    fn state(&self) -> [f64; 2] {
        self.state
    }

    fn steps(&self) -> usize {
        self.steps
    }
}
