/* The per-joint gait estimator pipeline (AO + kernel + phase + baselines + Kalman). */
#include "gs_gait.h"

#include <math.h>
#include <string.h>

#include "gs_math.h"

/* After a re-seed the next one waits this many accepted events: a pool whose own signal
 * keeps pulling it away from the events' stride (an encoder that lost the gait while the
 * insole still steps) is then left to drift out of the band, where the supervisor sees it. */
#define RESEED_EVERY 5u
/* A re-seed is refused when the angle's NMD at the events' stride is above this (header):
 * autocorrelation 1/2, halfway between a lag where the signal repeats (0) and one where it
 * is uncorrelated (1). */
#define GS_GAIT_LAG_NMD_MAX 0.5
/* The walk's first stride seeds omega when 2 pi/omega differs from it by less than this
 * factor: the largest cadence change issue 10 names (a third within two strides, 1/(1-1/3)),
 * and below gs_ao_reseed's harmonic re-map (n >= 2 at |r/n - 1| < 0.15, i.e. r >= 1.7):
 * one interval re-seeds omega only, never the harmonics. */
#define SEED_FIRST_MAX 1.5
/* With heel strikes, a contact held since its heel strike for this many strides (the longest
 * of the events' recent ones) is a stand (header): no stance of walking lasts a stride. The
 * stance is 60-65 % of a stride at walking speeds (devices/wearer.py, 62.5 % slow), about
 * 70 % at the slowest, and a slow-down by a third within two strides makes a stride at most
 * 1.54 / 1.16 = 1.33x the longest before it (gs_gait.h, the stop rule): 0.7 x 1.33 = 0.93. */
#define HELD_STRIDES 1.0
/* lock_gait_phase (header): a stride is learnt when its interval is within this factor of the
 * events' stride period. A missed event doubles the interval (a spurious one halves it); a
 * cadence change by a third within two strides makes each stride at most 1.16-1.54x the
 * events' median (gs_gait.h, the stop rule), so the slowest of those is not learnt either. */
#define STRIDE_LEARN_RATIO 1.4
/* samples learnt per tick once a stride ended: more than the one that arrives, so the
 * learning catches up within a stride */
#define STRIDE_LEARN_PER_TICK 2
/* the phases' mean squared errors at the events are exponential over about four events:
 * weights that follow a cadence step within the five strides issue 10 gives the learning */
#define FUSE_EVENT_GAIN 0.25
/* psi's correction of the phase changes by at most this rate, rad/s, along gs_follow's
 * path. Matrix (1 seed, a plain rate limit): 1 rad/s let the ankle's median error in
 * transitions rise from 0.029 to 0.045 rad (psi's corrections lagged) */
#define FUSE_RATE 2.0
/* and its step by at most this a tick, rad: half of issue 10's 0.01 rad jump (the second
 * difference of the phase error), the other half left to the gait phase's own. A plain
 * rate limit switched from +2 to -2 rad/s between two ticks on psi's per-sample
 * corrections: kinks of 0.016 rad at 200 Hz, 0.025 at 100 Hz (matrix medians, ankle). A
 * bound on the acceleration instead (50 rad/s^2, the same 0.005 at 100 Hz) slowed psi's
 * corrections at 1 kHz: the ankle's error in Yan's ramps rose from 0.024 to 0.031 rad
 * (0.5 deg, seed 1) */
#define FUSE_KINK 0.005
/* the two phases disagreeing by more than this many standard deviations of their errors at
 * the events is no noise but a slip. Matrix: the normal distribution's usual 3 also dropped
 * psi after cadence steps, where it is the better one (ankle after a step 0.347 rad median
 * against 0.325 with 5) */
#define FUSE_GATE 5.0

static void common(gs_gait_params_t *p)
{
    gs_kernel_params_lintzen(&p->kernel);
    gs_phase_params_default(&p->phase);
    gs_kalman_params_default(&p->kalman);
    p->use_kernel = 1;
    p->deriv.source = GS_DERIV_KERNEL;
    p->deriv.handover_s = 2.0;      /* two strides: |dw/dt| <= 0.8 /s */
    p->deriv.learnt_strides = 3.0;  /* every kernel passed three times (RLS memory ~2.5 strides) */
    p->deriv.learnt_ratio = 1.5;    /* see gs_gait_params_default */
    p->deriv.lock_gait_phase = 0;   /* phi_1, as the papers (the project's default: 1, header) */
    p->input_max = 1e6;
    p->amp_min = 0.02;
    p->conv_err_ratio = 0.4;
    p->conv_tau_s = 1.0;
    p->invalid_max = 50;
    p->clamp_reset_s = 2.0;
    p->still_ratio = 0.15;
    p->reseed_ratio = 1.2;
    p->conv_freq_tol = 0.15;
}

