//! The ranges of the tasks' constants: a config out of them is refused with what to change,
//! before any episode, where it would otherwise panic (a negative torque limit) or give
//! returns that mean nothing (a time step of 0, a mass of 0).

use super::Task;
use crate::error::EnvError;

/// Collects the first constant out of its range.
struct Check {
    task: &'static str,
    error: Option<String>,
}

impl Check {
    fn fail(&mut self, message: String) {
        self.error.get_or_insert(message);
    }
    /// Finite and > 0.
    fn positive(&mut self, name: &str, v: f64) {
        if !(v.is_finite() && v > 0.0) {
            self.fail(format!("{name} must be a finite number > 0, got {v}"));
        }
    }
    /// > 0, infinity allowed (a limit that never ends an episode).
    fn limit(&mut self, name: &str, v: f64) {
        // NaN fails too.
        if v.is_nan() || v <= 0.0 {
            self.fail(format!("{name} must be > 0 (infinity for none), got {v}"));
        }
    }
    /// Finite and >= 0.
    fn non_negative(&mut self, name: &str, v: f64) {
        if !(v.is_finite() && v >= 0.0) {
            self.fail(format!("{name} must be a finite number >= 0, got {v}"));
        }
    }
    /// Finite.
    fn finite(&mut self, name: &str, v: f64) {
        if !v.is_finite() {
            self.fail(format!("{name} must be finite, got {v}"));
        }
    }
    /// At least 1.
    fn count(&mut self, name: &str, v: usize) {
        if v == 0 {
            self.fail(format!("{name} must be at least 1, got 0"));
        }
    }
    /// The weights of the quadratic reward: finite and >= 0 (each name formatted only for a
    /// weight that fails: this runs before every episode).
    fn weights(&mut self, q: &[f64], r: f64) {
        if let Some(i) = q.iter().position(|v| !(v.is_finite() && *v >= 0.0)) {
            self.non_negative(&format!("q[{i}]"), q[i]);
        }
        self.non_negative("r", r);
    }
    fn done(self) -> Result<(), EnvError> {
        match self.error {
            None => Ok(()),
            Some(message) => Err(EnvError::InvalidConfig {
                task: self.task,
                message: format!("{message}; change it in the task's config"),
            }),
        }
    }
}

impl Task {
    /// Checks the task's constants: masses, lengths, the time step and the torque or force
    /// limits finite and > 0; frictions, noises, the target region and the reward's weights
    /// finite and >= 0 (the robot's gravity too; the others' finite); at least one substep and one step; the limits that end an episode
    /// (the pendulum's speed, the cart-pole's x and theta) > 0, infinity allowed; the
    /// robot's bumper angle in [0, rest angle) and its rest angle below 90 degrees. Every
    /// deserialised task is checked (a TOML or JSON config), and so is a task built in code
    /// before its episodes run ([`Task::check_params`] calls this).
    ///
    /// # Errors
    /// [`EnvError::InvalidConfig`] naming the first constant out of its range.
    pub fn check_config(&self) -> Result<(), EnvError> {
        let mut c = Check {
            task: self.name(),
            error: None,
        };
        match self {
            Task::Pendulum(p) => {
                c.positive("mass", p.mass);
                c.positive("length", p.length);
                c.finite("gravity", p.gravity);
                c.non_negative("friction", p.friction);
                c.positive("max_torque", p.max_torque);
                c.positive("dt", p.dt);
                c.count("substeps", p.substeps);
                c.count("max_steps", p.max_steps);
                c.limit("max_speed", p.max_speed);
                c.weights(&p.q, p.r);
            }
            Task::Cartpole(p) => {
                c.finite("gravity", p.gravity);
                c.positive("cart_mass", p.cart_mass);
                c.positive("pole_mass", p.pole_mass);
                c.positive("half_length", p.half_length);
                c.positive("dt", p.dt);
                c.count("max_steps", p.max_steps);
                c.non_negative("noise_xdot", p.noise_xdot);
                c.non_negative("noise_thetadot", p.noise_thetadot);
                c.limit("x_limit", p.x_limit);
                c.limit("theta_limit", p.theta_limit);
                c.non_negative("start_x", p.start_x);
                c.non_negative("start_theta", p.start_theta);
                c.non_negative("target", p.target);
                if let Some(m) = p.max_force {
                    c.positive("max_force", m);
                }
                c.weights(&p.q, p.r);
            }
            Task::Robot(p) => {
                c.positive("wheel_mass", p.wheel_mass);
                c.positive("wheel_radius", p.wheel_radius);
                c.positive("body_mass", p.body_mass);
                c.positive("com_distance", p.com_distance);
                c.non_negative("motor_inertia", p.motor_inertia);
                c.non_negative("motor_friction", p.motor_friction);
                c.non_negative("wheel_friction", p.wheel_friction);
                // The bumper's damping is 2 zeta sqrt(k_eff J_eff), k_eff proportional to
                // the gravity: a negative one would make it NaN.
                c.non_negative("gravity", p.gravity);
                c.non_negative("bumper_angle_deg", p.bumper_angle_deg);
                c.positive("rest_angle_deg", p.rest_angle_deg);
                if !(p.rest_angle_deg < 90.0 && p.bumper_angle_deg < p.rest_angle_deg) {
                    c.fail(format!(
                        "bumper_angle_deg ({}) must be below rest_angle_deg ({}), and rest_angle_deg below 90",
                        p.bumper_angle_deg, p.rest_angle_deg
                    ));
                }
                c.non_negative("bumper_damping_ratio", p.bumper_damping_ratio);
                c.positive("max_torque", p.max_torque);
                c.positive("dt", p.dt);
                c.count("substeps", p.substeps);
                c.count("max_steps", p.max_steps);
                c.non_negative("observation_noise", p.observation_noise);
                c.positive("success_angle_deg", p.success_angle_deg);
                c.weights(&p.q, p.r);
            }
        }
        c.done()
    }
}

