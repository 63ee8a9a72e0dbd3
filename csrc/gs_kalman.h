/* GS_CDEF — model-free Kalman filter on a chain of three integrators (position, velocity,
 * acceleration) driven by white jerk noise (Ronsse 2013 section II, the baseline of the
 * oscillator derivatives). Process noise spectral density q is the one tuning knob;
 * r is the measurement noise variance (e.g. LSB^2/12 plus sensor noise).
 */
#ifndef GS_KALMAN_H
#define GS_KALMAN_H

#include <stddef.h>
#include "gs_error.h"

typedef struct {
    double q;             /* jerk noise spectral density, signal unit^2 / s^5, > 0 */
    double r;             /* measurement noise variance, signal unit^2, > 0 */
    double p0;            /* initial variance of every state, (signal unit / s^j)^2, > 0 */
} gs_kalman_params_t;

typedef struct {
    gs_kalman_params_t p; /* parameters (validated by init) */
    double x[3];          /* state: position (unit), velocity (unit/s), acceleration (unit/s^2) */
    double P[3][3];       /* state covariance, matching units */
    double Q[6];          /* process noise Q for q_dt: 00 01 02 11 12 22, matching units */
    double q_dt;          /* dt of the cached Q, s (-1: none) */
    int initialised;      /* 1 once the first sample has set the position, 1 */
} gs_kalman_t;

typedef struct {
    double pos;           /* filtered position, signal unit */
    double vel;           /* velocity, signal unit / s */
    double acc;           /* acceleration, signal unit / s^2 */
} gs_kalman_out_t;

void gs_kalman_params_default(gs_kalman_params_t *p);  /* q=1e3, r=(2pi/2^14)^2/12 */
int gs_kalman_init(gs_kalman_t *s, const gs_kalman_params_t *p);
void gs_kalman_reset(gs_kalman_t *s);
/* Predict over dt (s) with F = [[1 dt dt^2/2][0 1 dt][0 0 1]] and the white-jerk Q, then
 * correct with z (skipped when z is non-finite: prediction only). */
void gs_kalman_step(gs_kalman_t *s, double z, double dt, gs_kalman_out_t *out);
/* Batch over n samples (dt_arr may be NULL: constant dt); out may be NULL. */
int gs_kalman_run(gs_kalman_t *s, const double *z, const double *dt_arr, double dt, size_t n,
                  gs_kalman_out_t *out);

#endif
