/* The C anchor of the batched robot (issue 21, item 4): the episode loop of
 * `crates/ephe-envs/src/batch/robot.rs` in plain C, 8 episodes in lockstep in
 * structure-of-arrays lane loops, for `cargo bench -p ephe-envs --features c-anchor --bench
 * c_anchor`. The quiet robot (no observation noise: the noise's random streams are the Rust
 * library's and are not ported), with the switching controller (linear stabilizer and CPG)
 * whose coefficients the Rust side computes (`SwitchingController::coefficients`), and the
 * model's constants from `RobotModel::new`.
 *
 * Two builds, as for the pendulum (anchor/pendulum.c):
 * - `robot_same_math`: the Rust kernel's operations in its order with the polynomial exp and
 *   sin_cos of math.rs (anchor/polymath.h), -ffp-contract=off: its returns are the Rust
 *   kernel's bit for bit (the benchmark checks it first);
 * - `robot_libm` (-DANCHOR_LIBM): the platform's exp, sin and cos through libmvec
 *   (`#pragma omp simd`), fused multiply-adds allowed.
 *
 * Not part of the library: compiled only with the `c-anchor` feature (build.rs). */

#include <math.h>
#include <stdint.h>

#define LANES 8

#ifdef ANCHOR_LIBM
#define ENTRY robot_libm
#define SIMD _Pragma("omp simd")
#define EXP exp
#else
#include "polymath.h"
#define ENTRY robot_same_math
#define SIMD
#define EXP exp_poly
#endif

/* RobotModel's constants, then RobotConfig's the loop reads and the success rule. */
typedef struct {
    double e11, mlr, e22, two_jm, mgl, fm, fw, phi_c, k_b, c_b;
    double dt, max_torque, q[4], r, limit;
    int64_t substeps, max_steps, window;
} config;

/* The controllers' coefficients, lane-wise (batch/robot.rs's Controllers). */
typedef struct {
    double gains[4][LANES], threshold[LANES], beta[LANES], cos[LANES], sin[LANES],
        input_x[LANES], input_y[LANES];
} controllers;

typedef double v4[4][LANES];

/* RobotModel::derivative lane-wise. */
static inline void derivative(const config *m, const v4 x, const double *u, v4 d) {
    double sn[LANES], cs[LANES];
    #ifdef ANCHOR_LIBM
    /* Two loops, so that GCC calls libmvec's vector sin and cos (one loop of both becomes
     * a scalar sincos per lane). */
    SIMD for (int l = 0; l < LANES; l++) sn[l] = sin(x[0][l]);
    SIMD for (int l = 0; l < LANES; l++) cs[l] = cos(x[0][l]);
#else
    for (int l = 0; l < LANES; l++) sincos_poly(x[0][l], &sn[l], &cs[l]);
#endif
    SIMD for (int l = 0; l < LANES; l++) {
        double phi = x[0][l], phidot = x[1][l], thetadot = x[3][l];
        double e12 = m->mlr * cs[l] - m->two_jm;
        double rhs1 = 2.0 * u[l] + m->mlr * phidot * phidot * sn[l] -
                      2.0 * (m->fm + m->fw) * thetadot + 2.0 * m->fm * phidot;
        /* RobotModel::bumper_torque (f64::signum: NaN for NaN). */
        double bumper = 0.0;
        if (!(fabs(phi) <= m->phi_c)) {
            double s = isnan(phi) ? phi : copysign(1.0, phi);
            double tau = -s * m->k_b * (fabs(phi) - m->phi_c) - m->c_b * phidot;
            bumper = tau * s > 0.0 ? 0.0 : tau;
        }
        double rhs2 = -2.0 * u[l] + m->mgl * sn[l] + 2.0 * m->fm * thetadot -
                      2.0 * m->fm * phidot + bumper;
        double det = m->e11 * m->e22 - e12 * e12;
        d[0][l] = phidot;
        d[1][l] = (m->e11 * rhs2 - e12 * rhs1) / det;
        d[2][l] = thetadot;
        d[3][l] = (m->e22 * rhs1 - e12 * rhs2) / det;
    }
}

