//! [`Task`]'s batched entry points: many episodes, a chunk of lanes at a time.

use super::{CARTPOLE_LANES, PENDULUM_LANES, ROBOT_LANES};
use crate::cartpole::random_start;
use crate::env::Env;
use crate::error::EnvError;
use crate::pendulum::Pendulum;
use crate::task::{
    EndReason, Episode, Evaluation, PENDULUM_SUCCESS_ANGLE, PENDULUM_SUCCESS_WINDOW, Protocol, Task,
};
use rand::SeedableRng;
use rand::rngs::Xoshiro256PlusPlus;

/// Where one batched episode starts (its state, or None to draw it from the seed as
/// `Task::episode` does) and the seed of its noise.
#[derive(Clone, Copy)]
struct Start<'a> {
    state: Option<&'a [f64]>,
    seed: u64,
}

fn episode(ret: f64, steps: usize, terminated: bool, success: bool) -> Episode {
    Episode {
        ret,
        steps,
        end: if terminated {
            EndReason::Terminated
        } else {
            EndReason::Truncated
        },
        success,
        trajectory: None,
    }
}

impl Task {
    /// One episode per (parameters, seed) pair, as [`Task::episode`] runs them, stepped
    /// [`Task::batch_lanes`] at a time in SIMD lanes (see [`crate::batch`]). Returns and successes agree
    /// with the scalar path to about 1e-12 relative; no trajectory is recorded.
    ///
    /// # Errors
    /// [`EnvError::LengthMismatch`] unless there is one seed per parameter vector; those of
    /// [`Task::check_params`] for any vector. Nothing is run then.
    pub fn episodes_batch(
        &self,
        params: &[&[f64]],
        seeds: &[u64],
    ) -> Result<Vec<Episode>, EnvError> {
        if params.len() != seeds.len() {
            return Err(EnvError::LengthMismatch {
                what: "episode seeds (give one per parameter vector)",
                expected: params.len(),
                found: seeds.len(),
            });
        }
        for p in params {
            self.check_params(p)?;
        }
        let starts: Vec<Start<'_>> = seeds
            .iter()
            .map(|&seed| Start { state: None, seed })
            .collect();
        Ok(self.run_batch(params, &starts))
    }

    /// The task's own evaluation protocol ([`Task::protocol`]), its episodes stepped in SIMD
    /// lanes.
    ///
    /// # Errors
    /// Those of [`Task::check_params`].
    pub fn evaluate_batch(&self, params: &[f64]) -> Result<Evaluation, EnvError> {
        self.evaluate_batch_with(params, &self.protocol())
    }

    /// [`Task::evaluate_with`], its episodes stepped in SIMD lanes: the same evaluation, bit
    /// for bit.
    ///
    /// # Errors
    /// Those of [`Task::check_params`] and [`Task::check_protocol`]; nothing is run then.
    pub fn evaluate_batch_with(
        &self,
        params: &[f64],
        protocol: &Protocol,
    ) -> Result<Evaluation, EnvError> {
        let task = self.for_protocol(params, protocol)?;
        let all = vec![params; protocol.episodes.len()];
        let starts: Vec<Start<'_>> = protocol
            .episodes
            .iter()
            .map(|e| Start {
                state: e.start.as_deref(),
                seed: e.seed,
            })
            .collect();
        let episodes = task.run_batch(&all, &starts);
        Ok(Evaluation::with_threshold(&episodes, protocol.success_min))
    }

    /// How many episodes of this task one batched chunk steps together.
    pub fn batch_lanes(&self) -> usize {
        match self {
            Task::Pendulum(_) => PENDULUM_LANES,
            Task::Cartpole(_) => CARTPOLE_LANES,
            Task::Robot(_) => ROBOT_LANES,
        }
    }

    fn run_batch(&self, params: &[&[f64]], starts: &[Start<'_>]) -> Vec<Episode> {
        let n = params.len();
        let lanes = self.batch_lanes();
        let mut out = Vec::with_capacity(n);
        for lo in (0..n).step_by(lanes) {
            let hi = (lo + lanes).min(n);
            let chunk = &params[lo..hi];
            match self {
                Task::Pendulum(c) => {
                    let s: Vec<[f64; 2]> = (lo..hi)
                        .map(|i| match starts[i].state {
                            None => Pendulum::new(c.clone()).reset(starts[i].seed),
                            Some(s) => [s[0], s[1]],
                        })
                        .collect();
                    let res = super::pendulum::run_chunk(
                        c,
                        chunk,
                        &s,
                        PENDULUM_SUCCESS_WINDOW,
                        PENDULUM_SUCCESS_ANGLE,
                    );
                    out.extend(
                        res.into_iter()
                            .map(|(r, st, term, ok)| episode(r, st, term, ok)),
                    );
                }
                Task::Cartpole(c) => {
                    let (s, mut rngs): (Vec<[f64; 4]>, Vec<Xoshiro256PlusPlus>) = (lo..hi)
                        .map(|i| match starts[i].state {
                            None => random_start(c, starts[i].seed),
                            Some(s) => (
                                [s[0], s[1], s[2], s[3]],
                                Xoshiro256PlusPlus::seed_from_u64(starts[i].seed),
                            ),
                        })
                        .unzip();
                    let res = super::cartpole::run_chunk(c, chunk, &s, &mut rngs);
                    out.extend(
                        res.into_iter()
                            .map(|(r, st, term, ok)| episode(r, st, term, ok)),
                    );
                }
                Task::Robot(c) => {
                    let rest = [c.rest_angle_deg.to_radians(), 0.0, 0.0, 0.0];
                    let (s, seeds): (Vec<[f64; 4]>, Vec<u64>) = (lo..hi)
                        .map(|i| match starts[i].state {
                            None => (rest, starts[i].seed),
                            Some(s) => ([s[0], s[1], s[2], s[3]], starts[i].seed),
                        })
                        .unzip();
                    let limit = c.success_angle_deg.to_radians();
                    let res =
                        super::robot::run_chunk(c, chunk, &s, &seeds, c.success_window, limit);
                    out.extend(res.into_iter().map(|(r, st, ok)| episode(r, st, false, ok)));
                }
            }
        }
        out
    }
}
