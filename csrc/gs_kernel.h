/* GS_CDEF — kernel-based filter in the phase domain (locally weighted regression).
 * Ronsse 2013 eqs 7-13, Lintzen eqs 8-11: N kernels Psi_i = exp(h (cos(phi - c_i) - 1)),
 * c_i = i 2pi/N, weights by per-kernel RLS with forgetting lambda (eq 8 / Lintzen eq 10),
 * value (eq 7), first and second time derivative by the exact quotient rule (eq 9 without
 * the sum(dPsi) ~ 0 shortcut; dPsi from eq 10, ddPsi from eq 13 without the d omega term),
 * and the phase-shifted look-up q_ref (Lintzen eq 11) with its derivative.
 *
 * Skipping: kernels with Psi < skip_eps are not evaluated. Their contribution to each
 * of the sums is < N * skip_eps * (1 + max|w|) * (1 + h omega)^2, and their RLS update is
 * replaced by the exact closed form of "no update but forgetting" (P / lambda^n, clamped),
 * which is what the full update does when Psi underflows. skip_eps = 0 evaluates all.
 *
 * Settled weights (settled = 1): the RLS update of the kernels the phase is passing through
 * uses the current pass's samples only up to now, so evaluating with those weights biases
 * the value toward the past and the derivatives much more (measured: acceleration error
 * 7x larger than with complete passes). With settled = 1 the value and derivatives use a
 * copy of each weight taken when the phase is opposite that kernel (its last pass complete);
 * learning itself is unchanged (Ronsse eq 8). settled = 0 evaluates as the paper does.
 *
 * Phase lock (lock = 1, gs_kernel_step_locked): the kernel's phase psi is its own, locked
 * to the learnt waveform f, with the stride's own gain and offset. The oscillators' phase phi_1 carries the stride-to-stride timing
 * with an error (measured on the emulated ankle with 1.7 % stride variability: sd 0.055 rad,
 * about 10 ms) that the look-up turns into a velocity error of theta'' / omega * that error
 * (15 % of the velocity's RMS there; 3.7 % with the true phase). An extended Kalman filter
 * on (psi, omega_k, gain, offset), psi' = omega_k, omega_k a random walk (density
 * lock_q_omega), gain and offset random walks (lock_q_gain, lock_q_offset) reverting to 1
 * and 0 over lock_tau_s, uses per tick: the sample, theta = offset + m + gain (f(psi) - m)
 * + noise (m the mean of the evaluation weights at the start of the tick; without gain and offset, the amplitude changes from
 * stride to stride and the kernels' smoothing would be read as phase and warp the waveform
 * in psi: a shifted look-up of a learnt sinusoid erred by 10 % of its amplitude; variance
 * lock_r_min + the
 * exponential mean of the squared residual over err_tau_s); phi_1 and omega as weak
 * measurements of psi and omega_k (variances lock_phase_var, lock_omega_var with every
 * sample, so their weight against the samples' does not depend on the rate), which keep the
 * pair (psi, learnt waveform) from drifting together. The
 * kernels learn the samples and are evaluated at psi; the outputs are offset + m +
 * gain (f - m), dtheta = gain f'(psi) omega_k, ddtheta = gain f''(psi) omega_k^2 (Ronsse eqs
 * 9-13, omega_k' ~ 0 as Ronsse's last term of eq 13), and so are the look-ups. |psi - phi_1| > lock_max_rad (oscillators re-seeded) re-locks
 * psi = phi_1, omega_k = omega. lock = 0: psi = phi_1, omega_k = omega (the papers).
 * lock_corr_s: samples held over several ticks (a 100 Hz sensor in a 1 kHz loop) are that
 * many fewer independent measurements; their variance counts x lock_corr_s / dt. On the
 * real tum_walk thighs held at 1 kHz, 0.01 s (their sample period) cut the velocity MAE
 * by 2-9 % against 0; 0 (the default) for fresh samples every tick.
 *
 * Reference look-up: when shift_rad is a whole number m of kernel spacings 2pi/N, the
 * kernels at phi + shift are the kernels at phi moved by m (Psi_i(phi + m 2pi/N) =
 * Psi_{i-m}(phi)), so q_ref = sum Psi_k(phi) w_{k+m} / sum Psi_k(phi) exactly, at no extra
 * exp; any other shift evaluates the kernels a second time.
 */
