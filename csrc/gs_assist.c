/* Assistance of one joint (see gs_assist.h). */
#include "gs_assist.h"

#include <math.h>
#include <string.h>

#define TWO_PI 6.28318530717958647692

static double clamp(double x, double lo, double hi) { return x < lo ? lo : (x > hi ? hi : x); }
/* 0 at 0, 1 at 1, zero slope at both (x in [0, 1]) */
static double smoothstep(double x) { return x * x * (3.0 - 2.0 * x); }

static int finite_table(const double *t, int32_t n)
{
    for (int32_t i = 0; i < n; i++)
        if (!isfinite(t[i]))
            return 0;
    return 1;
}

int gs_assist_check(const gs_assist_params_t *p)
{
    if (!p)
        return GS_E_PARAM;
    if (p->mode < GS_ASSIST_TRANSPARENT || p->mode > GS_ASSIST_PREDICTIVE)
        return GS_E_PARAM;
    if (p->mode == GS_ASSIST_PHASE_PROFILE || p->mode == GS_ASSIST_OSC_IMPEDANCE) {
        if (p->table_n < 2 || p->table_n > GS_MAX_PROFILE)
            return GS_E_RANGE;
        if (!finite_table(p->profile_nm, p->table_n) || !finite_table(p->k_nm_rad, p->table_n) ||
            !finite_table(p->b_nm_s_rad, p->table_n) ||
            !finite_table(p->shift_table_rad, p->table_n))
            return GS_E_PARAM;
    }
    if (!isfinite(p->shift_rad) || !isfinite(p->k_pred_nm_rad) || !(p->predict_s >= 0.0) ||
        !(p->predict_s <= 10.0) || !(p->walk_amp_zero_rad >= 0.0) ||
        !(p->walk_amp_full_rad > p->walk_amp_zero_rad) || !isfinite(p->walk_amp_full_rad) ||
        !(p->stand_fade_s > 0.0) || !isfinite(p->stand_fade_s))
        return GS_E_PARAM;
    if ((p->pull_sign != 1.0 && p->pull_sign != -1.0) || !(p->tau_max_nm >= 0) ||
        !(p->tau_slew_nm_s > 0) || !(p->lever_m > 0) || !(p->pretension_n >= 0) ||
        !(p->force_max_n > p->pretension_n) || !(p->kp_mv_n >= 0) || !(p->ki_mv_n_s >= 0) ||
        !(p->mv_min <= p->mv_closed) || !(p->mv_closed <= p->mv_max) || !(p->mv_slew_per_s > 0) ||
        !(p->weight_kg >= 0) || !isfinite(p->kc_stance + p->kp_stance + p->ka_stance +
                                          p->kc_swing + p->kp_swing + p->ka_swing +
                                          p->swing_start_rad + p->swing_end_rad))
        return GS_E_PARAM;
    return GS_OK;
}

int gs_assist_init(gs_assist_t *a, const gs_assist_params_t *p)
{
    if (!a)
        return GS_E_PARAM;
    int rc = gs_assist_check(p);
    if (rc != GS_OK)
        return rc;
    memset(a, 0, sizeof(*a));
    a->p = *p;
    a->walking = 1.0;          /* the amplitude gate decides until the estimator says still */
    gs_assist_reset(a);
    return GS_OK;
}

void gs_assist_reset(gs_assist_t *a)
{
    a->tau_cmd_nm = 0.0;
    a->integ_n_s = 0.0;
    a->valve_mv = a->p.mv_closed;
    a->hist_at = 0;
    a->hist_n = 0;             /* the history restarts (not cleared: a vent resets every tick) */
    a->holding = 0;
    a->hold_nm = 0.0;
}

int32_t gs_assist_hold_ticks(double omega_rad_s, double dt_s)
{
    if (!(isfinite(omega_rad_s) && omega_rad_s > 0.0 && dt_s > 0.0))
        return GS_ASSIST_HOLD_TICKS;
    double ticks = ceil(GS_ASSIST_HOLD_STRIDES * TWO_PI / omega_rad_s / dt_s);
    return ticks >= GS_ASSIST_HOLD_TICKS ? GS_ASSIST_HOLD_TICKS
         : ticks < 1.0 ? 1 : (int32_t)ticks;
}

/* The largest |commanded torque| over the hold's stride before this tick (header: the
 * fade's hold), of what the history has since its last reset. */
