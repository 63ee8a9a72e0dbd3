/* Model-free Kalman filter, chain of integrators (Ronsse 2013 section II baseline). */
#include "gs_kalman.h"

#include <math.h>

void gs_kalman_params_default(gs_kalman_params_t *p)
{
    const double lsb = 6.283185307179586 / 16384.0;
    p->q = 1e3;
    p->r = lsb * lsb / 12.0;
    p->p0 = 1.0;
}

int gs_kalman_init(gs_kalman_t *s, const gs_kalman_params_t *p)
{
    if (!(isfinite(p->q) && p->q > 0.0) || !(isfinite(p->r) && p->r > 0.0)
        || !(isfinite(p->p0) && p->p0 > 0.0))
        return GS_E_PARAM;
    s->p = *p;
    gs_kalman_reset(s);
    return GS_OK;
}

void gs_kalman_reset(gs_kalman_t *s)
{
    for (int i = 0; i < 3; i++) {
        s->x[i] = 0.0;
        for (int j = 0; j < 3; j++) s->P[i][j] = (i == j) ? s->p.p0 : 0.0;
    }
    s->initialised = 0;
    s->q_dt = -1.0;
}

void gs_kalman_step(gs_kalman_t *s, double z, double dt, gs_kalman_out_t *out)
{
    const int valid = isfinite(z);
    if (valid && !s->initialised) {
        s->x[0] = z;
        s->initialised = 1;
    }
    if (dt > 0.0 && isfinite(dt)) {
        double (*P)[3] = s->P;
        double *x = s->x;
        if (dt != s->q_dt) {                 /* white-jerk Q for this dt (cached) */
            const double q = s->p.q, t2 = dt * dt, t3 = t2 * dt, t4 = t3 * dt, t5 = t4 * dt;
            s->Q[0] = q * t5 / 20.0; s->Q[1] = q * t4 / 8.0; s->Q[2] = q * t3 / 6.0;
            s->Q[3] = q * t3 / 3.0;  s->Q[4] = q * t2 / 2.0; s->Q[5] = q * dt;
            s->q_dt = dt;
        }
        const double d2 = dt * dt / 2.0;
        /* x = F x */
        x[0] += dt * x[1] + d2 * x[2];
        x[1] += dt * x[2];
        /* P = F P F^T + Q on the 6 distinct entries of the symmetric P */
        const double p00 = P[0][0], p01 = P[0][1], p02 = P[0][2];
        const double p11 = P[1][1], p12 = P[1][2], p22 = P[2][2];
        const double f00 = p00 + dt * p01 + d2 * p02;       /* (F P) row 0 */
        const double f01 = p01 + dt * p11 + d2 * p12;
        const double f02 = p02 + dt * p12 + d2 * p22;
        const double f11 = p11 + dt * p12;                  /* (F P) row 1 */
        const double f12 = p12 + dt * p22;
        double n00 = f00 + dt * f01 + d2 * f02 + s->Q[0];
        double n01 = f01 + dt * f02 + s->Q[1];
        double n02 = f02 + s->Q[2];
        double n11 = f11 + dt * f12 + s->Q[3];
        double n12 = f12 + s->Q[4];
        double n22 = p22 + s->Q[5];
        if (valid) {
            /* K = P H^T / (H P H^T + r), H = [1 0 0]; P -= K H P */
            const double S = n00 + s->p.r;
            const double K0 = n00 / S, K1 = n01 / S, K2 = n02 / S;
            const double y = z - x[0];
            x[0] += K0 * y; x[1] += K1 * y; x[2] += K2 * y;
            n11 -= K1 * n01; n12 -= K1 * n02; n22 -= K2 * n02;
            n01 -= K0 * n01; n02 -= K0 * n02; n00 -= K0 * n00;
        }
        P[0][0] = n00; P[0][1] = P[1][0] = n01; P[0][2] = P[2][0] = n02;
        P[1][1] = n11; P[1][2] = P[2][1] = n12; P[2][2] = n22;
        if (!isfinite(x[0] + x[1] + x[2] + P[0][0] + P[1][1] + P[2][2])) gs_kalman_reset(s);
    }
    if (out) { out->pos = s->x[0]; out->vel = s->x[1]; out->acc = s->x[2]; }
}

int gs_kalman_run(gs_kalman_t *s, const double *z, const double *dt_arr, double dt, size_t n,
                  gs_kalman_out_t *out)
{
    if (!z) return GS_E_PARAM;
    for (size_t k = 0; k < n; k++) gs_kalman_step(s, z[k], dt_arr ? dt_arr[k] : dt, out ? &out[k] : NULL);
    return GS_OK;
}
