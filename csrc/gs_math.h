/* Private inline maths of the estimators (not exposed to cffi: no marker on purpose).
 *
 * gs_expd: exp(x) by a 64-entry 2^(j/64) table and a degree-5 polynomial on |r| <= ln2/128,
 *   relative error < 5e-16 on [-700, 700]
 *   (tested against libm in tests/estimator/test_math.py through gs_math_exp()).
 * gs_rot_small: sin/cos of a small angle |d| <= 0.25 rad by Taylor series (error < 1e-17),
 *   used to advance cached sin/cos of oscillator phases without libm calls.
 * gs_wrap_2pi / gs_wrap_pi: angle wrapping without fmod for the common (small) case.
 * gs_follow: a value that follows a target at most rate_max fast with its rate changing at
 *   most acc_max per second (the time-optimal path of bounded acceleration: it brakes
 *   along sqrt(2 acc |error|) and lands on the target rather than step past it), so the
 *   value's step changes by at most acc_max dt^2 a tick.
 * gs_pymax / gs_pymin: Python's max(a, b) / min(a, b) (a unless b is strictly larger /
 *   smaller, so a NaN b never wins), for the emulator's C engine to match the Python
 *   reference in devices/ bit for bit.
 */
#ifndef GS_MATH_H
#define GS_MATH_H

#include <math.h>
#include <stdint.h>
#include <string.h>

#define GS_TWO_PI 6.283185307179586476925286766559
#define GS_PI 3.1415926535897932384626433832795

static const double gs_exp2_tab64[64] = {
    0x1.0000000000000p+0, 0x1.02c9a3e778061p+0, 0x1.059b0d3158574p+0, 0x1.0874518759bc8p+0,
    0x1.0b5586cf9890fp+0, 0x1.0e3ec32d3d1a2p+0, 0x1.11301d0125b51p+0, 0x1.1429aaea92de0p+0,
    0x1.172b83c7d517bp+0, 0x1.1a35beb6fcb75p+0, 0x1.1d4873168b9aap+0, 0x1.2063b88628cd6p+0,
    0x1.2387a6e756238p+0, 0x1.26b4565e27cddp+0, 0x1.29e9df51fdee1p+0, 0x1.2d285a6e4030bp+0,
    0x1.306fe0a31b715p+0, 0x1.33c08b26416ffp+0, 0x1.371a7373aa9cbp+0, 0x1.3a7db34e59ff7p+0,
    0x1.3dea64c123422p+0, 0x1.4160a21f72e2ap+0, 0x1.44e086061892dp+0, 0x1.486a2b5c13cd0p+0,
    0x1.4bfdad5362a27p+0, 0x1.4f9b2769d2ca7p+0, 0x1.5342b569d4f82p+0, 0x1.56f4736b527dap+0,
    0x1.5ab07dd485429p+0, 0x1.5e76f15ad2148p+0, 0x1.6247eb03a5585p+0, 0x1.6623882552225p+0,
    0x1.6a09e667f3bcdp+0, 0x1.6dfb23c651a2fp+0, 0x1.71f75e8ec5f74p+0, 0x1.75feb564267c9p+0,
    0x1.7a11473eb0187p+0, 0x1.7e2f336cf4e62p+0, 0x1.82589994cce13p+0, 0x1.868d99b4492edp+0,
    0x1.8ace5422aa0dbp+0, 0x1.8f1ae99157736p+0, 0x1.93737b0cdc5e5p+0, 0x1.97d829fde4e50p+0,
    0x1.9c49182a3f090p+0, 0x1.a0c667b5de565p+0, 0x1.a5503b23e255dp+0, 0x1.a9e6b5579fdbfp+0,
    0x1.ae89f995ad3adp+0, 0x1.b33a2b84f15fbp+0, 0x1.b7f76f2fb5e47p+0, 0x1.bcc1e904bc1d2p+0,
    0x1.c199bdd85529cp+0, 0x1.c67f12e57d14bp+0, 0x1.cb720dcef9069p+0, 0x1.d072d4a07897cp+0,
    0x1.d5818dcfba487p+0, 0x1.da9e603db3285p+0, 0x1.dfc97337b9b5fp+0, 0x1.e502ee78b3ff6p+0,
    0x1.ea4afa2a490dap+0, 0x1.efa1bee615a27p+0, 0x1.f50765b6e4540p+0, 0x1.fa7c1819e90d8p+0,
};

/* exp(x) = 2^(k/64) * 2^m * p(r), x = (64 m + k) ln2/64 + r, |r| <= ln2/128. */
static inline double gs_expd(double x)
{
    if (x < -700.0) return 0.0;
    if (x > 700.0) x = 700.0;
    const double inv = 92.332482616893656877; /* 64/ln2 */
    const double ln2_64_hi = 0x1.62e42fef00000p-7; /* ln2/64, high 33 bits (k*hi exact) */
    const double ln2_64_lo = 1.162596423439437e-12; /* ln2/64 - hi */
    const double shifter = 0x1.8p52; /* round-to-nearest without a libm call */
    double kd = (x * inv + shifter) - shifter;
    long n = (long)kd;
    double r = (x - kd * ln2_64_hi) - kd * ln2_64_lo;
    const double r2 = r * r;              /* degree 5 (Estrin): r^6/720 < 4e-17 */
    double p = (1.0 + r) + r2 * ((0.5 + r * (1.0 / 6.0)) + r2 * (1.0 / 24.0 + r * (1.0 / 120.0)));
    long j = n & 63;
    long m = (n - j) / 64;
    uint64_t bits = (uint64_t)(m + 1023) << 52;
    double scale;
    memcpy(&scale, &bits, sizeof scale);
    return gs_exp2_tab64[j] * p * scale;
}

