/* GS_CDEF — the per-joint gait estimator: AO pool + kernel filter + gait phase + baselines +
 * Kalman baseline, behind one params struct and one output struct (DESIGN.md section 3).
 *
 * Step input is exactly what the daemon logs: theta (signal unit, rad for joint angles;
 * NaN/inf or |theta| > input_max = dropout), ev (event signal such as insole force in N,
 * NaN = none), dt (s). Replaying the logged (theta, ev, dt) through gs_gait_step from a fresh
 * gs_gait_init reproduces every output bit for bit.
 *
 * converged == 1 when ALL hold: fewer than invalid_max samples in a row were invalid (a
 * short dropout keeps it); omega_min < omega < omega_max (not at a clamp); |alpha1| >= amp_min;
 * err_rms <= conv_err_ratio * amp_sum (RMS of F = theta - theta_hat, exponential average
 * with time constant conv_tau_s); and, when an event mode is set, the phase is locked
 * (|phase at the last two events| < phase.lock_tol_rad and the next event is not overdue by
 * phase.miss_periods stride periods).
 *
 * With an event mode, converged also needs the oscillators' period 2 pi/omega within
 * conv_freq_tol of the events' own stride period (gs_phase: the median of the last three
 * intervals between detections, consistent): a pool locked on a harmonic or sub-harmonic
 * of the gait reconstructs the signal well and can even be "locked" at every n-th event,
 * but its period is not the stride's. And not while the wearer stands (below).
 *
 * Standing (still_ratio > 0): the RMS of the input around its mean (exponential, time
 * constant a quarter period) below still_ratio * sum |alpha_i|, at most 2 amp_min (a pool
 * that learnt garbage must not call walking standing), means the wearer stands (status
 * GS_GAIT_ST_STILL, still); with nothing learnt yet (sum |alpha_i| < amp_min, a cold start)
 * below amp_min; with heel strikes, once something is learnt, the contacts decide instead:
 * no contact onset for 1.5 strides after the last heel strike is a stop (faster than the
 * RMS at a short stand, and a strap that slips shrinks the angle, not the steps: the
 * supervisor must still see that amplitude collapse). The stride is the longest of the
 * last detection intervals and the last accepted stride (gs_phase_longest_stride), not their
 * median, and the onset is the contact's timed initial contact (hs_te) while it waits for
 * its stance: a wearer who slows by a third within two strides makes each stride 16 %
 * longer, the second 54 % longer than the old cadence's median, and a heel strike is
 * confirmed hs_stance_s after its onset -- with the median and the confirmation that
 * slow-down read as a stand for up to 0.3 s (matrix `steps` rows: three per walk, each
 * cutting the assistance through the stand gate). The wearer walks again above twice
 * that RMS, or at the next detection. Sooner than that rule, a heel strike's contact held
 * for a stride (HELD_STRIDES: no stance of walking lasts one) says the wearer stands on
 * it, until the next detection (held): the output's still and converged say so (the
 * assistance's stand gate, the supervisor's ready), the oscillators' learning does not
 * change. With the onset rule alone the gait phase ran on into a stand for half a stride
 * and the push-off profile came there (`gaitsync demo --scenario stop_and_go`, seeds 1-3:
 * 0.4-1.6 N m s of torque a leg on a phase more than 0.5 rad off). Learning the offset
 * alone from there instead mis-timed the walk after a turn (whose pivot holds the foot
 * too, the input moving on): 0.7 rad at its heel strikes (tests/estimator,
 * test_a_turn_re_times_the_walk; the recording GaCo02_01). While standing the oscillators
 * learn only their offset (eq 4, gs_ao_step_offset: the standing pose) and the kernel
 * filter nothing; phases free-run, and the gait's frequency and shape are kept for the next
 * steps (Yan 4.3: the AOs keep a reference from the previous cycles). No peak is detected
 * while standing (sway is no stride).
 *
 * Wrong harmonic (reseed_ratio > 0): at a detection, when the events' stride period is
 * consistent and 2 pi/omega differs from it by a factor of reseed_ratio or more (after a
 * reset or a stand, the first time: by more than 5 %, since the old cadence need not be the
 * new one), the pool is
 * re-seeded on the events' fundamental (gs_ao_reseed: harmonics re-mapped for a harmonic or
 * sub-harmonic lock, else omega alone); after a re-map the phase is re-anchored on the events
 * (0 at the last detection, advancing at the events' period) and the kernel filter cleared;
 * either way the next event is learnt with phase.kp_first (after a re-map the lock counts
 * again from there; status GS_GAIT_ST_RESEED, reseeds). After a re-seed on a disagreement
 * (not the one of a start) the next waits 5 accepted events: a pool its own signal keeps pulling away from the events (an encoder that lost
 * the gait while the insole still steps) then drifts out of the band, where the supervisor
 * faults it (est_omega), instead of being held by the insole.
 * A re-seed must agree with the angle's own periodicity: the input is kept at GS_GAIT_LAG_DT
 * (GS_GAIT_LAG_N samples, 10 s: two of the longest periods omega_min allows) and its
 * normalised mean squared difference at lag tau over the last max(stride, 2 pi/omega),
 * NMD(tau) = mean (theta(t) - theta(t - tau))^2 / (2 var theta), is ~0 at a lag where the
 * signal repeats (noise and stride-to-stride variability; gait_input walks at 0.1-0.5 deg:
 * median 0.01, at most 0.08 in Yan's ramps, up to 0.66 over an abrupt 35 % cadence step),
 * ~1 where it is uncorrelated (the ankle angle at half its stride, 0.85-1.03: its first and
 * second harmonics are about as large), ~2 in anti-phase (the hip at half its stride,
 * 1.83-1.93). The re-seed is refused when NMD at the events' stride exceeds
 * GS_GAIT_LAG_NMD_MAX = 0.5 (autocorrelation below 1/2: halfway between repeating and
 * uncorrelated) and exceeds NMD at the pool's own period: the events then fire more often than the
 * angle repeats (an insole vibrating in swing, a chattering cable) and the pool, not
 * the events, has the gait's fundamental (converged stays off: the periods disagree). With
 * less history than the two lags need, or a flat input, there is no evidence against it and
 * the re-seed goes ahead as before.
 *
 * Walking on after a stand (still, and since the last accepted event the input itself
 * rested or, while still, no longer repeated at the stride: NMD at the last stride over the
 * last stride above GS_GAIT_LAG_NMD_MAX. An insole that drops the heel strikes of a wearer
 * who walks on, whose input still repeats, is no stand: the phase stays continuous; a turn
 * -- an isolated stride of 1.5-3 s, the input no gait cycle of the old cadence, and never
 * at rest -- is, and the walk after it is re-timed).
 * While the wearer stands the pool free-runs: it keeps the gait's waveform and phi_e its
 * phase relation to the events, but its timing runs on (the gait's phase stopped), and the
 * strides of the deceleration before the stand were learnt as if they were the gait. The
 * stand starts a new walk for gs_phase (gs_phase_new_walk: the interval holding it is no
 * stride). At the first event after it, a pool that had converged (learnt) takes back the
 * amplitudes, omega and phi_e of the last event that confirmed them (|residual| <
 * lock_tol_rad) and is re-timed on the event (gs_ao_shift: all harmonics, the waveform
 * moves as a whole; gs_phase_shift): the output phase is 0 there at once, and the pool,
 * back in step with the input, has nothing left to correct. Learning that error into phi_e
 * instead (Yan eq 10 with kp_first) while the pool re-synchronised itself to the input
 * corrected the same free-run drift twice: the phase at the next event was off by about as
 * much the other way, and a bout after a stand rarely converged. The output phase steps
 * there (the free-running phase of a stand is no gait phase to be continuous with; while
 * the wearer stands the amplitudes are left as the deceleration left them, so the
 * assistance's amplitude fade and the supervisor's amplitude check see the stop). The
 * walk's first stride (one detection interval) then seeds omega when 2 pi/omega differs from
 * it by 5 % (as seed_pending's consistent stride would), by a factor of at most
 * SEED_FIRST_MAX = 1.5 (the largest cadence change issue 10 names, a third; below
 * gs_ao_reseed's harmonic re-map, so one interval re-seeds omega only, never the harmonics),
 * and the pool is re-timed on that event too (its timing ran at the old cadence for a
 * stride); the first consistent stride checks again. A lock after that needs two events, as
 * ever, the re-timed one counting as on time (gs_phase_shift moves its residual with the
 * phase: 0 there; its error before the re-time was the old timing's, and kept the lock a
 * stride longer: the matrix's rows after a stand converged at the 5th stride, now the 4th).
 * (At a cold start the pool's waveform is still being learnt: seeding omega on one stride
 * there gave no faster convergence on the matrix's cold rows.)
 *
 * Recovery: an oscillator pool whose omega sits at omega_min or omega_max for clamp_reset_s
 * (time at a clamp counts up, time off it counts down) -- drifting while nothing is learnt
 * yet -- is re-seeded: phases, amplitudes and omega back to init, the offset alpha0 kept
 * (status GS_GAIT_ST_AO_RESET, ao_resets).
 *
 * Supervisor signals: omega (band), alpha1 / amp_sum (collapse), status bits, converged.
 *
 * The estimate (theta_hat, dtheta, ddtheta; what the loop logs and assists with) comes from
 * deriv.source: the oscillators' harmonics (eq 5, Ronsse eq 6), the model-free Kalman
 * filter, or (GS_DERIV_KERNEL) the kernel filter once it has learnt the waveform -- its phase
 * covered deriv.learnt_strides strides since the last (re)start (with lock_gait_phase: it
 * learnt that many strides, below) and its fit error RMS is at
 * most deriv.learnt_ratio x the oscillators' -- and the harmonics before: the estimate is
 * (1 - w) AO + w kernel, w = (1 - cos(pi s)) / 2, the progress s moving toward 1 (learnt)
 * or 0 at 1 / deriv.handover_s, so neither the estimate nor its derivatives step
 * (|dw/dt| <= pi / (2 handover_s)). gs_gait_predict looks the same blend up at a phase
 * offset (a reference or a predicted future position for the assistance).
 *
 * The kernel lock's reference (gs_kernel_step_locked's phi_1, a weak measurement of its
 * phase psi): with deriv.lock_gait_phase the gait phase of this tick (Yan eq 11: phi_1 with
 * the phase error learnt at the events, eq 10; the default), else phi_1 itself (the papers'
 * presets, daemon/params.py). The kernel is stepped after the
 * phase for that; neither reads the other's state (with 0, the outputs of before, bit for
 * bit). The oscillators' phase lags a cadence change and drifts until the next events
 * correct it; the lock follows its reference within about a second, and the look-up at a
 * late phase errs by theta'' / omega x the lag. Measured on the demo's ankle (heel-strike preset, 40 s): phi_1
 * 0.4 rad behind the truth while the cadence rose, the estimate's velocity 38 % of its
 * RMS in the first 7 s converged (23 % overall); with the true phase as the reference
 * 6 % (9 %). The events' correction is what the gait phase adds: at each heel strike it is
 * 0 to within the detector's timing (1.5 ms sd there).
 * With lock_gait_phase the kernel also learns in the gait phase: each sample is kept
 * (GS_GAIT_STRIDE_N) until the event that ends its stride, then learnt at the stride's
 * time-normalised phase 2 pi (t - t_k-1) / (t_k - t_k-1) -- the gait phase as it turned out,
 * 0 at both events -- two samples a tick (gs_kernel_learn; the lock itself only tracks,
 * gs_kernel_track). Learnt at the lock's own psi, the waveform warps with it (gs_kernel.h):
 * on the demo's ankle psi ran up to 0.22 rad ahead and behind the truth within each stride,
 * the same every stride, and the velocity f'(psi) omega_k erred by 26 % of its RMS on the
 * leg that warped most (10 % on the other). A stride is not learnt when its interval is
 * more than STRIDE_LEARN_RATIO off the events' stride (a missed or a spurious event) or the
 * wearer stood during it; learning lags the signal by one stride. Without events
 * (phase.event_mode none) there is no stride to learn: the kernel learns at psi, the papers'
 * way, and the lock's reference is the gait phase, phi_1 there.
 *
 * The phase output (phase): with the kernel learning strides, the gait phase of eq 11 and
 * the kernel's psi, weighted by each one's error at the events. Eq 11 is corrected at the
 * events only and runs on omega between them; psi is corrected by every sample against the
 * waveform learnt in the gait phase (0 at both events of each stride). At each event both
 * are compared with it (eq 11's residual; psi as it was at the event's time), mean squared
 * errors v_gait and v_psi exponential over about four events (FUSE_EVENT_GAIN), and the
 * output is gait + u, u -> w k wrap(psi - gait) with k = v_gait / (v_gait + v_psi) moving
 * there over a stride and w the estimate's hand-over weight (psi counts once the kernel has
 * learnt). u changes at most FUSE_RATE, its step by at most FUSE_KINK a tick (gs_follow: a
 * re-lock of psi, or its corrections by each sample of a 100 Hz sensor, is no jump and no
 * kink), and falls back to 0 when the two disagree by more than
 * FUSE_GATE sigma of sqrt(v_gait + v_psi): one of them slipped since the last event, and
 * the gait phase is the one the next event corrects. Matrix (gaitsync bench accuracy
 * --matrix, 1 seed, hip and ankle rows): the oscillator phase below both baselines in all
 * 360 rows (314 with eq 11 alone), median RMSE at events at constant speed 0.038 / 0.031 rad
 * (0.057 / 0.052), rows over issue 10's 0.05 / 0.07 bounds 155 -> 40 (hip), 114 -> 1 (ankle);
 * the largest jump at 1 kHz 0.005 rad, at 100 Hz 0.032 (0.055 with a plain rate limit on
 * u, 0.035 with eq 11 alone), rows of the whole matrix over issue 10's 0.01 rad jump 154 of
 * 540 (233 with the plain limit, 119 with eq 11 alone). The vGRF preset keeps phi_1 (daemon/params.py).
 */