#ifndef GS_KERNEL_H
#define GS_KERNEL_H

#include <stddef.h>
#include <stdint.h>
#include "gs_limits.h"
#include "gs_error.h"

typedef struct {
    int n_kernels;        /* N, 1..GS_MAX_KERNELS (0 disables the filter in gs_gait) */
    double width_h;       /* kernel width h, 1 (36 Ronsse, 144 Lintzen) */
    double lambda;        /* RLS forgetting factor, (0, 1] */
    double p0;            /* initial RLS inverse covariance P_i, 1/(signal unit^2) scale, > 0 */
    double p_max;         /* upper clamp of P_i (keeps unvisited kernels finite), > 0 */
    double skip_eps;      /* kernels with Psi below this are skipped (0: none), [0, 1e-6] */
    double shift_rad;     /* phase shift a_phi of the reference look-up (Lintzen eq 12), rad */
    int settled;          /* 1: evaluate with settled weights (see above), 0: with the learning weights (paper), 1 */
    int lock;             /* 1: phase locked to the learnt waveform (see above, gs_kernel_step_locked), 0: phi_1, 1 */
    double lock_q_omega;  /* random-walk density of omega_k, rad^2/s^3, >= 0 */
    double lock_phase_var; /* variance of phi_1 as a measurement of psi, per sample, rad^2, > 0 */
    double lock_omega_var; /* variance of omega as a measurement of omega_k, per sample, rad^2/s^2, > 0 */
    double lock_r_min;    /* floor of the sample's measurement variance, signal unit^2, > 0 */
    double err_tau_s;     /* time constant of the residual's mean square, s, > 0 */
    double lock_max_rad;  /* |psi - phi_1| above this re-locks to the oscillators, rad, (0, pi] */
    double lock_q_gain;   /* random-walk density of the stride's gain, 1/s, >= 0 */
    double lock_q_offset; /* random-walk density of the stride's offset, signal unit^2/s, >= 0 */
    double lock_tau_s;    /* gain and offset revert to 1 and 0 with this time constant, s, > 0 */
    double lock_corr_s;   /* correlation time of the residual: its variance counts x lock_corr_s / dt, s, [0, 10] */
} gs_kernel_params_t;

typedef struct {
    gs_kernel_params_t p;                 /* parameters (validated by init) */
    double cc[GS_MAX_KERNELS + 1];        /* cos(c_i), precomputed (+1 padding for pairs), 1 */
    double sc[GS_MAX_KERNELS + 1];        /* sin(c_i), precomputed (+1 padding), 1 */
    double w[GS_MAX_KERNELS];             /* kernel weights w_i (learning), signal unit */
    double we[GS_MAX_KERNELS];            /* settled weights used for evaluation, signal unit */
    int settle_last;                      /* last kernel copied w -> we (-1: none), 1 */
    double P[GS_MAX_KERNELS];             /* RLS inverse covariance P_i, 1 */
    int64_t last[GS_MAX_KERNELS];         /* RLS tick of the last update of P_i, ticks */
    int64_t tick;                         /* RLS ticks (valid samples) so far, ticks */
    double cshift;                        /* cos(shift_rad), 1 */
    double sshift;                        /* sin(shift_rad), 1 */
    double log_inv_lambda;                /* -ln(lambda), 1 */
    int half_window;                      /* kernels evaluated each side of the nearest, 1 */
    int shift_kernels;                    /* shift_rad / (2pi/N) when that is an integer, else -1, 1 */
    int initialised;                      /* 1 once a first sample has seeded the weights, 1 */
    double psi;                           /* phase of the look-up (locked, or phi_1), rad in [0, 2pi) */
    double omega_k;                       /* frequency of the look-up (locked, or omega), rad/s */
    double lp[16];                        /* lock covariance of (psi, omega_k, gain, offset), row-major */
    double gain;                          /* lock: amplitude of this stride against the learnt waveform, 1 */
    double offset;                        /* lock: offset of this stride, signal unit */
    double wmean;                         /* lock: mean m of the evaluation weights at the start of the last tick, signal unit */
    double rho;                           /* lock: exp(-rho_dt / lock_tau_s), cached, 1 */
    double rho_dt;                        /* dt of the cached rho (0: none), s */
    double err2;                          /* exponential mean of (theta - value)^2 (locked step), signal unit^2 */
    int locked;                           /* 1 once the lock has been seeded from phi_1, 1 */
    unsigned relocks;                     /* re-locks to phi_1 so far, 1 */
} gs_kernel_t;

