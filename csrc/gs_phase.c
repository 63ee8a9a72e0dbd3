/* Gait phase: Yan 2017 eqs 6-11 (event detector, phase error learning). */
#include "gs_phase.h"

#include <math.h>

#include "gs_math.h"

/* A heel strike is placed at most this fraction of a period before its threshold crossing
 * (loading response: initial contact to the first vGRF peak is ~12 % of the stride). */
static const double hs_back_max_periods = 0.1;

void gs_phase_params_yan(gs_phase_params_t *p)
{
    p->event_mode = GS_EVENT_PEAK;
    p->rho = 0.7;
    p->beta = 0.5;
    p->peak_hyst = 0.003;
    p->peak_min_amp = 0.02;
    p->kp = 0.5;
    p->hs_on = 40.0;
    p->hs_off = 20.0;
    p->miss_periods = 2.0;
    p->lock_tol_rad = 0.2;
}

int gs_phase_init(gs_phase_t *s, const gs_phase_params_t *p)
{
    if (p->event_mode < GS_EVENT_NONE || p->event_mode > GS_EVENT_HEEL_STRIKE) return GS_E_PARAM;
    if (!(p->rho > 0.0 && p->rho <= 1.0) || !(p->beta >= 0.0 && p->beta <= 1.0)
        || !(p->peak_hyst >= 0.0 && isfinite(p->peak_hyst))
        || !(p->peak_min_amp >= 0.0 && isfinite(p->peak_min_amp)) || !(p->kp > 0.0 && p->kp <= 2.0)
        || !isfinite(p->hs_on) || !isfinite(p->hs_off) || p->hs_off > p->hs_on
        || !(p->miss_periods >= 1.0 && isfinite(p->miss_periods))
        || !(p->lock_tol_rad > 0.0 && p->lock_tol_rad <= GS_PI))
        return GS_E_PARAM;
    s->p = *p;
    gs_phase_reset(s);
    return GS_OK;
}

void gs_phase_reset(gs_phase_t *s)
{
    s->t = 0.0;
    s->t_k = -1.0;
    s->pe_tilde = 0.0;
    s->phi_e = 0.0;
    s->eps = 0.0;
    s->decay = 0.0;
    s->residual = GS_PI;
    s->prev_residual = GS_PI;
    s->run_max = 0.0;
    s->run_max_t = 0.0;
    s->run_max_phin = 0.0;
    s->run_max_phie = 0.0;
    s->in_window = 0;
    s->contact = 0;
    s->have_contact = 0;
    s->ev_last = NAN;
    s->ev_last_t = 0.0;
    s->ev_prev = NAN;
    s->ev_prev_t = 0.0;
    s->ev_base = NAN;
    s->t_off = -1.0;
    s->events = 0;
    s->rejected = 0;
}

/* A detection at time te with phi_n = phin and phi_e = phie there; returns 1 if accepted. */
static int candidate(gs_phase_t *s, double te, double phin, double phie, double omega)
{
    const double T = GS_TWO_PI / omega;
    if (s->t_k >= 0.0 && te - s->t_k < s->p.rho * T) {      /* eq 6 */
        s->rejected++;
        return 0;
    }
    const double pe = phin < GS_PI ? -phin : GS_TWO_PI - phin; /* eq 8 */
    double pt = pe;                                            /* eq 9 */
    if (s->events > 0) {
        if (pe > GS_PI / 2 && s->pe_tilde < -GS_PI / 2) pt = pe - GS_TWO_PI;
        else if (pe < -GS_PI / 2 && s->pe_tilde > GS_PI / 2) pt = pe + GS_TWO_PI;
    }
    s->pe_tilde = pt;
    s->prev_residual = s->residual;
    s->residual = gs_wrap_pi(phin + phie);
    double d = pt - phie;
    if (d > GS_PI || d < -GS_PI) d = gs_wrap_pi(d);  /* recovery if the lock slipped a turn */
    s->eps = s->p.kp * d;                            /* epsilon_phi(t_k), eq 10 */
    s->t_k = te;
    s->decay = gs_expd(-omega * (s->t - te));
    s->events++;
    return 1;
}

