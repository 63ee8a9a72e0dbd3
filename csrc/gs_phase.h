/* GS_CDEF — continuous gait phase from the oscillator phase, Yan et al. 2017 eqs 6-11.
 * Event detector gated by rho*T (eq 6): hip-angle peaks inside the window
 * theta >= alpha0 + beta*|alpha1|, or heel strikes from a force/insole signal (rising
 * through a threshold with hysteresis). A heel strike is timed at initial contact, where
 * Yan 2017 section 2.3 puts it (the CoP turns finite: the foot's first load), not when the
 * force reaches the threshold: the straight line through the two samples around the
 * threshold crossing is followed back to the swing baseline (the lowest sample since the
 * contact ended). Sample times are the ticks a new value arrived (a signal held between
 * samples, e.g. a 100 Hz insole fed at 1 kHz, is timed by its own samples). If the sample
 * before the crossing is still at the baseline (a flank steeper than one sample) the
 * crossing sample's time is used. The estimate is bounded to [last contact end,
 * crossing time] and to at most 0.1 period before the crossing (the loading flank ends
 * at the first vGRF peak, ~12 % of the stride).
 * phi_n = phi_1 mod 2pi (eq 7), phase error at the
 * event (eq 8) re-wrapped (eq 9), learnt by eq 10 (integrated exactly over each step for the
 * current omega), output phase eq 11 with the sign that makes it 0 at events:
 * phase = mod(phi_n + phi_e, 2pi) (eq 8 defines P_e = target - phi_n, so phi_n - phi_e as
 * printed in eq 11 would double the error; see DESIGN.md section 3).
 */
#ifndef GS_PHASE_H
#define GS_PHASE_H

#include "gs_error.h"

#define GS_EVENT_NONE 0
#define GS_EVENT_PEAK 1
#define GS_EVENT_HEEL_STRIKE 2

typedef struct {
    int event_mode;        /* GS_EVENT_NONE, GS_EVENT_PEAK (hip angle), GS_EVENT_HEEL_STRIKE */
    double rho;            /* gating: events closer than rho*T are discarded (eq 6), (0, 1] */
    double beta;           /* peak window theta >= alpha0 + beta*|alpha1|, [0, 1] */
    double peak_min_amp;   /* peaks count only while |alpha1| >= this (no events from noise when the amplitude collapsed, e.g. standing), signal unit */
    double peak_hyst;      /* a peak fires once theta fell this far below the running max, signal unit (0: first decrease, as the paper) */
    double kp;             /* phase-error learning gain k_p (eq 10), (0, 2] */
    double hs_on;          /* heel strike: contact when the event signal rises to this, signal unit (e.g. N) */
    double hs_off;         /* heel strike: contact ends below this (hysteresis), signal unit, <= hs_on */
    double miss_periods;   /* no event for this many periods T -> not locked, periods */
    double lock_tol_rad;   /* |phase at event| below this counts as locked, rad */
} gs_phase_params_t;

typedef struct {
    gs_phase_params_t p;   /* parameters (validated by init) */
    double t;              /* time since init/reset, s */
    double t_k;            /* time of the last accepted event, s (-1: none yet) */
    double pe_tilde;       /* re-wrapped phase error of the last event (eq 9), rad */
    double phi_e;          /* learnt phase error phi_e (eq 10), rad */
    double eps;            /* epsilon_phi(t_k) = kp (Pe~ - phi_e(t_k)), rad */
    double decay;          /* exp(-omega (t - t_k)) of eq 10, 1 */
    double residual;       /* output phase at the last event, wrapped to (-pi, pi], rad */
    double prev_residual;  /* the one before, rad */
    double run_max;        /* peak detector: running max inside the window, signal unit */
    double run_max_t;      /* time of run_max, s */
    double run_max_phin;   /* phi_n at run_max, rad */
    double run_max_phie;   /* phi_e at run_max, rad */
    int in_window;         /* peak detector: a candidate max is being tracked, 1 */
    int contact;           /* heel strike: contact state, 1 */
    int have_contact;      /* heel strike: contact state known (a finite sample seen), 1 */
    double ev_last;        /* heel strike: newest distinct event sample, signal unit */
    double ev_last_t;      /* time it arrived, s */
    double ev_prev;        /* the distinct sample before it, signal unit (NaN: none) */
    double ev_prev_t;      /* time that one arrived, s */
    double ev_base;        /* lowest sample since contact ended (swing baseline), signal unit */
    double t_off;          /* time contact last ended, s (-1: not seen) */
    unsigned events;       /* accepted events so far, 1 */
    unsigned rejected;     /* detections rejected by the rho*T gate, 1 */
} gs_phase_t;

typedef struct {
    double phase;          /* gait phase in [0, 2pi), 0 at events once converged (eq 11), rad */
    double phi_n;          /* oscillator phase mod 2pi (eq 7), rad */
    double phi_e;          /* learnt phase error (eq 10), rad */
    double pe_tilde;       /* re-wrapped phase error of the last event (eq 9), rad */
    double t_k;            /* time of the last accepted event (from init), s */
    double t;              /* time since init, s */
    double residual;       /* phase at the last event, (-pi, pi], rad */
    int event;             /* 1 on the tick an event was accepted, 1 */
    int locked;            /* last two events had |residual| < lock_tol and none is overdue, 1 */
    unsigned events;       /* events accepted so far, 1 */
} gs_phase_out_t;

void gs_phase_params_yan(gs_phase_params_t *p);  /* rho=0.7 kp=0.5 beta=0.5, peak events */

int gs_phase_init(gs_phase_t *s, const gs_phase_params_t *p);
void gs_phase_reset(gs_phase_t *s);
/* One tick of Yan eqs 6-11. phi1: oscillator phase (rad), omega (rad/s), alpha0/alpha1: offset
 * and fundamental amplitude (for the beta window), theta: the peak-detection signal,
 * ev: heel-strike signal (NaN = none), dt (s). Non-finite theta/ev detect nothing. */
void gs_phase_step(gs_phase_t *s, double phi1, double omega, double alpha0, double alpha1,
                   double theta, double ev, double dt, gs_phase_out_t *out);

#endif
