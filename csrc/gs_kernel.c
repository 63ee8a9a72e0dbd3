/* Kernel filter in the phase domain: Ronsse 2013 eqs 7-13, Lintzen eqs 8-11. */
#include "gs_kernel.h"

#include <math.h>
#include <string.h>

#include "gs_math.h"

void gs_kernel_params_ronsse(gs_kernel_params_t *p)
{
    p->n_kernels = 90; p->width_h = 36.0; p->lambda = 0.9995;
    p->p0 = 1.0; p->p_max = 1.0; p->skip_eps = 1e-12; p->shift_rad = 0.0; p->settled = 1;
    /* phase lock: omega_k wanders like the stride frequency (1.7 % CV stride to stride of
     * 5.7 rad/s ~ 0.1 rad/s per stride: 0.1 rad^2/s^3); phi_1 counts as a measurement of
     * 0.3 rad and omega of 1 rad/s with every sample (at 1 kHz a pull of about 1 Hz where the
     * waveform is flat) */
    p->lock = 1; p->lock_q_omega = 0.1; p->lock_phase_var = 0.09;
    p->lock_omega_var = 1.0; p->lock_r_min = 1e-8; p->err_tau_s = 1.0;
    /* gain and offset of the current stride, reverting to the learnt waveform's over 2 s
     * (its RLS memory, ~2.5 strides): a gain wandering by 1 % per second and an offset by
     * 1 mrad per second (rad-scaled signals); 10x more (the emulator's 3 % amplitude CV per
     * stride taken at face value) follows noise: velocity error 1.2x on the noisy hip
     * (gaitsync bench derivatives, seeds 1, 2, 5) */
    p->lock_q_gain = 1e-4; p->lock_q_offset = 1e-6; p->lock_tau_s = 2.0;
    p->lock_corr_s = 0.0;
    p->lock_max_rad = GS_PI / 2.0;
}

void gs_kernel_params_lintzen(gs_kernel_params_t *p)
{
    gs_kernel_params_ronsse(p);
    p->width_h = 144.0;
}

int gs_kernel_init(gs_kernel_t *s, const gs_kernel_params_t *p)
{
    if (p->n_kernels < 1 || p->n_kernels > GS_MAX_KERNELS) return GS_E_RANGE;
    if (!isfinite(p->width_h) || p->width_h <= 0.0 || p->width_h > 1e4
        || !(p->lambda > 0.0 && p->lambda <= 1.0)
        || !isfinite(p->p0) || p->p0 <= 0.0 || !isfinite(p->p_max) || p->p_max <= 0.0
        || !(p->skip_eps >= 0.0 && p->skip_eps <= 1e-6) || !isfinite(p->shift_rad)
        || (p->settled != 0 && p->settled != 1) || (p->lock != 0 && p->lock != 1)
        || !(p->lock_q_omega >= 0.0) || !isfinite(p->lock_q_omega)
        || !(p->lock_phase_var > 0.0) || !isfinite(p->lock_phase_var)
        || !(p->lock_omega_var > 0.0) || !isfinite(p->lock_omega_var)
        || !(p->lock_r_min > 0.0) || !isfinite(p->lock_r_min)
        || !(p->err_tau_s > 0.0) || !isfinite(p->err_tau_s)
        || !(p->lock_max_rad > 0.0 && p->lock_max_rad <= GS_PI)
        || !(p->lock_q_gain >= 0.0) || !isfinite(p->lock_q_gain)
        || !(p->lock_q_offset >= 0.0) || !isfinite(p->lock_q_offset)
        || !(p->lock_tau_s > 0.0) || !isfinite(p->lock_tau_s)
        || !(p->lock_corr_s >= 0.0) || !(p->lock_corr_s <= 10.0))
        return GS_E_PARAM;
    s->p = *p;
    const int N = p->n_kernels;
    const double dc = GS_TWO_PI / (double)N;
    for (int i = 0; i < N; i++) {
        s->cc[i] = cos(dc * (double)i);
        s->sc[i] = sin(dc * (double)i);
    }
    for (int i = N; i <= GS_MAX_KERNELS; i++) { s->cc[i] = 1.0; s->sc[i] = 0.0; } /* padding */
    s->cshift = cos(p->shift_rad);
    s->sshift = sin(p->shift_rad);
    s->log_inv_lambda = -log(p->lambda);
    {
        const double m = p->shift_rad / dc;
        const double mr = floor(m + 0.5);
        s->shift_kernels = -1;
        if (fabs(m - mr) <= 1e-9 * (1.0 + fabs(m))) {
            int mi = (int)fmod(mr, (double)N);
            if (mi < 0) mi += N;
            s->shift_kernels = mi;
        }
    }
    /* Kernel at index distance k from the nearest centre is at least (k - 1/2) dc away, so
     * Psi < eps for all k > m once h (1 - cos((m + 1/2) dc)) >= -ln eps. */
    s->half_window = N;
    if (p->skip_eps > 0.0) {
        double x = 1.0 + log(p->skip_eps) / p->width_h;
        if (x > -1.0) {
            double dstar = acos(x);
            int m = (int)ceil(dstar / dc - 0.5);
            if (m < 0) m = 0;
            if (2 * m + 1 < N) s->half_window = m;
        }
    }
    gs_kernel_reset(s);
    return GS_OK;
}

