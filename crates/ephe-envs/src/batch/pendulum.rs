//! The pendulum swing-up with the 16x16 RBF policy, [`super::PENDULUM_LANES`] episodes at a time.

use super::Book;
use super::PENDULUM_LANES as LANES;
use super::lanes::{exp, sin_cos, tanh};
use crate::pendulum::PendulumConfig;
use crate::policy::{RBF_GRID, RbfAxis, RbfGrid};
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

/// [`RbfAxis::features`] lane-wise: the same operations in the same order.
#[inline(always)]
fn axis_features(axis: &RbfAxis, x: &V) -> [V; RBF_GRID] {
    const LAST: usize = RBF_GRID - 1;
    let mut g = [[0.0; LANES]; RBF_GRID];
    let (mut first, mut last) = ([0.0; LANES], [0.0; LANES]);
    let (mut up, mut down) = ([0.0; LANES], [0.0; LANES]);
    for l in 0..LANES {
        let xl = x[l].clamp(axis.low, axis.high);
        let (d, e) = (xl - axis.first, xl - axis.last);
        first[l] = axis.curvature * (d * d);
        last[l] = axis.curvature * (e * e);
        up[l] = axis.slope * d;
        down[l] = -(axis.slope * e);
    }
    g[0] = exp(&first);
    g[LAST] = exp(&last);
    let up = exp(&up);
    let down = exp(&down);
    for k in 0..RBF_GRID / 2 - 1 {
        for l in 0..LANES {
            g[k + 1][l] = (g[k][l] * up[l]) * axis.ratios[k];
            g[LAST - 1 - k][l] = (g[LAST - k][l] * down[l]) * axis.ratios[k];
        }
    }
    g
}

/// The pendulum's (phi', phidot') at (x0, x1): (x1, -mu' x1 + g' sin x0 + u').
#[inline(always)]
fn derivative(x0: &V, x1: &V, a_fric: f64, a_grav: f64, a_u: &V) -> (V, V) {
    let (s, _) = sin_cos(x0);
    let mut d1 = [0.0; LANES];
    for l in 0..LANES {
        d1[l] = -a_fric * x1[l] + a_grav * s[l] + a_u[l];
    }
    (*x1, d1)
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
    let (angle_axis, velocity_axis) = RbfGrid::axes();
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
        // The factors by RbfAxis::features's recurrence, lane-wise.
        let a = axis_features(angle_axis, &w);
        let b = axis_features(velocity_axis, phidot);
        // Each row's inner sum runs over j in order, as the scalar path's, and the rows
        // enter the total in order; two rows advance together, their accumulators held in
        // registers (one row's serial sum left the adder waiting on its own latency).
        let mut total = [0.0; LANES];
        for i in (0..RBF_GRID).step_by(2) {
            let mut upper = [-0.0; LANES]; // f64's Sum starts from -0.0
            let mut lower = [-0.0; LANES];
            for j in 0..RBF_GRID {
                for l in 0..LANES {
                    upper[l] += theta[i][j][l] * b[j][l];
                    lower[l] += theta[i + 1][j][l] * b[j][l];
                }
            }
            for l in 0..LANES {
                total[l] += a[i][l] * upper[l];
            }
            for l in 0..LANES {
                total[l] += a[i + 1][l] * lower[l];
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
        // A function, not a closure: the closure was not inlined (a third of the time).
        let f = |x0: &V, x1: &V| derivative(x0, x1, a_fric, a_grav, &a_u);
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
