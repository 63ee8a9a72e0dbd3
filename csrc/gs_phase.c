/* Gait phase: Yan 2017 eqs 6-11 (event detectors, gate, phase error learning). */
#include "gs_phase.h"

#include <math.h>

#include "gs_math.h"

/* A heel strike is placed at most this fraction of a period before its threshold crossing
 * (loading response: initial contact to the first vGRF peak is ~12 % of the stride). */
static const double hs_back_max_periods = 0.1;
/* Peak fit: bins per period (GS_PEAK_BINS of them hold half a period), fits per hump, and
 * the re-centring tolerance (fraction of W). */
static const double bins_per_period = 1024.0;
static const int fit_iter_max = 3;
static const double fit_recentre = 0.25;
/* the events' stride period is consistent when the intervals lie within this of it */
static const double stride_tol = 0.2;

void gs_phase_params_yan(gs_phase_params_t *p)
{
    p->event_mode = GS_EVENT_PEAK;
    p->rho = 0.7;
    p->beta = 0.5;
    p->peak_hyst = 0.003;
    p->peak_min_amp = 0.02;
    p->fit_periods = 0.0;
    p->window_hyst = 0.0;
    p->kp = 0.5;
    p->kp_first = 0.5;
    p->max_rate = 0.0;
    p->hs_on = 40.0;
    p->hs_off = 20.0;
    p->hs_relative = 0;
    p->hs_debounce = 1;
    p->hs_fit_samples = 1;
    p->hs_stance_s = 0.0;
    p->gate_events = 0;
    p->stride_min_s = 0.4;
    p->miss_periods = 2.0;
    p->lock_tol_rad = 0.2;
}

void gs_phase_params_default(gs_phase_params_t *p)
{
    gs_phase_params_yan(p);
    p->fit_periods = 0.15;
    p->window_hyst = 0.25;
    p->kp_first = 1.0;
    p->max_rate = 1.0;
    p->hs_relative = 1;
    p->hs_debounce = 2;
    p->hs_fit_samples = 3;
    p->gate_events = 1;
    /* walking has double support: a stance lasts more than half its stride, and no stride
     * is shorter than stride_min_s (header) */
    p->hs_stance_s = 0.5 * p->stride_min_s;
}