/* out = a + s k, entry by entry. */
static inline void add(const v4 a, const v4 k, double s, v4 out) {
    for (int i = 0; i < 4; i++) SIMD for (int l = 0; l < LANES; l++) out[i][l] = a[i][l] + s * k[i][l];
}

/* Runs LANES episodes from the starts x_in ([4][LANES]); writes each lane's return, steps
 * and success (|phi| < limit in each of the last `window` pre-step states). */
void ENTRY(const config *c, const controllers *ctl, const double *x_in, double *ret,
           int64_t *steps_out, int32_t *success_out) {
    v4 x;
    for (int i = 0; i < 4; i++)
        for (int l = 0; l < LANES; l++) x[i][l] = x_in[i * LANES + l];
    double xc[LANES] = {0}, yc[LANES] = {0};
    const double h = c->dt / (double)c->substeps;
    double book_ret[LANES] = {0};
    int64_t book_steps[LANES] = {0};
    int alive[LANES], window_ok[LANES];
    for (int l = 0; l < LANES; l++) alive[l] = window_ok[l] = 1;
    int64_t window_start = c->max_steps > c->window ? c->max_steps - c->window : 0;
    for (int64_t t = 0;; t++) {
        int any = 0;
        for (int l = 0; l < LANES; l++) any |= alive[l];
        if (!any) break;
        if (t >= window_start)
            for (int l = 0; l < LANES; l++)
                if (alive[l] && !(fabs(x[0][l]) < c->limit)) window_ok[l] = 0;
        /* SwitchingController::act on the (noise-free) observation, then the saturation. */
        double u[LANES], cost[LANES], reward[LANES];
        SIMD for (int l = 0; l < LANES; l++) {
            double o0 = x[0][l], o1 = x[1][l], o2 = x[2][l], o3 = x[3][l];
            double raw = fabs(o0) < ctl->threshold[l]
                             ? ctl->gains[0][l] * o0 + ctl->gains[1][l] * o1 +
                                   ctl->gains[2][l] * o2 + ctl->gains[3][l] * o3
                             : yc[l];
            double cx = xc[l], cy = yc[l];
            double b = ctl->beta[l] * o1;
            xc[l] = ctl->cos[l] * cx + ctl->sin[l] * cy + b * ctl->input_x[l];
            yc[l] = -ctl->sin[l] * cx + ctl->cos[l] * cy - b * ctl->input_y[l];
            double a = raw < -c->max_torque ? -c->max_torque
                                            : (raw > c->max_torque ? c->max_torque : raw);
            u[l] = isnan(a) ? 0.0 : a;
            double s = -0.0 + c->q[0] * o0 * o0 + c->q[1] * o1 * o1 + c->q[2] * o2 * o2 +
                       c->q[3] * o3 * o3;
            cost[l] = -s - c->r * u[l] * u[l];
        }
        SIMD for (int l = 0; l < LANES; l++) reward[l] = EXP(cost[l]);
        for (int64_t sub = 0; sub < c->substeps; sub++) {
            v4 k1, k2, k3, k4, y;
            derivative(c, x, u, k1);
            add(x, k1, 0.5 * h, y);
            derivative(c, y, u, k2);
            add(x, k2, 0.5 * h, y);
            derivative(c, y, u, k3);
            add(x, k3, h, y);
            derivative(c, y, u, k4);
            for (int i = 0; i < 4; i++)
                SIMD for (int l = 0; l < LANES; l++) x[i][l] +=
                    h / 6.0 * (k1[i][l] + 2.0 * k2[i][l] + 2.0 * k3[i][l] + k4[i][l]);
        }
        for (int l = 0; l < LANES; l++) {
            if (alive[l]) {
                book_ret[l] += reward[l];
                book_steps[l] += 1;
                if (book_steps[l] >= c->max_steps) alive[l] = 0;
            }
        }
    }
    for (int l = 0; l < LANES; l++) {
        ret[l] = book_ret[l];
        steps_out[l] = book_steps[l];
        success_out[l] = window_ok[l];
    }
}
