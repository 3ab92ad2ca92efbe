//! Batched rollouts: up to 8 or 16 episodes of one task advance together, one control
//! step at a time, in structure-of-arrays layout, so that the arithmetic of all of them runs
//! in SIMD registers (AVX-512: 8 doubles; AVX2: 4); [`crate::Task::batch_lanes`] says how
//! many per task.
//!
//! The scalar path (`Task::episode`) stays the reference. The batched path computes the same
//! equations with the same operations in the same order and the same transcendental kernels
//! ([`crate::math`]), so each of its episodes is bit for bit the scalar one (tested on every
//! task, with random and evaluation starts). Its results do not depend on the CPU: each
//! chunk's step function is compiled for AVX-512, AVX2 and baseline x86-64 (the
//! `multiversion` crate picks one at run time), and none of them fuses or reorders
//! floating-point operations.
//! Terminated episodes stay in their lane, masked out, their return frozen.

// Lane loops index several arrays by the same lane; iterators would hide that.
#![allow(clippy::needless_range_loop)]

pub mod cartpole;
mod episodes;
pub mod lanes;
pub mod pendulum;
pub mod robot;

/// Lanes of the pendulum's chunks: 16, two AVX-512 registers per value, so that two
/// independent dependency chains hide the latency of the polynomial kernels.
pub const PENDULUM_LANES: usize = 16;
/// Lanes of the cart-pole's chunks (16, as the pendulum's).
pub const CARTPOLE_LANES: usize = 16;
/// Lanes of the robot's chunks: 8, as its RK4 state of 16 lanes spills out of registers.
pub const ROBOT_LANES: usize = 8;

/// Per-lane bookkeeping of a chunk of episodes: return, steps, end, success window.
#[derive(Debug, Clone)]
pub(crate) struct Book<const L: usize> {
    pub ret: [f64; L],
    pub steps: [usize; L],
    pub alive: [bool; L],
    pub terminated: [bool; L],
    pub window_ok: [bool; L],
    max_steps: usize,
    window_start: usize,
}

impl<const L: usize> Book<L> {
    /// `active` lanes run; the others start finished and are ignored.
    pub fn new(active: usize, max_steps: usize, window: usize) -> Self {
        let mut alive = [false; L];
        alive[..active].fill(true);
        Book {
            ret: [0.0; L],
            steps: [0; L],
            alive,
            terminated: [false; L],
            window_ok: [true; L],
            max_steps,
            window_start: max_steps.saturating_sub(window),
        }
    }

    /// Any lane still running.
    #[inline(always)]
    pub fn any_alive(&self) -> bool {
        self.alive.iter().any(|&a| a)
    }

    /// Before step `t`: marks lanes whose state fails the success predicate in the window.
    #[inline(always)]
    pub fn check_window(&mut self, t: usize, ok: &[bool; L]) {
        if t >= self.window_start {
            for l in 0..L {
                if self.alive[l] && !ok[l] {
                    self.window_ok[l] = false;
                }
            }
        }
    }

    /// After a step: adds the rewards of the running lanes and ends those that terminated or
    /// reached the step limit.
    #[inline(always)]
    pub fn record(&mut self, reward: &[f64; L], terminated: &[bool; L]) {
        for l in 0..L {
            if self.alive[l] {
                self.ret[l] += reward[l];
                self.steps[l] += 1;
                if terminated[l] {
                    self.terminated[l] = true;
                    self.alive[l] = false;
                } else if self.steps[l] >= self.max_steps {
                    self.alive[l] = false;
                }
            }
        }
    }

    /// Whether lane `l` ran to the end with its success predicate holding over the window
    /// (false when it terminated).
    pub fn window_held(&self, l: usize) -> bool {
        !self.terminated[l] && self.window_ok[l]
    }
}
