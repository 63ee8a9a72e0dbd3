/* Lenzi and Ferris gait phases (Yan 2017 section 2.2.3). */
#include "gs_baseline.h"

#include <math.h>

#include "gs_math.h"

int gs_baseline_init(gs_baseline_t *s)
{
    gs_baseline_reset(s);
    return GS_OK;
}

void gs_baseline_reset(gs_baseline_t *s)
{
    for (int i = 0; i < GS_FERRIS_STRIDES; i++) s->strides[i] = 0.0;
    s->n_strides = 0;
    s->head = 0;
    s->t_k = -1.0;
    s->mean = 0.0;
}

void gs_baseline_step(gs_baseline_t *s, double t, int event, double t_k, double omega,
                      gs_baseline_out_t *out)
{
    if (!(omega > 0.0) || !isfinite(omega)) omega = GS_TWO_PI;
    if (event) {
        if (s->t_k >= 0.0 && t_k > s->t_k) {
            s->strides[s->head] = t_k - s->t_k;
            s->head = (s->head + 1) % GS_FERRIS_STRIDES;
            if (s->n_strides < GS_FERRIS_STRIDES) s->n_strides++;
            double acc = 0.0;                 /* mean of the last strides, once per event */
            for (int i = 0; i < s->n_strides; i++) acc += s->strides[i];
            s->mean = acc / (double)s->n_strides;
        }
        s->t_k = t_k;
    }
    const double mean = s->n_strides > 0 ? s->mean : GS_TWO_PI / omega;
    const double el = s->t_k >= 0.0 ? t - s->t_k : t;
    if (out) {
        out->lenzi = gs_wrap_2pi(omega * el);
        out->ferris = gs_wrap_2pi(GS_TWO_PI * el / mean);
        out->stride_mean = mean;
    }
}
