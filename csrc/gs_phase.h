/* GS_CDEF — continuous gait phase from the oscillator phase, Yan et al. 2017 eqs 6-11.
 *
 * Events (Yan 2.1.2 / 2.2.1). Two detectors, each firing at most once per stride by its own
 * hysteresis, then the rho*T gate of eq 6:
 * - peaks of the hip angle inside Yan's window theta >= alpha0 + beta*|alpha1|. The window
 *   closes below alpha0 + (beta - window_hyst)*|alpha1| (a Schmitt trigger: noise at the
 *   threshold does not split one hump into two), so a hump gives one detection. With
 *   fit_periods > 0 the peak is timed by a least-squares cubic fitted to the samples within
 *   +-W = fit_periods * T of the running maximum, once W has passed it (re-centred on the
 *   fitted vertex up to 3 times): the vertex is the event, so noise and the sample grid do
 *   not time it (a noisy running maximum leads the true one by up to ~100 ms at 0.1 deg and
 *   1 kHz). The samples are kept in GS_PEAK_BINS time bins of T/1024 (bin means, weighted by
 *   their counts). A fit without a maximum inside its span is retried over W/2 and W/4
 *   (W comes from a period, which the oscillators may have wrong while they start); if
 *   none has one, the hump is rejected (the stride runs on the oscillators). fit_periods = 0 is the paper's rule: the running maximum,
 *   taken when theta falls peak_hyst below it (0: the first decrease).
 * - heel strikes: the event signal (insole force) rising through hs_on after falling below
 *   hs_off; with hs_relative both are above the swing baseline (the mean of the last swing's
 *   samples near its minimum, so an insole offset drift moves the thresholds with it; until
 *   a first swing is seen, 0: the thresholds are absolute), and
 *   with hs_debounce = n the contact counts once n distinct samples in a row are above
 *   hs_on (a one-sample spike in swing is no contact). The heel strike is timed at initial
 *   contact, where Yan 2017 section 2.3 puts it (the CoP turns finite: the foot's first
 *   load), not when the force reaches the threshold: a straight line through the flank is
 *   followed back to the swing baseline (with hs_relative its mean, else the lowest sample
 *   since the contact ended): the least-squares line through the sample before the
 *   crossing (when it is already on the flank, above the baseline) and the first
 *   hs_fit_samples samples at or above hs_on (1: the two samples around the crossing;
 *   more average the noise of a 100 Hz insole, and the event waits for them). Sample times are
 *   the ticks a new value arrived (a signal held between samples, e.g. a 100 Hz insole fed
 *   at 1 kHz, is timed by its own samples). If the sample before the crossing is still at
 *   the baseline (a flank steeper than one sample) the crossing sample's time is used. The
 *   estimate is bounded to [last contact end, crossing time] and to at most 0.1 period
 *   before the crossing (the loading flank ends at the first vGRF peak, ~12 % of the
 *   stride).
 *   With hs_stance_s > 0 a contact is a heel strike only once it has stayed loaded (at or
 *   above hs_off) for hs_stance_s from its crossing: a stance, not a transient. Walking
 *   always has double support, so each stance lasts more than half its stride (Winter 2009,
 *   ch. 4: ~60 %), and no stride is shorter than stride_min_s: the default is
 *   stride_min_s / 2 = 0.2 s. A load that comes and goes faster (an insole or its mount
 *   vibrating: a 4 Hz lobe lasts at most 0.125 s; a tap, a cable jerk) gives no detection, so
 *   a vibration in swing cannot put a second "heel strike" into a stride. The event keeps
 *   its initial-contact time (the phase error is taken from the phi_n history), only its
 *   acceptance waits.
 * Gate (eq 6): a detection at t* is accepted when t* - t_k >= rho * T_g. With gate_events,
 * T_g is the shortest of what the oscillators and the events say: 2 pi / omega, the median
 * of the last three intervals between detections (accepted or not) and the last accepted
 * stride; so real events are not rejected while omega still holds an old cadence, and a
 * spurious detection (rejected) does not move the gate by itself. Without it T_g = 2pi/omega
 * (the paper). Either way T_g >= stride_min_s, and detections closer than stride_min_s to
 * the previous one are rejected and give no interval (noise peaks while standing). An
 * interval of miss_periods times the longest of 2 pi/omega, the events' median stride and
 * the last accepted stride is a stop: no interval, the history is cleared (a new walk). The
 * accepted stride is in it because a pool locked on a harmonic (2 pi/omega = stride / n,
 * n >= miss_periods) would make every real stride look like a stop and erase the stride
 * history that is to reveal the lock (a vibrating insole left the ankle pool at 2x for
 * 15 s that way). The median of the last three detection intervals is also reported as the
 * events' own stride period (stride_s, with stride_ok when the three agree within 20 %,
 * or the first two do): gs_gait compares it with the oscillators' to find a lock on the
 * wrong harmonic.
 *
 * The phase error of a detection is computed with phi_n at the event's own time, from a
 * history of phi_n (GS_PHASE_HIST points T/256 apart, linear between them): the oscillator
 * phase does not advance at omega alone (eq 1's correction term), so extrapolating back
 * from the detecting tick at omega would be off by up to a few tenths of a radian while
 * the pool learns. The same history holds phi_e: the residual at a detection (what `locked`
 * judges) is the output phase at the event's own time, phi_n + phi_e there, not with the
 * phi_e of the accepting tick (which has learnt for a further hs_stance_s or W since).
 * Phase (eqs 7-11): phi_n = phi_1 mod 2pi (eq 7); the phase error at the event (eq 8),
 * re-wrapped (eq 9), is learnt by eq 10 from the tick the event is accepted (integrated
 * exactly over each step for the current omega; the event itself may lie up to W before,
 * for a fitted peak: starting eq 10's decay at the event time would lose that part of the
 * correction); the first event after the lock was lost (no accepted event for miss_periods
 * periods, a reset, or gs_phase_set_phi_e) is learnt with kp_first. With max_rate > 0, phi_e
 * follows eq 10's trajectory at most max_rate fast (a correction of a radian is spread over
 * a second instead of landing in the first ticks: at 100 Hz eq 10's first step is
 * eps omega dt, 0.05 rad for eps = 0.8), and catches up with it. Output phase eq 11 with
 * the sign that makes it 0 at events: phase = mod(phi_n + phi_e, 2pi) (eq 8 defines
 * P_e = target - phi_n, so phi_n - phi_e as printed in eq 11 would double the error; see
 * DESIGN.md section 3).
 */