void gs_kernel_reset(gs_kernel_t *s)
{
    for (int i = 0; i < GS_MAX_KERNELS; i++) {
        s->w[i] = 0.0; s->we[i] = 0.0; s->P[i] = s->p.p0; s->last[i] = 0;
    }
    s->tick = 0;
    s->initialised = 0;
    s->settle_last = -1;
    s->psi = 0.0;
    s->omega_k = 0.0;
    for (int i = 0; i < 16; i++) s->lp[i] = 0.0;
    s->gain = 1.0;
    s->offset = 0.0;
    s->wmean = 0.0;
    s->rho = 1.0;
    s->rho_dt = 0.0;
    s->err2 = 0.0;
    s->locked = 0;
    s->relocks = 0;
}

typedef struct { double s0, s1, a0, a1, b0, b1, c0, c1; } sums_t;

static inline void finish(const sums_t *z, double h, double omega, double *v, double *dv,
                          double *ddv)
{
    if (!(z->s0 > 0.0)) { *v = 0.0; *dv = 0.0; *ddv = 0.0; return; }
    const double hw = h * omega, hw2 = h * omega * omega;
    const double ds0 = -hw * z->a0, ds1 = -hw * z->a1;                   /* eq 10 summed */
    const double dds0 = hw2 * (h * z->b0 - z->c0), dds1 = hw2 * (h * z->b1 - z->c1); /* eq 13 */
    const double val = z->s1 / z->s0;                                   /* eq 7 */
    const double d1 = (ds1 - val * ds0) / z->s0;                        /* eq 9, exact */
    *v = val;
    *dv = d1;
    *ddv = (dds1 - 2.0 * d1 * ds0 - val * dds0) / z->s0;                /* quotient rule, 2nd */
}

/* Index of the centre nearest to phi in [0, N). */
static inline int nearest(double phi, int N)
{
    double x = phi * ((double)N / GS_TWO_PI) + 0.5;
    int j = (int)x;
    if (x < 0.0) j -= 1;
    j %= N;
    if (j < 0) j += N;
    return j;
}