void gs_gait_params_default(gs_gait_params_t *p)
{
    memset(p, 0, sizeof *p);
    gs_ao_params_yan_hip(&p->ao);
    common(p);
    /* the project's hip-peak default (preset gaitsync-hip): Yan's structure with the gains
     * chosen on generated walks (daemon/bench/matrix.py search_defaults, training seeds),
     * validated on the matrix's seeds and the recordings (README) */
    p->ao.harmonics = 5;
    p->ao.nu_phi = 10.8;
    p->ao.nu_omega = 3.0;
    p->ao.eta = 0.75;
    p->ao.amp_floor = 0.15;
    p->phase.kp = 0.83;
    p->phase.beta = 0.27;
    p->phase.lock_tol_rad = 0.3;
    p->conv_tau_s = 0.5;
    /* the kernel in the gait phase (header), its lock's reference as weak as one sample in
     * 11 of the papers' 0.09 rad^2: the events pin the waveform's phase. gaitsync bench
     * accuracy, noisy hip (0.1 / 0.5 deg at 1 kHz, 0.5 deg at 100 Hz), seeds 1-2: velocity
     * MAE 0.061-0.130 -> 0.022-0.079 rad/s, 0.48x / 0.36-0.37x / 0.41-0.44x the best Kalman
     * setting's (1.35-1.36x / 0.68-0.70x / 0.68-0.71x before), acceleration lag -8 / -4 / 0 ms
     * -> 1-2 / 1 / 0 ms; the demo's ankle (heel strikes) in the commit that made it */
    p->deriv.lock_gait_phase = 1;
    p->kernel.lock_phase_var = 1.0;
}

void gs_gait_params_full(gs_gait_params_t *p)
{
    memset(p, 0, sizeof *p);
    gs_ao_params_lintzen(&p->ao);
    common(p);
}

int gs_gait_init(gs_gait_t *s, const gs_gait_params_t *p)
{
    int rc;
    if (!(isfinite(p->input_max) && p->input_max > 0.0) || !(p->amp_min >= 0.0)
        || !isfinite(p->amp_min) || !(p->conv_err_ratio > 0.0) || !isfinite(p->conv_err_ratio)
        || !(p->conv_tau_s > 0.0) || !isfinite(p->conv_tau_s)
        || !(p->clamp_reset_s >= 0.0) || !isfinite(p->clamp_reset_s)
        || !(p->still_ratio >= 0.0 && p->still_ratio < 1.0)
        || !(p->reseed_ratio == 0.0 || (p->reseed_ratio > 1.0 && isfinite(p->reseed_ratio)))
        || !(p->conv_freq_tol > 0.0 && isfinite(p->conv_freq_tol))
        || (p->use_kernel != 0 && p->use_kernel != 1)
        || !(p->deriv.source >= GS_DERIV_AO && p->deriv.source <= GS_DERIV_KALMAN)
        || !(p->deriv.handover_s > 0.0) || !isfinite(p->deriv.handover_s)
        || !(p->deriv.learnt_strides >= 0.0) || !isfinite(p->deriv.learnt_strides)
        || !(p->deriv.learnt_ratio > 0.0) || !isfinite(p->deriv.learnt_ratio)
        || (p->deriv.lock_gait_phase != 0 && p->deriv.lock_gait_phase != 1))
        return GS_E_PARAM;
    if ((rc = gs_ao_init(&s->ao, &p->ao)) != GS_OK) return rc;
    if (p->use_kernel && (rc = gs_kernel_init(&s->kernel, &p->kernel)) != GS_OK) return rc;
    if ((rc = gs_phase_init(&s->phase, &p->phase)) != GS_OK) return rc;
    if ((rc = gs_kalman_init(&s->kalman, &p->kalman)) != GS_OK) return rc;
    gs_baseline_init(&s->base);
    s->p = *p;
    gs_gait_reset(s);
    return GS_OK;
}

