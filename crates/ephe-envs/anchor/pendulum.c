/* The C anchor of the batched pendulum (issue 21, item 4): the episode loop of
 * `crates/ephe-envs/src/batch/pendulum.rs` written in plain C, 16 episodes in lockstep in
 * structure-of-arrays lane loops, for the benchmark `cargo bench -p ephe-envs --features
 * c-anchor --bench c_anchor` to measure the Rust kernel against in the same process.
 *
 * Two builds of this one file:
 * - `pendulum_same_math` (the default): the same operations in the same order as the Rust
 *   kernel (the features by `RbfAxis::features`'s recurrence, four exponentials per axis),
 *   with the polynomial exp, sin and tanh of `crates/ephe-envs/src/math.rs`; compiled
 *   with -ffp-contract=off (no fused multiply-add, as Rust never fuses), so its returns are
 *   the Rust kernel's bit for bit (the benchmark checks it before it times anything).
 * - `pendulum_libm` (-DANCHOR_LIBM): what a C programmer would write, one exp per feature
 *   and the platform's exp, sin and tanh, with `#pragma omp simd` so that GCC calls glibc's
 *   vector math library (libmvec)
 *   for the lanes, and fused multiply-adds allowed: faster, and not reproducible across
 *   libraries or instruction sets, which is why ephe does not compute this way.
 *
 * Not part of the library: compiled only with the `c-anchor` feature (build.rs). */

#include <math.h>
#include <stdint.h>
#include <string.h>

#define LANES 16
#define GRID 16

#ifdef ANCHOR_LIBM
#define ENTRY pendulum_libm
#define SIMD _Pragma("omp simd")
#else
#define ENTRY pendulum_same_math
#define SIMD
#endif

typedef double v[LANES];

#ifndef ANCHOR_LIBM
#include "polymath.h"
#define EXP exp_poly
#define SIN sin_poly
#define TANH tanh_poly
#else
#define EXP exp
#define SIN sin
#define TANH tanh
#endif

/* The constants of PendulumConfig (mass, length, gravity, friction, max_torque, dt,
 * substeps, max_steps, max_speed, q0, q1, r) and the success rule (window, angle). */
typedef struct {
    double mass, length, gravity, friction, max_torque, dt;
    int64_t substeps, max_steps;
    double max_speed, q0, q1, r;
    int64_t window;
    double angle;
} config;

/* Runs LANES episodes: theta is [GRID][GRID][LANES] (the Rust kernel's layout), starts are
 * (phi0, phidot0) per lane; writes each lane's return, steps, terminated and success. */