static void step_core(gs_kernel_t *s, double theta, double phi, double sin_phi, double cos_phi,
                      double omega, gs_kernel_out_t *out)
{
    const int N = s->p.n_kernels;
    const double h = s->p.width_h, lam = s->p.lambda, pmax = s->p.p_max;
    const int valid = isfinite(theta) && isfinite(phi);
    if (!isfinite(phi)) { phi = 0.0; sin_phi = 0.0; cos_phi = 1.0; }
    if (valid && !s->initialised) {              /* seed the weights with the first sample */
        for (int i = 0; i < N; i++) { s->w[i] = theta; s->we[i] = theta; }
        s->initialised = 1;
    }
    if (valid) s->tick++;
    const int64_t tick = s->tick;
    const int m = s->half_window;
    int lo, cnt;
    if (m >= N) { lo = 0; cnt = N; } else { lo = nearest(phi, N) - m; cnt = 2 * m + 1; }
    if (lo < 0) lo += N;
    /* pass 1: cos/sin of phi - c_j from the precomputed centre cos/sin, and Psi_j (eq 7),
     * over at most two contiguous runs of centres (the window may wrap past c_{N-1}) */
    double cdv[GS_MAX_KERNELS + 1], sdv[GS_MAX_KERNELS + 1], psv[GS_MAX_KERNELS + 1];
    const int run1 = (lo + cnt <= N) ? cnt : N - lo;
    const gs_v2d c_phi = {cos_phi, cos_phi}, s_phi = {sin_phi, sin_phi}, h2 = {h, h};
    if (run1 == cnt) {                 /* contiguous: two centres per step (cc/sc padded) */
        for (int k = 0; k < cnt; k += 2) {
            gs_v2d cc2, sc2;
            memcpy(&cc2, &s->cc[lo + k], sizeof cc2);
            memcpy(&sc2, &s->sc[lo + k], sizeof sc2);
            const gs_v2d cd2 = c_phi * cc2 + s_phi * sc2;      /* cos(phi - c_j) */
            const gs_v2d sd2 = s_phi * cc2 - c_phi * sc2;      /* sin(phi - c_j) */
            const gs_v2d e2 = gs_expd_neg2(h2 * (cd2 - 1.0));  /* Psi_j, eq 7 */
            memcpy(&cdv[k], &cd2, sizeof cd2);
            memcpy(&sdv[k], &sd2, sizeof sd2);
            memcpy(&psv[k], &e2, sizeof e2);
        }
    } else {
        for (int k = 0; k < cnt; k++) {
            const int j = k < run1 ? lo + k : k - run1;
            cdv[k] = cos_phi * s->cc[j] + sin_phi * s->sc[j];
            sdv[k] = sin_phi * s->cc[j] - cos_phi * s->sc[j];
        }
        cdv[cnt] = 1.0;                                     /* pad to an even count */
        for (int k = 0; k < cnt; k += 2) {
            gs_v2d c2;
            memcpy(&c2, &cdv[k], sizeof c2);
            const gs_v2d e2 = gs_expd_neg2(h2 * (c2 - 1.0));
            memcpy(&psv[k], &e2, sizeof e2);
        }
    }
    /* evaluation weights: the learning weights (paper) or the settled copy (see header) */
    const double *we = s->p.settled ? s->we : s->w;
    /* pass 2a: forgetting owed by kernels entering the window (Psi was ~0 while they were
     * skipped; the full update would have divided P by lambda on each of those ticks) */
    if (valid) {
        for (int k = 0; k < cnt; k++) {
            const int j = k < run1 ? lo + k : k - run1;
            const int64_t missed = tick - 1 - s->last[j];
            if (missed > 0) {
                const double g = s->log_inv_lambda * (double)missed;
                double P = s->P[j];
                P = (P >= pmax || g > 700.0) ? pmax : P * gs_expd(g);
                s->P[j] = P > pmax ? pmax : P;
            }
            s->last[j] = tick;
        }
    }
    /* pass 2b: RLS (eq 8) and the sums of eqs 7, 9, 10, 13 with the updated weights; two
     * kernels per step while the window does not wrap, then one by one */
    const int msh = s->shift_kernels;
    double qs1 = 0.0, qa1 = 0.0;        /* sum Psi_k w_{k+m}, sum Psi_k sin(d_k) w_{k+m} */
    int k = 0;
    gs_v2d v_s0 = {0, 0}, v_s1 = {0, 0}, v_a0 = {0, 0}, v_a1 = {0, 0};
    gs_v2d v_b0 = {0, 0}, v_b1 = {0, 0}, v_c0 = {0, 0}, v_c1 = {0, 0};
    if (run1 == cnt) {
        const gs_v2d lam2 = {lam, lam}, pmax2 = {pmax, pmax}, th2 = {theta, theta};
        for (; k + 1 < cnt; k += 2) {
            const int j = lo + k;
            gs_v2d psi2, cd2, sd2, w2, P2;
            memcpy(&psi2, &psv[k], sizeof psi2);
            memcpy(&cd2, &cdv[k], sizeof cd2);
            memcpy(&sd2, &sdv[k], sizeof sd2);
            memcpy(&w2, &s->w[j], sizeof w2);
            if (valid) {
                memcpy(&P2, &s->P[j], sizeof P2);
                P2 = P2 / (lam2 + psi2 * P2);                  /* eq 8 */
                const gs_v2u over = (gs_v2u)(P2 > pmax2);
                gs_v2u pb, mb;
                memcpy(&pb, &P2, sizeof pb);
                memcpy(&mb, &pmax2, sizeof mb);
                pb = (pb & ~over) | (mb & over);                 /* min(P, p_max) */
                memcpy(&P2, &pb, sizeof P2);
                w2 += psi2 * P2 * (th2 - w2);                    /* eq 8, weight */
                memcpy(&s->P[j], &P2, sizeof P2);
                memcpy(&s->w[j], &w2, sizeof w2);
            }
            if (s->p.settled) memcpy(&w2, &we[j], sizeof w2);
            const gs_v2d pw = psi2 * w2, ps = psi2 * sd2, pws = pw * sd2;
            v_s0 += psi2; v_s1 += pw;
            v_a0 += ps; v_a1 += pws;
            v_b0 += ps * sd2; v_b1 += pws * sd2;
            v_c0 += psi2 * cd2; v_c1 += pw * cd2;
        }
    }
    sums_t z = {v_s0[0] + v_s0[1], v_s1[0] + v_s1[1], v_a0[0] + v_a0[1], v_a1[0] + v_a1[1],
                v_b0[0] + v_b0[1], v_b1[0] + v_b1[1], v_c0[0] + v_c0[1], v_c1[0] + v_c1[1]};
    for (; k < cnt; k++) {
        const int j = k < run1 ? lo + k : k - run1;
        const double cd = cdv[k], sd = sdv[k], psi = psv[k];
        double w = s->w[j];
        if (valid) {
            double P = s->P[j];
            P = P / (lam + psi * P);             /* eq 8: (P - P^2/(lam/psi + P)) / lam */
            if (P > pmax) P = pmax;
            w += psi * P * (theta - w);          /* eq 8, weight */
            s->P[j] = P;
            s->w[j] = w;
        }
        if (s->p.settled) w = we[j];
        const double pw = psi * w, ps = psi * sd, pws = pw * sd;
        z.s0 += psi; z.s1 += pw;
        z.a0 += ps; z.a1 += pws;
        z.b0 += ps * sd; z.b1 += pws * sd;
        z.c0 += psi * cd; z.c1 += pw * cd;
    }
    if (msh > 0) {                     /* after the RLS pass: with the updated weights */
        for (k = 0; k < cnt; k++) {
            int jm = (k < run1 ? lo + k : k - run1) + msh;
            if (jm >= N) jm -= N;
            const double pwm = psv[k] * we[jm];
            qs1 += pwm; qa1 += pwm * sdv[k];
        }
    }
    finish(&z, h, omega, &out->value, &out->dvalue, &out->ddvalue);
    out->psi_sum = z.s0;
    out->n_eval = cnt;
    out->psi = phi;
    out->omega_k = omega;
    if (msh == 0) {
        out->q_ref = out->value;
        out->dq_ref = out->dvalue;
        return;
    }
    if (msh > 0) {                                /* whole-kernel shift: reuse the Psi */
        sums_t y = {z.s0, qs1, z.a0, qa1, 0, 0, 0, 0};
        double dd;
        finish(&y, h, omega, &out->q_ref, &out->dq_ref, &dd);
        return;
    }
    /* Lintzen eq 11: the same sums at phi + shift (no learning). */
    const double sp = sin_phi * s->cshift + cos_phi * s->sshift;
    const double cp = cos_phi * s->cshift - sin_phi * s->sshift;
    if (m < N) {
        lo = nearest(gs_wrap_2pi(phi + s->p.shift_rad), N) - m;
        if (lo < 0) lo += N;
    }
    sums_t y = {0, 0, 0, 0, 0, 0, 0, 0};
    const int run2 = (lo + cnt <= N) ? cnt : N - lo;
    for (int k = 0; k < cnt; k++) {
        const int j = k < run2 ? lo + k : k - run2;
        cdv[k] = cp * s->cc[j] + sp * s->sc[j];
        sdv[k] = sp * s->cc[j] - cp * s->sc[j];
    }
    cdv[cnt] = 1.0;
    for (int k = 0; k < cnt; k += 2) {
        gs_v2d c2;
        memcpy(&c2, &cdv[k], sizeof c2);
        const gs_v2d e2 = gs_expd_neg2(h * (c2 - 1.0));
        memcpy(&psv[k], &e2, sizeof e2);
    }
    for (int k = 0; k < cnt; k++) {
        const int j = k < run2 ? lo + k : k - run2;
        const double psi = psv[k], pw = psi * we[j];
        y.s0 += psi; y.s1 += pw;
        y.a0 += psi * sdv[k]; y.a1 += pw * sdv[k];
    }
    double dd;
    finish(&y, h, omega, &out->q_ref, &out->dq_ref, &dd);
}