#ifndef GS_GAIT_H
#define GS_GAIT_H

#include <stddef.h>
#include "gs_error.h"
#include "gs_ao.h"
#include "gs_kernel.h"
#include "gs_phase.h"
#include "gs_kalman.h"
#include "gs_baseline.h"

/* deriv.source: where the estimate theta_hat, dtheta, ddtheta comes from */
#define GS_DERIV_AO 0             /* the oscillators' harmonics (eq 5, Ronsse eq 6) */
#define GS_DERIV_KERNEL 1         /* the kernel filter once learnt, the harmonics before (hand-over) */
#define GS_DERIV_KALMAN 2         /* the model-free Kalman filter (Ronsse section II) */

/* status bits of gs_gait_out_t.status (this tick) */
#define GS_GAIT_ST_INVALID 1      /* the input sample was invalid and skipped */
#define GS_GAIT_ST_OMEGA_CLAMP 2  /* omega sits at omega_min or omega_max */
#define GS_GAIT_ST_AMP_LOW 4      /* |alpha1| < amp_min (amplitude collapse, e.g. standing) */
#define GS_GAIT_ST_DT_GAP 8       /* dt > ao.dt_max: a gap, oscillators free-ran */
#define GS_GAIT_ST_BAD_DT 16      /* dt not finite or <= 0: nothing was stepped */
#define GS_GAIT_ST_AO_RESET 32    /* omega sat at a clamp for clamp_reset_s: oscillators re-seeded */
#define GS_GAIT_ST_STILL 64       /* the wearer stands: the oscillators do not learn */
#define GS_GAIT_ST_RESEED 128     /* omega disagreed with the events' stride: re-seeded on it */

