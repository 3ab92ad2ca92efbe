//! The pendulum swing-up with the 16x16 RBF policy, [`super::PENDULUM_LANES`] episodes at a time.

use super::Book;
use super::PENDULUM_LANES as LANES;
use super::lanes::{exp, sin_cos, tanh};
use crate::pendulum::PendulumConfig;
use crate::policy::{RBF_GRID, RbfGrid};
use std::f64::consts::PI;

/// One value per lane.
type V = [f64; LANES];

/// One chunk's result per lane: return, steps, terminated, success window held.
pub(crate) type LaneResult = (f64, usize, bool, bool);

/// Runs up to [`super::PENDULUM_LANES`] episodes (`thetas[l]` with 256 weights, from `starts[l]`) in lockstep;
/// `window` and `angle` are the success rule (|phi_w| < angle over the last `window`
/// pre-step states).
pub(crate) fn run_chunk(
    c: &PendulumConfig,
    thetas: &[&[f64]],
    starts: &[[f64; 2]],
    window: usize,
    angle: f64,
) -> Vec<LaneResult> {
    let active = thetas.len();
    debug_assert!(active <= LANES && starts.len() == active);
    // theta[i][j][lane], the layout the bilinear form reads lane-wise.
    let mut theta = Box::new([[[0.0; LANES]; RBF_GRID]; RBF_GRID]);
    let mut phi = [0.0; LANES];
    let mut phidot = [0.0; LANES];
    for l in 0..LANES {
        let src = l.min(active - 1); // idle lanes copy a running one
        for i in 0..RBF_GRID {
            for j in 0..RBF_GRID {
                theta[i][j][l] = thetas[src][i * RBF_GRID + j];
            }
        }
        phi[l] = starts[src][0];
        phidot[l] = starts[src][1];
    }
    let mut book = Book::new(active, c.max_steps, window);
    chunk_loop(c, &theta, &mut phi, &mut phidot, &mut book, angle);
    (0..active)
        .map(|l| {
            (
                book.ret[l],
                book.steps[l],
                book.terminated[l],
                book.window_held(l),
            )
        })
        .collect()
}

/// wrap_angle lane-wise: phi - 2 pi floor((phi + pi) / (2 pi)).
#[inline(always)]
fn wrap(phi: &V) -> V {
    let two_pi = 2.0 * PI;
    let mut out = [0.0; LANES];
    for l in 0..LANES {
        out[l] = phi[l] - two_pi * ((phi[l] + PI) / two_pi).floor();
    }
    out
}

/// The episode loop, compiled for AVX-512, AVX2 and baseline x86-64.
#[multiversion::multiversion(targets("x86_64+avx512f+avx512dq+avx512vl", "x86_64+avx2+fma"))]
fn chunk_loop(
    c: &PendulumConfig,
    theta: &[[V; RBF_GRID]; RBF_GRID],
    phi: &mut V,
    phidot: &mut V,
    book: &mut Book<LANES>,
    angle: f64,
) {
    let ka = -0.5 / (RbfGrid::ANGLE_WIDTH * RbfGrid::ANGLE_WIDTH);
    let kb = -0.5 / (RbfGrid::VELOCITY_WIDTH * RbfGrid::VELOCITY_WIDTH);
    let ml2 = c.mass * c.length * c.length;
    let (a_fric, a_grav) = (c.friction / ml2, c.gravity / c.length);
    let h = c.dt / c.substeps as f64;
    let mut t = 0;
    while book.any_alive() {
        // The success window looks at the state before the step.
        let w = wrap(phi);
        let mut ok = [false; LANES];
        for l in 0..LANES {
            ok[l] = w[l].abs() < angle;
        }
        book.check_window(t, &ok);
        // Policy: u = u_max tanh(sum_i a_i sum_j theta_ij b_j) (RbfPolicy::activation).
        let mut a = [[0.0; LANES]; RBF_GRID];
        let mut b = [[0.0; LANES]; RBF_GRID];
        for k in 0..RBF_GRID {
            let (ck, dk) = (RbfGrid::angle_centre(k), RbfGrid::velocity_centre(k));
            let mut xa = [0.0; LANES];
            let mut xb = [0.0; LANES];
            for l in 0..LANES {
                let da = w[l] - ck;
                let db = phidot[l] - dk;
                xa[l] = ka * (da * da);
                xb[l] = kb * (db * db);
            }
            a[k] = exp(&xa);
            b[k] = exp(&xb);
        }
        let mut total = [0.0; LANES];
        for i in 0..RBF_GRID {
            let mut inner = [-0.0; LANES]; // f64's Sum starts from -0.0
            for j in 0..RBF_GRID {
                for l in 0..LANES {
                    inner[l] += theta[i][j][l] * b[j][l];
                }
            }
            for l in 0..LANES {
                total[l] += a[i][l] * inner[l];
            }
        }
        let th = tanh(&total);
        let mut u = [0.0; LANES];
        let mut cost = [0.0; LANES];
        for l in 0..LANES {
            u[l] = (c.max_torque * th[l]).clamp(-c.max_torque, c.max_torque);
            // quadratic_reward on (phi_w, phidot): -0.0 + q0 w w + q1 pd pd.
            cost[l] = -0.0 + c.q[0] * w[l] * w[l] + c.q[1] * phidot[l] * phidot[l];
            cost[l] = -cost[l] - c.r * u[l] * u[l];
        }
        let reward = exp(&cost);
        // RK4 on (phi, phidot), `substeps` substeps (env::rk4 with Pendulum's f).
        let mut a_u = [0.0; LANES];
        for l in 0..LANES {
            a_u[l] = u[l] / ml2;
        }
        let f = |x0: &V, x1: &V| -> (V, V) {
            let (s, _) = sin_cos(x0);
            let mut d1 = [0.0; LANES];
            for l in 0..LANES {
                d1[l] = -a_fric * x1[l] + a_grav * s[l] + a_u[l];
            }
            (*x1, d1)
        };
        for _ in 0..c.substeps {
            let (k1a, k1b) = f(phi, phidot);
            let (mut y0, mut y1) = (*phi, *phidot);
            for l in 0..LANES {
                y0[l] += 0.5 * h * k1a[l];
                y1[l] += 0.5 * h * k1b[l];
            }
            let (k2a, k2b) = f(&y0, &y1);
            let (mut y0, mut y1) = (*phi, *phidot);
            for l in 0..LANES {
                y0[l] += 0.5 * h * k2a[l];
                y1[l] += 0.5 * h * k2b[l];
            }
            let (k3a, k3b) = f(&y0, &y1);
            let (mut y0, mut y1) = (*phi, *phidot);
            for l in 0..LANES {
                y0[l] += h * k3a[l];
                y1[l] += h * k3b[l];
            }
            let (k4a, k4b) = f(&y0, &y1);
            for l in 0..LANES {
                phi[l] += h / 6.0 * (k1a[l] + 2.0 * k2a[l] + 2.0 * k3a[l] + k4a[l]);
                phidot[l] += h / 6.0 * (k1b[l] + 2.0 * k2b[l] + 2.0 * k3b[l] + k4b[l]);
            }
        }
        let mut terminated = [false; LANES];
        for l in 0..LANES {
            terminated[l] = !(phidot[l].abs() < c.max_speed && phi[l].is_finite());
        }
        book.record(&reward, &terminated);
        t += 1;
    }
}