/* Settled weights: copy w -> we for the kernels opposite the phase (their last pass is
 * complete), walking forward from the last copied one (at most 8 per tick; a backward or
 * larger jump copies just the opposite kernel). */
static void settle(gs_kernel_t *s, double phi)
{
    const int N = s->p.n_kernels;
    int j = nearest(isfinite(phi) ? phi : 0.0, N) + N / 2;
    if (j >= N) j -= N;
    int d = s->settle_last < 0 ? 1 : j - s->settle_last;
    if (d < 0) d += N;
    if (d > 8) d = 1;
    for (int k = d - 1; k >= 0; k--) {
        int i = j - k;
        if (i < 0) i += N;
        s->we[i] = s->w[i];
    }
    s->settle_last = j;
}

void gs_kernel_step(gs_kernel_t *s, double theta, double phi, double sin_phi, double cos_phi,
                    double omega, gs_kernel_out_t *out)
{
    step_core(s, theta, phi, sin_phi, cos_phi, omega, out);
    if (s->p.settled) settle(s, phi);
}

/* Scalar measurement update of the lock state x = (psi, omega_k, gain, offset):
 * y = H . x + noise of variance r (Kalman gain K = P H' / (H P H' + r), P -= K H P);
 * ph = P H' is given (for H a unit vector it is a column of P). */
