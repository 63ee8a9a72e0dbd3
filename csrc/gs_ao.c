/* Adaptive-oscillator pool: Ronsse 2013 eqs 1-6, Yan 2017 eqs 1-5 and 12-16. */
#include "gs_ao.h"

#include <math.h>
#include <string.h>

#include "gs_math.h"

static void preset_common(gs_ao_params_t *p)
{
    p->amp_floor = 0.05;
    p->omega0 = GS_TWO_PI / 1.1;
    p->omega_min = GS_TWO_PI / 4.0;
    p->omega_max = GS_TWO_PI / 0.4;
    p->dt_max = 0.05;
}

void gs_ao_params_ronsse(gs_ao_params_t *p)
{
    preset_common(p);
    p->harmonics = 6; p->nu_phi = 6.0; p->nu_omega = 6.0; p->eta = 0.25; p->normalize = 0;
}

void gs_ao_params_lintzen(gs_ao_params_t *p)
{
    preset_common(p);
    p->harmonics = 10; p->nu_phi = 17.0; p->nu_omega = 17.0; p->eta = 0.25; p->normalize = 0;
}

void gs_ao_params_yan_hip(gs_ao_params_t *p)
{
    preset_common(p);
    p->harmonics = 3; p->nu_phi = 1.0; p->nu_omega = 1.0; p->eta = 0.4; p->normalize = 1;
}

void gs_ao_params_yan_vgrf(gs_ao_params_t *p)
{
    preset_common(p);
    p->harmonics = 5; p->nu_phi = 4.0; p->nu_omega = 4.0; p->eta = 1.6; p->normalize = 1;
    p->amp_floor = 50.0;
}

static void refresh(gs_ao_t *s);

static int finite_pos(double x) { return isfinite(x) && x > 0.0; }

int gs_ao_init(gs_ao_t *s, const gs_ao_params_t *p)
{
    if (p->harmonics < 1 || p->harmonics > GS_MAX_HARMONICS) return GS_E_RANGE;
    if (!isfinite(p->nu_phi) || p->nu_phi < 0.0 || !isfinite(p->nu_omega) || p->nu_omega < 0.0
        || !isfinite(p->eta) || p->eta < 0.0 || !finite_pos(p->amp_floor)
        || !finite_pos(p->omega_min) || !finite_pos(p->omega_max) || p->omega_max < p->omega_min
        || !isfinite(p->omega0) || p->omega0 < p->omega_min || p->omega0 > p->omega_max
        || !finite_pos(p->dt_max))
        return GS_E_PARAM;
    s->p = *p;
    gs_ao_reset(s);
    return GS_OK;
}

void gs_ao_reset(gs_ao_t *s)
{
    for (int i = 0; i < GS_MAX_HARMONICS; i++) {
        s->phi[i] = 0.0; s->sphi[i] = 0.0; s->cphi[i] = 1.0; s->alpha[i] = 0.0;
    }
    s->alpha0 = 0.0;
    s->omega = s->p.omega0;
    s->domega = 0.0;
    s->err = 0.0;
    s->resync = 0;
    s->clamps = 0;
    refresh(s);
}

/* Recompute the cached outputs (eq 5, Ronsse eq 6) from the state. */
static void refresh(gs_ao_t *s)
{
    const int K = s->p.harmonics;
    double th = s->alpha0, dth = 0.0, ddth = 0.0, asum = 0.0;
    for (int i = 0; i < K; i++) {
        double iw = (double)(i + 1) * s->omega;
        th += s->alpha[i] * s->sphi[i];                   /* eq 5 */
        dth += s->alpha[i] * iw * s->cphi[i];             /* Ronsse eq 6, velocity */
        ddth -= s->alpha[i] * iw * iw * s->sphi[i];       /* Ronsse eq 6, acceleration */
        asum += fabs(s->alpha[i]);
    }
    s->theta_hat = th; s->dtheta_hat = dth; s->ddtheta_hat = ddth; s->amp_sum = asum;
}