#define GS_GAIT_LAG_N 1024        /* input history for the periodicity check (header), samples */
#define GS_GAIT_LAG_DT 0.01       /* its sample interval, s (100 Hz: the 6th harmonic of a 1 s stride 16x over) */
#define GS_GAIT_STRIDE_N 8192     /* samples kept to learn a stride once it ended (lock_gait_phase, header): 8.2 s at 1 kHz, two of the longest strides the oscillators' band allows (4 s) */

typedef struct {
    int source;                   /* GS_DERIV_*, 1 */
    double handover_s;            /* duration of the raised-cosine hand-over AO <-> kernel, s, > 0 */
    double learnt_strides;        /* the kernel's phase must have covered this many strides, 1 */
    double learnt_ratio;          /* and its fit error RMS be <= this x the oscillators' err_rms, 1 */
    int lock_gait_phase;          /* 1: the kernel works in the gait phase: its lock's reference, and each stride learnt once it ended (header), 0: phi_1 (the papers), 1 */
} gs_deriv_params_t;

typedef struct {
    gs_ao_params_t ao;            /* adaptive oscillators */
    gs_kernel_params_t kernel;    /* kernel filter (used when use_kernel) */
    gs_phase_params_t phase;      /* event detector and phase error learning */
    gs_kalman_params_t kalman;    /* Kalman baseline */
    gs_deriv_params_t deriv;      /* source of the estimate (see header comment) */
    int use_kernel;               /* 1: run the kernel filter (kf_*, q_ref), 1 */
    double input_max;             /* |theta| above this is a dropout, signal unit */
    double amp_min;               /* |alpha1| below this: amplitude collapse, signal unit */
    double conv_err_ratio;        /* converged needs err_rms <= this * amp_sum, 1 */
    double conv_tau_s;            /* time constant of err_rms, s */
    unsigned invalid_max;         /* converged needs fewer invalid samples in a row, samples */
    double clamp_reset_s;         /* omega at a clamp this long re-seeds the oscillators (keeps the offset), s (0: never) */
    double still_ratio;           /* standing below this input RMS / amplitude (header), 1 (0: never) */
    double reseed_ratio;          /* re-seed when 2 pi/omega and the events' stride differ by this factor (header), 1 (0: never) */
    double conv_freq_tol;         /* converged needs |2 pi/omega / events' stride - 1| <= this (event modes), 1 */
} gs_gait_params_t;