static void lock_apply(gs_kernel_t *s, double y, const double H[4], const double ph[4], double r)
{
    const double S = H[0] * ph[0] + H[1] * ph[1] + H[2] * ph[2] + H[3] * ph[3] + r;
    if (!(S > 0.0) || !isfinite(S) || !isfinite(y)) return;
    double *P = s->lp, k[4];
    const double inv = 1.0 / S;
    for (int i = 0; i < 4; i++) k[i] = ph[i] * inv;
    s->psi += k[0] * y;
    s->omega_k += k[1] * y;
    s->gain += k[2] * y;
    s->offset += k[3] * y;
    for (int i = 0; i < 4; i++)
        for (int j = 0; j < 4; j++) P[4 * i + j] -= k[i] * ph[j];
}

static void lock_update(gs_kernel_t *s, double y, const double H[4], double r)
{
    const double *P = s->lp;
    double ph[4];
    for (int i = 0; i < 4; i++)
        ph[i] = P[4 * i] * H[0] + P[4 * i + 1] * H[1] + P[4 * i + 2] * H[2] + P[4 * i + 3] * H[3];
    lock_apply(s, y, H, ph, r);
}

/* The same with H the unit vector of state i. */
static void lock_update_axis(gs_kernel_t *s, double y, int i, double r)
{
    const double *P = s->lp;
    double H[4] = {0.0, 0.0, 0.0, 0.0};
    H[i] = 1.0;
    const double ph[4] = {P[i], P[4 + i], P[8 + i], P[12 + i]};
    lock_apply(s, y, H, ph, r);
}