void gs_ao_output(const gs_ao_t *s, gs_ao_out_t *out)
{
    out->theta_hat = s->theta_hat;
    out->dtheta_hat = s->dtheta_hat;
    out->ddtheta_hat = s->ddtheta_hat;
    out->phi1 = s->phi[0];
    out->omega = s->omega;
    out->alpha0 = s->alpha0;
    out->alpha1 = s->alpha[0];
    out->amp_sum = s->amp_sum;
    out->err = s->err;
}

/* Advance phase i by d (rad): the angle, and its cached sin/cos by rotation with a
 * polynomial sin/cos of d (no libm call for |d| <= 0.25). Steps of more than 0.25 rad and,
 * every GS_AO_RESYNC steps, one harmonic in turn are recomputed exactly with libm, so the
 * rounding drift of the rotation stays below ~1e-13. */
#define GS_AO_RESYNC 256u

static inline __attribute__((always_inline)) void advance(gs_ao_t *s, int i, double d, int exact)
{
    double a = s->phi[i] + d;
    if (a >= GS_TWO_PI) a -= GS_TWO_PI;
    else if (a < 0.0) a += GS_TWO_PI;
    if (!(a >= 0.0 && a < GS_TWO_PI)) a = gs_wrap_2pi(a);
    s->phi[i] = a;
    double sd, cd;
    const double ad = fabs(d);
    if (ad <= 0.07) {                       /* Taylor to d^7 / d^8: error < 2e-16 */
        const double d2 = d * d;
        sd = d * (1.0 - d2 * (1.0 / 6.0 - d2 * (1.0 / 120.0 - d2 * (1.0 / 5040.0))));
        cd = 1.0 - d2 * (0.5 - d2 * (1.0 / 24.0 - d2 * (1.0 / 720.0 - d2 * (1.0 / 40320.0))));
    } else if (ad <= 0.25 && !exact) {
        gs_sincos_small(d, &sd, &cd);
    } else {
        exact = 1;
    }
    if (exact) {
        s->sphi[i] = sin(a);
        s->cphi[i] = cos(a);
        return;
    }
    const double so = s->sphi[i], co = s->cphi[i];
    s->sphi[i] = so * cd + co * sd;
    s->cphi[i] = co * cd - so * sd;
}

/* Index of the harmonic to recompute exactly this step, or an index >= K for none. */
static inline unsigned next_resync(gs_ao_t *s)
{
    const unsigned r = s->resync;
    s->resync = (r + 1 >= GS_AO_RESYNC * (unsigned)s->p.harmonics) ? 0 : r + 1;
    return (r % GS_AO_RESYNC == 0) ? r / GS_AO_RESYNC : (unsigned)GS_MAX_HARMONICS;
}

static inline void clamp_omega(gs_ao_t *s)
{
    if (s->omega < s->p.omega_min) { s->omega = s->p.omega_min; s->clamps++; }
    else if (s->omega > s->p.omega_max) { s->omega = s->p.omega_max; s->clamps++; }
    else if (!isfinite(s->omega)) { s->omega = s->p.omega0; s->clamps++; }
}

static inline double normaliser(const gs_ao_t *s)
{
    double asum = 0.0;
    for (int i = 0; i < s->p.harmonics; i++) asum += fabs(s->alpha[i]);
    return asum > s->p.amp_floor ? asum : s->p.amp_floor;
}