void gs_gait_reset(gs_gait_t *s)
{
    gs_ao_reset(&s->ao);
    if (s->p.use_kernel) gs_kernel_reset(&s->kernel);
    gs_phase_reset(&s->phase);
    gs_kalman_reset(&s->kalman);
    gs_baseline_reset(&s->base);
    s->err2 = 0.0;
    s->invalid_run = 0;
    s->clamp_s = 0.0;
    s->ao_resets = 0;
    s->act_mean = 0.0;
    s->act_var = 0.0;
    s->act_init = 0;
    s->still = 0;
    s->held = 0;
    s->seed_pending = 1;
    s->reseed_next = 0;
    s->reseeds = 0;
    s->reseed_refused = 0;
    s->learnt = 0;
    s->resume_pending = 0;
    s->angle_still = 0;
    s->rested = 0;
    s->reanchors = 0;
    for (int i = 0; i < GS_MAX_HARMONICS; i++) s->walk_alpha[i] = 0.0;
    s->walk_omega = 0.0;
    s->walk_phi_e = 0.0;
    for (int i = 0; i < GS_GAIT_LAG_N; i++) s->lag_x[i] = NAN;
    s->lag_head = 0;
    s->lag_count = 0;
    s->lag_t = 0.0;
    s->kf_turns = 0.0;
    s->handover = 0.0;
    s->kf_relocks = 0;
    s->sb_n = s->sb_cur = s->sb_end = s->sb_ev_n = 0;
    s->sb_t0 = s->sb_t1 = 0.0;
    s->sb_ev_t = -1.0;
    s->sb_broken = 0;
    s->fuse_v_gait = s->fuse_v_psi = 0.0;
    s->fuse_k = 0.0;
    s->fuse_u = s->fuse_du = 0.0;
    memset(&s->last, 0, sizeof s->last);
    s->last.theta = NAN;
    s->last.ev = NAN;
    s->last.t_event = -1.0;
}

/* lock_gait_phase with events: the kernel learns strides (header); without events there are
 * none to learn, and it learns at its lock's phase as the papers' */
static int learns_strides(const gs_gait_t *s)
{
    return s->p.deriv.lock_gait_phase && s->p.phase.event_mode != GS_EVENT_NONE;
}

/* lock_gait_phase (header): keep this tick's sample (NaN: not to learn); at an event, the
 * stride it ends is learnt at the time-normalised phase between its two events when its
 * interval agrees with the events' stride and the wearer did not stand in it; learn up to
 * STRIDE_LEARN_PER_TICK samples of it. */
static void learn_strides(gs_gait_t *s, double x, const gs_phase_out_t *ph)
{
    const unsigned long long N = GS_GAIT_STRIDE_N;
    s->sb_x[s->sb_n % N] = x;
    s->sb_t[s->sb_n % N] = ph->t;
    s->sb_n++;
    const unsigned long long oldest = s->sb_n > N ? s->sb_n - N : 0;
    if (s->still) s->sb_broken = 1;
    if (ph->event) {
        unsigned long long i = s->sb_n;      /* the first sample at or after the event */
        while (i > oldest && s->sb_t[(i - 1) % N] >= ph->t_k) i--;
        const double T = ph->t_k - s->sb_ev_t;
        const double ref = ph->stride_s > 0.0 ? ph->stride_s : T;
        if (s->sb_ev_t >= 0.0 && !s->sb_broken && s->sb_ev_n >= oldest && T > 0.0
            && T <= ref * STRIDE_LEARN_RATIO && T * STRIDE_LEARN_RATIO >= ref) {
            s->sb_cur = s->sb_ev_n;
            s->sb_end = i;
            s->sb_t0 = s->sb_ev_t;
            s->sb_t1 = ph->t_k;
        }
        s->sb_ev_t = ph->t_k;
        s->sb_ev_n = i;
        s->sb_broken = s->still;
    }
    if (s->sb_cur < oldest) s->sb_cur = oldest;
    if (s->sb_cur >= s->sb_end) return;
    for (int k = 0; k < STRIDE_LEARN_PER_TICK && s->sb_cur < s->sb_end; k++, s->sb_cur++) {
        const unsigned long long j = s->sb_cur % N;
        gs_kernel_learn(&s->kernel, s->sb_x[j],
                        GS_TWO_PI * (s->sb_t[j] - s->sb_t0) / (s->sb_t1 - s->sb_t0));
    }
    if (s->sb_cur >= s->sb_end) s->kf_turns += 1.0;          /* one more stride learnt */
}

/* Standing detector (header): exponential mean and variance of the input over half a
 * period; standing below still_ratio * max(sum |alpha_i|, amp_min), walking above twice. */