/* Exponential mean of the squared residual theta - value over err_tau_s; the residual. */
static double track_err(gs_kernel_t *s, double theta, double value, double dt)
{
    const double res = theta - value;
    double k = dt / s->p.err_tau_s;
    if (k > 1.0) k = 1.0;
    s->err2 += k * (res * res - s->err2);
    return res;
}

/* Mean of the evaluation weights: the learnt waveform's mean over the stride. */
static double waveform_mean(const gs_kernel_t *s)
{
    const double *w = s->p.settled ? s->we : s->w;
    double m = 0.0;
    for (int i = 0; i < s->p.n_kernels; i++) m += w[i];
    return m / (double)s->p.n_kernels;
}

/* The bare learnt waveform f at phi (sin and cos given) and f' omega (settled weights, skip
 * window; the exponentials two at a time as in step_core). */
static void raw_lookup(const gs_kernel_t *s, double phi, double sp, double cp, double omega,
                       double *value, double *dvalue)
{
    const int N = s->p.n_kernels;
    const double h = s->p.width_h;
    phi = gs_wrap_2pi(phi);
    const double *w = s->p.settled ? s->we : s->w;
    const int m = s->half_window;
    int lo = 0, cnt = N;
    if (m < N) {
        lo = nearest(phi, N) - m;
        if (lo < 0) lo += N;
        cnt = 2 * m + 1;
    }
    double cdv[GS_MAX_KERNELS], sdv[GS_MAX_KERNELS], wv[GS_MAX_KERNELS];
    for (int k = 0; k < cnt; k++) {
        int j = lo + k;
        if (j >= N) j -= N;
        cdv[k] = cp * s->cc[j] + sp * s->sc[j];
        sdv[k] = sp * s->cc[j] - cp * s->sc[j];
        wv[k] = w[j];
    }
    const gs_v2d h2 = {h, h};
    gs_v2d v_s0 = {0, 0}, v_s1 = {0, 0}, v_a0 = {0, 0}, v_a1 = {0, 0};
    int k = 0;
    for (; k + 1 < cnt; k += 2) {
        gs_v2d c2, sd2, w2;
        memcpy(&c2, &cdv[k], sizeof c2);
        memcpy(&sd2, &sdv[k], sizeof sd2);
        memcpy(&w2, &wv[k], sizeof w2);
        gs_v2d x2 = h2 * (c2 - 1.0);
        for (int i = 0; i < 2; i++) if (x2[i] < -700.0) x2[i] = -700.0;   /* exp ~ 1e-304 */
        const gs_v2d e2 = gs_expd_neg2(x2), pw = e2 * w2;
        v_s0 += e2; v_s1 += pw; v_a0 += e2 * sd2; v_a1 += pw * sd2;
    }
    sums_t z = {v_s0[0] + v_s0[1], v_s1[0] + v_s1[1], v_a0[0] + v_a0[1], v_a1[0] + v_a1[1],
                0, 0, 0, 0};
    if (k < cnt) {                                    /* an odd count: the last one alone */
        const double x = h * (cdv[k] - 1.0);
        const double e = x < -700.0 ? 0.0 : gs_expd_neg(x), pw = e * wv[k];
        z.s0 += e; z.s1 += pw; z.a0 += e * sdv[k]; z.a1 += pw * sdv[k];
    }
    double ddv;
    finish(&z, h, omega, value, dvalue, &ddv);
}