typedef struct {
    double value;         /* learnt signal at phi (eq 7), signal unit */
    double dvalue;        /* time derivative (exact quotient rule), signal unit / s */
    double ddvalue;       /* second time derivative (exact quotient rule), signal unit / s^2 */
    double q_ref;         /* look-up at phi + shift_rad (Lintzen eq 11), signal unit */
    double dq_ref;        /* its time derivative, signal unit / s */
    double psi_sum;       /* sum Psi_i at phi (evaluated kernels), 1 */
    int n_eval;           /* kernels evaluated this step, 1 */
    double psi;           /* phase the kernels were evaluated at, rad in [0, 2pi) */
    double omega_k;       /* frequency the derivatives used, rad/s */
} gs_kernel_out_t;

void gs_kernel_params_ronsse(gs_kernel_params_t *p);   /* N=90 h=36 lambda=0.9995, lock on */
void gs_kernel_params_lintzen(gs_kernel_params_t *p);  /* N=90 h=144 lambda=0.9995 */

/* Validate parameters, precompute centre cos/sin and the skip window, clear state. */
int gs_kernel_init(gs_kernel_t *s, const gs_kernel_params_t *p);
/* Clear weights and covariances, keep parameters. */
void gs_kernel_reset(gs_kernel_t *s);
/* One step at phase phi (rad) given as sin_phi/cos_phi too (from the oscillator), frequency
 * omega (rad/s) for the derivatives: learn theta by RLS (Ronsse eq 8) unless theta is
 * non-finite, then evaluate value and derivatives (eqs 7, 9, 10, 13) with the updated weights. */
void gs_kernel_step(gs_kernel_t *s, double theta, double phi, double sin_phi, double cos_phi,
                    double omega, gs_kernel_out_t *out);
/* One tick with the phase lock (see above): predict (psi, omega_k) over dt (s), correct them
 * with theta (against the waveform at the predicted psi), phi_1 (rad) and omega (rad/s), then
 * learn theta and evaluate at the corrected psi (gs_kernel_step). With p.lock = 0 this is
 * gs_kernel_step at phi_1. */
void gs_kernel_step_locked(gs_kernel_t *s, double theta, double phi1, double omega, double dt,
                           gs_kernel_out_t *out);
/* gs_kernel_step_locked without learning: theta is the lock's measurement only. With
 * gs_kernel_learn the caller chooses the phase each sample is learnt at -- the time-normalised
 * phase between two gait events, once the stride has ended (gs_gait.h, lock_gait_phase): a
 * waveform learnt at psi, the lock's own estimate, can warp together with psi (any smooth
 * re-parametrisation psi -> g(psi) with f -> f o g^-1 fits the samples as well; the lock's
 * reference holds only their mean), and then f'(psi) omega_k is not the velocity. */
void gs_kernel_track(gs_kernel_t *s, double theta, double phi1, double omega, double dt,
                     gs_kernel_out_t *out);
/* Learn theta at phase phi (rad) by RLS (Ronsse eq 8; the first sample seeds the weights),
 * settling the kernels opposite phi (settled = 1); nothing is evaluated. A non-finite theta
 * or phi is skipped. */
void gs_kernel_learn(gs_kernel_t *s, double theta, double phi);
/* The learnt waveform at the look-up phase plus dphi (rad), evaluated at the current psi and
 * omega_k (no learning; the kernels within the skip window): value and its velocity
 * f'(psi + dphi) omega_k (Lintzen eq 11: the same shift for position and velocity). */
void gs_kernel_lookup(const gs_kernel_t *s, double dphi, double *value, double *dvalue);
/* Evaluate value and derivatives at any phase without learning (all kernels, no skip). */
void gs_kernel_eval(const gs_kernel_t *s, double phi, double omega, double *value,
                    double *dvalue, double *ddvalue);
/* Batch: n steps with phases, sines/cosines and omegas given per tick; out may be NULL. */
int gs_kernel_run(gs_kernel_t *s, const double *theta, const double *phi, const double *omega,
                  size_t n, gs_kernel_out_t *out);

#endif