static void update_still(gs_gait_t *s, double th, double dt)
{
    if (!s->act_init) {
        s->act_mean = th;
        s->act_var = 0.0;
        s->act_init = 1;
    }
    double k = dt / (0.25 * GS_TWO_PI / s->ao.omega);
    if (k > 1.0) k = 1.0;
    const double d = th - s->act_mean;
    s->act_mean += k * d;
    s->act_var += k * (d * d - s->act_var);
    if (!(s->p.still_ratio > 0.0)) {
        s->still = 0;
        return;
    }
    /* relative to what the pool learnt, at most 2 amp_min (a pool that learnt garbage, or a
     * huge stride, must not call walking standing); nothing learnt yet: amp_min */
    double ref = s->ao.amp_sum >= s->p.amp_min ? s->p.still_ratio * s->ao.amp_sum
                                               : s->p.amp_min;
    if (ref > 2.0 * s->p.amp_min) ref = 2.0 * s->p.amp_min;
    const double rms = sqrt(s->act_var);
    s->angle_still = rms < ref;          /* the input itself stands (whoever decides still) */
    if (s->p.phase.event_mode == GS_EVENT_HEEL_STRIKE && s->ao.amp_sum >= s->p.amp_min) {
        /* the contacts say whether the wearer walks (a strap that slips shrinks the angle,
         * not the steps: the supervisor must see that amplitude collapse) */
        if (s->still && rms > 2.0 * ref) {
            s->still = 0;
            s->seed_pending = 1;
        }
        return;
    }
    if (s->still) {
        if (rms > 2.0 * ref) {
            s->still = 0;
            s->seed_pending = 1;                 /* walking again: maybe another cadence */
        }
    } else if (rms < ref) {
        s->still = 1;
    }
}

/* The input history for the periodicity check: one sample every GS_GAIT_LAG_DT (the last
 * valid input, NaN while invalid); returns the samples added. */
static int lag_add(gs_gait_t *s, double th, double dt)
{
    s->lag_t += dt;
    int k = 0;
    while (s->lag_t + 1e-9 >= GS_GAIT_LAG_DT && k++ < GS_GAIT_LAG_N) {
        s->lag_x[s->lag_head] = th;
        s->lag_head = (s->lag_head + 1) % GS_GAIT_LAG_N;
        if (s->lag_count < GS_GAIT_LAG_N) s->lag_count++;
        s->lag_t -= GS_GAIT_LAG_DT;
    }
    if (s->lag_t + 1e-9 >= GS_GAIT_LAG_DT) s->lag_t = 0.0;   /* a gap longer than the ring */
    return k;
}

/* NMD(tau) over the last win seconds (header); NaN without the history or variance. */
static double lag_nmd(const gs_gait_t *s, double tau, double win)
{
    const int L = (int)lround(tau / GS_GAIT_LAG_DT), N = (int)lround(win / GS_GAIT_LAG_DT);
    if (L < 1 || N < 2 || L + N > s->lag_count) return NAN;
    double d2 = 0.0, sx = 0.0, sxx = 0.0;
    int n = 0;
    for (int i = 1; i <= N; i++) {
        const double a = s->lag_x[(s->lag_head - i + GS_GAIT_LAG_N) % GS_GAIT_LAG_N];
        const double b = s->lag_x[(s->lag_head - i - L + 2 * GS_GAIT_LAG_N) % GS_GAIT_LAG_N];
        if (!isfinite(a) || !isfinite(b)) continue;
        d2 += (a - b) * (a - b);
        sx += a + b;
        sxx += a * a + b * b;
        n++;
    }
    if (n < N / 2) return NAN;
    const double mean = sx / (2 * n), var = sxx / (2 * n) - mean * mean;
    if (!(var > 0.0)) return NAN;
    return d2 / n / (2.0 * var);
}

/* The angle repeats at the events' stride, or there is no evidence it does not (header). */
static int angle_agrees(const gs_gait_t *s, double stride, double period)
{
    const double win = stride > period ? stride : period;
    const double at_stride = lag_nmd(s, stride, win), at_period = lag_nmd(s, period, win);
    if (!isfinite(at_stride) || !isfinite(at_period)) return 1;
    return !(at_stride > GS_GAIT_LAG_NMD_MAX && at_stride > at_period);
}

/* Re-seed the oscillators on the events' stride period (header). */
static void reseed(gs_gait_t *s, const gs_phase_out_t *ph)
{
    const double w = GS_TWO_PI / ph->stride_s;
    const double target = gs_wrap_2pi(w * (ph->t - ph->t_det));   /* 0 at the detection */
    const int code = gs_ao_reseed(&s->ao, w, gs_wrap_2pi(target - s->phase.phi_e));
    if (code == 1) {
        gs_phase_relearn(&s->phase);                                /* no jump */
    } else if (code != 0) {
        s->learnt = 0;                          /* a new waveform: no learnt phase relation */
        s->walk_omega = 0.0;
        gs_phase_set_phi_e(&s->phase, gs_wrap_pi(target - s->ao.phi[0]));
        if (s->p.use_kernel) {
            gs_kernel_reset(&s->kernel);
            s->kf_turns = 0.0;                  /* the kernel learns its waveform anew */
        }
    }
    s->reseeds++;
}

