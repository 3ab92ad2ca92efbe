//! The smartphone robot with the switching controller, [`super::ROBOT_LANES`] episodes at a time.

use super::Book;
use super::ROBOT_LANES as LANES;
use super::lanes::{exp, sin_cos};
use crate::controller::SwitchingController;
use crate::robot::{RobotConfig, RobotModel};
use rand::SeedableRng;
use rand::rngs::Xoshiro256PlusPlus;
use rand_distr::{Distribution, StandardNormal};

/// One value per lane.
type V = [f64; LANES];

/// One chunk's result per lane: return, steps, success window held.
pub(crate) type LaneResult = (f64, usize, bool);

/// The controller's coefficients, lane-wise.
struct Controllers {
    gains: [V; 4],
    threshold: V,
    beta: V,
    cos: V,
    sin: V,
    input_x: V,
    input_y: V,
}

/// Runs up to [`super::ROBOT_LANES`] episodes (`params[l]`, from `starts[l]`, observation noise seeded by
/// `seeds[l]`) in lockstep; success is |phi| < `limit` over the last `window` pre-step states.
pub(crate) fn run_chunk(
    c: &RobotConfig,
    params: &[&[f64]],
    starts: &[[f64; 4]],
    seeds: &[u64],
    window: usize,
    limit: f64,
) -> Vec<LaneResult> {
    let active = params.len();
    let mut ctl = Controllers {
        gains: [[0.0; LANES]; 4],
        threshold: [0.0; LANES],
        beta: [0.0; LANES],
        cos: [0.0; LANES],
        sin: [0.0; LANES],
        input_x: [0.0; LANES],
        input_y: [0.0; LANES],
    };
    let mut x = [[0.0; LANES]; 4];
    let mut rngs: Vec<Xoshiro256PlusPlus> = Vec::with_capacity(active);
    for l in 0..LANES {
        let src = l.min(active - 1);
        // The same constructor as the scalar path, so these coefficients are its bits.
        let (g, thr, beta, cos, sin, ix, iy) =
            SwitchingController::new(params[src], c.dt, c.max_torque).coefficients();
        for i in 0..4 {
            ctl.gains[i][l] = g[i];
            x[i][l] = starts[src][i];
        }
        (ctl.threshold[l], ctl.beta[l], ctl.cos[l], ctl.sin[l]) = (thr, beta, cos, sin);
        (ctl.input_x[l], ctl.input_y[l]) = (ix, iy);
        if l < active {
            rngs.push(Xoshiro256PlusPlus::seed_from_u64(seeds[l]));
        }
    }
    let model = RobotModel::new(c);
    let mut book = Book::new(active, c.max_steps, window);
    chunk_loop(c, &model, &ctl, &mut x, &mut book, &mut rngs, limit);
    (0..active)
        .map(|l| (book.ret[l], book.steps[l], book.window_held(l)))
        .collect()
}

/// The observation: the true state plus N(0, noise^2) per component, lane by lane in the
/// scalar path's order.
#[inline(always)]
fn observe(
    c: &RobotConfig,
    x: &[V; 4],
    rngs: &mut [Xoshiro256PlusPlus],
    book: &Book<LANES>,
) -> [V; 4] {
    let mut o = *x;
    if c.observation_noise > 0.0 {
        for (l, rng) in rngs.iter_mut().enumerate() {
            if book.alive[l] {
                for oi in o.iter_mut() {
                    let z: f64 = StandardNormal.sample(rng);
                    oi[l] += c.observation_noise * z;
                }
            }
        }
    }
    o
}

