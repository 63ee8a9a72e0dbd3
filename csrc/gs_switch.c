/* Bumpless parameter changes (see gs_switch.h). */
#include "gs_switch.h"

#include <math.h>

#define PI 3.14159265358979323846

int gs_switch_init(gs_switch_t *s, double fade_s)
{
    if (!s || !(fade_s > 0) || !isfinite(fade_s))
        return GS_E_PARAM;
    s->fade_s = fade_s;
    s->t_s = 0.0;
    s->active = 0;
    return GS_OK;
}

int gs_switch_start(gs_switch_t *s, gs_assist_t *a, const gs_assist_params_t *to)
{
    if (s->active)
        return GS_E_STATE;
    int rc = gs_assist_check(to);
    if (rc != GS_OK)
        return rc;
    s->from = a->p;
    a->p = *to;
    s->t_s = 0.0;
    s->active = 1;
    return GS_OK;
}

double gs_switch_weight(const gs_switch_t *s)
{
    if (!s->active)
        return 1.0;
    double x = s->t_s / s->fade_s;
    return x >= 1.0 ? 1.0 : 0.5 * (1.0 - cos(PI * x));
}

int gs_switch_step(gs_switch_t *s, gs_assist_t *a, const gs_assist_input_t *in,
                   gs_assist_output_t *out)
{
    if (!s->active)
        return gs_assist_step(a, in, out);
    s->t_s += in->dt_s > 0 ? in->dt_s : 0.0;
    double w = gs_switch_weight(s);
    double old_nm = gs_assist_mode_torque(&s->from, in);
    double new_nm = gs_assist_mode_torque(&a->p, in);
    if (!isfinite(old_nm))
        old_nm = 0.0;
    if (!isfinite(new_nm))
        new_nm = 0.0;
    if (s->t_s >= s->fade_s)
        s->active = 0;
    return gs_assist_step_raw(a, in, (1.0 - w) * old_nm + w * new_nm, out);
}

void gs_switch_merge_gains(gs_gait_params_t *dst, const gs_gait_params_t *src)
{
    dst->ao.nu_phi = src->ao.nu_phi;
    dst->ao.nu_omega = src->ao.nu_omega;
    dst->ao.eta = src->ao.eta;
    dst->phase.kp = src->phase.kp;
}

int gs_switch_check_gains(const gs_gait_params_t *base, const gs_gait_params_t *p)
{
    gs_gait_params_t merged = *base;
    gs_switch_merge_gains(&merged, p);
    gs_ao_t ao;
    gs_phase_t ph;
    return gs_ao_init(&ao, &merged.ao) == GS_OK && gs_phase_init(&ph, &merged.phase) == GS_OK
           ? GS_OK : GS_E_PARAM;
}

int gs_switch_gait_gains(gs_gait_t *g, const gs_gait_params_t *p)
{
    gs_gait_params_t merged = g->p;
    merged.ao = g->ao.p;
    merged.phase = g->phase.p;
    if (gs_switch_check_gains(&merged, p) != GS_OK)
        return GS_E_PARAM;
    gs_switch_merge_gains(&merged, p);
    g->ao.p = merged.ao;
    g->p.ao = merged.ao;
    g->phase.p = merged.phase;
    g->p.phase = merged.phase;
    return GS_OK;
}
