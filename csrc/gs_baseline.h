/* GS_CDEF — baseline gait phases of Yan 2017 section 2.2.3, for comparison:
 * Lenzi phase omega(t) (t - t_k), reset at each event; Ferris phase 2pi (t - t_k) / mean of
 * the last (up to) 10 stride durations (2pi/omega until one stride is known). Both are
 * reported mod 2pi in [0, 2pi).
 */
#ifndef GS_BASELINE_H
#define GS_BASELINE_H

#include "gs_error.h"

#define GS_FERRIS_STRIDES 10

typedef struct {
    double strides[GS_FERRIS_STRIDES]; /* last stride durations (ring), s */
    int n_strides;                     /* valid entries in strides, 1 */
    int head;                          /* next ring slot, 1 */
    double t_k;                        /* time of the last event, s (-1: none) */
    double mean;                       /* mean of the ring, s */
} gs_baseline_t;

typedef struct {
    double lenzi;          /* Lenzi phase in [0, 2pi), rad */
    double ferris;         /* Ferris phase in [0, 2pi), rad */
    double stride_mean;    /* Ferris mean stride duration, s */
} gs_baseline_out_t;

int gs_baseline_init(gs_baseline_t *s);
void gs_baseline_reset(gs_baseline_t *s);
/* t: current time (s); event: 1 when an event was accepted with time t_k (s); omega (rad/s). */
void gs_baseline_step(gs_baseline_t *s, double t, int event, double t_k, double omega,
                      gs_baseline_out_t *out);

#endif