#ifndef GS_PHASE_H
#define GS_PHASE_H

#include "gs_error.h"

#define GS_EVENT_NONE 0
#define GS_EVENT_PEAK 1
#define GS_EVENT_HEEL_STRIKE 2
#define GS_PEAK_BINS 512        /* time bins of the peak fit: T/1024 each, half a period */
#define GS_PHASE_STRIDES 3      /* detection intervals kept for the events' stride period */
#define GS_HS_FLANK 8           /* samples of the heel-strike flank line, at most */
#define GS_PHASE_HIST 256       /* phi_n history for back-dated events: T/256 apart, a period */

typedef struct {
    int event_mode;        /* GS_EVENT_NONE, GS_EVENT_PEAK (hip angle), GS_EVENT_HEEL_STRIKE */
    double rho;            /* gating: events closer than rho*T_g are discarded (eq 6), (0, 1] */
    double beta;           /* peak window theta >= alpha0 + beta*|alpha1|, [0, 1] */
    double peak_min_amp;   /* peaks count only while |alpha1| >= this (no events from noise when the amplitude collapsed, e.g. standing), signal unit */
    double peak_hyst;      /* paper rule (fit_periods 0): a peak fires once theta fell this far below the running max, signal unit (0: first decrease, as the paper) */
    double fit_periods;    /* half-width W of the cubic peak fit, stride periods (0: the paper's running maximum), [0, 0.25] */
    double window_hyst;    /* the peak window closes below alpha0 + (beta - this)*|alpha1|, 1 */
    double kp;             /* phase-error learning gain k_p (eq 10), (0, 2] */
    double kp_first;       /* k_p for the first event after the lock was lost, (0, 2] */
    double max_rate;       /* phi_e follows eq 10 at most this fast (a large correction is spread, not a jump), rad/s (0: as eq 10) */
    double hs_on;          /* heel strike: contact when the event signal rises to this (above the swing baseline with hs_relative), signal unit (e.g. N) */
    double hs_off;         /* heel strike: contact ends below this (hysteresis), signal unit, <= hs_on */
    int hs_relative;       /* 1: hs_on/hs_off above the tracked swing baseline, 0: absolute (the paper) */
    int hs_debounce;       /* distinct samples in a row above hs_on for a contact, 1 (the paper)..8 */
    int hs_fit_samples;    /* samples at or above hs_on in the onset line (header), 1..GS_HS_FLANK-1 */
    double hs_stance_s;    /* heel strike: the contact must stay loaded (at or above hs_off) this long to be a stance (header), s (0: fires at the crossing, the paper) */
    int gate_events;       /* 1: the eq 6 period is the shortest of the oscillators' and the events' (header), 0: 2 pi/omega (the paper) */
    double stride_min_s;   /* no stride is shorter (a physical limit): closer detections are rejected and give no interval, and T_g is at least this, s */
    double miss_periods;   /* no event for this many periods T -> not locked, periods */
    double lock_tol_rad;   /* |phase at event| below this counts as locked, rad */
} gs_phase_params_t;

