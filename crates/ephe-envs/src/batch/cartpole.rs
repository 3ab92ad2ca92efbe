//! The cart-pole with the linear policy, [`super::CARTPOLE_LANES`] episodes at a time.

use super::Book;
use super::CARTPOLE_LANES as LANES;
use super::lanes::{exp, sin_cos};
use crate::cartpole::{CartPoleConfig, noise_uniforms};
use crate::math;
use rand::rngs::Xoshiro256PlusPlus;

/// One value per lane.
type V = [f64; LANES];

/// One chunk's result per lane: return, steps, terminated, in the target region at the end.
pub(crate) type LaneResult = (f64, usize, bool, bool);

/// Runs up to [`super::CARTPOLE_LANES`] episodes (`gains[l]`, from `starts[l]`, noise from `rngs[l]`, which
/// continue where the start was drawn) in lockstep.
pub(crate) fn run_chunk(
    c: &CartPoleConfig,
    gains: &[&[f64]],
    starts: &[[f64; 4]],
    rngs: &mut [Xoshiro256PlusPlus],
) -> Vec<LaneResult> {
    let active = gains.len();
    let mut k = [[0.0; LANES]; 4];
    let mut s = [[0.0; LANES]; 4];
    for l in 0..LANES {
        let src = l.min(active - 1);
        for i in 0..4 {
            k[i][l] = gains[src][i];
            s[i][l] = starts[src][i];
        }
    }
    let mut book = Book::new(active, c.max_steps, 0);
    chunk_loop(c, &k, &mut s, &mut book, rngs);
    (0..active)
        .map(|l| {
            let in_target = s[0][l].abs() <= c.target && s[2][l].abs() <= c.target;
            (
                book.ret[l],
                book.steps[l],
                book.terminated[l],
                !book.terminated[l] && in_target,
            )
        })
        .collect()
}

#[multiversion::multiversion(targets("x86_64+avx512f+avx512dq+avx512vl", "x86_64+avx2+fma"))]
fn chunk_loop(
    c: &CartPoleConfig,
    k: &[V; 4],
    s: &mut [V; 4],
    book: &mut Book<LANES>,
    rngs: &mut [Xoshiro256PlusPlus],
) {
    let total = c.cart_mass + c.pole_mass;
    while book.any_alive() {
        // The policy, the force limit and the reward each in a loop of its own over the
        // lanes, with no branch or panic path inside, so that each is vectorised across
        // the lanes (one loop of all three stayed scalar: `perf annotate`).
        let mut u = [0.0; LANES];
        for l in 0..LANES {
            // LinearPolicy: sum of k_i x_i (f64's Sum starts from -0.0).
            let a = -0.0 + k[0][l] * s[0][l] + k[1][l] * s[1][l] + k[2][l] * s[2][l];
            u[l] = a + k[3][l] * s[3][l];
        }
        if let Some(m) = c.max_force {
            // f64::clamp(-m, m) (m >= 0, checked with the config) without its assertion:
            // the same comparisons in the same order, so NaN passes through as it does.
            for ul in &mut u {
                if *ul < -m {
                    *ul = -m;
                }
                if *ul > m {
                    *ul = m;
                }
            }
        }
        let q = &c.q;
        let mut cost = [0.0; LANES];
        for l in 0..LANES {
            let x = -0.0
                + q[0] * s[0][l] * s[0][l]
                + q[1] * s[1][l] * s[1][l]
                + q[2] * s[2][l] * s[2][l]
                + q[3] * s[3][l] * s[3][l];
            cost[l] = -x - c.r * u[l] * u[l];
        }
        let reward = exp(&cost);
        // CartPole::euler_step, Gymnasium's order.
        let (sin, cos) = sin_cos(&s[2]);
        for l in 0..LANES {
            let (xdot, thetadot) = (s[1][l], s[3][l]);
            let temp = (u[l] + c.pole_mass * c.half_length * thetadot * thetadot * sin[l]) / total;
            let theta_acc = (c.gravity * sin[l] - cos[l] * temp)
                / (c.half_length * (4.0 / 3.0 - c.pole_mass * cos[l] * cos[l] / total));
            let x_acc = temp - c.pole_mass * c.half_length * theta_acc * cos[l] / total;
            s[0][l] += c.dt * xdot;
            s[1][l] = xdot + c.dt * x_acc;
            s[2][l] += c.dt * thetadot;
            s[3][l] = thetadot + c.dt * theta_acc;
        }
        // Dynamics noise: the uniforms drawn per running lane from its own stream, in the
        // scalar path's order, then the Box-Muller transform in SIMD lanes.
        if c.noise_xdot > 0.0 || c.noise_thetadot > 0.0 {
            let mut u1 = [1.0; LANES];
            let mut u2 = [0.0; LANES];
            for (l, rng) in rngs.iter_mut().enumerate() {
                if book.alive[l] {
                    (u1[l], u2[l]) = noise_uniforms(rng);
                }
            }
            let mut z1 = [0.0; LANES];
            let mut z2 = [0.0; LANES];
            for l in 0..LANES {
                (z1[l], z2[l]) = math::normal_pair(u1[l], u2[l]);
            }
            for l in 0..LANES {
                if c.noise_xdot > 0.0 {
                    s[1][l] += c.noise_xdot * z1[l];
                }
                if c.noise_thetadot > 0.0 {
                    s[3][l] += c.noise_thetadot * z2[l];
                }
            }
        }
        let mut terminated = [false; LANES];
        for l in 0..LANES {
            terminated[l] = !(s[0][l].abs() < c.x_limit
                && s[2][l].abs() < c.theta_limit
                && s[1][l].is_finite()
                && s[3][l].is_finite());
        }
        book.record(&reward, &terminated);
    }
}