int gs_phase_init(gs_phase_t *s, const gs_phase_params_t *p)
{
    if (p->event_mode < GS_EVENT_NONE || p->event_mode > GS_EVENT_HEEL_STRIKE) return GS_E_PARAM;
    if (!(p->rho > 0.0 && p->rho <= 1.0) || !(p->beta >= 0.0 && p->beta <= 1.0)
        || !(p->peak_hyst >= 0.0 && isfinite(p->peak_hyst))
        || !(p->peak_min_amp >= 0.0 && isfinite(p->peak_min_amp)) || !(p->kp > 0.0 && p->kp <= 2.0)
        || !(p->kp_first > 0.0 && p->kp_first <= 2.0)
        || !(p->max_rate >= 0.0 && isfinite(p->max_rate))
        || !(p->fit_periods >= 0.0 && p->fit_periods <= 0.25)
        || !(p->window_hyst >= 0.0 && p->window_hyst <= 1.0)
        || !isfinite(p->hs_on) || !isfinite(p->hs_off) || p->hs_off > p->hs_on
        || (p->hs_relative != 0 && p->hs_relative != 1)
        || p->hs_debounce < 1 || p->hs_debounce > 8
        || p->hs_fit_samples < 1 || p->hs_fit_samples > GS_HS_FLANK - 1
        || !(p->hs_stance_s >= 0.0 && p->hs_stance_s <= 10.0)
        || (p->gate_events != 0 && p->gate_events != 1)
        || !(p->stride_min_s >= 0.0 && p->stride_min_s <= 10.0)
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
    s->phi_e_eq10 = 0.0;
    s->eps = 0.0;
    s->decay = 0.0;
    s->residual = GS_PI;
    s->prev_residual = GS_PI;
    s->first_pending = 1;
    s->phin_prev = NAN;
    s->phin_acc = 0.0;
    for (int i = 0; i < GS_PHASE_HIST; i++) {
        s->hist_t[i] = 0.0;
        s->hist_p[i] = 0.0;
        s->hist_e[i] = 0.0;
    }
    s->hist_head = 0;
    s->hist_count = 0;
    s->run_max = 0.0;
    s->run_max_t = 0.0;
    s->run_max_phin = 0.0;
    s->in_window = 0;
    s->pk_done = 0;
    s->pk_iter = 0;
    s->pk_center = -1.0;
    s->bin_w = 0.0;
    s->bin_t0 = -1.0;
    s->bin_head = 0;
    s->bin_count = 0;
    for (int i = 0; i < GS_PEAK_BINS; i++) {
        s->bin_st[i] = 0.0;
        s->bin_sx[i] = 0.0;
        s->bin_n[i] = 0;
    }
    s->contact = 0;
    s->have_contact = 0;
    s->above = 0;
    for (int i = 0; i < GS_HS_FLANK; i++) {
        s->fl_t[i] = 0.0;
        s->fl_x[i] = 0.0;
    }
    s->fl_n = 0;
    s->ev_last = NAN;
    s->ev_last_t = 0.0;
    s->ev_prev = NAN;
    s->ev_prev_t = 0.0;
    s->ev_base = NAN;
    s->base = NAN;
    s->sw_sum = 0.0;
    s->sw_n = 0;
    s->t_off = -1.0;
    s->hs_pending = 0;
    s->hs_te = 0.0;
    s->hs_t_cross = 0.0;
    s->t_det = -1.0;
    for (int i = 0; i < GS_PHASE_STRIDES; i++) s->det_iv[i] = 0.0;
    s->n_det_iv = 0;
    s->det_head = 0;
    s->acc_iv = 0.0;
    s->new_walk = 0;
    s->events = 0;
    s->rejected = 0;
    s->detections = 0;
    s->fit_rejects = 0;
}

void gs_phase_relearn(gs_phase_t *s)
{
    s->first_pending = 1;
}

void gs_phase_shift(gs_phase_t *s, double dphi)
{
    if (!isfinite(dphi)) return;
    for (int k = 0; k < s->hist_count; k++)
        s->hist_p[(s->hist_head - k + GS_PHASE_HIST) % GS_PHASE_HIST] += dphi;
    s->phin_acc += dphi;
    if (isfinite(s->phin_prev)) s->phin_prev = gs_wrap_2pi(s->phin_prev + dphi);
    s->pe_tilde -= dphi;               /* eq 9's memory: the error of the shifted phi_n */
    s->residual = gs_wrap_pi(s->residual + dphi);   /* the output phase at that event too */
    s->eps = 0.0;                      /* the pool took the correction */
    s->decay = 0.0;
}

void gs_phase_new_walk(gs_phase_t *s)
{
    s->new_walk = 1;
}

double gs_phase_longest_stride(const gs_phase_t *s)
{
    double m = s->acc_iv;
    for (int i = 0; i < s->n_det_iv; i++)
        if (s->det_iv[i] > m) m = s->det_iv[i];
    return m;
}

void gs_phase_set_phi_e(gs_phase_t *s, double phi_e)
{
    s->phi_e = phi_e;
    s->phi_e_eq10 = phi_e;
    s->eps = 0.0;
    s->decay = 0.0;
    s->pe_tilde = gs_wrap_pi(phi_e);
    s->residual = GS_PI;
    s->prev_residual = GS_PI;
    s->first_pending = 1;
}

static double median3(double a, double b, double c)
{
    if (a > b) { double x = a; a = b; b = x; }
    if (b > c) b = c;
    return a > b ? a : b;
}

/* The events' stride period (median of the detection intervals) and whether it is
 * consistent (every interval within stride_tol of it; two suffice before the third). */
static double event_stride(const gs_phase_t *s, int *ok)
{
    const int n = s->n_det_iv;
    double m = 0.0;
    *ok = 0;
    if (n == 0) return 0.0;
    if (n == 1) return s->det_iv[0];
    if (n == 2) m = 0.5 * (s->det_iv[0] + s->det_iv[1]);
    else m = median3(s->det_iv[0], s->det_iv[1], s->det_iv[2]);
    int good = m > 0.0;
    for (int i = 0; i < n && good; i++)
        good = fabs(s->det_iv[i] - m) <= stride_tol * m;
    *ok = good;
    return m;
}

/* The period of the eq 6 gate (header): 2 pi/omega, or with gate_events the shortest of it,
 * the events' median stride and the last accepted stride. */
static double gate_period(const gs_phase_t *s, double omega)
{
    double T = GS_TWO_PI / omega;
    if (s->p.gate_events) {
        if (s->n_det_iv >= GS_PHASE_STRIDES) {
            int ok;
            const double m = event_stride(s, &ok);
            if (m > 0.0 && m < T) T = m;
        }
        if (s->acc_iv > 0.0 && s->acc_iv < T) T = s->acc_iv;
    }
    return T > s->p.stride_min_s ? T : s->p.stride_min_s;
}

static double phie_at(const gs_phase_t *s, double te);

/* A detection at time te with phi_n = phin there; returns 1 if accepted (eqs 6, 8-10). */
static int candidate(gs_phase_t *s, double te, double phin, double omega)
{
    const double Tg = gate_period(s, omega);
    const double T = GS_TWO_PI / omega;
    s->detections++;
    if (s->t_det >= 0.0 && te - s->t_det < s->p.stride_min_s) {   /* not a stride */
        s->rejected++;
        return 0;
    }
    const int fresh = s->new_walk;
    if (fresh) {                                      /* the stand is in it: no stride */
        s->new_walk = 0;
        s->n_det_iv = 0;                              /* a new walk */
        s->det_head = 0;
        s->acc_iv = 0.0;
    } else if (s->t_det >= 0.0 && te > s->t_det) {
        const double iv = te - s->t_det;
        int ok;
        const double m = event_stride(s, &ok);
        /* a stop (header): the last accepted stride counts too, or a pool on a harmonic
         * (T = stride / n, n >= miss_periods) makes every stride a stop */
        double ref = m > T ? m : T;
        if (s->acc_iv > ref) ref = s->acc_iv;
        if (iv >= s->p.miss_periods * ref) {
            s->n_det_iv = 0;                          /* after a stop: a new walk */
            s->det_head = 0;
        } else {
            s->det_iv[s->det_head] = iv;
            s->det_head = (s->det_head + 1) % GS_PHASE_STRIDES;
            if (s->n_det_iv < GS_PHASE_STRIDES) s->n_det_iv++;
        }
    }
    s->t_det = te;
    if (s->t_k >= 0.0 && te - s->t_k < s->p.rho * Tg) {      /* eq 6 */
        s->rejected++;
        return 0;
    }
    const double pe = phin < GS_PI ? -phin : GS_TWO_PI - phin; /* eq 8 */
    double pt = pe;                                            /* eq 9 */
    if (s->events > 0) {
        if (pe > GS_PI / 2 && s->pe_tilde < -GS_PI / 2) pt = pe - GS_TWO_PI;
        else if (pe < -GS_PI / 2 && s->pe_tilde > GS_PI / 2) pt = pe + GS_TWO_PI;
    }
    const int lost = s->t_k < 0.0 || (s->t - s->t_k) >= s->p.miss_periods * T;
    const double kp = (s->first_pending || lost) ? s->p.kp_first : s->p.kp;
    s->first_pending = 0;
    s->pe_tilde = pt;
    s->prev_residual = s->residual;
    s->residual = gs_wrap_pi(phin + phie_at(s, te));  /* the output phase at te (header) */
    s->phi_e_eq10 = s->phi_e;              /* what is still to be applied is in the new eps */
    double d = pt - s->phi_e;
    if (d > GS_PI || d < -GS_PI) d = gs_wrap_pi(d);  /* recovery if the lock slipped a turn */
    s->eps = kp * d;                                 /* epsilon_phi(t_k), eq 10 */
    s->acc_iv = s->t_k >= 0.0 && te > s->t_k && !fresh ? te - s->t_k : 0.0;
    s->t_k = te;
    s->decay = 1.0;                                  /* eq 10 from the accepting tick */
    s->events++;
    return 1;
}

/* Initial contact of the heel strike whose flank samples are s->fl_* (the crossing is the
 * first at or above hs_on, at t_cross): the least-squares line through them, followed back
 * to the swing baseline `base` (header); bounded to [t_off, t_cross] and to
 * hs_back_max_periods * T before the crossing. */
static double hs_onset_time(const gs_phase_t *s, double omega, double base, double t_cross)
{
    double te = t_cross;
    const int n = s->fl_n;
    if (n >= 2 && isfinite(base)) {
        double mt = 0.0, mx = 0.0;
        for (int i = 0; i < n; i++) { mt += s->fl_t[i]; mx += s->fl_x[i]; }
        mt /= n;
        mx /= n;
        double stt = 0.0, stx = 0.0;
        for (int i = 0; i < n; i++) {
            stt += (s->fl_t[i] - mt) * (s->fl_t[i] - mt);
            stx += (s->fl_t[i] - mt) * (s->fl_x[i] - mx);
        }
        const double slope = stt > 0.0 ? stx / stt : 0.0;
        if (slope > 0.0 && s->fl_x[0] > base) te = mt - (mx - base) / slope;
    }
    double lo = t_cross - hs_back_max_periods * GS_TWO_PI / omega;
    if (s->t_off > lo) lo = s->t_off;
    if (te > t_cross) te = t_cross;
    return te < lo ? (lo < t_cross ? lo : t_cross) : te;
}

/* -- peak fit ------------------------------------------------------------------------------ */
static void bin_add(gs_phase_t *s, double theta, double Tref)
{
    if (s->bin_t0 < 0.0 || s->t - s->bin_t0 >= s->bin_w) {
        if (s->bin_t0 >= 0.0) s->bin_head = (s->bin_head + 1) % GS_PEAK_BINS;
        s->bin_t0 = s->t;
        s->bin_w = Tref / bins_per_period;
        s->bin_st[s->bin_head] = 0.0;
        s->bin_sx[s->bin_head] = 0.0;
        s->bin_n[s->bin_head] = 0;
        if (s->bin_count < GS_PEAK_BINS) s->bin_count++;
    }
    s->bin_st[s->bin_head] += s->t;
    s->bin_sx[s->bin_head] += theta;
    s->bin_n[s->bin_head]++;
}

/* Solve the 4x4 system a x = b in place (partial pivoting); 0 if singular. */
static int solve4(double a[4][4], double b[4])
{
    for (int c = 0; c < 4; c++) {
        int piv = c;
        for (int r = c + 1; r < 4; r++)
            if (fabs(a[r][c]) > fabs(a[piv][c])) piv = r;
        if (!(fabs(a[piv][c]) > 1e-300)) return 0;
        if (piv != c) {
            for (int k = 0; k < 4; k++) { double x = a[c][k]; a[c][k] = a[piv][k]; a[piv][k] = x; }
            double x = b[c]; b[c] = b[piv]; b[piv] = x;
        }
        for (int r = c + 1; r < 4; r++) {
            const double f = a[r][c] / a[c][c];
            for (int k = c; k < 4; k++) a[r][k] -= f * a[c][k];
            b[r] -= f * b[c];
        }
    }
    for (int c = 3; c >= 0; c--) {
        double x = b[c];
        for (int k = c + 1; k < 4; k++) x -= a[c][k] * b[k];
        b[c] = x / a[c][c];
    }
    return 1;
}

/* Least-squares cubic through the bins within [c - W, c + W] (bin means weighted by their
 * sample counts, time scaled to [-1, 1]); its maximum inside the span -> *vertex (s).
 * Returns 0 when there are fewer than 8 bins, no maximum inside the span, or fewer than 3
 * bins on either side of it (a vertex the data does not surround). */
static int fit_peak(const gs_phase_t *s, double c, double W, double *vertex)
{
    double m[4][4] = {{0}}, v[4] = {0};
    double xs[GS_PEAK_BINS];
    int used = 0;
    for (int k = 0; k < s->bin_count; k++) {
        const int i = (s->bin_head - k + GS_PEAK_BINS) % GS_PEAK_BINS;
        const int n = s->bin_n[i];
        if (n == 0) continue;
        const double x = (s->bin_st[i] / n - c) / W;
        if (x < -1.0) break;                         /* bins are in time order */
        if (x > 1.0) continue;
        const double y = s->bin_sx[i] / n;
        double p[7];
        p[0] = 1.0;
        for (int e = 1; e < 7; e++) p[e] = p[e - 1] * x;
        for (int r = 0; r < 4; r++) {
            for (int q = 0; q < 4; q++) m[r][q] += n * p[r + q];
            v[r] += n * p[r] * y;
        }
        xs[used++] = x;
    }
    if (used < 8 || !solve4(m, v)) return 0;
    const double a1 = v[1], a2 = v[2], a3 = v[3];
    /* p'(x) = a1 + 2 a2 x + 3 a3 x^2 = 0 with p''(x) = 2 a2 + 6 a3 x < 0, nearest 0 */
    double best = NAN;
    if (fabs(a3) < 1e-12 * (fabs(a1) + fabs(a2) + 1e-300)) {
        if (a2 < 0.0) best = -a1 / (2.0 * a2);
    } else {
        const double disc = 4.0 * a2 * a2 - 12.0 * a3 * a1;
        if (disc >= 0.0) {
            const double sq = sqrt(disc);
            const double r1 = (-2.0 * a2 + sq) / (6.0 * a3), r2 = (-2.0 * a2 - sq) / (6.0 * a3);
            const double rs[2] = {r1, r2};
            for (int i = 0; i < 2; i++)
                if (2.0 * a2 + 6.0 * a3 * rs[i] < 0.0 && (isnan(best) || fabs(rs[i]) < fabs(best)))
                    best = rs[i];
        }
    }
    if (!(fabs(best) <= 1.0)) return 0;
    int left = 0, right = 0;                         /* samples on both sides of the vertex */
    for (int i = 0; i < used; i++) {
        if (xs[i] < best) left++;
        else right++;
    }
    if (left < 3 || right < 3) return 0;
    *vertex = c + best * W;
    return 1;
}

/* phi_n history (header): one point per T/256, the newest always the current tick. */
static void hist_add(gs_phase_t *s, double phin, double omega)
{
    if (isfinite(s->phin_prev)) s->phin_acc += gs_wrap_pi(phin - s->phin_prev);
    else s->phin_acc = phin;
    s->phin_prev = phin;
    const double spacing = GS_TWO_PI / omega / GS_PHASE_HIST;
    if (s->hist_count == 0 || s->t - s->hist_t[(s->hist_head - 1 + GS_PHASE_HIST)
                                                  % GS_PHASE_HIST] >= spacing
        || s->hist_count == 1) {
        if (s->hist_count > 0) s->hist_head = (s->hist_head + 1) % GS_PHASE_HIST;
        if (s->hist_count < GS_PHASE_HIST) s->hist_count++;
    }
    s->hist_t[s->hist_head] = s->t;                   /* the newest point follows the tick */
    s->hist_p[s->hist_head] = s->phin_acc;
    s->hist_e[s->hist_head] = s->phi_e;
}

/* phi_e at time te <= t from the history (linear between its points; before its oldest
 * point: the oldest). */
static double phie_at(const gs_phase_t *s, double te)
{
    int i = s->hist_head;
    double t1 = s->hist_t[i], e1 = s->hist_e[i];
    if (s->hist_count == 0) return s->phi_e;
    for (int k = 1; k < s->hist_count; k++) {
        const int j = (s->hist_head - k + GS_PHASE_HIST) % GS_PHASE_HIST;
        const double t0 = s->hist_t[j], e0 = s->hist_e[j];
        if (t0 <= te) {
            const double f = t1 > t0 ? (te - t0) / (t1 - t0) : 1.0;
            return e0 + f * gs_wrap_pi(e1 - e0);
        }
        t1 = t0;
        e1 = e0;
    }
    return e1;
}

/* phi_n at time te <= t from the history (linear between its points; before its oldest
 * point: extrapolated at omega). */
static double phin_at(const gs_phase_t *s, double te, double omega)
{
    int i = s->hist_head;
    double t1 = s->hist_t[i], p1 = s->hist_p[i];
    if (s->hist_count == 0) return 0.0;
    for (int k = 1; k < s->hist_count; k++) {
        const int j = (s->hist_head - k + GS_PHASE_HIST) % GS_PHASE_HIST;
        const double t0 = s->hist_t[j], p0 = s->hist_p[j];
        if (t0 <= te) {
            const double f = t1 > t0 ? (te - t0) / (t1 - t0) : 1.0;
            return gs_wrap_2pi(p0 + f * (p1 - p0));
        }
        t1 = t0;
        p1 = p0;
    }
    return gs_wrap_2pi(p1 - omega * (t1 - te));
}

/* The peak detector (header); returns 1 and *te when this tick gives a detection. */
static int peak_step(gs_phase_t *s, double theta, double alpha0, double alpha1, double phin,
                     double omega, double *te, double *te_phin)
{
    const double A = fabs(alpha1);
    if (s->p.fit_periods > 0.0) bin_add(s, theta, gate_period(s, omega));
    if (A < s->p.peak_min_amp) {
        s->in_window = 0;
        return 0;
    }
    const double thr = alpha0 + s->p.beta * A;
    if (s->p.fit_periods <= 0.0) {                     /* the paper's running maximum */
        int fire = 0;
        if (theta >= thr) {
            if (!s->in_window || theta > s->run_max) {
                s->run_max = theta; s->run_max_t = s->t; s->run_max_phin = phin;
                s->in_window = 1;
            } else if (theta < s->run_max - s->p.peak_hyst) {
                fire = 1;
            }
        } else if (s->in_window) {
            fire = 1;
        }
        if (!fire) return 0;
        s->in_window = 0;
        *te = s->run_max_t;
        *te_phin = s->run_max_phin;
        return 1;
    }
    const double W = s->p.fit_periods * gate_period(s, omega);
    if (!s->in_window) {
        if (theta < thr) return 0;
        s->in_window = 1;
        s->pk_done = 0;
        s->pk_iter = 0;
        s->pk_center = -1.0;
        s->run_max = theta;
        s->run_max_t = s->t;
        return 0;
    }
    const int closing = theta < alpha0 + (s->p.beta - s->p.window_hyst) * A;
    if (closing) s->in_window = 0;
    if (s->pk_done) return 0;
    if (s->pk_center < 0.0 && theta > s->run_max) {
        s->run_max = theta;
        s->run_max_t = s->t;
    }
    double c = s->pk_center < 0.0 ? s->run_max_t : s->pk_center;
    while (closing || s->t >= c + W) {
        double v;
        /* a span with no maximum inside (W from a period the oscillators got wrong, e.g.
         * at a clamp while they start): narrow it, down to a quarter */
        if (!fit_peak(s, c, W, &v) && !fit_peak(s, c, 0.5 * W, &v)
            && !fit_peak(s, c, 0.25 * W, &v)) {
            s->pk_done = 1;
            s->fit_rejects++;
            return 0;
        }
        s->pk_iter++;
        if (fabs(v - c) <= fit_recentre * W || s->pk_iter >= fit_iter_max || closing) {
            s->pk_done = 1;
            *te = v;
            *te_phin = phin_at(s, v, omega);
            return 1;
        }
        s->pk_center = c = v;                           /* re-centre, when the data is there */
    }
    return 0;
}

/* The heel-strike detector (header); returns 1 and *te when this tick gives a detection. */
static int heel_step(gs_phase_t *s, double ev, double omega, double *te)
{
    const int fresh = !(ev == s->ev_last);              /* a new sample arrived this tick */
    if (fresh) {
        s->ev_prev = s->ev_last;
        s->ev_prev_t = s->ev_last_t;
        s->ev_last = ev;
        s->ev_last_t = s->t;
    }
    const double b0 = s->p.hs_relative ? (isfinite(s->base) ? s->base : 0.0) : 0.0;
    const double on = b0 + s->p.hs_on, off = b0 + s->p.hs_off;
    int fire = 0;
    if (!s->have_contact) {
        s->contact = ev >= on;
        s->have_contact = 1;
        if (!s->contact) s->ev_base = ev;
    } else if (!s->contact && ev >= on) {
        if (fresh) {
            if (s->above == 0) {                         /* the crossing */
                const double base = s->p.hs_relative && isfinite(s->base) ? s->base : s->ev_base;
                s->fl_n = 0;
                if (isfinite(s->ev_prev) && s->ev_prev > base && s->ev_prev < ev
                    && s->ev_prev_t >= s->t_off) {
                    s->fl_t[0] = s->ev_prev_t;           /* already on the flank */
                    s->fl_x[0] = s->ev_prev;
                    s->fl_n = 1;
                }
            }
            if (s->above < s->p.hs_fit_samples && s->fl_n < GS_HS_FLANK) {
                s->fl_t[s->fl_n] = s->t;
                s->fl_x[s->fl_n] = ev;
                s->fl_n++;
            }
            s->above++;
        }
        const int need = s->p.hs_debounce > s->p.hs_fit_samples ? s->p.hs_debounce
                                                                 : s->p.hs_fit_samples;
        if (s->above >= need) {
            const double base = s->p.hs_relative && isfinite(s->base) ? s->base : s->ev_base;
            const int first = s->fl_n > s->p.hs_fit_samples ? 1 : 0;  /* the crossing sample */
            s->hs_te = hs_onset_time(s, omega, base, s->fl_t[first]);
            s->hs_t_cross = s->fl_t[first];
            s->hs_pending = 1;               /* a heel strike once it is a stance (header) */
            s->contact = 1;
            s->above = 0;
            if (s->p.hs_relative && s->sw_n >= 2) s->base = s->sw_sum / s->sw_n;
        }
    } else if (s->contact && ev < off) {
        s->hs_pending = 0;                   /* unloaded before hs_stance_s: no stance */
        s->contact = 0;
        s->t_off = s->t;
        s->ev_base = ev;
        s->sw_sum = 0.0;
        s->sw_n = 0;
    }
    if (s->contact && s->hs_pending && s->t - s->hs_t_cross >= s->p.hs_stance_s) {
        *te = s->hs_te;
        s->hs_pending = 0;
        fire = 1;
    }
    if (!s->contact) {
        if (ev < on && fresh) s->above = 0;              /* a spike: no contact */
        if (!(ev >= s->ev_base)) s->ev_base = ev;        /* lowest sample of the swing */
        /* swing baseline: the samples within half of hs_off of the swing's lowest one */
        if (fresh && ev <= s->ev_base + 0.5 * (s->p.hs_off > 0.0 ? s->p.hs_off : 0.0)
            && s->t_off >= 0.0) {
            s->sw_sum += ev;
            s->sw_n++;
        }
    }
    return fire;
}

void gs_phase_step(gs_phase_t *s, double phi1, double omega, double alpha0, double alpha1,
                   double theta, double ev, double dt, gs_phase_out_t *out)
{
    int event = 0, detected = 0;
    if (!(omega > 0.0) || !isfinite(omega)) omega = GS_TWO_PI;
    const double phin = gs_wrap_2pi(isfinite(phi1) ? phi1 : 0.0);  /* eq 7 */
    if (dt > 0.0 && isfinite(dt)) {
        s->t += dt;
        if (s->events > 0) {                          /* eq 10, exact over the step */
            const double nd = s->decay * gs_expd_neg(-omega * dt);
            s->phi_e_eq10 += s->eps * (s->decay - nd);
            s->decay = nd;
            double d = s->phi_e_eq10 - s->phi_e;
            const double lim = s->p.max_rate * dt;
            if (s->p.max_rate > 0.0 && fabs(d) > lim) d = d > 0.0 ? lim : -lim;
            s->phi_e += d;
        }
        hist_add(s, phin, omega);
        double te = 0.0, te_phin = 0.0;
        if (s->p.event_mode == GS_EVENT_PEAK && isfinite(theta)) {
            detected = peak_step(s, theta, alpha0, alpha1, phin, omega, &te, &te_phin);
        } else if (s->p.event_mode == GS_EVENT_HEEL_STRIKE && isfinite(ev)) {
            detected = heel_step(s, ev, omega, &te);
            te_phin = phin_at(s, te, omega);
        }
        if (detected) event = candidate(s, te, te_phin, omega);
    }
    if (!out) return;
    out->phase = gs_wrap_2pi(phin + s->phi_e);                     /* eq 11, sign see header */
    out->phi_n = phin;
    out->phi_e = s->phi_e;
    out->pe_tilde = s->pe_tilde;
    out->t_k = s->t_k;
    out->t = s->t;
    out->residual = s->residual;
    out->stride_s = event_stride(s, &out->stride_ok);
    out->t_det = s->t_det;
    out->event = event;
    out->detected = detected;
    out->events = s->events;
    const double T = GS_TWO_PI / omega;
    out->locked = s->events >= 2 && fabs(s->residual) < s->p.lock_tol_rad
                  && fabs(s->prev_residual) < s->p.lock_tol_rad
                  && (s->t - s->t_k) < s->p.miss_periods * T;
}
