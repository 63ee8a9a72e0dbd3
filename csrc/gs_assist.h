/* GS_CDEF — assistance of one joint (DESIGN.md §4): the torque of the mode, then the
 * force loop on the load cell to the proportional-valve command.
 *   transparent           tau = 0 (the force loop holds the pretension force)
 *   phase_profile         tau = table(phase), periodic linear interpolation
 *   impedance             tau = W (kc + kp theta_hat + ka theta_hat'') (Ronsse 2013 eq 14;
 *                         stance / swing gain sets chosen by insole contact, else by
 *                         the phase window [swing_start, swing_end))
 *   oscillator_impedance  tau = k(phi)(q_ref - q) + b(phi)(q_ref' - q') (Lintzen eq 1): q
 *                         measured, q' the estimate's velocity; q_ref, q_ref' the learnt
 *                         waveform and its velocity Delta_phi(phi) ahead (eq 11, the same
 *                         shift for both) with Delta_phi(phi) = shift_rad + shift_table(phi)
 *                         (eq 12: a_phi + f(phi)); k, b and f are tables over the stride
 *   predictive            tau = k_pred (q_pred - q): the learnt waveform omega predict_s
 *                         ahead, i.e. the position predict_s in the future, attracting the
 *                         measured angle with a constant stiffness (Ronsse et al. 2011's
 *                         model-free assistance, as Lintzen section 1 describes it; it
 *                         differs from oscillator_impedance by a horizon in time, not phase,
 *                         so the lead shrinks as cadence slows, and by no damping or tables)
 * Every mode's torque is scaled by the gait's activity: 0 while the first-harmonic amplitude
 * |alpha1| is below walk_amp_zero, 1 above walk_amp_full, a smoothstep between; and by the
 * stand gate: 0 while the estimator says the wearer stands (gs_gait_out_t.still), 1 while
 * it walks, ramped over stand_fade_s (linear, applied as a smoothstep). The estimator holds
 * |alpha1| through a stand (its oscillators learn only their offset), so the amplitude
 * alone kept 87 % of the torque on a standing ankle until the supervisor's STOPPED, 2.5 s
 * into the stand, then faded it for 1 s (the 60-minute soak: push-offs of 14 N m on a
 * wearer who stood; the estimator says still 0.6 s into a stand on generated walks). A wearer who
 * stops walking gets no torque from the oscillators' memory (with the reference modes that
 * torque moved a standing ankle, which the kernel filter then learnt: a limit cycle that hid
 * the stop from the supervisor's STOPPED detector).
 * phi in the tables is the gait phase (0 at the phase event, e.g. heel strike), the
 * waveform the estimator's (gs_gait_predict: oscillators handed over to the kernel filter).
 * gs_assist_mode_torque(_ref) is a pure function of (input, params), so two modes can be
 * evaluated side by side. The mode torque is computed at support ratio 1 (tau_raw); the
 * commanded torque is
 * level * scale * tau_raw, made one-sided (a pneumatic muscle only pulls: torque in
 * the pull direction only), clamped to tau_max and slew-limited (|dtau/dt| <=
 * tau_slew). A fade never pushes harder than the stride before it: from the tick the
 * input's fading flag rises (the supervisor's FADE_OUT), the pull is held at or below the
 * largest |commanded torque| of the gs_assist_hold_ticks() ticks before that tick, until
 * the flag falls. The fade's scale takes torque away only if what it scales does not
 * grow, and a fault's inputs can make it grow (a noisy encoder raises the gait amplitude
 * and so the activity gate below; a wearer who stood while the oscillators ran on, a
 * ramp-in still rising when the fault came: the 60-minute soak's stride after a
 * detection was up to 6.3 N m above the one before).
 * Muscle force set-point = pretension + tau / lever, clamped to force_max.
 * Valve command = closed + kp e + ki integral(e) (e = force set-point - load cell),
 * clamped to [mv_min, mv_max] with anti-windup and slew-limited. Vent: mode VENT,
 * torque and integrator cleared at once. */
#ifndef GS_ASSIST_H
#define GS_ASSIST_H

#include <stdint.h>

#include "gs_error.h"
#include "gs_gait.h"
#include "gs_limits.h"