void gs_ao_step(gs_ao_t *s, double theta, double dt, gs_ao_out_t *out)
{
    const int K = s->p.harmonics;
    const unsigned rs = next_resync(s);
    if (!(dt > 0.0) || !isfinite(dt)) {        /* not a step: outputs of the current state */
        if (out) gs_ao_output(s, out);
        return;
    }
    const int learn = isfinite(theta) && dt <= s->p.dt_max;   /* else free-run: F = 0 */
    const double F = learn ? theta - s->theta_hat : 0.0;      /* eq 5 of the current state */
    const double nrm = s->amp_sum > s->p.amp_floor ? s->amp_sum : s->p.amp_floor;
    const double Fn = s->p.normalize ? F / nrm : F;           /* Yan eqs 1-2 */
    const double w = s->omega;
    const double eF = dt * s->p.eta * F;
    const double pF = dt * s->p.nu_phi * Fn;
    s->domega = s->p.nu_omega * Fn * s->cphi[0];              /* eq 2 */
    s->omega = w + dt * s->domega;
    s->alpha0 += eF;                                          /* eq 4 */
    s->err = F;
    clamp_omega(s);
    const double wn = s->omega;
    int i = 0;
    /* two harmonics at a time (SSE2 lanes) while their phase steps are small and neither is
     * due for its exact resync; the same arithmetic as advance() */
    gs_v2d v_th = {0, 0}, v_dth = {0, 0}, v_ddth = {0, 0}, v_as = {0, 0};
    const gs_v2d two_pi = {GS_TWO_PI, GS_TWO_PI}, zero = {0, 0};
    const gs_v2u absmask = {0x7FFFFFFFFFFFFFFFull, 0x7FFFFFFFFFFFFFFFull};
    for (; i + 1 < K; i += 2) {
        gs_v2d c2, s2, al2, ph2;
        memcpy(&c2, &s->cphi[i], sizeof c2);
        memcpy(&s2, &s->sphi[i], sizeof s2);
        memcpy(&al2, &s->alpha[i], sizeof al2);
        memcpy(&ph2, &s->phi[i], sizeof ph2);
        const gs_v2d ii = {(double)(i + 1), (double)(i + 2)};
        al2 += eF * s2;                                           /* eq 3 */
        const gs_v2d d = dt * ii * w + pF * c2;                   /* eq 1 */
        if (fabs(d[0]) > 0.07 || fabs(d[1]) > 0.07 || rs == (unsigned)i || rs == (unsigned)i + 1) {
            memcpy(&s->alpha[i], &al2, sizeof al2);
            advance(s, i, d[0], (unsigned)i == rs);
            advance(s, i + 1, d[1], (unsigned)i + 1 == rs);
            memcpy(&s2, &s->sphi[i], sizeof s2);
            memcpy(&c2, &s->cphi[i], sizeof c2);
        } else {
            gs_v2d a = ph2 + d;
            gs_v2u hi, lo, ab, tb;
            const gs_v2d up = a - two_pi, dn = a + two_pi;
            hi = (gs_v2u)(a >= two_pi);
            lo = (gs_v2u)(a < zero);
            memcpy(&ab, &a, sizeof ab);
            gs_v2u ub, db;
            memcpy(&ub, &up, sizeof ub);
            memcpy(&db, &dn, sizeof db);
            tb = (ab & ~(hi | lo)) | (ub & hi) | (db & lo);
            memcpy(&a, &tb, sizeof a);
            if (a[0] >= GS_TWO_PI) a[0] = 0.0;     /* -tiny + 2pi rounds to 2pi */
            if (a[1] >= GS_TWO_PI) a[1] = 0.0;
            memcpy(&s->phi[i], &a, sizeof a);
            const gs_v2d d2 = d * d;                              /* Taylor to d^7 / d^8 */
            const gs_v2d sd = d * (1.0 - d2 * (1.0 / 6.0 - d2 * (1.0 / 120.0 - d2 * (1.0 / 5040.0))));
            const gs_v2d cd = 1.0 - d2 * (0.5 - d2 * (1.0 / 24.0 - d2 * (1.0 / 720.0
                              - d2 * (1.0 / 40320.0))));
            const gs_v2d sn = s2 * cd + c2 * sd, cn = c2 * cd - s2 * sd;
            memcpy(&s->sphi[i], &sn, sizeof sn);
            memcpy(&s->cphi[i], &cn, sizeof cn);
            memcpy(&s->alpha[i], &al2, sizeof al2);
            s2 = sn;
            c2 = cn;
        }
        const gs_v2d iw = ii * wn, as = al2 * s2;
        gs_v2u alb;
        memcpy(&alb, &al2, sizeof alb);
        alb &= absmask;
        gs_v2d aal;
        memcpy(&aal, &alb, sizeof aal);
        v_th += as;                                               /* eq 5 */
        v_dth += al2 * iw * c2;                                   /* Ronsse eq 6 */
        v_ddth -= iw * iw * as;
        v_as += aal;
    }
    double th = s->alpha0 + (v_th[0] + v_th[1]), dth = v_dth[0] + v_dth[1];
    double ddth = v_ddth[0] + v_ddth[1], asum = v_as[0] + v_as[1];
    for (; i < K; i++) {
        const double c = s->cphi[i];
        const double al = s->alpha[i] + eF * s->sphi[i];      /* eq 3 */
        s->alpha[i] = al;
        advance(s, i, dt * (double)(i + 1) * w + pF * c, (unsigned)i == rs); /* eq 1 */
        const double iw = (double)(i + 1) * wn;
        const double as = al * s->sphi[i];
        th += as;                                             /* eq 5 */
        dth += al * iw * s->cphi[i];                          /* Ronsse eq 6 */
        ddth -= iw * iw * as;
        asum += fabs(al);
    }
    s->theta_hat = th; s->dtheta_hat = dth; s->ddtheta_hat = ddth; s->amp_sum = asum;
    if (!isfinite(th + dth + ddth + wn)) gs_ao_reset(s);      /* last line of defence */
    if (out) gs_ao_output(s, out);
}

