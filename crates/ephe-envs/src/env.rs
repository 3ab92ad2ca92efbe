//! The environment interface (gymnasium's meaning, Rust types) and the shared reward.

/// The result of one control step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step<O> {
    /// What the controller sees after the step.
    pub observation: O,
    /// r_t, computed from the state and action of this step before integrating.
    pub reward: f64,
    /// The episode ended by the task's termination rule.
    pub terminated: bool,
    /// The episode ended at the step limit.
    pub truncated: bool,
}

/// An episodic environment with a scalar action, advanced at a fixed control period with the
/// action held constant over the period (zero-order hold).
pub trait Env {
    /// Observation type (a fixed-size array).
    type Obs: Copy + AsRef<[f64]>;
    /// Starts an episode: draws the start state from `seed` and seeds the episode's noise.
    fn reset(&mut self, seed: u64) -> Self::Obs;
    /// Starts an episode from the given true state; `seed` seeds the noise.
    fn reset_to(&mut self, state: Self::Obs, seed: u64) -> Self::Obs;
    /// Applies `action` for one control period.
    fn step(&mut self, action: f64) -> Step<Self::Obs>;
    /// The true state (what the reward is computed from).
    fn state(&self) -> Self::Obs;
    /// Number of steps taken in this episode.
    fn steps(&self) -> usize;
}

/// r = exp(-x' Q x - R u^2) for diagonal Q, the reward of every task (the paper's Eq. 10).
#[inline]
pub fn quadratic_reward(x: &[f64], q_diag: &[f64], u: f64, r: f64) -> f64 {
    let cost: f64 = x.iter().zip(q_diag).map(|(x, q)| q * x * x).sum();
    crate::math::exp(-cost - r * u * u)
}

/// One classic fourth-order Runge-Kutta step of `dx/dt = f(x)` over `h`.
#[inline]
pub(crate) fn rk4<const N: usize>(
    x: [f64; N],
    h: f64,
    f: impl Fn(&[f64; N]) -> [f64; N],
) -> [f64; N] {
    let add = |a: &[f64; N], b: &[f64; N], s: f64| -> [f64; N] {
        let mut out = *a;
        for i in 0..N {
            out[i] += s * b[i];
        }
        out
    };
    let k1 = f(&x);
    let k2 = f(&add(&x, &k1, 0.5 * h));
    let k3 = f(&add(&x, &k2, 0.5 * h));
    let k4 = f(&add(&x, &k3, h));
    let mut out = x;
    for i in 0..N {
        out[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
    out
}
