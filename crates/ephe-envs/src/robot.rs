//! The two-wheeled smartphone robot on its bumpers (the EPHE paper's section 3.3;
//! TASKS.md section 3).
//!
//! A planar wheeled inverted pendulum (the NXTway-GS model, Yamamoto 2008, with torque
//! input) whose body rests on one-sided rotational springs, the bumpers, beyond 30 deg.

use crate::env::{Env, Step, quadratic_reward, rk4};
use rand::SeedableRng;
use rand::rngs::Xoshiro256PlusPlus;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// Constants of the robot; the defaults are TASKS.md section 3's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobotConfig {
    /// Wheel mass m \[kg\]; 0.03 \[S: NXTway-GS\].
    pub wheel_mass: f64,
    /// Wheel radius R \[m\]; 0.04 \[S\].
    pub wheel_radius: f64,
    /// Body mass M \[kg\]; 0.6 \[S\].
    pub body_mass: f64,
    /// Distance from the axle to the body's centre of mass L \[m\]; 0.072 \[S\].
    pub com_distance: f64,
    /// Motor inertia Jm \[kg m^2\]; 1e-5 \[S\].
    pub motor_inertia: f64,
    /// Friction between body and motor fm; 0.0022 \[S\].
    pub motor_friction: f64,
    /// Friction between wheel and floor fw; 0 \[S\].
    pub wheel_friction: f64,
    /// Gravity g \[m/s^2\]; 9.81 \[S\].
    pub gravity: f64,
    /// The bumpers act beyond |phi| > phi_c \[deg\]; 30 \[C\].
    pub bumper_angle_deg: f64,
    /// The body rests on its bumper at this tilt \[deg\] (sets k_b); 60 \[P\].
    pub rest_angle_deg: f64,
    /// Damping ratio zeta of the bounce (sets c_b); 0.1 \[C\].
    pub bumper_damping_ratio: f64,
    /// Torque limit per wheel |u| <= u_max \[N m\]; 0.07 \[C\].
    pub max_torque: f64,
    /// Control period dt \[s\]; 0.02 \[P\].
    pub dt: f64,
    /// RK4 substeps per control period; 5 \[C\].
    pub substeps: usize,
    /// Step limit (the only end of an episode); 1000 \[P\].
    pub max_steps: usize,
    /// Std of the noise added to each observed state component; 0.01 \[P\].
    pub observation_noise: f64,
    /// Q on (phi, phidot, vartheta, varthetadot); (5, 0.05, 0, 0.01) \[C\].
    pub q: [f64; 4],
    /// R on u; 1 \[C\].
    pub r: f64,
    /// Success: |phi| below this \[deg\] ...; 10 \[C\].
    pub success_angle_deg: f64,
    /// ... in each of the last this many pre-step states; 100 \[C\].
    pub success_window: usize,
}

impl Default for RobotConfig {
    fn default() -> Self {
        RobotConfig {
            wheel_mass: 0.03,
            wheel_radius: 0.04,
            body_mass: 0.6,
            com_distance: 0.072,
            motor_inertia: 1e-5,
            motor_friction: 0.0022,
            wheel_friction: 0.0,
            gravity: 9.81,
            bumper_angle_deg: 30.0,
            rest_angle_deg: 60.0,
            bumper_damping_ratio: 0.1,
            max_torque: 0.07,
            dt: 0.02,
            substeps: 5,
            max_steps: 1000,
            observation_noise: 0.01,
            q: [5.0, 0.05, 0.0, 0.01],
            r: 1.0,
            success_angle_deg: 10.0,
            success_window: 100,
        }
    }
}

/// Coefficients derived once from a [`RobotConfig`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotModel {
    /// E11 = (2m + M) R^2 + 2 Jw + 2 Jm.
    pub e11: f64,
    /// M L R (the cos(phi) part of E12).
    pub mlr: f64,
    /// E22 = M L^2 + Jpsi + 2 Jm.
    pub e22: f64,
    /// 2 Jm.
    pub two_jm: f64,
    /// M g L.
    pub mgl: f64,
    /// fm.
    pub fm: f64,
    /// fw.
    pub fw: f64,
    /// phi_c \[rad\].
    pub phi_c: f64,
    /// k_b = M g L sin(rest) / (rest - phi_c).
    pub k_b: f64,
    /// c_b = 2 zeta sqrt(k_eff J_eff).
    pub c_b: f64,
}

impl RobotModel {
    /// The coefficients of TASKS.md section 3 for these constants.
    pub fn new(c: &RobotConfig) -> Self {
        let (m, r, big_m, l) = (c.wheel_mass, c.wheel_radius, c.body_mass, c.com_distance);
        let jw = m * r * r / 2.0;
        let jpsi = big_m * l * l / 3.0;
        let two_jm = 2.0 * c.motor_inertia;
        let e11 = (2.0 * m + big_m) * r * r + 2.0 * jw + two_jm;
        let e22 = big_m * l * l + jpsi + two_jm;
        let mgl = big_m * c.gravity * l;
        let phi_c = c.bumper_angle_deg.to_radians();
        let rest = c.rest_angle_deg.to_radians();
        let k_b = mgl * rest.sin() / (rest - phi_c);
        let k_eff = k_b - mgl * rest.cos();
        let e12_rest = big_m * l * r * rest.cos() - two_jm;
        let j_eff = e22 - e12_rest * e12_rest / e11;
        let c_b = 2.0 * c.bumper_damping_ratio * (k_eff * j_eff).sqrt();
        RobotModel {
            e11,
            mlr: big_m * l * r,
            e22,
            two_jm,
            mgl,
            fm: c.motor_friction,
            fw: c.wheel_friction,
            phi_c,
            k_b,
            c_b,
        }
    }