static double stride_peak(const gs_assist_t *a, double omega, double dt)
{
    int32_t n = gs_assist_hold_ticks(omega, dt);
    if (n > a->hist_n)
        n = a->hist_n;
    double peak = 0.0;
    for (int32_t k = 1; k <= n; k++) {
        double v = a->hist_nm[(a->hist_at - k + GS_ASSIST_HOLD_TICKS) % GS_ASSIST_HOLD_TICKS];
        if (v > peak)
            peak = v;
    }
    return peak;
}

double gs_assist_table(const double *table, int32_t n, double phase_rad)
{
    double x = fmod(phase_rad, TWO_PI);
    if (x < 0)
        x += TWO_PI;
    double pos = x / TWO_PI * n;
    int32_t i = (int32_t)pos;
    if (i >= n)
        i = n - 1;
    double f = pos - i;
    return table[i] * (1.0 - f) + table[(i + 1) % n] * f;
}

static int in_window(double phase, double start, double end)
{
    double x = fmod(phase, TWO_PI), s = fmod(start, TWO_PI), e = fmod(end, TWO_PI);
    if (x < 0) x += TWO_PI;
    if (s < 0) s += TWO_PI;
    if (e < 0) e += TWO_PI;
    return s <= e ? (x >= s && x < e) : (x >= s || x < e);
}

/* The estimate's waveform dphi ahead (gs_gait_predict), or theta_hat without an estimator. */
static void predict(const gs_assist_input_t *in, double dphi, double *q, double *dq)
{
    if (in->gait) {
        gs_gait_predict(in->gait, dphi, q, dq);
    } else {
        *q = in->theta_hat_rad;
        *dq = in->dtheta_hat_rad_s;
    }
}

double gs_assist_mode_torque_ref(const gs_assist_params_t *p, const gs_assist_input_t *in,
                                 double *q_ref, double *dq_ref)
{
    double qr = in->theta_hat_rad, dqr = in->dtheta_hat_rad_s, tau = 0.0;
    const double q = isnan(in->angle_rad) ? in->theta_hat_rad : in->angle_rad;
    switch (p->mode) {
    case GS_ASSIST_PHASE_PROFILE:
        tau = gs_assist_table(p->profile_nm, p->table_n, in->phase_rad);
        break;
    case GS_ASSIST_IMPEDANCE: {   /* Ronsse 2013 eq 14 with kf = 1 */
        int swing = in->contact >= 0 ? in->contact == 0
                                     : in_window(in->phase_rad, p->swing_start_rad, p->swing_end_rad);
        double kc = swing ? p->kc_swing : p->kc_stance;
        double kp = swing ? p->kp_swing : p->kp_stance;
        double ka = swing ? p->ka_swing : p->ka_stance;
        tau = p->weight_kg * (kc + kp * in->theta_hat_rad + ka * in->ddtheta_hat_rad_s2);
        break;
    }
    case GS_ASSIST_OSC_IMPEDANCE: {   /* Lintzen eq 1 with kappa = 1 */
        const double dphi = p->shift_rad                                      /* eq 12 */
                            + gs_assist_table(p->shift_table_rad, p->table_n, in->phase_rad);
        predict(in, dphi, &qr, &dqr);                                         /* eq 11 */
        double k = gs_assist_table(p->k_nm_rad, p->table_n, in->phase_rad);
        double b = gs_assist_table(p->b_nm_s_rad, p->table_n, in->phase_rad);
        tau = k * (qr - q) + b * (dqr - in->dtheta_hat_rad_s);
        break;
    }
    case GS_ASSIST_PREDICTIVE:        /* Ronsse et al. 2011, model-free: position predict_s ahead */
        predict(in, (isfinite(in->omega_rad_s) ? in->omega_rad_s : 0.0) * p->predict_s, &qr, &dqr);
        tau = p->k_pred_nm_rad * (qr - q);
        break;
    default:
        break;
    }
    if (q_ref) *q_ref = qr;
    if (dq_ref) *dq_ref = dqr;
    /* the gait's activity (header comment): smoothstep of the first-harmonic amplitude */
    double x = (fabs(in->amplitude_rad) - p->walk_amp_zero_rad)
               / (p->walk_amp_full_rad - p->walk_amp_zero_rad);
    x = isfinite(x) ? clamp(x, 0.0, 1.0) : 0.0;
    return tau * smoothstep(x);
}