void gs_kernel_learn(gs_kernel_t *s, double theta, double phi)
{
    if (!isfinite(theta) || !isfinite(phi)) return;
    phi = gs_wrap_2pi(phi);
    gs_kernel_out_t tmp;
    step_core(s, theta, phi, sin(phi), cos(phi), 0.0, &tmp);        /* Ronsse eq 8 at phi */
    if (s->p.settled) settle(s, phi);
}

static void step_locked(gs_kernel_t *s, double theta, double phi1, double omega, double dt,
                        int learn, gs_kernel_out_t *out)
{
    const int dt_ok = dt > 0.0 && isfinite(dt);
    if (!s->p.lock || !isfinite(phi1) || !isfinite(omega) || !dt_ok) {
        s->psi = phi1;
        s->omega_k = omega;
        s->gain = 1.0;
        s->offset = 0.0;
        s->locked = 0;
        const int seeded = s->initialised;
        if (learn)
            gs_kernel_step(s, theta, phi1, sin(phi1), cos(phi1), omega, out);
        else
            step_core(s, NAN, phi1, sin(phi1), cos(phi1), omega, out);
        if (isfinite(theta) && seeded && dt_ok) track_err(s, theta, out->value, dt);
        return;
    }
    double *P = s->lp;
    if (!s->locked || fabs(gs_wrap_pi(s->psi - phi1)) > s->p.lock_max_rad) {
        if (s->locked) s->relocks++;
        s->psi = phi1;
        s->omega_k = omega;
        s->gain = 1.0;
        s->offset = 0.0;
        for (int i = 0; i < 16; i++) P[i] = 0.0;
        P[0] = s->p.lock_phase_var;
        P[5] = s->p.lock_omega_var;
        P[10] = s->p.lock_q_gain * s->p.lock_tau_s / 2.0;     /* the stationary variances */
        P[15] = s->p.lock_q_offset * s->p.lock_tau_s / 2.0;
        s->locked = 1;
    } else {       /* predict: psi' = omega_k, omega_k a random walk, gain and offset revert */
        if (dt != s->rho_dt) { s->rho = exp(-dt / s->p.lock_tau_s); s->rho_dt = dt; }
        const double rho = s->rho;
        s->psi = gs_wrap_2pi(s->psi + s->omega_k * dt);
        s->gain = 1.0 + rho * (s->gain - 1.0);
        s->offset *= rho;
        /* P = F P F' with F = [[1 dt 0 0][0 1 0 0][0 0 rho 0][0 0 0 rho]]: rows, then columns */
        for (int j = 0; j < 4; j++) P[j] += dt * P[4 + j];            /* row psi += dt row omega */
        for (int j = 0; j < 4; j++) { P[8 + j] *= rho; P[12 + j] *= rho; }
        for (int i = 0; i < 4; i++) P[4 * i] += dt * P[4 * i + 1];    /* col psi += dt col omega */
        for (int i = 0; i < 4; i++) { P[4 * i + 2] *= rho; P[4 * i + 3] *= rho; }
        P[5] += s->p.lock_q_omega * dt;
        P[10] += s->p.lock_q_gain * dt;
        P[15] += s->p.lock_q_offset * dt;
    }
    const double wk = s->omega_k, psi0 = s->psi;
    const double sp0 = sin(psi0), cp0 = cos(psi0);
    s->wmean = waveform_mean(s);                      /* m of this tick */
    if (isfinite(theta) && s->initialised) {          /* theta = offset + m + gain (f - m) */
        double f, df;
        raw_lookup(s, psi0, sp0, cp0, wk, &f, &df);   /* at the predicted psi */
        const double m = s->wmean;
        const double res = track_err(s, theta, s->offset + m + s->gain * (f - m), dt);
        if (fabs(wk) > 1e-3) {
            const double H[4] = {s->gain * df / wk, 0.0, f - m, 1.0};
            const double corr = s->p.lock_corr_s > dt ? s->p.lock_corr_s / dt : 1.0;
            lock_update(s, res, H, s->p.lock_r_min + s->err2 * corr);
        }
    }
    lock_update_axis(s, gs_wrap_pi(phi1 - s->psi), 0, s->p.lock_phase_var);
    lock_update_axis(s, omega - s->omega_k, 1, s->p.lock_omega_var);
    s->psi = gs_wrap_2pi(s->psi);
    if (!(s->omega_k > 1e-3)) s->omega_k = 1e-3;      /* the phase runs forward */
    const double psi = s->psi, d = gs_wrap_pi(psi - psi0);
    double sp = 0.0, cp = 1.0;
    if (fabs(d) <= 0.25) {                            /* rotate sin/cos by the correction */
        double sd, cd;
        gs_sincos_small(d, &sd, &cd);
        sp = sp0 * cd + cp0 * sd;
        cp = cp0 * cd - sp0 * sd;
    } else {
        sp = sin(psi);
        cp = cos(psi);
    }
    if (learn)
        gs_kernel_step(s, theta, psi, sp, cp, s->omega_k, out);  /* Ronsse 7-13 at psi */
    else
        step_core(s, NAN, psi, sp, cp, s->omega_k, out);         /* eqs 7, 9-13 only */
    const double m = s->wmean, g = s->gain, b = s->offset;
    out->value = b + m + g * (out->value - m);
    out->dvalue *= g;
    out->ddvalue *= g;
    out->q_ref = b + m + g * (out->q_ref - m);
    out->dq_ref *= g;
}

