/* The polynomial exp, sin, sin_cos and tanh of `crates/ephe-envs/src/math.rs`, term for
 * term, for the C anchors' "same arithmetic" builds (compiled with -ffp-contract=off, so
 * that they round as the Rust functions do). */

#ifndef EPHE_ANCHOR_POLYMATH_H
#define EPHE_ANCHOR_POLYMATH_H

#include <math.h>
#include <stdint.h>
#include <string.h>

/* math.rs: round_int, exp, sin_cos (sin only here) and tanh, term for term. */
static const double SHIFT = 6755399441055744.0;

static inline double round_int(double x, int64_t *n) {
    double t = x + SHIFT;
    int64_t tb, sb;
    double s = SHIFT;
    memcpy(&tb, &t, 8);
    memcpy(&sb, &s, 8);
    *n = tb - sb;
    return t - SHIFT;
}

static const double EXP_TAYLOR[12] = {
    1.0 / 6227020800.0, 1.0 / 479001600.0, 1.0 / 39916800.0, 1.0 / 3628800.0,
    1.0 / 362880.0,     1.0 / 40320.0,     1.0 / 5040.0,     1.0 / 720.0,
    1.0 / 120.0,        1.0 / 24.0,        1.0 / 6.0,        0.5,
};

static inline double exp_poly(double x) {
    const double LOG2E = 1.4426950408889634;
    uint64_t hi_bits = 0x3FE62E42FEE00000ULL, lo_bits = 0x3DEA39EF35793C76ULL;
    double ln2_hi, ln2_lo;
    memcpy(&ln2_hi, &hi_bits, 8);
    memcpy(&ln2_lo, &lo_bits, 8);
    x = x < -708.0 ? -708.0 : (x > 709.0 ? 709.0 : x);
    int64_t ni;
    double n = round_int(x * LOG2E, &ni);
    double r = (x - n * ln2_hi) - n * ln2_lo;
    double p = EXP_TAYLOR[0];
    for (int k = 1; k < 12; k++) p = p * r + EXP_TAYLOR[k];
    p = 1.0 + r + r * r * p;
    uint64_t scale_bits = (uint64_t)(ni + 1023) << 52;
    double scale;
    memcpy(&scale, &scale_bits, 8);
    return p * scale;
}

static const double SIN_TAYLOR[8] = {
    1.0 / 355687428096000.0, -1.0 / 1307674368000.0, 1.0 / 6227020800.0, -1.0 / 39916800.0,
    1.0 / 362880.0,          -1.0 / 5040.0,          1.0 / 120.0,        -1.0 / 6.0,
};

static const double COS_TAYLOR[8] = {
    -1.0 / 6402373705728000.0, 1.0 / 20922789888000.0, -1.0 / 87178291200.0,
    1.0 / 479001600.0,         -1.0 / 3628800.0,       1.0 / 40320.0,
    -1.0 / 720.0,              1.0 / 24.0,
};

/* math.rs's sin_cos: both of the same reduction. */
static inline void sincos_poly(double x, double *sin_out, double *cos_out) {
    const double FRAC_2_PI = 0.6366197723675814;
    uint64_t b1 = 0x3FF921FB54400000ULL, b2 = 0x3DD0B4611A600000ULL, b3 = 0x3BA3198A2E000000ULL;
    double p1, p2, p3;
    memcpy(&p1, &b1, 8);
    memcpy(&p2, &b2, 8);
    memcpy(&p3, &b3, 8);
    int64_t ni;
    double n = round_int(x * FRAC_2_PI, &ni);
    double r = ((x - n * p1) - n * p2) - n * p3;
    double r2 = r * r;
    double s = SIN_TAYLOR[0];
    for (int k = 1; k < 8; k++) s = s * r2 + SIN_TAYLOR[k];
    s = r + r * r2 * s;
    double c = COS_TAYLOR[0];
    for (int k = 1; k < 8; k++) c = c * r2 + COS_TAYLOR[k];
    c = 1.0 - 0.5 * r2 + r2 * r2 * c;
    int64_t q = ni & 3;
    double sn = (q & 1) == 0 ? s : c, cs = (q & 1) == 0 ? c : s;
    *sin_out = (q & 2) == 0 ? sn : -sn;
    *cos_out = ((q + 1) & 2) == 0 ? cs : -cs;
}

/* math.rs's sin (the cos of sincos_poly, unused, is left out by the compiler). */
static inline double sin_poly(double x) {
    double s, c;
    sincos_poly(x, &s, &c);
    return s;
}

static const double TANH_TAYLOR[16] = {
    4.294911078273806e-7,   -1.0597268320104654e-6, 2.6147711512907546e-6,
    -6.451689215655431e-6,  1.5918905069328964e-5,  -3.927832388331683e-5,
    9.691537956929451e-5,   -2.3912911424355248e-4, 5.90027440945586e-4,
    -1.4558343870513183e-3, 3.592128036572481e-3,   -8.863235529902197e-3,
    2.1869488536155203e-2,  -5.396825396825397e-2,  1.3333333333333333e-1,
    -3.333333333333333e-1,
};

static inline double tanh_poly(double x) {
    double ax = fabs(x);
    double x2 = x * x;
    double p = TANH_TAYLOR[0];
    for (int k = 1; k < 16; k++) p = p * x2 + TANH_TAYLOR[k];
    double small = x + x * x2 * p;
    double a = 2.0 * ax;
    double e = exp_poly(a < 40.0 ? a : 40.0);
    double large = copysign((e - 1.0) / (e + 1.0), x);
    return ax < 0.5 ? small : large;
}

#endif
