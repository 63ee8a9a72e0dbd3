/* The wearer model; see gs_emu_wearer.h and devices/wearer.py (its equations). */
#include "gs_emu_wearer.h"

#include <math.h>

#include "gs_math.h"
#include <string.h>

#include "gs_error.h"

#define TWO_PI (2.0 * 3.141592653589793)
#define PI 3.141592653589793
#define DEG (3.141592653589793 / 180.0)
#define V_GAIT_MIN 0.3
#define ACTIVATION_TIME_S 0.8
#define WINTER_TOE_OFF 0.60

/* Python's max(a, b) / min(a, b): the first unless the second is strictly beyond */

static double stride_frequency(double v)
{
    return 0.90 * pow(gs_pymax(v, V_GAIT_MIN) / 1.2, 0.45);
}

static double stance_fraction(double v) { return 0.655 - 0.045 * gs_pymax(v, V_GAIT_MIN); }

static double smoothstep(double x)
{
    if (x <= 0.0)
        return 0.0;
    if (x >= 1.0)
        return 1.0;
    return x * x * (3.0 - 2.0 * x);
}

static double profile_speed(gs_emu_wearer_t *w, double t)
{
    const double *T = w->profile_t, *V = w->profile_v;
    int n = w->n_profile;
    if (t <= T[0])
        return V[0];
    if (t >= T[n - 1])
        return V[n - 1];
    int i = w->profile_i;
    int i1 = i + 1 < n - 1 ? i + 1 : n - 1;
    if (!(T[i] <= t && t < T[i1])) {           /* bisect_right(T, t) - 1 */
        int lo = 0, hi = n;
        while (lo < hi) {
            int mid = (lo + hi) / 2;
            if (t < T[mid])
                hi = mid;
            else
                lo = mid + 1;
        }
        i = lo - 1 > 0 ? lo - 1 : 0;
        w->profile_i = i;
    }
    double t0 = T[i], t1 = T[i + 1];
    if (t1 <= t0)
        return V[i + 1];
    return V[i] + (V[i + 1] - V[i]) * (t - t0) / (t1 - t0);
}

/* Wearer._factor: the factor of stride k, drawn on first use. */
static double factor(gs_emu_wearer_t *w, gs_emu_factors_t *tab, int64_t k, double cv)
{
    int slot = (int)(k & (GS_EMU_FACTOR_SLOTS - 1));
    if (tab->used[slot] && tab->key[slot] == k)
        return tab->value[slot];
    double f = cv > 0 ? 1.0 + cv * gs_emu_rng_gauss(&w->rng, 0.0, 1.0) : 1.0;
    f = gs_pymin(gs_pymax(f, 1.0 - 3 * cv), 1.0 + 3 * cv);
    tab->used[slot] = 1;
    tab->key[slot] = k;
    tab->value[slot] = f;
    return f;
}

static double blend(gs_emu_wearer_t *w, gs_emu_factors_t *tab, double p, double cv)
{
    double kf = floor(p);
    int64_t k = (int64_t)kf;
    double f0 = factor(w, tab, k, cv), f1 = factor(w, tab, k + 1, cv);
    double s = smoothstep(p - kf);
    return f0 + (f1 - f0) * s;
}