int gs_gait_step(gs_gait_t *s, double theta, double ev, double dt, gs_gait_out_t *out)
{
    gs_gait_out_t *o = &s->last;
    if (!(dt > 0.0) || !isfinite(dt)) {
        o->status = GS_GAIT_ST_BAD_DT;
        o->event = 0;
        if (out) *out = *o;
        return GS_E_PARAM;
    }
    unsigned st = 0;
    const int valid = isfinite(theta) && fabs(theta) <= s->p.input_max;
    const double th = valid ? theta : NAN;
    if (!valid) { st |= GS_GAIT_ST_INVALID; s->invalid_run++; } else s->invalid_run = 0;
    if (dt > s->ao.p.dt_max) st |= GS_GAIT_ST_DT_GAP;
    if (valid) update_still(s, th, dt);
    const int lag_new = lag_add(s, th, dt);
    /* heel strikes also know a stop: no contact onset for 1.5 strides after the last heel
     * strike (header) */
    if (s->p.still_ratio > 0.0 && s->p.phase.event_mode == GS_EVENT_HEEL_STRIKE
        && s->last.stride_s > 0.0 && s->phase.t_det >= 0.0 && !s->still) {
        const double T = gs_phase_longest_stride(&s->phase);
        const double next = s->phase.hs_pending ? s->phase.hs_te : s->phase.t + dt;
        if (next - s->phase.t_det > 1.5 * T)
            s->still = 1;
        /* a contact held for a stride: the wearer stands on it (header, `held`) */
        if (s->phase.contact && s->phase.t_off < s->phase.t_det
            && s->phase.t + dt - s->phase.t_det > HELD_STRIDES * T)
            s->held = 1;
    }
    if (s->still) st |= GS_GAIT_ST_STILL;
    if (s->angle_still) s->rested = 1;
    /* a stand (header): the input rested, or while still it no longer repeats at the stride
     * (checked as the history gains a sample) */
    if (s->still && !s->rested && lag_new && s->last.stride_s > 0.0
        && lag_nmd(s, s->last.stride_s, s->last.stride_s) > GS_GAIT_LAG_NMD_MAX)
        s->rested = 1;
    if (s->still && s->rested) {
        if (!s->resume_pending) gs_phase_new_walk(&s->phase);   /* a new walk */
        s->resume_pending = 1;
    }

    gs_ao_out_t a;
    if (s->still) gs_ao_step_offset(&s->ao, th, dt, &a);             /* eq 4 alone */
    else gs_ao_step(&s->ao, th, dt, &a);                              /* Yan eqs 1-5 */
    const int ao_learnt = valid && !s->still && !(st & GS_GAIT_ST_DT_GAP);
    if (ao_learnt) {                                                  /* err_rms */
        double k = dt / s->p.conv_tau_s;
        if (k > 1.0) k = 1.0;
        s->err2 += k * (a.err * a.err - s->err2);
    }
    o->t = s->phase.t + dt;
    o->theta = theta;
    o->ev = ev;
    o->ao_theta_hat = a.theta_hat;
    o->ao_dtheta = a.dtheta_hat;
    o->ao_ddtheta = a.ddtheta_hat;
    o->omega = a.omega;
    o->phi1 = a.phi1;
    o->alpha0 = a.alpha0;
    o->alpha1 = a.alpha1;
    o->amp_sum = a.amp_sum;
    o->err = a.err;
    o->err_rms = sqrt(s->err2);

    gs_phase_out_t ph;
    /* standing gives no peaks (sway is no stride); a contact still tells the first step */
    const double th_ev = s->still && s->p.phase.event_mode == GS_EVENT_PEAK ? NAN : th;
    /* the peak window's amplitude: the pool's largest harmonic, alpha_1 of Yan's window
     * whenever the pool has the gait's fundamental (the hip's first harmonic dominates);
     * on a sub-harmonic (omega at 1/n of the gait) the gait sits in harmonic n and
     * alpha_1 ~ 0: below peak_min_amp no peak would count, no event would come to reveal
     * the lock (gs_ao_reseed) and the pool stayed there for good */
    double peak_amp = a.alpha1;                 /* (heel strikes: no peak window) */
    if (s->p.phase.event_mode == GS_EVENT_PEAK)
        for (int i = 1; i < s->ao.p.harmonics; i++)
            if (fabs(s->ao.alpha[i]) > fabs(peak_amp)) peak_amp = s->ao.alpha[i];
    gs_phase_step(&s->phase, a.phi1, a.omega, a.alpha0, peak_amp, th_ev, ev, dt, &ph); /* 6-11 */
    if (ph.detected) s->held = 0;                     /* a step: no longer held */
    if (ph.detected && s->still) {                    /* steps again: walking */
        s->still = 0;
        s->seed_pending = 1;
    }
    /* walking on after a stand: the pool is re-timed on the event (header) */
    const int resuming = ph.event && s->resume_pending;     /* the first event after a stand */
    int reanchor = resuming && s->learnt;
    if (ph.event) {
        s->resume_pending = 0;
        s->rested = s->angle_still;
    }
    if (s->p.use_kernel) {
        gs_kernel_out_t kf;
        if (learns_strides(s)) {                          /* in the gait phase (header) */
            learn_strides(s, ao_learnt ? th : NAN, &ph);             /* Ronsse eq 8 */
            gs_kernel_track(&s->kernel, ao_learnt ? th : NAN, ph.phase, a.omega, dt,
                            &kf);                                    /* eqs 7, 9-13 */
        } else {
            const double ref = s->p.deriv.lock_gait_phase ? ph.phase : a.phi1;
            gs_kernel_step_locked(&s->kernel, ao_learnt ? th : NAN, ref, a.omega, dt,
                                  &kf);                                /* Ronsse eqs 7-13 */
        }
        o->kf_value = kf.value;
        o->kf_dvalue = kf.dvalue;
        o->kf_ddvalue = kf.ddvalue;
        o->q_ref = kf.q_ref;
        o->dq_ref = kf.dq_ref;
        o->kf_phase = kf.psi;
        o->kf_omega = kf.omega_k;
        o->kf_err_rms = sqrt(s->kernel.err2);
    } else {
        o->kf_value = o->kf_dvalue = o->kf_ddvalue = 0.0;
        o->q_ref = a.theta_hat;
        o->dq_ref = a.dtheta_hat;
        o->kf_phase = a.phi1;
        o->kf_omega = a.omega;
        o->kf_err_rms = 0.0;
    }
    o->phase = ph.phase;
    o->phi_e = ph.phi_e;
    o->pe_tilde = ph.pe_tilde;
    o->residual = ph.residual;
    o->t_event = ph.t_k;
    o->event = ph.event;
    o->locked = ph.locked;
    o->events = ph.events;

    gs_baseline_out_t b;
    gs_baseline_step(&s->base, ph.t, ph.event, ph.t_k, a.omega, &b);  /* Yan 2.2.3 */
    o->phase_lenzi = b.lenzi;
    o->phase_ferris = b.ferris;

    gs_kalman_out_t kl;
    gs_kalman_step(&s->kalman, th, dt, &kl);                          /* Ronsse II */
    o->kalman_pos = kl.pos;
    o->kalman_vel = kl.vel;
    o->kalman_acc = kl.acc;

    const int freq_ok = ph.stride_ok
                        && fabs(GS_TWO_PI / a.omega / ph.stride_s - 1.0) <= s->p.conv_freq_tol;
    if (ph.detected && ph.stride_ok && s->p.reseed_ratio > 0.0 && !s->still
        && ph.events >= s->reseed_next) {
        const double r = GS_TWO_PI / a.omega / ph.stride_s;
        /* a start or a restart takes the events' stride unless omega already agrees */
        const double lim = s->seed_pending ? 1.05 : s->p.reseed_ratio;
        if ((r >= lim || r <= 1.0 / lim)
            && !angle_agrees(s, ph.stride_s, GS_TWO_PI / a.omega)) {
            s->reseed_refused++;
        } else if (r >= lim || r <= 1.0 / lim) {
            reseed(s, &ph);
            st |= GS_GAIT_ST_RESEED;
            if (!s->seed_pending) s->reseed_next = ph.events + RESEED_EVERY;
        }
        s->seed_pending = 0;
    } else if (ph.event && s->seed_pending && s->learnt && s->phase.n_det_iv == 1
               && ph.stride_s > 0.0 && s->p.reseed_ratio > 0.0 && !s->still) {
        /* walking on after a stand: the first stride seeds omega and re-times the pool
         * (header); the first consistent stride checks again (seed_pending kept) */
        const double r = GS_TWO_PI / a.omega / ph.stride_s;
        if ((r >= 1.05 || r <= 1.0 / 1.05) && r < SEED_FIRST_MAX && r > 1.0 / SEED_FIRST_MAX
            && angle_agrees(s, ph.stride_s, GS_TWO_PI / a.omega)) {
            reseed(s, &ph);
            st |= GS_GAIT_ST_RESEED;
            reanchor = 1;
        }
    }
    if (reanchor) {
        /* the pool and phi_e as the last event that confirmed them had them (the strides
         * of the deceleration before the stand are no gait to learn), re-timed on this
         * event: its phase 0 (header) */
        double d = s->phase.eps;
        if (resuming && s->walk_omega > 0.0) {
            for (int i = 0; i < s->ao.p.harmonics; i++) s->ao.alpha[i] = s->walk_alpha[i];
            s->ao.omega = s->walk_omega;
            d = gs_wrap_pi(s->phase.pe_tilde - s->walk_phi_e);
            gs_ao_shift(&s->ao, d);
            gs_phase_shift(&s->phase, d);
            gs_phase_set_phi_e(&s->phase, s->walk_phi_e);
        } else {
            gs_ao_shift(&s->ao, d);
            gs_phase_shift(&s->phase, d);
        }
        s->reanchors++;
    }
    const int at_clamp = !(a.omega > s->ao.p.omega_min && a.omega < s->ao.p.omega_max);
    if (at_clamp) st |= GS_GAIT_ST_OMEGA_CLAMP;
    s->clamp_s = at_clamp ? s->clamp_s + dt : (s->clamp_s > dt ? s->clamp_s - dt : 0.0);
    if (s->p.clamp_reset_s > 0.0 && s->clamp_s >= s->p.clamp_reset_s) {   /* re-seed */
        const double off = s->ao.alpha0;
        gs_ao_reset(&s->ao);
        s->ao.alpha0 = off;
        s->ao.theta_hat = off;
        s->clamp_s = 0.0;
        s->ao_resets++;
        s->learnt = 0;
        st |= GS_GAIT_ST_AO_RESET;
    }
    /* derivative source and the AO -> kernel hand-over (header comment) */
    if (s->p.use_kernel) {
        if ((st & GS_GAIT_ST_AO_RESET) || s->kernel.relocks != s->kf_relocks) s->kf_turns = 0.0;
        s->kf_relocks = s->kernel.relocks;
        if (ao_learnt && !learns_strides(s))              /* (else: strides learnt) */
            s->kf_turns += fabs(o->kf_omega) * dt / GS_TWO_PI;
        const int learnt = s->kf_turns >= s->p.deriv.learnt_strides && s->kernel.initialised
                           && o->kf_err_rms <= s->p.deriv.learnt_ratio * o->err_rms;
        const double ds = dt / s->p.deriv.handover_s;
        s->handover = learnt ? fmin(1.0, s->handover + ds) : fmax(0.0, s->handover - ds);
    }
    const double w = 0.5 - 0.5 * cos(GS_PI * s->handover);
    o->kernel_weight = w;
    /* the gait phase: the oscillators' (Yan eq 11) and the kernel's locked phase psi, each
     * weighted by the other's error at the events (header), psi's once the kernel has
     * learnt (the estimate's hand-over weight w) */
    if (s->p.use_kernel && learns_strides(s)) {
        const unsigned long long N = GS_GAIT_STRIDE_N;
        s->sb_psi[(s->sb_n - 1) % N] = o->kf_phase;        /* this tick's sample's psi */
        if (ph.event && s->sb_ev_n < s->sb_n) {  /* both phases as they were at the event */
            const unsigned long long i = s->sb_ev_n % N;
            const double r_psi = gs_wrap_pi(s->sb_psi[i] - o->kf_omega * (s->sb_t[i] - ph.t_k));
            s->fuse_v_gait += FUSE_EVENT_GAIN * (ph.residual * ph.residual - s->fuse_v_gait);
            s->fuse_v_psi += FUSE_EVENT_GAIN * (r_psi * r_psi - s->fuse_v_psi);
        }
        const double vs = s->fuse_v_gait + s->fuse_v_psi;
        const double target = vs > 0.0 ? s->fuse_v_gait / vs : 0.0;
        const double T = ph.stride_s > 0.0 ? ph.stride_s : GS_TWO_PI / a.omega;
        s->fuse_k += fmin(1.0, dt / T) * (target - s->fuse_k);   /* over a stride */
        /* psi's correction of the gait phase moves at most FUSE_RATE, its rate changing by
         * a bounded step a tick (psi re-locking, or corrected by each sample of a 100 Hz
         * sensor, is no jump of the phase); beyond
         * FUSE_GATE sigma of the two at the events one of them slipped since (psi off the
         * waveform, the oscillators off the events): the gait phase, which the next event
         * corrects, is kept */
        const double d = gs_wrap_pi(o->kf_phase - ph.phase);
        const double u = d * d <= FUSE_GATE * FUSE_GATE * vs ? w * s->fuse_k * d : 0.0;
        gs_follow(&s->fuse_u, &s->fuse_du, gs_wrap_pi(u - s->fuse_u), FUSE_RATE,
                  FUSE_KINK / (dt * dt), dt);
        s->fuse_u = gs_wrap_pi(s->fuse_u);
        o->phase = gs_wrap_2pi(ph.phase + s->fuse_u);
    }
    if (s->p.deriv.source == GS_DERIV_KALMAN) {
        o->theta_hat = kl.pos;
        o->dtheta = kl.vel;
        o->ddtheta = kl.acc;
    } else if (s->p.deriv.source == GS_DERIV_KERNEL && w >= 1.0) {
        o->theta_hat = o->kf_value;
        o->dtheta = o->kf_dvalue;
        o->ddtheta = o->kf_ddvalue;
    } else if (s->p.deriv.source == GS_DERIV_KERNEL && w > 0.0) {
        o->theta_hat = a.theta_hat + w * (o->kf_value - a.theta_hat);
        o->dtheta = a.dtheta_hat + w * (o->kf_dvalue - a.dtheta_hat);
        o->ddtheta = a.ddtheta_hat + w * (o->kf_ddvalue - a.ddtheta_hat);
    } else {
        o->theta_hat = a.theta_hat;
        o->dtheta = a.dtheta_hat;
        o->ddtheta = a.ddtheta_hat;
    }
    const int amp_low = !(fabs(a.alpha1) >= s->p.amp_min);
    if (amp_low) st |= GS_GAIT_ST_AMP_LOW;
    o->input_valid = valid;
    o->invalid_run = s->invalid_run;
    o->status = st;
    o->ao_resets = s->ao_resets;
    o->stride_s = ph.stride_s;
    o->still = s->still || s->held;
    o->reseeds = s->reseeds;
    o->converged = s->invalid_run < s->p.invalid_max && !at_clamp && !amp_low && !o->still
                   && !(st & GS_GAIT_ST_RESEED)
                   && o->err_rms <= s->p.conv_err_ratio * a.amp_sum
                   && (s->p.phase.event_mode == GS_EVENT_NONE || (ph.locked && freq_ok));
    if (o->converged) s->learnt = 1;
    if (ph.event && s->learnt && fabs(ph.residual) < s->p.phase.lock_tol_rad && !reanchor) {
        for (int i = 0; i < s->ao.p.harmonics; i++) s->walk_alpha[i] = s->ao.alpha[i];
        s->walk_omega = s->ao.omega;
        s->walk_phi_e = s->phase.phi_e_eq10 + s->phase.eps;     /* where eq 10 takes it */
    }
    if (st & (GS_GAIT_ST_AO_RESET)) s->walk_omega = 0.0;
    if (out) *out = *o;
    return GS_OK;
}