void gs_kernel_step_locked(gs_kernel_t *s, double theta, double phi1, double omega, double dt,
                           gs_kernel_out_t *out)
{
    step_locked(s, theta, phi1, omega, dt, 1, out);
}

void gs_kernel_track(gs_kernel_t *s, double theta, double phi1, double omega, double dt,
                     gs_kernel_out_t *out)
{
    step_locked(s, theta, phi1, omega, dt, 0, out);
}

void gs_kernel_lookup(const gs_kernel_t *s, double dphi, double *value, double *dvalue)
{
    double f, df;
    const double phi = s->psi + dphi;
    raw_lookup(s, phi, sin(phi), cos(phi), s->omega_k, &f, &df);
    if (s->p.lock && s->locked) {                     /* this stride's gain and offset */
        f = s->offset + s->wmean + s->gain * (f - s->wmean);
        df *= s->gain;
    }
    if (value) *value = f;
    if (dvalue) *dvalue = df;
}

void gs_kernel_eval(const gs_kernel_t *s, double phi, double omega, double *value,
                    double *dvalue, double *ddvalue)
{
    const double h = s->p.width_h;
    sums_t z = {0, 0, 0, 0, 0, 0, 0, 0};
    const double sp = sin(phi), cp = cos(phi);
    for (int j = 0; j < s->p.n_kernels; j++) {
        const double cd = cp * s->cc[j] + sp * s->sc[j];
        const double sd = sp * s->cc[j] - cp * s->sc[j];
        const double psi = exp(h * (cd - 1.0));
        const double pw = psi * (s->p.settled ? s->we[j] : s->w[j]);
        z.s0 += psi; z.s1 += pw;
        z.a0 += psi * sd; z.a1 += pw * sd;
        z.b0 += psi * sd * sd; z.b1 += pw * sd * sd;
        z.c0 += psi * cd; z.c1 += pw * cd;
    }
    double v, dv, ddv;
    finish(&z, h, omega, &v, &dv, &ddv);
    if (value) *value = v;
    if (dvalue) *dvalue = dv;
    if (ddvalue) *ddvalue = ddv;
}

int gs_kernel_run(gs_kernel_t *s, const double *theta, const double *phi, const double *omega,
                  size_t n, gs_kernel_out_t *out)
{
    if (!theta || !phi || !omega) return GS_E_PARAM;
    gs_kernel_out_t tmp;
    for (size_t k = 0; k < n; k++)
        gs_kernel_step(s, theta[k], phi[k], sin(phi[k]), cos(phi[k]), omega[k],
                       out ? &out[k] : &tmp);
    return GS_OK;
}