/* exp(x) for x in [-700, 0] (kernel exponents h (cos d - 1)): gs_expd without the clamps. */
static inline double gs_expd_neg(double x)
{
    const double inv = 92.332482616893656877;
    const double shifter = 0x1.8p52;
    double t = x * inv + shifter;
    double kd = t - shifter;
    double r = (x - kd * 0x1.62e42fef00000p-7) - kd * 1.162596423439437e-12;
    const double r2 = r * r;              /* degree 5 (Estrin): r^6/720 < 4e-17 */
    double p = (1.0 + r) + r2 * ((0.5 + r * (1.0 / 6.0)) + r2 * (1.0 / 24.0 + r * (1.0 / 120.0)));
    uint64_t tb;
    memcpy(&tb, &t, sizeof tb);
    /* low bits of t hold n = round(x * 64/ln2) in two's complement */
    int64_t n = (int64_t)(tb << 12) >> 12;
    uint64_t bits = (uint64_t)((n >> 6) + 1023) << 52;
    double scale;
    memcpy(&scale, &bits, sizeof scale);
    return gs_exp2_tab64[n & 63] * p * scale;
}

/* Two lanes of gs_expd_neg with SSE2 vector arithmetic (GCC/Clang vector extensions, no
 * -march flag needed); the table look-up is two scalar loads. Same result bit for bit as
 * gs_expd_neg on each lane. */
typedef double gs_v2d __attribute__((vector_size(16)));
typedef uint64_t gs_v2u __attribute__((vector_size(16)));

static inline gs_v2d gs_expd_neg2(gs_v2d x)
{
    const gs_v2d inv = {92.332482616893656877, 92.332482616893656877};
    const gs_v2d shifter = {0x1.8p52, 0x1.8p52};
    const gs_v2d hi = {0x1.62e42fef00000p-7, 0x1.62e42fef00000p-7};
    const gs_v2d lo = {1.162596423439437e-12, 1.162596423439437e-12};
    gs_v2d t = x * inv + shifter;
    gs_v2d kd = t - shifter;
    gs_v2d r = (x - kd * hi) - kd * lo;
    gs_v2d r2 = r * r;
    gs_v2d p = (1.0 + r) + r2 * ((0.5 + r * (1.0 / 6.0)) + r2 * (1.0 / 24.0 + r * (1.0 / 120.0)));
    gs_v2u tb;
    memcpy(&tb, &t, sizeof tb);
    const gs_v2u m52 = {0xFFFFFFFFFFFFFull, 0xFFFFFFFFFFFFFull};
    const gs_v2u low = tb & m52;                  /* 2^51 + n, n = round(x 64/ln2) */
    const gs_v2u bias = {(1ull << 45) - 1023ull, (1ull << 45) - 1023ull};
    gs_v2u e = ((low >> 6) - bias) << 52;          /* 2^floor(n/64) */
    gs_v2d scale;
    memcpy(&scale, &e, sizeof scale);
    gs_v2d tab = {gs_exp2_tab64[low[0] & 63], gs_exp2_tab64[low[1] & 63]};
    return tab * p * scale;
}

/* sin and cos of a small angle d (|d| <= 0.25): Taylor to d^11 / d^12. */
static inline void gs_sincos_small(double d, double *s, double *c)
{
    double d2 = d * d;
    *s = d * (1.0 - d2 / 6.0 * (1.0 - d2 / 20.0 * (1.0 - d2 / 42.0 * (1.0 - d2 / 72.0
             * (1.0 - d2 / 110.0)))));
    *c = 1.0 - d2 / 2.0 * (1.0 - d2 / 12.0 * (1.0 - d2 / 30.0 * (1.0 - d2 / 56.0
             * (1.0 - d2 / 90.0 * (1.0 - d2 / 132.0)))));
}

/* Angle into [0, 2pi). Fast path for angles already within one turn. */
static inline double gs_wrap_2pi(double a)
{
    if (a >= 0.0 && a < GS_TWO_PI) return a;
    if (a >= GS_TWO_PI && a < 2.0 * GS_TWO_PI) { a -= GS_TWO_PI; return a < GS_TWO_PI ? a : 0.0; }
    if (a < 0.0 && a >= -GS_TWO_PI) { a += GS_TWO_PI; return a < GS_TWO_PI ? a : 0.0; }
    a = fmod(a, GS_TWO_PI);
    if (a < 0.0) a += GS_TWO_PI;
    return a < GS_TWO_PI ? a : 0.0;
}

/* Angle into (-pi, pi]. */
static inline double gs_wrap_pi(double a)
{
    a = gs_wrap_2pi(a);
    return a > GS_PI ? a - GS_TWO_PI : a;
}

/* One tick of gs_follow (header): err is target - *x (wrapped by the caller for angles);
 * *v is the follower's rate. */
static inline void gs_follow(double *x, double *v, double err, double rate_max,
                             double acc_max, double dt)
{
    const double want = copysign(fmin(fmin(rate_max, fabs(err) / dt),
                                      sqrt(2.0 * acc_max * fabs(err))), err);
    const double dv = acc_max * dt;
    *v += fmax(-dv, fmin(dv, want - *v));
    *x += *v * dt;
}

static inline double gs_pymax(double a, double b) { return b > a ? b : a; }
static inline double gs_pymin(double a, double b) { return b < a ? b : a; }

#endif
