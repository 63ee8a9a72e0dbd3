/* Valve + muscle; see gs_emu_muscle.h and devices/pneumatics.py. */
#include "gs_emu_muscle.h"

#include <math.h>

#include "gs_math.h"

void gs_emu_muscle_reset(gs_emu_muscle_t *m)
{
    m->command_mv = GS_EMU_CLOSED_MV;
    m->y = 0.0;
    m->p_kpa = 0.0;
    m->force_n = 0.0;
    m->torque_nm = 0.0;
    m->eps = m->eps0;
    m->slow_factor = 1.0;
    m->leak_per_s = 0.0;
}

void gs_emu_muscle_command(gs_emu_muscle_t *m, int mode, double sp)
{
    if (mode == GS_EMU_MODE_VENT)
        m->command_mv = 0.0;
    else if (mode == GS_EMU_MODE_HOLD)
        m->command_mv = GS_EMU_CLOSED_MV;
    else
        m->command_mv = gs_pymin(gs_pymax(sp, 0.0), 10000.0);
}

static double opening_target(const gs_emu_muscle_t *m)
{
    double d = m->command_mv - GS_EMU_CLOSED_MV;
    if (fabs(d) <= m->deadband_mv)
        return 0.0;
    return gs_pymax(-1.0, gs_pymin(1.0, (d - copysign(m->deadband_mv, d)) /
                                        (GS_EMU_CLOSED_MV - m->deadband_mv)));
}

static double force_at(const gs_emu_muscle_t *m, double p_kpa, double eps)
{
    if (eps >= m->eps_max || p_kpa <= 0.0)
        return 0.0;
    double e = 1.0 - m->k * gs_pymax(eps, 0.0);
    return gs_pymax(0.0, m->area_m2 * p_kpa * 1e3 * (m->a * e * e - m->b));
}

double gs_emu_muscle_step(gs_emu_muscle_t *m, double dt, double q)
{
    double tv = m->tau_v_s * m->slow_factor;
    double target = opening_target(m);
    m->y += (target - m->y) * gs_pymin(1.0, dt / tv);
    double y = m->y;
    double p = m->p_kpa;
    double dp = -m->leak_per_s * p;
    if (y > 0.0)
        dp += y * (m->ps_kpa - p) / m->t_fill_s;
    else if (y < 0.0)
        dp += y * p / m->t_exh_s;
    p += dp * dt;
    m->p_kpa = gs_pymin(gs_pymax(p, 0.0), m->ps_kpa);
    m->eps = m->eps0 + m->sign * m->r_m * q / m->l0_m;
    m->force_n = force_at(m, m->p_kpa, m->eps);
    m->torque_nm = m->sign * m->r_m * m->force_n;
    return m->torque_nm;
}