/* Initial contact of the heel strike detected now (s->ev_last, arrived at s->t, crossed
 * hs_on): the line through the previous and this sample, followed back to the swing
 * baseline (header); bounded to [t_off, t] and to hs_back_max_periods * T. */
static double hs_onset_time(const gs_phase_t *s, double omega)
{
    const double t = s->t, f2 = s->ev_last, f1 = s->ev_prev, base = s->ev_base;
    double te = t;
    if (isfinite(f1) && isfinite(base) && f1 > base && f2 > f1 && t > s->ev_prev_t)
        te = t - (f2 - base) * (t - s->ev_prev_t) / (f2 - f1);
    double lo = t - hs_back_max_periods * GS_TWO_PI / omega;
    if (s->t_off > lo) lo = s->t_off;
    return te < lo ? (lo < t ? lo : t) : te;
}

void gs_phase_step(gs_phase_t *s, double phi1, double omega, double alpha0, double alpha1,
                   double theta, double ev, double dt, gs_phase_out_t *out)
{
    int event = 0;
    if (!(omega > 0.0) || !isfinite(omega)) omega = GS_TWO_PI;
    const double phin = gs_wrap_2pi(isfinite(phi1) ? phi1 : 0.0);  /* eq 7 */
    if (dt > 0.0 && isfinite(dt)) {
        s->t += dt;
        if (s->events > 0) {                          /* eq 10, exact over the step */
            const double nd = s->decay * gs_expd_neg(-omega * dt);
            s->phi_e += s->eps * (s->decay - nd);
            s->decay = nd;
        }
        if (s->p.event_mode == GS_EVENT_PEAK && isfinite(theta)
            && !(fabs(alpha1) < s->p.peak_min_amp)) {
            const double thr = alpha0 + s->p.beta * fabs(alpha1);
            int fire = 0;
            if (theta >= thr) {
                if (!s->in_window || theta > s->run_max) {
                    s->run_max = theta; s->run_max_t = s->t;
                    s->run_max_phin = phin; s->run_max_phie = s->phi_e;
                    s->in_window = 1;
                } else if (theta < s->run_max - s->p.peak_hyst) {
                    fire = 1;
                }
            } else if (s->in_window) {
                fire = 1;
            }
            if (fire) {
                s->in_window = 0;
                event = candidate(s, s->run_max_t, s->run_max_phin, s->run_max_phie, omega);
            }
        } else if (s->p.event_mode == GS_EVENT_HEEL_STRIKE && isfinite(ev)) {
            if (!(ev == s->ev_last)) {                /* a new sample arrived this tick */
                s->ev_prev = s->ev_last;
                s->ev_prev_t = s->ev_last_t;
                s->ev_last = ev;
                s->ev_last_t = s->t;
            }
            if (!s->have_contact) {
                s->contact = ev >= s->p.hs_on;
                s->have_contact = 1;
                if (!s->contact) s->ev_base = ev;
            } else if (!s->contact && ev >= s->p.hs_on) {
                s->contact = 1;
                const double te = hs_onset_time(s, omega);      /* initial contact */
                event = candidate(s, te, gs_wrap_2pi(phin - omega * (s->t - te)), s->phi_e,
                                  omega);
            } else if (s->contact && ev < s->p.hs_off) {
                s->contact = 0;
                s->t_off = s->t;
                s->ev_base = ev;
            }
            if (!s->contact && !(ev >= s->ev_base)) s->ev_base = ev;  /* swing baseline */
        }
    }
    if (!out) return;
    out->phase = gs_wrap_2pi(phin + s->phi_e);                     /* eq 11, sign see header */
    out->phi_n = phin;
    out->phi_e = s->phi_e;
    out->pe_tilde = s->pe_tilde;
    out->t_k = s->t_k;
    out->t = s->t;
    out->residual = s->residual;
    out->event = event;
    out->events = s->events;
    const double T = GS_TWO_PI / omega;
    out->locked = s->events >= 2 && fabs(s->residual) < s->p.lock_tol_rad
                  && fabs(s->prev_residual) < s->p.lock_tol_rad
                  && (s->t - s->t_k) < s->p.miss_periods * T;
}