void gs_ao_step_offset(gs_ao_t *s, double theta, double dt, gs_ao_out_t *out)
{
    double F = 0.0;
    if (isfinite(theta) && dt > 0.0 && isfinite(dt) && dt <= s->p.dt_max) {
        F = theta - s->alpha0;         /* the free-running harmonics are not the signal */
        s->alpha0 += dt * s->p.eta * F;                       /* eq 4 */
    }
    gs_ao_step(s, NAN, dt, out);                              /* phases advance at i omega */
    s->err = F;
    if (out) out->err = F;
}

void gs_ao_step_bilateral(gs_ao_t *s, double theta_l, double theta_r, double dt,
                          gs_ao_out_t *out_l, gs_ao_out_t *out_r)
{
    const int K = s->p.harmonics;
    const unsigned rs = next_resync(s);
    int ok = dt > 0.0 && isfinite(dt);
    if (ok) {
        double fl = 0.0, fr = 0.0;
        int vl = isfinite(theta_l) && dt <= s->p.dt_max;
        int vr = isfinite(theta_r) && dt <= s->p.dt_max;
        double thl = s->alpha0, thr = s->alpha0;
        for (int i = 0; i < K; i++) {
            double sg = (i % 2 == 0) ? -1.0 : 1.0;                   /* sin(phi + i*pi) */
            thl += s->alpha[i] * s->sphi[i];                         /* eq 12 */
            thr += sg * s->alpha[i] * s->sphi[i];                    /* eq 13 */
        }
        if (vl) fl = theta_l - thl;
        if (vr) fr = theta_r - thr;
        const double nrm = s->p.normalize ? normaliser(s) : 1.0;
        const double w = s->omega;
        s->domega = s->p.nu_omega / nrm * (fl * s->cphi[0] - fr * s->cphi[0]); /* eq 14 */
        s->omega = w + dt * s->domega;
        s->alpha0 += dt * s->p.eta * (fl + fr);                                  /* eq 16 */
        const double pF = dt * s->p.nu_phi * fl / nrm;
        for (int i = 0; i < K; i++) {
            double sg = (i % 2 == 0) ? -1.0 : 1.0;
            double c = s->cphi[i];
            s->alpha[i] += dt * s->p.eta * (fl + sg * fr) * s->sphi[i];          /* eq 15 */
            advance(s, i, dt * (double)(i + 1) * w + pF * c, (unsigned)i == rs); /* eq 1 */
        }
        s->err = fl;
        clamp_omega(s);
        refresh(s);
        if (!isfinite(s->theta_hat + s->dtheta_hat + s->ddtheta_hat + s->omega)) gs_ao_reset(s);
    }
    if (out_l) gs_ao_output(s, out_l);
    if (out_r) {
        gs_ao_output(s, out_r);
        double thr = s->alpha0, dthr = 0.0, ddthr = 0.0;
        for (int i = 0; i < K; i++) {
            double sg = (i % 2 == 0) ? -1.0 : 1.0;
            double iw = (double)(i + 1) * s->omega;
            thr += sg * s->alpha[i] * s->sphi[i];
            dthr += sg * s->alpha[i] * iw * s->cphi[i];
            ddthr -= sg * s->alpha[i] * iw * iw * s->sphi[i];
        }
        out_r->theta_hat = thr;
        out_r->dtheta_hat = dthr;
        out_r->ddtheta_hat = ddthr;
        out_r->phi1 = gs_wrap_2pi(s->phi[0] + GS_PI);
    }
}