/// RobotModel::derivative lane-wise.
#[inline(always)]
fn derivative(m: &RobotModel, x: &[V; 4], u: &V) -> [V; 4] {
    let (sin, cos) = sin_cos(&x[0]);
    let mut d = [[0.0; LANES]; 4];
    for l in 0..LANES {
        let (phi, phidot, thetadot) = (x[0][l], x[1][l], x[3][l]);
        let e12 = m.mlr * cos[l] - m.two_jm;
        let rhs1 = 2.0 * u[l] + m.mlr * phidot * phidot * sin[l] - 2.0 * (m.fm + m.fw) * thetadot
            + 2.0 * m.fm * phidot;
        // RobotModel::bumper_torque.
        let bumper = if phi.abs() <= m.phi_c {
            0.0
        } else {
            let s = phi.signum();
            let tau = -s * m.k_b * (phi.abs() - m.phi_c) - m.c_b * phidot;
            if tau * s > 0.0 { 0.0 } else { tau }
        };
        let rhs2 =
            -2.0 * u[l] + m.mgl * sin[l] + 2.0 * m.fm * thetadot - 2.0 * m.fm * phidot + bumper;
        let det = m.e11 * m.e22 - e12 * e12;
        d[0][l] = phidot;
        d[1][l] = (m.e11 * rhs2 - e12 * rhs1) / det;
        d[2][l] = thetadot;
        d[3][l] = (m.e22 * rhs1 - e12 * rhs2) / det;
    }
    d
}

#[multiversion::multiversion(targets("x86_64+avx512f+avx512dq+avx512vl", "x86_64+avx2+fma"))]
fn chunk_loop(
    c: &RobotConfig,
    m: &RobotModel,
    ctl: &Controllers,
    x: &mut [V; 4],
    book: &mut Book<LANES>,
    rngs: &mut [Xoshiro256PlusPlus],
    limit: f64,
) {
    let mut xc = [0.0; LANES];
    let mut yc = [0.0; LANES];
    let h = c.dt / c.substeps as f64;
    let mut obs = observe(c, x, rngs, book);
    let mut t = 0;
    while book.any_alive() {
        let mut ok = [false; LANES];
        for l in 0..LANES {
            ok[l] = x[0][l].abs() < limit;
        }
        book.check_window(t, &ok);
        // SwitchingController::act, then Robot::step's saturation (NaN applies no torque).
        let mut u = [0.0; LANES];
        let mut cost = [0.0; LANES];
        for l in 0..LANES {
            let o = [obs[0][l], obs[1][l], obs[2][l], obs[3][l]];
            let g = [
                ctl.gains[0][l],
                ctl.gains[1][l],
                ctl.gains[2][l],
                ctl.gains[3][l],
            ];
            let raw = if o[0].abs() < ctl.threshold[l] {
                g[0] * o[0] + g[1] * o[1] + g[2] * o[2] + g[3] * o[3]
            } else {
                yc[l]
            };
            let (cx, cy) = (xc[l], yc[l]);
            let b = ctl.beta[l] * o[1];
            xc[l] = ctl.cos[l] * cx + ctl.sin[l] * cy + b * ctl.input_x[l];
            yc[l] = -ctl.sin[l] * cx + ctl.cos[l] * cy - b * ctl.input_y[l];
            let a = raw.clamp(-c.max_torque, c.max_torque);
            // Robot::step clamps again, a no-op on a clamped value; NaN applies no torque.
            u[l] = if a.is_nan() { 0.0 } else { a };
            let q = &c.q;
            let (p, pd, th, thd) = (x[0][l], x[1][l], x[2][l], x[3][l]);
            let s = -0.0 + q[0] * p * p + q[1] * pd * pd + q[2] * th * th + q[3] * thd * thd;
            cost[l] = -s - c.r * u[l] * u[l];
        }
        let reward = exp(&cost);
        for _ in 0..c.substeps {
            let add = |a: &[V; 4], k: &[V; 4], s: f64| -> [V; 4] {
                let mut out = *a;
                for i in 0..4 {
                    for l in 0..LANES {
                        out[i][l] += s * k[i][l];
                    }
                }
                out
            };
            let k1 = derivative(m, x, &u);
            let k2 = derivative(m, &add(x, &k1, 0.5 * h), &u);
            let k3 = derivative(m, &add(x, &k2, 0.5 * h), &u);
            let k4 = derivative(m, &add(x, &k3, h), &u);
            for i in 0..4 {
                for l in 0..LANES {
                    x[i][l] += h / 6.0 * (k1[i][l] + 2.0 * k2[i][l] + 2.0 * k3[i][l] + k4[i][l]);
                }
            }
        }
        book.record(&reward, &[false; LANES]);
        obs = observe(c, x, rngs, book);
        t += 1;
    }
}
