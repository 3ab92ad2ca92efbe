//! The smartphone robot's switching controller: a linear stabilizer near upright and a CPG
//! destabilizer that pumps energy into the bounce elsewhere (the paper's Fig. 3).

use crate::policy::Policy;

/// Names of the 7 parameters, in order.
pub const PARAM_NAMES: [&str; 7] = ["k1", "k2", "k3", "k4", "phi_s_deg", "omega", "beta"];

/// theta = (k1, k2, k3, k4, phi_s \[deg\], omega \[rad/s\], beta) (TASKS.md section 3).
///
/// If |phi_obs| < phi_s: u = k1 phi + k2 phidot + k3 vartheta + k4 varthetadot (observed);
/// else u = y_c, the CPG's output. Then u is saturated to +-max_torque. The CPG
/// x_c' = omega y_c + beta phidot_obs, y_c' = -omega x_c runs at every step, whichever
/// controller acts, discretised exactly over dt with the input held: a rotation by
/// omega dt of the old state, then x_c += beta phidot sin(omega dt) / omega and
/// y_c -= beta phidot (1 - cos(omega dt)) / omega. phi_s is clamped to \[1, 89\] deg; no
/// other parameter is clamped.
#[derive(Debug, Clone, PartialEq)]
pub struct SwitchingController {
    gains: [f64; 4],
    threshold: f64,
    beta: f64,
    max_torque: f64,
    cos: f64,
    sin: f64,
    /// sin(omega dt) / omega, the input's gain into x_c (dt when omega = 0).
    input_x: f64,
    /// (1 - cos(omega dt)) / omega, the input's gain into y_c (0 when omega = 0).
    input_y: f64,
    xc: f64,
    yc: f64,
    mode: u8,
}

impl SwitchingController {
    /// A controller with parameters `theta` (7 values, see [`PARAM_NAMES`]), control period
    /// `dt` and torque limit `max_torque`.
    ///
    /// Panics unless `theta.len() == 7` (the task checks lengths before building it).
    pub fn new(theta: &[f64], dt: f64, max_torque: f64) -> Self {
        assert_eq!(
            theta.len(),
            7,
            "the switching controller takes 7 parameters"
        );
        let omega = theta[5];
        let (sin, cos) = (omega * dt).sin_cos();
        // Written with half angles, these stay accurate as omega -> 0 (no 0/0).
        let half = 0.5 * omega * dt;
        let sinc_half = if half == 0.0 { 1.0 } else { half.sin() / half };
        let input_x = dt * sinc_half * half.cos(); // sin(w dt) / w = dt sinc(h) cos(h)
        let input_y = dt * sinc_half * half.sin(); // (1 - cos(w dt)) / w = 2 sin^2(h) / w
        SwitchingController {
            gains: [theta[0], theta[1], theta[2], theta[3]],
            threshold: theta[4].clamp(1.0, 89.0).to_radians(),
            beta: theta[6],
            max_torque,
            cos,
            sin,
            input_x,
            input_y,
            xc: 0.0,
            yc: 0.0,
            mode: 0,
        }
    }

    /// The CPG's state (x_c, y_c).
    pub fn cpg_state(&self) -> (f64, f64) {
        (self.xc, self.yc)
    }

    /// Advances the CPG by one control period with input phidot_obs held.
    #[inline]
    pub fn advance_cpg(&mut self, phidot_obs: f64) {
        let (x, y) = (self.xc, self.yc);
        let b = self.beta * phidot_obs;
        self.xc = self.cos * x + self.sin * y + b * self.input_x;
        self.yc = -self.sin * x + self.cos * y - b * self.input_y;
    }

    /// (gains, threshold \[rad\], beta, cos(omega dt), sin(omega dt), input_x, input_y): what the
    /// batched rollout needs to run this controller lane-wise.
    pub fn coefficients(&self) -> ([f64; 4], f64, f64, f64, f64, f64, f64) {
        (
            self.gains,
            self.threshold,
            self.beta,
            self.cos,
            self.sin,
            self.input_x,
            self.input_y,
        )
    }

    /// Sets the CPG's state (for tests and for a warm start).
    pub fn set_cpg_state(&mut self, xc: f64, yc: f64) {
        self.xc = xc;
        self.yc = yc;
    }
}

impl Policy for SwitchingController {
    fn reset(&mut self) {
        self.xc = 0.0;
        self.yc = 0.0;
        self.mode = 0;
    }

    /// Mode 0: the linear stabilizer acted; mode 1: the CPG destabilizer.
    #[inline]
    fn act(&mut self, o: &[f64]) -> f64 {
        let u = if o[0].abs() < self.threshold {
            self.mode = 0;
            self.gains[0] * o[0]
                + self.gains[1] * o[1]
                + self.gains[2] * o[2]
                + self.gains[3] * o[3]
        } else {
            self.mode = 1;
            self.yc
        };
        self.advance_cpg(o[1]);
        u.clamp(-self.max_torque, self.max_torque)
    }

    fn mode(&self) -> u8 {
        self.mode
    }
}