#[cfg(test)]
mod tests {
    use crate::{CartPoleConfig, EnvError, PendulumConfig, RobotConfig, Task};

    #[test]
    fn the_papers_tasks_pass_and_each_bad_constant_is_named() {
        for task in [Task::pendulum(), Task::cartpole(), Task::robot()] {
            task.check_config().unwrap();
            task.quiet().check_config().unwrap();
        }
        let bad = [
            (
                Task::Pendulum(PendulumConfig {
                    max_torque: -5.0,
                    ..Default::default()
                }),
                "max_torque",
            ),
            (
                Task::Pendulum(PendulumConfig {
                    substeps: 0,
                    ..Default::default()
                }),
                "substeps",
            ),
            (
                Task::Cartpole(CartPoleConfig {
                    max_force: Some(-1.0),
                    ..Default::default()
                }),
                "max_force",
            ),
            (
                Task::Cartpole(CartPoleConfig {
                    dt: 0.0,
                    ..Default::default()
                }),
                "dt",
            ),
            (
                Task::Robot(RobotConfig {
                    bumper_angle_deg: 30.0,
                    rest_angle_deg: 20.0,
                    ..Default::default()
                }),
                "bumper_angle_deg",
            ),
            (
                Task::Robot(RobotConfig {
                    observation_noise: f64::NAN,
                    ..Default::default()
                }),
                "observation_noise",
            ),
            (
                Task::Robot(RobotConfig {
                    gravity: -9.81,
                    ..Default::default()
                }),
                "gravity",
            ),
            (
                Task::Cartpole(CartPoleConfig {
                    q: [1.0, -1.0, 1.0, 1.0],
                    ..Default::default()
                }),
                "q[1]",
            ),
        ];
        for (task, name) in bad {
            let e = task.check_config().unwrap_err();
            assert!(
                matches!(&e, EnvError::InvalidConfig { message, .. } if message.contains(name)),
                "{e}"
            );
            // Every episode path refuses it before stepping (no panic in a clamp).
            let params = vec![0.0; task.dim()];
            assert_eq!(task.episode(&params, 1).unwrap_err(), e);
            assert!(task.evaluate(&params).is_err());
            assert!(task.episodes_batch(&[params.as_slice()], &[1]).is_err());
        }
        // Infinite limits (no termination by them) are allowed.
        Task::Cartpole(CartPoleConfig {
            x_limit: f64::INFINITY,
            ..Default::default()
        })
        .check_config()
        .unwrap();
    }

    #[test]
    fn a_config_file_with_a_bad_constant_is_refused_when_read() {
        let e = serde_json::from_str::<Task>(r#"{"task": "pendulum", "max_torque": -5.0}"#)
            .unwrap_err()
            .to_string();
        assert!(e.contains("max_torque must be a finite number > 0"), "{e}");
        let ok: Task = serde_json::from_str(r#"{"task": "robot"}"#).unwrap();
        assert_eq!(ok, Task::robot());
    }
}