static void sample(gs_emu_wearer_t *w, double dt, double act)
{
    double vg = w->v_gait;
    double s = stance_fraction(vg);
    double c = (WINTER_TOE_OFF - s) * TWO_PI / sin(TWO_PI * s);
    double bump = gs_pymin(gs_pymax(0.21 + 0.49 * (vg - 0.67), 0.1), 0.45);
    double pd = w->pd, pdd = w->pdd;
    int have_prev = w->has_m_prev;
    for (int leg = 0; leg < GS_EMU_LEGS; leg++) {
        double pl = w->p + 0.5 * leg;
        double u = pl - floor(pl);
        double amp = blend(w, &w->amp, pl, w->amp_cv);
        double su = sin(TWO_PI * u), cu = cos(TWO_PI * u);
        double ww = u + c * su / TWO_PI;
        double wu = 1.0 + c * cu;
        double wuu = -TWO_PI * c * su;
        double x = ww * GS_EMU_TABLE_N;
        int i = (int)x;
        if (i >= GS_EMU_TABLE_N)
            i = GS_EMU_TABLE_N - 1;
        double fr = x - i;
        double wd = wu * pd;
        double wdd = wuu * pd * pd + wu * pdd;
        for (int j = 0; j < GS_EMU_JOINTS; j++) {
            const double *t0 = w->table + (size_t)(3 * j + 0) * (GS_EMU_TABLE_N + 1);
            const double *t1 = w->table + (size_t)(3 * j + 1) * (GS_EMU_TABLE_N + 1);
            const double *t2 = w->table + (size_t)(3 * j + 2) * (GS_EMU_TABLE_N + 1);
            double D = t0[i] + (t0[i + 1] - t0[i]) * fr;
            double D1 = t1[i] + (t1[i + 1] - t1[i]) * fr;
            double D2 = t2[i] + (t2[i + 1] - t2[i]) * fr;
            double kv = 1.0 + w->rom_gain[j] * (vg - 1.2);
            double a0 = w->a0[j];
            double stand = w->stand_deg[j];
            double m = act * kv * amp;
            double md = 0.0, mdd = 0.0;
            if (dt > 0 && have_prev) {
                md = (m - w->m_prev[leg][j]) / dt;
                mdd = (md - w->md_prev[leg][j]) / dt;
            }
            w->m_prev[leg][j] = m;
            w->md_prev[leg][j] = md;
            double qdeg = stand + act * (a0 - stand) + m * D;
            double dD = D1 * wd;
            double ddD = D2 * wd * wd + D1 * wdd;
            double qd_deg = md * D + m * dD;
            double qdd_deg = mdd * D + 2.0 * md * dD + m * ddD;
            double q = qdeg * DEG, qd = qd_deg * DEG, qdd = qdd_deg * DEG;
            if (w->actuated[j]) {
                q += w->e[leg][j];
                qd += w->ed[leg][j];
                qdd += w->edd[leg][j];
            }
            w->q[leg][j] = q;
            w->qd[leg][j] = qd;
            w->qdd[leg][j] = qdd;
        }
        double fw, copw;
        if (u < s) {
            double xs = u / s;
            fw = w->bw_n * (1.1 * sin(PI * xs) + bump * sin(3 * PI * xs));
            copw = w->foot_mm * (0.05 + 0.80 * pow(xs, 0.7));
        } else {
            fw = 0.0;
            copw = NAN;
        }
        double half = 0.5 * w->bw_n;
        double f = act * fw + (1.0 - act) * half;
        double cop;
        if (fw > 0.0)
            cop = act * copw + (1.0 - act) * 0.45 * w->foot_mm;
        else if (act < 1.0)
            cop = 0.45 * w->foot_mm;
        else
            cop = NAN;
        w->grf[leg] = f;
        w->cop[leg] = cop;
        w->contact[leg] = f > 0.0;
        double ev = w->toe_off_event ? s : 0.0;
        double ph = u - ev;
        w->phase[leg] = TWO_PI * (ph - floor(ph));
    }
    w->has_m_prev = 1;
    w->stance = s;
}

void gs_emu_wearer_step(gs_emu_wearer_t *w, double dt, const double tau[GS_EMU_LEGS][GS_EMU_JOINTS])
{
    w->t += dt;
    double v = w->stopped ? 0.0 : profile_speed(w, w->t);
    w->speed = v;
    int walking = v > 0.0;
    if (walking)
        w->v_gait = gs_pymax(v, V_GAIT_MIN);
    if (dt > 0) {
        double rate = dt / ACTIVATION_TIME_S;
        w->act_lin = walking ? gs_pymin(1.0, w->act_lin + rate) : gs_pymax(0.0, w->act_lin - rate);
    }
    double act = smoothstep(w->act_lin);
    double per = blend(w, &w->period, w->p, w->stride_cv);
    double pd = w->act_lin > 0.0 ? stride_frequency(w->v_gait) / per : 0.0;
    w->p += pd * dt;
    if (dt > 0 && w->has_pd_prev)
        w->pdd = (pd - w->pd_prev) / dt;
    w->pd_prev = pd;
    w->has_pd_prev = 1;
    w->pd = pd;
    if (dt > 0) {
        for (int leg = 0; leg < GS_EMU_LEGS; leg++)
            for (int j = 0; j < GS_EMU_JOINTS; j++) {
                if (!w->actuated[j])
                    continue;
                double edd = (tau[leg][j] - w->K * w->e[leg][j] - w->B * w->ed[leg][j]) / w->J;
                w->ed[leg][j] += edd * dt;
                w->e[leg][j] += w->ed[leg][j] * dt;
                w->edd[leg][j] = edd;
            }
    }
    sample(w, dt, act);
}

int gs_emu_wearer_init(gs_emu_wearer_t *w)
{
    if (w->table == NULL || w->n_profile < 1 || w->profile_t == NULL || w->profile_v == NULL ||
        !(w->J > 0))
        return GS_E_PARAM;
    w->t = 0.0;
    w->p = w->pd = w->pdd = 0.0;
    w->profile_i = 0;
    w->speed = profile_speed(w, 0.0);
    w->v_gait = gs_pymax(w->speed, 1.0);
    w->act_lin = w->speed > 0 ? 1.0 : 0.0;
    w->stopped = 0;
    w->has_pd_prev = 0;
    w->has_m_prev = 0;
    memset(&w->period, 0, sizeof w->period);
    memset(&w->amp, 0, sizeof w->amp);
    memset(w->e, 0, sizeof w->e);
    memset(w->ed, 0, sizeof w->ed);
    memset(w->edd, 0, sizeof w->edd);
    static const double zero[GS_EMU_LEGS][GS_EMU_JOINTS];
    gs_emu_wearer_step(w, 0.0, zero);
    return GS_OK;
}