/* |x/n - 1| < tol for the integer n nearest x >= 2, else 0 */
static int near_int(double x)
{
    const double n = floor(x + 0.5);
    return (n >= 2.0 && fabs(x / n - 1.0) < 0.15) ? (int)n : 0;
}

int gs_ao_reseed(gs_ao_t *s, double omega, double phi1_hint)
{
    const int K = s->p.harmonics;
    if (!(omega > 0.0) || !isfinite(omega) || !(s->omega > 0.0)) return 0;
    const double r = omega / s->omega;
    int code = 1;
    double al[GS_MAX_HARMONICS] = {0}, ph[GS_MAX_HARMONICS] = {0};
    int n;
    if ((n = near_int(r)) != 0 && n <= K && fabs(s->alpha[n - 1]) >= fabs(s->alpha[0])) {
        /* sub-harmonic (the signal's fundamental is what harmonic n carries): j <- j*n */
        for (int j = 1; j * n <= K; j++) {
            al[j - 1] = s->alpha[j * n - 1];
            ph[j - 1] = s->phi[j * n - 1];
        }
        code = n;
    } else if ((n = near_int(1.0 / r)) != 0) {         /* harmonic: j*n <- j */
        const double base = s->phi[0];
        double best = 0.0, bd = 1e9;
        for (int m = 0; m < n; m++) {                  /* n phi1' = phi1 (mod 2 pi) */
            const double c = gs_wrap_2pi((base + GS_TWO_PI * m) / n);
            const double d = fabs(gs_wrap_pi(c - phi1_hint));
            if (d < bd) { bd = d; best = c; }
        }
        for (int i = 1; i <= K; i++) ph[i - 1] = gs_wrap_2pi(i * best);
        for (int j = 1; j * n <= K; j++) {
            al[j * n - 1] = s->alpha[j - 1];
            ph[j * n - 1] = s->phi[j - 1];
        }
        code = -n;
    }
    if (code != 1) {
        for (int i = 0; i < K; i++) {
            s->alpha[i] = al[i];
            s->phi[i] = ph[i];
            s->sphi[i] = sin(ph[i]);
            s->cphi[i] = cos(ph[i]);
        }
    }
    s->omega = omega;
    clamp_omega(s);
    s->domega = 0.0;
    refresh(s);
    return code;
}

void gs_ao_shift(gs_ao_t *s, double dphi)
{
    if (!isfinite(dphi)) return;
    for (int i = 0; i < s->p.harmonics; i++) {
        s->phi[i] = gs_wrap_2pi(s->phi[i] + (double)(i + 1) * dphi);
        s->sphi[i] = sin(s->phi[i]);
        s->cphi[i] = cos(s->phi[i]);
    }
    refresh(s);
}

int gs_ao_run(gs_ao_t *s, const double *theta, const double *dt_arr, double dt, size_t n,
              gs_ao_out_t *out)
{
    if (!theta) return GS_E_PARAM;
    for (size_t k = 0; k < n; k++)
        gs_ao_step(s, theta[k], dt_arr ? dt_arr[k] : dt, out ? &out[k] : NULL);
    return GS_OK;
}

double gs_math_exp(double x) { return gs_expd(x); }