    /// The bumper torque: for |phi| > phi_c, -sgn(phi) k_b (|phi| - phi_c) - c_b phidot,
    /// set to 0 when it would pull the body toward the ground; else 0.
    #[inline]
    pub fn bumper_torque(&self, phi: f64, phidot: f64) -> f64 {
        if phi.abs() <= self.phi_c {
            return 0.0;
        }
        let s = phi.signum();
        let tau = -s * self.k_b * (phi.abs() - self.phi_c) - self.c_b * phidot;
        if tau * s > 0.0 { 0.0 } else { tau }
    }

    /// d/dt (phi, phidot, vartheta, varthetadot) under wheel torque `u`: the 2x2 mass
    /// matrix \[[E11, E12\], \[E12, E22\]] on (vartheta'', phi'') solved by Cramer's rule.
    #[inline]
    pub fn derivative(&self, x: &[f64; 4], u: f64) -> [f64; 4] {
        let [phi, phidot, _theta, thetadot] = *x;
        let (sin, cos) = crate::math::sin_cos(phi);
        let e12 = self.mlr * cos - self.two_jm;
        let rhs1 = 2.0 * u + self.mlr * phidot * phidot * sin
            - 2.0 * (self.fm + self.fw) * thetadot
            + 2.0 * self.fm * phidot;
        let rhs2 = -2.0 * u + self.mgl * sin + 2.0 * self.fm * thetadot - 2.0 * self.fm * phidot
            + self.bumper_torque(phi, phidot);
        let det = self.e11 * self.e22 - e12 * e12;
        let theta_acc = (self.e22 * rhs1 - e12 * rhs2) / det;
        let phi_acc = (self.e11 * rhs2 - e12 * rhs1) / det;
        [phidot, phi_acc, thetadot, theta_acc]
    }
}

/// The robot: true state (phi, phidot, vartheta, varthetadot), phi = body tilt (+ forward,
/// 0 upright), vartheta = wheel angle; the observation is the state plus Gaussian noise.
#[derive(Debug, Clone)]
pub struct Robot {
    config: RobotConfig,
    model: RobotModel,
    state: [f64; 4],
    steps: usize,
    rng: Xoshiro256PlusPlus,
}

impl Robot {
    /// A robot with the given constants, resting on its bumper until reset.
    pub fn new(config: RobotConfig) -> Self {
        let model = RobotModel::new(&config);
        let state = [config.rest_angle_deg.to_radians(), 0.0, 0.0, 0.0];
        Robot {
            config,
            model,
            state,
            steps: 0,
            rng: Xoshiro256PlusPlus::seed_from_u64(0),
        }
    }

    /// Its constants.
    pub fn config(&self) -> &RobotConfig {
        &self.config
    }

    /// The derived coefficients.
    pub fn model(&self) -> &RobotModel {
        &self.model
    }

    /// The true state plus N(0, observation_noise^2) on each component.
    fn observe(&mut self) -> [f64; 4] {
        let mut o = self.state;
        if self.config.observation_noise > 0.0 {
            for v in &mut o {
                let z: f64 = StandardNormal.sample(&mut self.rng);
                *v += self.config.observation_noise * z;
            }
        }
        o
    }
}

impl Env for Robot {
    type Obs = [f64; 4];

    /// Rest on the bumper: phi = +60 deg, all rates 0, vartheta = 0 \[P\]; the seed drives the
    /// observation noise only.
    fn reset(&mut self, seed: u64) -> [f64; 4] {
        let start = [self.config.rest_angle_deg.to_radians(), 0.0, 0.0, 0.0];
        self.reset_to(start, seed)
    }

    fn reset_to(&mut self, state: [f64; 4], seed: u64) -> [f64; 4] {
        self.state = state;
        self.steps = 0;
        self.rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        self.observe()
    }

    /// Saturates u to +-max_torque, rewards the true state and the saturated u, integrates by
    /// RK4 over `substeps` substeps, and returns a fresh noisy observation.
    fn step(&mut self, action: f64) -> Step<[f64; 4]> {
        let c = &self.config;
        // A NaN action (an overflow inside an absurd policy) applies no torque, so that the
        // state and the return stay finite.
        let u = if action.is_nan() {
            0.0
        } else {
            action.clamp(-c.max_torque, c.max_torque)
        };
        let reward = quadratic_reward(&self.state, &c.q, u, c.r);
        let h = c.dt / c.substeps as f64;
        let model = self.model;
        for _ in 0..c.substeps {
            self.state = rk4(self.state, h, |x| model.derivative(x, u));
        }
        self.steps += 1;
        let truncated = self.steps >= self.config.max_steps;
        Step {
            observation: self.observe(),
            reward,
            terminated: false,
            truncated,
        }
    }

    fn state(&self) -> [f64; 4] {
        self.state
    }

    fn steps(&self) -> usize {
        self.steps
    }
}
