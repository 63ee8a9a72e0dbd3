/* GS_CDEF — bumpless parameter changes while running (`gaitsync ctl set`).
 *
 * Assistance: a change of mode, gains or profile never steps the torque. For fade_s
 * after gs_switch_start the mode torque is the raised-cosine cross-fade of the old
 * and the new parameters' mode torques, both evaluated on the same input (the mode
 * computation, gs_assist_mode_torque, is a black box):
 *     w(t) = (1 - cos(pi t / fade_s)) / 2,   0 <= t <= fade_s
 *     tau_raw = (1 - w) tau_old + w tau_new
 * so |dw/dt| <= pi / (2 fade_s), the bound of the supervisor's fades, and
 * |dtau_raw/dt| <= max(|dtau_old/dt|, |dtau_new/dt|) + pi / (2 fade_s) |tau_new - tau_old|.
 * The rest of the step (level, supervisor scale, one-sided clamp, slew limit, force
 * loop) runs on the new parameters from the first tick: the keys that may change
 * (daemon/settings.py) only enter the mode torque.
 *
 * Estimator: gs_switch_gait_gains changes the learning gains that need no re-learning
 * (the state keeps its meaning): ao nu_phi, nu_omega, eta (Yan 2017 eqs 1-4) and the
 * phase-error learning gain kp (Yan eq 10). The loop applies it before the tick's
 * estimator step; `gaitsync log replay` applies it at the same tick. */
#ifndef GS_SWITCH_H
#define GS_SWITCH_H

#include <stdint.h>

#include "gs_error.h"
#include "gs_assist.h"
#include "gs_gait.h"

typedef struct {
    gs_assist_params_t from;   /* parameters being faded out */
    double fade_s;             /* cross-fade duration, s (> 0) */
    double t_s;                /* time since the change, s */
    int32_t active;            /* 1 while the cross-fade runs */
} gs_switch_t;

/* Idle switch with this fade duration. GS_OK or GS_E_PARAM (fade_s not > 0). */
int gs_switch_init(gs_switch_t *s, double fade_s);

/* Start fading from a's parameters to *to: a takes *to at once (its torque, integrator
 * and valve state are kept), the old parameters' mode torque fades out. *to is
 * validated as gs_assist_init does. GS_OK, GS_E_PARAM / GS_E_RANGE (bad params),
 * GS_E_STATE (a cross-fade still runs). */
int gs_switch_start(gs_switch_t *s, gs_assist_t *a, const gs_assist_params_t *to);

/* One assistance tick through the switch: gs_assist_step when idle, else the step on
 * the cross-faded mode torque (header comment). */
int gs_switch_step(gs_switch_t *s, gs_assist_t *a, const gs_assist_input_t *in,
                   gs_assist_output_t *out);

/* Weight of the new parameters in [0, 1] (1 when idle). */
double gs_switch_weight(const gs_switch_t *s);

/* Copy the no-re-learning gains of p (ao nu_phi, nu_omega, eta; phase kp) into g;
 * everything else of g is kept. GS_OK or GS_E_PARAM (a gain refused by the modules'
 * init checks; g unchanged). */
int gs_switch_gait_gains(gs_gait_t *g, const gs_gait_params_t *p);

/* Copy those gains of src into dst (a params struct), nothing else. */
void gs_switch_merge_gains(gs_gait_params_t *dst, const gs_gait_params_t *src);

/* GS_OK if base with p's gains merged in is a valid oscillator and phase configuration,
 * GS_E_PARAM otherwise; changes nothing. */
int gs_switch_check_gains(const gs_gait_params_t *base, const gs_gait_params_t *p);

#endif