typedef struct {
    double t;                     /* time since init (sum of dt), s */
    double theta;                 /* input sample as given, signal unit */
    double ev;                    /* event signal as given, signal unit */
    double theta_hat;             /* the estimate (deriv.source, see header comment), signal unit */
    double dtheta;                /* its velocity, signal unit / s */
    double ddtheta;               /* its acceleration, signal unit / s^2 */
    double ao_theta_hat;          /* AO reconstruction (eq 5), signal unit */
    double ao_dtheta;             /* AO velocity (Ronsse eq 6), signal unit / s */
    double ao_ddtheta;            /* AO acceleration (Ronsse eq 6), signal unit / s^2 */
    double kf_value;              /* kernel filter value (Ronsse eq 7), signal unit */
    double kf_dvalue;             /* kernel filter velocity (exact eq 9), signal unit / s */
    double kf_ddvalue;            /* kernel filter acceleration (exact), signal unit / s^2 */
    double kf_phase;              /* kernel filter look-up phase psi (locked, gs_kernel.h), rad */
    double kf_omega;              /* its frequency omega_k, rad/s */
    double kf_err_rms;            /* exponential RMS of theta - kf_value, signal unit */
    double kernel_weight;         /* w of the hand-over: 0 oscillators, 1 kernel filter, 1 */
    double q_ref;                 /* phase-shifted reference (Lintzen eq 11), signal unit */
    double dq_ref;                /* its velocity, signal unit / s */
    double omega;                 /* fundamental frequency, rad/s */
    double phi1;                  /* oscillator fundamental phase in [0, 2pi), rad */
    double alpha0;                /* offset, signal unit */
    double alpha1;                /* fundamental amplitude, signal unit */
    double amp_sum;               /* sum |alpha_i|, signal unit */
    double err;                   /* tracking error F = theta - theta_hat (AO), signal unit */
    double err_rms;               /* exponential RMS of F, signal unit */
    double phase;                 /* gait phase in [0, 2pi), 0 at events: Yan eq 11 and, learning strides, the kernel's psi (header), rad */
    double phase_lenzi;           /* Lenzi baseline phase, rad */
    double phase_ferris;          /* Ferris baseline phase, rad */
    double phi_e;                 /* learnt phase error (Yan eq 10), rad */
    double pe_tilde;              /* re-wrapped phase error at the last event (eq 9), rad */
    double residual;              /* phase at the last event, (-pi, pi], rad */
    double t_event;               /* time of the last event (-1: none); for peaks the time of the maximum, which is accepted once theta fell peak_hyst below it (a few ms later), s */
    double kalman_pos;            /* Kalman position, signal unit */
    double kalman_vel;            /* Kalman velocity, signal unit / s */
    double kalman_acc;            /* Kalman acceleration, signal unit / s^2 */
    int event;                    /* 1 on the tick a gait event was accepted (see t_event), 1 */
    int locked;                   /* phase locked to events (see header), 1 */
    int converged;                /* the criterion in the header comment, 1 */
    int input_valid;              /* this tick's theta was used, 1 */
    unsigned events;              /* events accepted so far, 1 */
    unsigned invalid_run;         /* invalid samples in a row, samples */
    unsigned status;              /* GS_GAIT_ST_* bits of this tick */
    unsigned ao_resets;           /* oscillator re-seeds so far (divergence recoveries), 1 */
    double stride_s;              /* the events' stride period (gs_phase), s (0: not known) */
    int still;                    /* the wearer stands (header): the oscillators' still, or a heel strike's contact held, 1 */
    unsigned reseeds;             /* re-seeds on the events' stride so far (header), 1 */
} gs_gait_out_t;

