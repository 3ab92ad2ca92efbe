//! [`Task`]'s batched entry points: many episodes, a chunk of lanes at a time.

use super::{CARTPOLE_LANES, PENDULUM_LANES, ROBOT_LANES};
use crate::cartpole::{CartPoleConfig, random_start};
use crate::env::Env;
use crate::error::EnvError;
use crate::pendulum::Pendulum;
use crate::task::{
    EVAL_EPISODES, EndReason, Episode, Evaluation, PENDULUM_SUCCESS_ANGLE, PENDULUM_SUCCESS_WINDOW,
    ROBOT_EVAL_SEED, Task, cartpole_eval_start, pendulum_eval_start,
};
use rand::SeedableRng;
use rand::rngs::Xoshiro256PlusPlus;

/// Where each batched episode starts.
enum Starts<'a> {
    /// From each seed, as `Task::episode` draws it.
    Random(&'a [u64]),
    /// From these states, with these noise seeds.
    At(&'a [Vec<f64>], &'a [u64]),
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
        Ok(self.run_batch(params, Starts::Random(seeds)))
    }

    /// The evaluation protocol of [`Task::evaluate`], its 10 episodes stepped in SIMD lanes.
    ///
    /// # Errors
    /// Those of [`Task::check_params`].
    pub fn evaluate_batch(&self, params: &[f64]) -> Result<Evaluation, EnvError> {
        self.check_params(params)?;
        let all = vec![params; EVAL_EPISODES];
        let episodes = match self {
            Task::Pendulum(_) => {
                let starts: Vec<Vec<f64>> = (0..EVAL_EPISODES)
                    .map(|k| pendulum_eval_start(k).to_vec())
                    .collect();
                self.run_batch(&all, Starts::At(&starts, &[0; EVAL_EPISODES]))
            }
            Task::Cartpole(c) => {
                let quiet = Task::Cartpole(CartPoleConfig {
                    noise_xdot: 0.0,
                    noise_thetadot: 0.0,
                    ..c.clone()
                });
                let starts: Vec<Vec<f64>> = (0..EVAL_EPISODES)
                    .map(|k| cartpole_eval_start(k).to_vec())
                    .collect();
                quiet.run_batch(&all, Starts::At(&starts, &[0; EVAL_EPISODES]))
            }
            Task::Robot(_) => {
                let seeds: Vec<u64> = (0..EVAL_EPISODES as u64)
                    .map(|k| ROBOT_EVAL_SEED + k)
                    .collect();
                self.run_batch(&all, Starts::Random(&seeds))
            }
        };
        Ok(Evaluation::of(&episodes))
    }

    /// How many episodes of this task one batched chunk steps together.
    pub fn batch_lanes(&self) -> usize {
        match self {
            Task::Pendulum(_) => PENDULUM_LANES,
            Task::Cartpole(_) => CARTPOLE_LANES,
            Task::Robot(_) => ROBOT_LANES,
        }
    }

    fn run_batch(&self, params: &[&[f64]], starts: Starts<'_>) -> Vec<Episode> {
        let n = params.len();
        let lanes = self.batch_lanes();
        let mut out = Vec::with_capacity(n);
        for lo in (0..n).step_by(lanes) {
            let hi = (lo + lanes).min(n);
            let chunk = &params[lo..hi];
            match self {
                Task::Pendulum(c) => {
                    let s: Vec<[f64; 2]> = (lo..hi)
                        .map(|i| match &starts {
                            Starts::Random(seeds) => Pendulum::new(c.clone()).reset(seeds[i]),
                            Starts::At(states, _) => [states[i][0], states[i][1]],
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
                        .map(|i| match &starts {
                            Starts::Random(seeds) => random_start(c, seeds[i]),
                            Starts::At(states, seeds) => (
                                [states[i][0], states[i][1], states[i][2], states[i][3]],
                                Xoshiro256PlusPlus::seed_from_u64(seeds[i]),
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
                        .map(|i| match &starts {
                            Starts::Random(seeds) => (rest, seeds[i]),
                            Starts::At(states, seeds) => (
                                [states[i][0], states[i][1], states[i][2], states[i][3]],
                                seeds[i],
                            ),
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