double gs_assist_mode_torque(const gs_assist_params_t *p, const gs_assist_input_t *in)
{
    return gs_assist_mode_torque_ref(p, in, NULL, NULL);
}

static int step_core(gs_assist_t *a, const gs_assist_input_t *in, double raw,
                     gs_assist_output_t *out);

int gs_assist_step(gs_assist_t *a, const gs_assist_input_t *in, gs_assist_output_t *out)
{
    double raw = gs_assist_mode_torque_ref(&a->p, in, &out->q_ref_rad, &out->dq_ref_rad_s);
    return step_core(a, in, raw, out);
}

int gs_assist_step_raw(gs_assist_t *a, const gs_assist_input_t *in, double raw,
                       gs_assist_output_t *out)
{
    (void)gs_assist_mode_torque_ref(&a->p, in, &out->q_ref_rad, &out->dq_ref_rad_s);
    return step_core(a, in, raw, out);
}

/* The commanded torque, force set-point and valve command for the mode torque raw. */
static int step_core(gs_assist_t *a, const gs_assist_input_t *in, double raw,
                     gs_assist_output_t *out)
{
    const gs_assist_params_t *p = &a->p;
    double dt = in->dt_s > 0 ? in->dt_s : 1e-3;
    if (!isfinite(raw))
        raw = 0.0;
    out->tau_raw_nm = raw;
    if (in->vent) {
        gs_assist_reset(a);
        a->valve_mv = p->mv_min;
        out->tau_cmd_nm = 0.0;
        out->force_cmd_n = 0.0;
        out->valve_mv = p->mv_min;
        out->valve_mode = 0;
        return GS_OK;
    }
    double level = isfinite(in->level) ? clamp(in->level, 0.0, 10.0) : 0.0;
    double scale = isfinite(in->scale) ? clamp(in->scale, 0.0, 1.0) : 0.0;
    /* the stand gate (header): a linear ramp towards 0 or 1, applied as a smoothstep */
    double ramp = dt / p->stand_fade_s;
    a->walking += clamp((in->still ? 0.0 : 1.0) - a->walking, -ramp, ramp);
    /* One-sided: only the pull direction, clamped. */
    double pull = clamp(p->pull_sign * level * scale * smoothstep(a->walking) * raw, 0.0,
                        p->tau_max_nm);
    /* A fade holds the pull at the stride before it (header) */
    if (in->fading && !a->holding) {
        a->hold_nm = stride_peak(a, in->omega_rad_s, dt);
        a->holding = 1;
    } else if (!in->fading) {
        a->holding = 0;
    }
    if (a->holding && pull > a->hold_nm)
        pull = a->hold_nm;
    double target = p->pull_sign * pull;
    double step = p->tau_slew_nm_s * dt;
    a->tau_cmd_nm += clamp(target - a->tau_cmd_nm, -step, step);
    out->tau_cmd_nm = a->tau_cmd_nm;
    a->hist_nm[a->hist_at] = fabs(a->tau_cmd_nm);
    a->hist_at = (a->hist_at + 1) % GS_ASSIST_HOLD_TICKS;
    if (a->hist_n < GS_ASSIST_HOLD_TICKS)
        a->hist_n++;

    double force_cmd = clamp(p->pretension_n + fabs(a->tau_cmd_nm) / p->lever_m, 0.0, p->force_max_n);
    out->force_cmd_n = force_cmd;

    /* Force loop: PI around the closed command, anti-windup by conditional integration. */
    double u;
    if (isnan(in->force_n)) {
        u = p->mv_closed + p->ki_mv_n_s * a->integ_n_s;
    } else {
        double e = force_cmd - in->force_n;
        double u_try = p->mv_closed + p->kp_mv_n * e + p->ki_mv_n_s * (a->integ_n_s + e * dt);
        int saturated_up = u_try > p->mv_max && e > 0;
        int saturated_dn = u_try < p->mv_min && e < 0;
        if (!saturated_up && !saturated_dn)
            a->integ_n_s += e * dt;
        u = p->mv_closed + p->kp_mv_n * e + p->ki_mv_n_s * a->integ_n_s;
    }
    u = clamp(u, p->mv_min, p->mv_max);
    double mstep = p->mv_slew_per_s * dt;
    a->valve_mv += clamp(u - a->valve_mv, -mstep, mstep);
    out->valve_mv = a->valve_mv;
    out->valve_mode = 2;
    return GS_OK;
}