void ENTRY(const config *c, const double *theta_in, const double *phi0, const double *phidot0,
           double *ret, int64_t *steps_out, int32_t *terminated_out, int32_t *success_out) {
    const double PI = 3.14159265358979323846;
    const double two_pi = 2.0 * PI;
    const double aw = 2.0 * PI / (double)(GRID - 1), vw = 4.0 * PI / (double)(GRID - 1);
    const double ka = -0.5 / (aw * aw), kb = -0.5 / (vw * vw);
    const double ml2 = c->mass * c->length * c->length;
    const double a_fric = c->friction / ml2, a_grav = c->gravity / c->length;
    const double h = c->dt / (double)c->substeps;
    const double(*theta)[GRID][LANES] = (const double(*)[GRID][LANES])theta_in;
    double ck[GRID], dk[GRID];
    for (int k = 0; k < GRID; k++) {
        ck[k] = -PI + 2.0 * PI * (double)k / (double)(GRID - 1);
        dk[k] = -2.0 * PI + 4.0 * PI * (double)k / (double)(GRID - 1);
    }
#ifndef ANCHOR_LIBM
    const double slope_a = 1.0 / aw, slope_b = 1.0 / vw;
    /* RbfAxis's clamp, OUTSIDE = 20 spacings beyond the end centres. */
    const double low_a = ck[0] - 20.0 * aw, high_a = ck[GRID - 1] + 20.0 * aw;
    const double low_b = dk[0] - 20.0 * vw, high_b = dk[GRID - 1] + 20.0 * vw;
    double ratios[GRID / 2 - 1];
    for (int k = 0; k < GRID / 2 - 1; k++) ratios[k] = EXP(-((double)k + 0.5));
#endif
    v phi, phidot;
    double book_ret[LANES] = {0};
    int64_t book_steps[LANES] = {0};
    int alive[LANES], term[LANES] = {0}, window_ok[LANES];
    for (int l = 0; l < LANES; l++) {
        phi[l] = phi0[l];
        phidot[l] = phidot0[l];
        alive[l] = 1;
        window_ok[l] = 1;
    }
    int64_t window_start = c->max_steps > c->window ? c->max_steps - c->window : 0;
    for (int64_t t = 0;; t++) {
        int any = 0;
        for (int l = 0; l < LANES; l++) any |= alive[l];
        if (!any) break;
        v w;
        SIMD for (int l = 0; l < LANES; l++) w[l] = phi[l] - two_pi * floor((phi[l] + PI) / two_pi);
        if (t >= window_start)
            for (int l = 0; l < LANES; l++)
                if (alive[l] && !(fabs(w[l]) < c->angle)) window_ok[l] = 0;
        double a[GRID][LANES], b[GRID][LANES];
#ifdef ANCHOR_LIBM
        /* The features as a C programmer would write them: one exp each. */
        for (int k = 0; k < GRID; k++) {
            SIMD for (int l = 0; l < LANES; l++) {
                double da = w[l] - ck[k], db = phidot[l] - dk[k];
                a[k][l] = EXP(ka * (da * da));
                b[k][l] = EXP(kb * (db * db));
            }
        }
#else
        /* RbfAxis::features: from each end of each axis, g_0 = exp(c d^2), g_15 = exp(c e^2)
         * with d = x - x_0, e = x - x_15, c = -1 / (2 s^2); g_(k+1) = (g_k exp(d / s)) r_k
         * and g_(14-k) = (g_(15-k) exp(-(e / s))) r_k, r_k = exp(-(k + 1/2)), k < 7. */
        {
            v fa, la, ua, da_, fb, lb, ub, db_;
            for (int l = 0; l < LANES; l++) {
                double x = w[l] < low_a ? low_a : (w[l] > high_a ? high_a : w[l]);
                double d = x - ck[0], e = x - ck[GRID - 1];
                fa[l] = ka * (d * d);
                la[l] = ka * (e * e);
                ua[l] = slope_a * d;
                da_[l] = -(slope_a * e);
                x = phidot[l] < low_b ? low_b : (phidot[l] > high_b ? high_b : phidot[l]);
                d = x - dk[0];
                e = x - dk[GRID - 1];
                fb[l] = kb * (d * d);
                lb[l] = kb * (e * e);
                ub[l] = slope_b * d;
                db_[l] = -(slope_b * e);
            }
            for (int l = 0; l < LANES; l++) {
                a[0][l] = EXP(fa[l]);
                a[GRID - 1][l] = EXP(la[l]);
                ua[l] = EXP(ua[l]);
                da_[l] = EXP(da_[l]);
                b[0][l] = EXP(fb[l]);
                b[GRID - 1][l] = EXP(lb[l]);
                ub[l] = EXP(ub[l]);
                db_[l] = EXP(db_[l]);
            }
            for (int k = 0; k < GRID / 2 - 1; k++)
                for (int l = 0; l < LANES; l++) {
                    a[k + 1][l] = (a[k][l] * ua[l]) * ratios[k];
                    a[GRID - 2 - k][l] = (a[GRID - 1 - k][l] * da_[l]) * ratios[k];
                    b[k + 1][l] = (b[k][l] * ub[l]) * ratios[k];
                    b[GRID - 2 - k][l] = (b[GRID - 1 - k][l] * db_[l]) * ratios[k];
                }
        }
#endif
        v total;
        for (int l = 0; l < LANES; l++) total[l] = 0.0;
        for (int i = 0; i < GRID; i++) {
            v inner;
            for (int l = 0; l < LANES; l++) inner[l] = -0.0;
            for (int j = 0; j < GRID; j++)
                SIMD for (int l = 0; l < LANES; l++) inner[l] += theta[i][j][l] * b[j][l];
            SIMD for (int l = 0; l < LANES; l++) total[l] += a[i][l] * inner[l];
        }
        v u, reward, a_u;
        SIMD for (int l = 0; l < LANES; l++) {
            double th = TANH(total[l]);
            double x = c->max_torque * th;
            u[l] = x < -c->max_torque ? -c->max_torque : (x > c->max_torque ? c->max_torque : x);
            double cost = -0.0 + c->q0 * w[l] * w[l] + c->q1 * phidot[l] * phidot[l];
            cost = -cost - c->r * u[l] * u[l];
            reward[l] = EXP(cost);
            a_u[l] = u[l] / ml2;
        }
        for (int64_t s = 0; s < c->substeps; s++) {
            SIMD for (int l = 0; l < LANES; l++) {
                double x0 = phi[l], x1 = phidot[l];
                double k1a = x1, k1b = -a_fric * x1 + a_grav * SIN(x0) + a_u[l];
                double y0 = x0 + 0.5 * h * k1a, y1 = x1 + 0.5 * h * k1b;
                double k2a = y1, k2b = -a_fric * y1 + a_grav * SIN(y0) + a_u[l];
                y0 = x0 + 0.5 * h * k2a;
                y1 = x1 + 0.5 * h * k2b;
                double k3a = y1, k3b = -a_fric * y1 + a_grav * SIN(y0) + a_u[l];
                y0 = x0 + h * k3a;
                y1 = x1 + h * k3b;
                double k4a = y1, k4b = -a_fric * y1 + a_grav * SIN(y0) + a_u[l];
                phi[l] = x0 + h / 6.0 * (k1a + 2.0 * k2a + 2.0 * k3a + k4a);
                phidot[l] = x1 + h / 6.0 * (k1b + 2.0 * k2b + 2.0 * k3b + k4b);
            }
        }
        for (int l = 0; l < LANES; l++) {
            int terminated = !(fabs(phidot[l]) < c->max_speed && isfinite(phi[l]));
            if (alive[l]) {
                book_ret[l] += reward[l];
                book_steps[l] += 1;
                if (terminated) {
                    term[l] = 1;
                    alive[l] = 0;
                } else if (book_steps[l] >= c->max_steps) {
                    alive[l] = 0;
                }
            }
        }
    }
    for (int l = 0; l < LANES; l++) {
        ret[l] = book_ret[l];
        steps_out[l] = book_steps[l];
        terminated_out[l] = term[l];
        success_out[l] = !term[l] && window_ok[l];
    }
}