typedef struct {
    gs_phase_params_t p;   /* parameters (validated by init) */
    double t;              /* time since init/reset, s */
    double t_k;            /* time of the last accepted event, s (-1: none yet) */
    double pe_tilde;       /* re-wrapped phase error of the last event (eq 9), rad */
    double phi_e;          /* learnt phase error phi_e (eq 10, rate-limited by max_rate), rad */
    double phi_e_eq10;     /* phi_e as eq 10 alone would have it, rad */
    double eps;            /* epsilon_phi(t_k) = kp (Pe~ - phi_e(t_k)), rad */
    double decay;          /* exp(-omega (t - t_accept)) of eq 10, 1 */
    double residual;       /* output phase at the last event, wrapped to (-pi, pi], rad */
    double prev_residual;  /* the one before, rad */
    int first_pending;     /* the next accepted event is learnt with kp_first, 1 */
    double phin_prev;      /* phi_n of the previous tick, rad */
    double phin_acc;       /* phi_n unwrapped (sum of the wrapped increments), rad */
    double hist_t[GS_PHASE_HIST];  /* phi_n history: times, s */
    double hist_p[GS_PHASE_HIST];  /* and unwrapped phi_n, rad */
    double hist_e[GS_PHASE_HIST];  /* and phi_e, rad */
    int hist_head;         /* newest entry, 1 */
    int hist_count;        /* entries, 1 */
    /* peak detector */
    double run_max;        /* running max inside the window, signal unit */
    double run_max_t;      /* time of run_max, s */
    double run_max_phin;   /* phi_n at run_max (paper rule), rad */
    int in_window;         /* inside the peak window (a hump is being tracked), 1 */
    int pk_done;           /* this hump has given its detection (or was rejected), 1 */
    int pk_iter;           /* fits tried on this hump, 1 */
    double pk_center;      /* centre of the next fit, s (-1: follow run_max_t) */
    double bin_w;          /* width of the current bin, s */
    double bin_t0;         /* start time of the current bin, s */
    int bin_head;          /* index of the current bin, 1 */
    int bin_count;         /* bins holding samples, 1 */
    double bin_st[GS_PEAK_BINS];  /* sum of sample times in each bin, s */
    double bin_sx[GS_PEAK_BINS];  /* sum of samples in each bin, signal unit */
    int bin_n[GS_PEAK_BINS];      /* samples in each bin, 1 */
    /* heel-strike detector */
    int contact;           /* contact state, 1 */
    int have_contact;      /* contact state known (a finite sample seen), 1 */
    int above;             /* distinct samples in a row above hs_on while not in contact, 1 */
    double fl_t[GS_HS_FLANK];  /* heel-strike flank samples: arrival times, s */
    double fl_x[GS_HS_FLANK];  /* and values, signal unit */
    int fl_n;              /* flank samples, 1 */
    double ev_last;        /* newest distinct event sample, signal unit */
    double ev_last_t;      /* time it arrived, s */
    double ev_prev;        /* the distinct sample before it, signal unit (NaN: none) */
    double ev_prev_t;      /* time that one arrived, s */
    double ev_base;        /* lowest sample since contact ended, signal unit */
    double base;           /* swing baseline (hs_relative), signal unit (NaN: none seen) */
    double sw_sum;         /* sum of this swing's samples near its minimum, signal unit */
    int sw_n;              /* their count, 1 */
    double t_off;          /* time contact last ended, s (-1: not seen) */
    int hs_pending;        /* a contact's onset is timed (hs_te) and waits for hs_stance_s of load, 1 */
    double hs_te;          /* its initial-contact time, s */
    double hs_t_cross;     /* its threshold crossing, s */
    /* events */
    double t_det;          /* time of the last detection (accepted or not), s (-1: none) */
    double det_iv[GS_PHASE_STRIDES]; /* last intervals between detections (ring), s */
    int n_det_iv;          /* valid entries of det_iv, 1 */
    int det_head;          /* next slot of det_iv, 1 */
    double acc_iv;         /* last accepted stride t_k - t_{k-1}, s (0: none) */
    int new_walk;          /* the wearer stood (gs_phase_new_walk): the next detection's interval is no stride, 1 */
    unsigned events;       /* accepted events so far, 1 */
    unsigned rejected;     /* detections rejected by the rho*T gate, 1 */
    unsigned detections;   /* detections so far (accepted or not), 1 */
    unsigned fit_rejects;  /* humps whose fit had no maximum inside its span, 1 */
} gs_phase_t;