int gs_gait_run(gs_gait_t *s, const double *theta, const double *ev, const double *dt_arr,
                double dt, size_t n, gs_gait_out_t *out)
{
    if (!theta) return GS_E_PARAM;
    int bad = 0;
    for (size_t k = 0; k < n; k++) {
        if (gs_gait_step(s, theta[k], ev ? ev[k] : NAN, dt_arr ? dt_arr[k] : dt,
                         out ? &out[k] : NULL) != GS_OK)
            bad++;
    }
    return bad;
}

void gs_gait_predict(const gs_gait_t *s, double dphi, double *theta, double *dtheta)
{
    const gs_ao_t *ao = &s->ao;
    double th = ao->alpha0, dth = 0.0;
    for (int i = 0; i < ao->p.harmonics; i++) {            /* eq 5, Ronsse eq 6 at phi + i dphi */
        const double k = (double)(i + 1), ph = ao->phi[i] + k * dphi;
        th += ao->alpha[i] * sin(ph);
        dth += ao->alpha[i] * k * ao->omega * cos(ph);
    }
    const double w = s->p.use_kernel ? s->last.kernel_weight : 0.0;
    if (w > 0.0) {                                            /* Lintzen eq 11 */
        double kv, kdv;
        gs_kernel_lookup(&s->kernel, dphi, &kv, &kdv);
        th += w * (kv - th);
        dth += w * (kdv - dth);
    }
    if (theta) *theta = th;
    if (dtheta) *dtheta = dth;
}