typedef struct {
    gs_gait_params_t p;           /* parameters (validated by init) */
    gs_ao_t ao;                   /* oscillator pool state */
    gs_kernel_t kernel;           /* kernel filter state */
    gs_phase_t phase;             /* phase estimator state */
    gs_kalman_t kalman;           /* Kalman baseline state */
    gs_baseline_t base;           /* Lenzi / Ferris state */
    double err2;                  /* exponential mean of F^2, signal unit^2 */
    unsigned invalid_run;         /* invalid samples in a row, samples */
    double clamp_s;               /* leaky time omega has been sitting at a clamp, s */
    double kf_turns;              /* strides the kernel's phase covered since its last (re)start, 1 */
    double handover;              /* hand-over progress s in [0, 1], 1 */
    unsigned kf_relocks;          /* kernel re-locks seen, 1 */
    unsigned ao_resets;           /* oscillator re-seeds so far, 1 */
    double act_mean;              /* standing detector: exponential mean of the input, signal unit */
    double act_var;               /* and of its squared deviation, signal unit^2 */
    int act_init;                 /* act_mean seeded, 1 */
    int still;                    /* the wearer stands (header), 1 */
    int held;                     /* a heel strike's contact held for HELD_STRIDES, until the next detection (header: the output's still, not the oscillators'), 1 */
    int seed_pending;             /* started or walking again: the next consistent stride re-seeds omega unless within 5 %, 1 */
    unsigned reseed_next;         /* no re-seed before this many accepted events (5 after the last), 1 */
    unsigned reseeds;             /* re-seeds on the events' stride so far, 1 */
    unsigned reseed_refused;      /* re-seeds refused: the angle does not repeat at the events' stride (header), 1 */
    int learnt;                   /* converged since the pool's waveform last started anew (reset, oscillator reset, harmonic re-map), 1 */
    int angle_still;              /* the input's RMS is below the standing threshold (update_still), 1 */
    int rested;                   /* since the last accepted event the input rested (angle_still) or, still, stopped repeating at the stride (header), 1 */
    int resume_pending;           /* the wearer stood: the next accepted event re-anchors the pool (header), 1 */
    unsigned reanchors;           /* re-anchors so far (header), 1 */
    double walk_alpha[GS_MAX_HARMONICS]; /* the pool's amplitudes at the last event that confirmed it (header), signal unit */
    double walk_omega;            /* and its omega then, rad/s (0: none kept) */
    double walk_phi_e;            /* and phi_e then, rad */
    double lag_x[GS_GAIT_LAG_N];  /* input history every GS_GAIT_LAG_DT (ring; NaN: invalid), signal unit */
    int lag_head;                 /* next slot of lag_x, 1 */
    int lag_count;                /* valid entries of lag_x, 1 */
    double lag_t;                 /* time since the last lag_x sample, s */
    double sb_x[GS_GAIT_STRIDE_N]; /* samples for the kernel to learn once their stride ended (ring; NaN: not to learn), signal unit */
    double sb_t[GS_GAIT_STRIDE_N]; /* their times (gs_phase's), s */
    double sb_psi[GS_GAIT_STRIDE_N]; /* and the kernel's psi at them (lock_gait_phase, header), rad */
    unsigned long long sb_n;      /* samples written so far, 1 */
    unsigned long long sb_cur;    /* next sample to learn (absolute count), 1 */
    unsigned long long sb_end;    /* first sample after the stride being learnt, 1 */
    double sb_t0;                 /* that stride's first event, s */
    double sb_t1;                 /* and its last, s */
    double sb_ev_t;               /* time of the last accepted event (-1: none), s */
    unsigned long long sb_ev_n;   /* first sample at or after it, 1 */
    int sb_broken;                /* the wearer stood since: the stride is not learnt, 1 */
    double fuse_v_gait;           /* mean squared error of the oscillators' gait phase at the events (header), rad^2 */
    double fuse_v_psi;            /* and of the kernel's psi, rad^2 */
    double fuse_k;                /* psi's weight in the phase output, following fuse_v_gait / (sum) over a stride, 1 */
    double fuse_u;                /* psi's correction of the gait phase in the output (smoothed), rad */
    double fuse_du;               /* its rate, rad/s */
    gs_gait_out_t last;           /* outputs of the last step, for bad-dt ticks */
} gs_gait_t;

