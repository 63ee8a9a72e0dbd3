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
}

void gs_kalman_step(gs_kalman_t *s, double z, double dt, gs_kalman_out_t *out)
{
    const int valid = isfinite(z);
    if (valid && !s->initialised) {
        s->x[0] = z;
        s->initialised = 1;
    }
    if (dt > 0.0 && isfinite(dt)) {
        const double d2 = dt * dt / 2.0;
        double (*P)[3] = s->P;
        double *x = s->x;
        /* x = F x */
        x[0] += dt * x[1] + d2 * x[2];
        x[1] += dt * x[2];
        /* P = F P F^T + Q */
        double FP[3][3];
        for (int j = 0; j < 3; j++) {
            FP[0][j] = P[0][j] + dt * P[1][j] + d2 * P[2][j];
            FP[1][j] = P[1][j] + dt * P[2][j];
            FP[2][j] = P[2][j];
        }
        double N[3][3];
        for (int i = 0; i < 3; i++) {
            N[i][0] = FP[i][0] + dt * FP[i][1] + d2 * FP[i][2];
            N[i][1] = FP[i][1] + dt * FP[i][2];
            N[i][2] = FP[i][2];
        }
        const double q = s->p.q, t2 = dt * dt, t3 = t2 * dt, t4 = t3 * dt, t5 = t4 * dt;
        N[0][0] += q * t5 / 20.0; N[0][1] += q * t4 / 8.0; N[0][2] += q * t3 / 6.0;
        N[1][0] += q * t4 / 8.0;  N[1][1] += q * t3 / 3.0; N[1][2] += q * t2 / 2.0;
        N[2][0] += q * t3 / 6.0;  N[2][1] += q * t2 / 2.0; N[2][2] += q * dt;
        for (int i = 0; i < 3; i++)
            for (int j = 0; j < 3; j++) P[i][j] = 0.5 * (N[i][j] + N[j][i]);
        if (valid) {
            /* K = P H^T / (H P H^T + r), H = [1 0 0] */
            const double S = P[0][0] + s->p.r;
            const double K0 = P[0][0] / S, K1 = P[1][0] / S, K2 = P[2][0] / S;
            const double y = z - x[0];
            x[0] += K0 * y; x[1] += K1 * y; x[2] += K2 * y;
            const double r0[3] = {P[0][0], P[0][1], P[0][2]};
            for (int j = 0; j < 3; j++) {
                P[0][j] -= K0 * r0[j];
                P[1][j] -= K1 * r0[j];
                P[2][j] -= K2 * r0[j];
            }
        }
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
