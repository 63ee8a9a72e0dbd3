/* Standalone timing harness for the estimator (not part of the extension):
 *   cc -std=c11 -O2 -D_GNU_SOURCE -I.. gait_bench.c ../gs_*.c -lm -o /tmp/gait_bench
 * Prints min and median CPU ns/step over repeated runs of the full hip pipeline. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "gs_gait.h"

static double now(void)
{
    struct timespec t;
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);   /* CPU time: robust to a shared machine */
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

static int cmp(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

int main(int argc, char **argv)
{
    const size_t n = 200000;
    const int reps = argc > 1 ? atoi(argv[1]) : 9;
    double *th = malloc(n * sizeof *th);
    const double w = 6.283185307179586 / 1.1;
    for (size_t k = 0; k < n; k++) {
        double t = 1e-3 * (double)k;
        th[k] = 0.35 * sin(w * t) + 0.1 * sin(2 * w * t + 0.5) + 0.05;
    }
    for (int cfg = 0; cfg < 3; cfg++) {
        gs_gait_params_t p;
        if (cfg == 0) { gs_gait_params_full(&p); p.kernel.shift_rad = 3 * 6.283185307179586 / 90; }
        else gs_gait_params_default(&p);
        if (cfg == 2) p.use_kernel = 0;
        static gs_gait_t s;
        if (gs_gait_init(&s, &p) != GS_OK) return 1;
        double r[64];
        for (int i = 0; i < reps && i < 64; i++) {
            double t0 = now();
            gs_gait_run(&s, th, NULL, NULL, 1e-3, n, NULL);
            r[i] = (now() - t0) / (double)n * 1e9;
        }
        qsort(r, (size_t)reps, sizeof r[0], cmp);
        printf("cfg %d: min %.1f median %.1f ns/step\n", cfg, r[0], r[reps / 2]);
    }
    free(th);
    return 0;
}
