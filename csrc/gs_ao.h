/* GS_CDEF — pool of adaptive oscillators: K harmonics + offset.
 * Ronsse et al. 2013 eqs 1-6 (un-normalised error), Yan et al. 2017 eqs 1-5
 * (error normalised by the summed amplitudes, option `normalize`), Yan eqs 12-16
 * (bilateral fusion, gs_ao_step_bilateral). Explicit Euler, one step per sample.
 */
#ifndef GS_AO_H
#define GS_AO_H

#include <stddef.h>
#include "gs_limits.h"
#include "gs_error.h"

typedef struct {
    int harmonics;        /* K, number of harmonics, 1..GS_MAX_HARMONICS */
    double nu_phi;        /* phase learning gain nu_phi, 1/(signal unit * s) (or 1/s normalised) */
    double nu_omega;      /* frequency learning gain nu_omega, same unit as nu_phi / s */
    double eta;           /* amplitude/offset learning gain eta, 1/s */
    int normalize;        /* 1: F divided by sum |alpha_i| in phase/frequency eqs (Yan eqs 1-2) */
    double amp_floor;     /* lower bound of the normaliser sum |alpha_i|, signal unit (> 0) */
    double omega0;        /* initial fundamental frequency, rad/s */
    double omega_min;     /* lower clamp of omega, rad/s (> 0) */
    double omega_max;     /* upper clamp of omega, rad/s */
    double dt_max;        /* longer steps are free-run (no learning), s */
} gs_ao_params_t;

typedef struct {
    gs_ao_params_t p;                       /* parameters (validated by init) */
    double phi[GS_MAX_HARMONICS];           /* phase of harmonic i+1 in [0, 2pi), rad */
    double sphi[GS_MAX_HARMONICS];          /* cached sin(phi[i]), 1 */
    double cphi[GS_MAX_HARMONICS];          /* cached cos(phi[i]), 1 */
    double alpha[GS_MAX_HARMONICS];         /* amplitude of harmonic i+1, signal unit */
    double alpha0;                          /* offset alpha_0, signal unit */
    double omega;                           /* fundamental frequency, rad/s */
    double domega;                          /* d omega / dt of the last step, rad/s^2 */
    double err;                             /* tracking error F = theta - theta_hat of the last step, signal unit */
    double theta_hat;                       /* eq 5 of the current state (cached), signal unit */
    double dtheta_hat;                      /* Ronsse eq 6 velocity of the current state, unit/s */
    double ddtheta_hat;                     /* Ronsse eq 6 acceleration of the current state, unit/s^2 */
    double amp_sum;                         /* sum |alpha_i| of the current state, signal unit */
    unsigned resync;                        /* schedule of the exact sin/cos resync, steps */
    unsigned clamps;                        /* count of steps where omega hit a clamp, 1 */
} gs_ao_t;

typedef struct {
    double theta_hat;     /* reconstructed signal (eq 5 / Ronsse eq 3), signal unit */
    double dtheta_hat;    /* analytic velocity (Ronsse eq 6), signal unit / s */
    double ddtheta_hat;   /* analytic acceleration (Ronsse eq 6), signal unit / s^2 */
    double phi1;          /* fundamental phase phi_1 in [0, 2pi), rad */
    double omega;         /* fundamental frequency, rad/s */
    double alpha0;        /* offset, signal unit */
    double alpha1;        /* amplitude of the fundamental, signal unit */
    double amp_sum;       /* sum |alpha_i|, i = 1..K, signal unit */
    double err;           /* F = theta - theta_hat before the update, signal unit */
} gs_ao_out_t;

/* Parameter presets of the papers (fills *p). */
void gs_ao_params_ronsse(gs_ao_params_t *p);   /* K=6 nu=6 eta=0.25, not normalised */
void gs_ao_params_lintzen(gs_ao_params_t *p);  /* K=10 nu=17 eta=0.25, not normalised */
void gs_ao_params_yan_hip(gs_ao_params_t *p);  /* K=3 nu=1 eta=0.4, normalised */
void gs_ao_params_yan_vgrf(gs_ao_params_t *p); /* K=5 nu=4 eta=1.6, normalised */

/* Validate parameters and clear the state. GS_E_PARAM / GS_E_RANGE on bad values. */
int gs_ao_init(gs_ao_t *s, const gs_ao_params_t *p);
/* Clear the state (phases 0, amplitudes 0, omega = omega0), keep parameters. */
void gs_ao_reset(gs_ao_t *s);
/* One Euler step of Yan eqs 1-4 / Ronsse eqs 4-5 on sample theta (signal unit) over dt (s);
 * a non-finite theta free-runs the oscillators (phases advance at i*omega, nothing learnt).
 * Outputs (eq 5, Ronsse eq 6) are computed from the updated state. */
void gs_ao_step(gs_ao_t *s, double theta, double dt, gs_ao_out_t *out);
/* A step that learns the offset alone (eq 4 with F = theta - alpha0: the free-running
 * harmonics are not in the signal) and free-runs the rest (F = 0 in eqs 1-3): for a wearer
 * standing still (gs_gait), so what the pool learnt of the gait is kept. */
void gs_ao_step_offset(gs_ao_t *s, double theta, double dt, gs_ao_out_t *out);
/* Bilateral fusion, Yan eqs 12-16: one pool learns left (theta_l) and right (theta_r),
 * right = left shifted by i*pi per harmonic; phases follow eq 1 with the left error.
 * out_r gets the right-side reconstruction (eq 13). Either input may be NaN. */
void gs_ao_step_bilateral(gs_ao_t *s, double theta_l, double theta_r, double dt,
                          gs_ao_out_t *out_l, gs_ao_out_t *out_r);
/* Re-seed the pool on the fundamental omega (rad/s) measured elsewhere (stride times between
 * gait events), keeping what it learnt. With r = omega / s->omega near an integer n >= 2
 * (|r/n - 1| < 0.15) and harmonic n carrying more than harmonic 1, the pool sat on a
 * sub-harmonic: harmonic j takes harmonic j*n's amplitude and phase (the signal's
 * fundamental was on harmonic n), the rest are cleared.
 * With 1/r near n >= 2 it sat on a harmonic: harmonic j*n takes harmonic j's, the others are
 * cleared, and phase 1 is the root of phi_n / n nearest phi1_hint (rad). Otherwise only
 * omega changes. omega is clamped to the band; the offset is kept. Returns n (1: omega only,
 * n >= 2: sub-harmonic remap, -n: harmonic remap). */
int gs_ao_reseed(gs_ao_t *s, double omega, double phi1_hint);
/* Advance the pool by dphi (rad) of its fundamental: phase i by i * dphi, so the learnt
 * waveform (amplitudes, the harmonics' relative phases) moves in time as a whole and only
 * its timing changes (gs_gait re-anchoring the pool on a gait event). */
void gs_ao_shift(gs_ao_t *s, double dphi);
/* Evaluate outputs from the current state without stepping. */
void gs_ao_output(const gs_ao_t *s, gs_ao_out_t *out);
/* Batch: n steps; out may be NULL (only the final state is kept). dt_arr may be NULL (dt used). */
int gs_ao_run(gs_ao_t *s, const double *theta, const double *dt_arr, double dt, size_t n,
              gs_ao_out_t *out);
/* exp(x) of the estimators' private maths (gs_math.h), exposed for its accuracy test. */
double gs_math_exp(double x);

#endif