#define GS_ASSIST_TRANSPARENT 0
#define GS_ASSIST_PHASE_PROFILE 1
#define GS_ASSIST_IMPEDANCE 2
#define GS_ASSIST_OSC_IMPEDANCE 3
#define GS_ASSIST_PREDICTIVE 4

/* ticks of commanded torque kept for the fade's hold: one and a half of the longest
 * stride of the supervisor's band (omega_min 2 rad/s: 3.1 s) at 1 kHz */
#define GS_ASSIST_HOLD_TICKS 4800
/* the stride the hold looks back on, in strides of 2 pi / omega: the oscillator's omega
 * lags a cadence change (#10's matrix: +-35 % within two strides), and one stride of it
 * can miss the push-off of a stride up to that much longer; 1.5 keeps it */
#define GS_ASSIST_HOLD_STRIDES 1.5

typedef struct {
    int32_t mode;              /* GS_ASSIST_* */
    int32_t table_n;           /* points in the phase tables, 2..GS_MAX_PROFILE (uniform over [0, 2pi)) */
    double profile_nm[GS_MAX_PROFILE];   /* phase_profile torque table, N m */
    double k_nm_rad[GS_MAX_PROFILE];     /* oscillator_impedance stiffness k(phi), N m/rad */
    double b_nm_s_rad[GS_MAX_PROFILE];   /* oscillator_impedance damping b(phi), N m s/rad */
    double shift_table_rad[GS_MAX_PROFILE]; /* oscillator_impedance phase modulation f(phi) (Lintzen eq 12), rad */
    double shift_rad;          /* oscillator_impedance constant phase shift a_phi (Lintzen eq 12), rad */
    double k_pred_nm_rad;      /* predictive: stiffness toward the predicted position, N m/rad */
    double predict_s;          /* predictive: prediction horizon, s */
    double walk_amp_zero_rad;  /* no torque below this first-harmonic amplitude, rad (signal unit) */
    double walk_amp_full_rad;  /* full torque above this one (> walk_amp_zero), rad */
    double stand_fade_s;       /* the stand gate's ramp (header), s (> 0) */
    double weight_kg;          /* impedance: wearer weight W, kg */
    double kc_stance;          /* impedance: constant gain, stance, N m/kg */
    double kp_stance;          /* impedance: position gain, stance, N m/(kg rad) */
    double ka_stance;          /* impedance: acceleration gain, stance, N m s^2/(kg rad) */
    double kc_swing;           /* impedance: constant gain, swing, N m/kg */
    double kp_swing;           /* impedance: position gain, swing, N m/(kg rad) */
    double ka_swing;           /* impedance: acceleration gain, swing, N m s^2/(kg rad) */
    double swing_start_rad;    /* impedance: swing phase window start, rad */
    double swing_end_rad;      /* impedance: swing phase window end, rad */
    double pull_sign;          /* +1: positive torque is the muscle's pull direction, -1: negative */
    double tau_max_nm;         /* commanded torque limit (pull direction), N m */
    double tau_slew_nm_s;      /* commanded torque slew limit, N m/s */
    double lever_m;            /* muscle moment arm, m */
    double pretension_n;       /* force held in transparent, N */
    double force_max_n;        /* muscle force set-point limit, N */
    double kp_mv_n;            /* force loop proportional gain, mV/N */
    double ki_mv_n_s;          /* force loop integral gain, mV/(N s) */
    double mv_closed;          /* valve command that holds (closed), mV */
    double mv_min;             /* lowest valve command (full exhaust), mV */
    double mv_max;             /* highest valve command (full fill), mV */
    double mv_slew_per_s;      /* valve command slew limit, mV/s */
} gs_assist_params_t;