typedef struct {
    double phase;          /* gait phase in [0, 2pi), 0 at events once converged (eq 11), rad */
    double phi_n;          /* oscillator phase mod 2pi (eq 7), rad */
    double phi_e;          /* learnt phase error (eq 10), rad */
    double pe_tilde;       /* re-wrapped phase error of the last event (eq 9), rad */
    double t_k;            /* time of the last accepted event (from init), s */
    double t;              /* time since init, s */
    double residual;       /* phase at the last event, (-pi, pi], rad */
    double stride_s;       /* the events' stride period: median of the last 3 detection intervals, s (0: not known) */
    double t_det;          /* time of the last detection, s (-1: none) */
    int stride_ok;         /* stride_s is consistent (header), 1 */
    int event;             /* 1 on the tick an event was accepted, 1 */
    int detected;          /* 1 on the tick a detection was made (accepted or not), 1 */
    int locked;            /* last two events had |residual| < lock_tol and none is overdue, 1 */
    unsigned events;       /* events accepted so far, 1 */
} gs_phase_out_t;

/* The paper's detector and learning (rho=0.7 kp=0.5 beta=0.5, peak events, running
 * maximum, absolute heel-strike thresholds, gate on 2 pi/omega). */
void gs_phase_params_yan(gs_phase_params_t *p);
/* The project's default: Yan's rho, kp, beta with the fitted peaks, the Schmitt window,
 * the debounced relative heel strikes, kp_first 1 and the events' gate (header). */
void gs_phase_params_default(gs_phase_params_t *p);

int gs_phase_init(gs_phase_t *s, const gs_phase_params_t *p);
void gs_phase_reset(gs_phase_t *s);
/* One tick of Yan eqs 6-11. phi1: oscillator phase (rad), omega (rad/s), alpha0/alpha1: offset
 * and the gait's amplitude for the beta window (Yan: the fundamental's; gs_gait passes the
 * pool's largest harmonic, which is the fundamental's unless the pool sits on a
 * sub-harmonic), theta: the peak-detection signal,
 * ev: heel-strike signal (NaN = none), dt (s). Non-finite theta/ev detect nothing. */
void gs_phase_step(gs_phase_t *s, double phi1, double omega, double alpha0, double alpha1,
                   double theta, double ev, double dt, gs_phase_out_t *out);
/* The next accepted event is learnt with kp_first (the oscillators' frequency was reset). */
void gs_phase_relearn(gs_phase_t *s);
/* Re-anchor after the oscillators were re-seeded (gs_gait): phi_e := phi_e (rad), the eq 10
 * learning in progress dropped, P~_e set to match (eq 9 continuity), the next event learnt
 * with kp_first, and the lock cleared. */
void gs_phase_set_phi_e(gs_phase_t *s, double phi_e);
/* The oscillators' phase phi_1 was advanced by dphi (rad) on this tick, after this tick's
 * gs_phase_step (gs_gait re-timing the pool on the event just accepted, gs_ao_shift): the
 * phi_n history, P~_e and that event's residual (the lock's memory of it) follow (as if
 * the pool had been there), and the eq 10 correction
 * of that event is dropped (the pool took it): phi_e is kept, so the output phase steps by
 * dphi on the next tick. */
void gs_phase_shift(gs_phase_t *s, double dphi);
/* The wearer stood (gs_gait): at the next detection a new walk begins. The interval to it
 * holds the stand and is no stride, and the events' stride history (the detection intervals,
 * the last accepted stride) is cleared there (kept until then: it is the stride the stand
 * is judged by). */
void gs_phase_new_walk(gs_phase_t *s);

/* The longest of the last detection intervals and the last accepted stride, s (0: none):
 * the stride a wearer who slows down takes now (the events' median, never longer, holds
 * the old cadence for two strides). */
double gs_phase_longest_stride(const gs_phase_t *s);

#endif