/* Defaults (preset gaitsync-hip): Yan's hip AO structure (normalised error) with K=5 and the
 * gains chosen on generated walks, Lintzen kernel filter (N=90 h=144), the project's phase
 * (gs_phase_params_default: fitted peaks, events' gate) and recovery mechanisms. */
void gs_gait_params_default(gs_gait_params_t *p);
/* The full hip pipeline of the benchmarks: Lintzen AO (K=10, nu=17) + kernel N=90 h=144. */
void gs_gait_params_full(gs_gait_params_t *p);
/* Validate every sub-parameter set and clear the state. */
int gs_gait_init(gs_gait_t *s, const gs_gait_params_t *p);
/* Clear the state, keep parameters. */
void gs_gait_reset(gs_gait_t *s);
/* One tick: AO (Yan eqs 1-5 / Ronsse 1-6), kernel filter (Ronsse 7-13), phase (Yan 6-11),
 * baselines, Kalman. Returns GS_OK, or GS_E_PARAM for a non-finite / non-positive dt (then
 * nothing is stepped and out repeats the last outputs with GS_GAIT_ST_BAD_DT). */
int gs_gait_step(gs_gait_t *s, double theta, double ev, double dt, gs_gait_out_t *out);
/* Batch over n ticks in C. ev may be NULL (no event signal), dt_arr NULL (constant dt),
 * out NULL (only the final state is kept; last outputs in s->last). Returns the number of
 * ticks with a bad dt (0 normally). */
int gs_gait_run(gs_gait_t *s, const double *theta, const double *ev, const double *dt_arr,
                double dt, size_t n, gs_gait_out_t *out);
/* The estimate's waveform dphi (rad) ahead of the current phase, and its velocity: the
 * oscillators' alpha0 + sum alpha_i sin(phi_i + i dphi) (velocity sum alpha_i i omega
 * cos(...)) blended with the kernel filter's look-up at psi + dphi (gs_kernel_lookup) by
 * kernel_weight. Lintzen eq 11 with dphi = Delta_phi(phi_1); a predicted future position
 * with dphi = omega dt. Reads the state only. */
void gs_gait_predict(const gs_gait_t *s, double dphi, double *theta, double *dtheta);

#endif