typedef struct {
    double dt_s;               /* tick, s */
    double angle_rad;          /* measured angle q, rad (NaN: use theta_hat) */
    double force_n;            /* load-cell force, N (NaN: force loop holds its integrator) */
    int32_t contact;           /* 1 stance, 0 swing, -1 unknown (use the phase window) */
    double theta_hat_rad;      /* estimated angle, rad */
    double dtheta_hat_rad_s;   /* estimated velocity, rad/s */
    double ddtheta_hat_rad_s2; /* estimated acceleration, rad/s^2 */
    double phase_rad;          /* gait phase, rad */
    double omega_rad_s;        /* gait frequency, rad/s */
    double amplitude_rad;      /* gait first-harmonic amplitude |alpha1| (the estimator's), rad */
    const gs_gait_t *gait;     /* the estimator, read only (gs_gait_predict; NULL: the reference is theta_hat) */
    double level;              /* support ratio kappa / kf, 1 */
    double scale;              /* supervisor scale, 1 */
    int32_t vent;              /* 1: safe stop, vent the valve */
    int32_t fading;            /* 1: the supervisor fades out (FADE_OUT): hold the pull at the stride before */
    int32_t still;             /* 1: the estimator says the wearer stands (gs_gait_out_t.still) */
} gs_assist_input_t;

typedef struct {
    double tau_raw_nm;         /* mode torque at support ratio 1, N m */
    double q_ref_rad;          /* reference (oscillator_impedance) or predicted (predictive) angle; theta_hat in the other modes, rad */
    double dq_ref_rad_s;       /* its velocity, rad/s */
    double tau_cmd_nm;         /* commanded torque (one-sided, clamped, slew-limited), N m */
    double force_cmd_n;        /* muscle force set-point, N */
    double valve_mv;           /* valve command, mV */
    int32_t valve_mode;        /* 0 vent, 2 proportional */
} gs_assist_output_t;

typedef struct {
    gs_assist_params_t p;      /* parameters (validated copy) */
    double tau_cmd_nm;         /* previous commanded torque, N m */
    double integ_n_s;          /* force-error integral, N s */
    double valve_mv;           /* previous valve command, mV */
    double hist_nm[GS_ASSIST_HOLD_TICKS]; /* |commanded torque| of the last ticks (ring), N m */
    int32_t hist_at;           /* next slot of hist_nm */
    int32_t hist_n;            /* slots written since the last reset (<= GS_ASSIST_HOLD_TICKS) */
    int32_t holding;           /* 1: a fade holds the pull at or below hold_nm */
    double hold_nm;            /* the largest |commanded torque| of the stride before the fade, N m */
    double walking;            /* the stand gate's ramp, 0 (stands) .. 1 (walks) */
} gs_assist_t;

/* Validate params: GS_OK, GS_E_PARAM or GS_E_RANGE (table size). */
int gs_assist_check(const gs_assist_params_t *p);

/* Validate and copy params (gs_assist_check), history cleared. */
int gs_assist_init(gs_assist_t *a, const gs_assist_params_t *p);

/* One tick (equations in the header comment). */
int gs_assist_step(gs_assist_t *a, const gs_assist_input_t *in, gs_assist_output_t *out);

/* The mode torque at support ratio 1 of params p for this input (tau_raw of a step). */
double gs_assist_mode_torque(const gs_assist_params_t *p, const gs_assist_input_t *in);

/* One tick with the mode torque given instead of computed (the bumpless parameter
 * switch, gs_switch.h, passes the cross-fade of two params' mode torques). */
int gs_assist_step_raw(gs_assist_t *a, const gs_assist_input_t *in, double tau_raw_nm,
                       gs_assist_output_t *out);

/* The ticks a fade's hold looks back on: ceil(GS_ASSIST_HOLD_STRIDES 2 pi / omega / dt),
 * at least 1, at most GS_ASSIST_HOLD_TICKS (also for omega not in (0, inf) or dt <= 0).
 * The faultcheck judge measures a reaction's overshoot over the same ticks. */
int32_t gs_assist_hold_ticks(double omega_rad_s, double dt_s);

/* Clear torque, integrator and valve state (valve back to closed); keep params. */
void gs_assist_reset(gs_assist_t *a);

/* The mode's torque at support ratio 1 (the modes in the header comment); *q_ref, *dq_ref
 * (may be NULL) get the reference it used. Pure: reads in and p only. */
double gs_assist_mode_torque_ref(const gs_assist_params_t *p, const gs_assist_input_t *in,
                                 double *q_ref, double *dq_ref);

/* Periodic linear interpolation of a uniform table over [0, 2pi) at phase. */
double gs_assist_table(const double *table, int32_t n, double phase_rad);

#endif
