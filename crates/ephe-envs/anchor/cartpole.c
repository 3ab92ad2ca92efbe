/* The C anchor of the batched cart-pole (issue 21, item 4): the episode loop of
 * `crates/ephe-envs/src/batch/cartpole.rs` in plain C, 16 episodes in lockstep in
 * structure-of-arrays lane loops, for `cargo bench -p ephe-envs --features c-anchor --bench
 * c_anchor`. The quiet cart-pole (no dynamics noise: the noise's random streams are the
 * Rust library's and are not ported), with the linear policy u = k . x.
 *
 * Two builds, as for the pendulum (anchor/pendulum.c):
 * - `cartpole_same_math`: the Rust kernel's operations in its order with the polynomial
 *   exp and sin_cos of math.rs (anchor/polymath.h), -ffp-contract=off: its returns are the
 *   Rust kernel's bit for bit (the benchmark checks it first);
 * - `cartpole_libm` (-DANCHOR_LIBM): the platform's exp, sin and cos through libmvec
 *   (`#pragma omp simd`), fused multiply-adds allowed.
 *
 * Not part of the library: compiled only with the `c-anchor` feature (build.rs). */

#include <math.h>
#include <stdint.h>

#define LANES 16

#ifdef ANCHOR_LIBM
#define ENTRY cartpole_libm
#define SIMD _Pragma("omp simd")
#define EXP exp
#else
#include "polymath.h"
#define ENTRY cartpole_same_math
#define SIMD
#define EXP exp_poly
#endif

/* The constants of CartPoleConfig the loop reads (max_force < 0: none). */
typedef struct {
    double gravity, cart_mass, pole_mass, half_length, dt, x_limit, theta_limit;
    double q[4];
    double r, target, max_force;
    int64_t max_steps;
} config;

/* Runs LANES episodes: k and s are [4][LANES] (gains and start states per lane); writes
 * each lane's return, steps, terminated and success (ran to the end inside the target). */
void ENTRY(const config *c, const double *k_in, const double *s_in, double *ret,
           int64_t *steps_out, int32_t *terminated_out, int32_t *success_out) {
    const double(*k)[LANES] = (const double(*)[LANES])k_in;
    double s[4][LANES];
    for (int i = 0; i < 4; i++)
        for (int l = 0; l < LANES; l++) s[i][l] = s_in[i * LANES + l];
    const double total = c->cart_mass + c->pole_mass;
    double book_ret[LANES] = {0};
    int64_t book_steps[LANES] = {0};
    int alive[LANES], term[LANES] = {0};
    for (int l = 0; l < LANES; l++) alive[l] = 1;
    for (;;) {
        int any = 0;
        for (int l = 0; l < LANES; l++) any |= alive[l];
        if (!any) break;
        double u[LANES], cost[LANES], reward[LANES], sn[LANES], cs[LANES];
        SIMD for (int l = 0; l < LANES; l++) {
            double a = -0.0 + k[0][l] * s[0][l] + k[1][l] * s[1][l] + k[2][l] * s[2][l];
            u[l] = a + k[3][l] * s[3][l];
            if (c->max_force >= 0.0)
                u[l] = u[l] < -c->max_force ? -c->max_force
                                            : (u[l] > c->max_force ? c->max_force : u[l]);
            double x = -0.0 + c->q[0] * s[0][l] * s[0][l] + c->q[1] * s[1][l] * s[1][l] +
                       c->q[2] * s[2][l] * s[2][l] + c->q[3] * s[3][l] * s[3][l];
            cost[l] = -x - c->r * u[l] * u[l];
        }
        SIMD for (int l = 0; l < LANES; l++) reward[l] = EXP(cost[l]);
        #ifdef ANCHOR_LIBM
    /* Two loops, so that GCC calls libmvec's vector sin and cos (one loop of both becomes
     * a scalar sincos per lane). */
    SIMD for (int l = 0; l < LANES; l++) sn[l] = sin(s[2][l]);
    SIMD for (int l = 0; l < LANES; l++) cs[l] = cos(s[2][l]);
#else
    for (int l = 0; l < LANES; l++) sincos_poly(s[2][l], &sn[l], &cs[l]);
#endif
        /* CartPole::euler_step, Gymnasium's order. */
        SIMD for (int l = 0; l < LANES; l++) {
            double xdot = s[1][l], thetadot = s[3][l];
            double temp =
                (u[l] + c->pole_mass * c->half_length * thetadot * thetadot * sn[l]) / total;
            double theta_acc =
                (c->gravity * sn[l] - cs[l] * temp) /
                (c->half_length * (4.0 / 3.0 - c->pole_mass * cs[l] * cs[l] / total));
            double x_acc = temp - c->pole_mass * c->half_length * theta_acc * cs[l] / total;
            s[0][l] += c->dt * xdot;
            s[1][l] = xdot + c->dt * x_acc;
            s[2][l] += c->dt * thetadot;
            s[3][l] = thetadot + c->dt * theta_acc;
        }
        for (int l = 0; l < LANES; l++) {
            int terminated = !(fabs(s[0][l]) < c->x_limit && fabs(s[2][l]) < c->theta_limit &&
                               isfinite(s[1][l]) && isfinite(s[3][l]));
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
        success_out[l] =
            !term[l] && fabs(s[0][l]) <= c->target && fabs(s[2][l]) <= c->target;
    }
}
