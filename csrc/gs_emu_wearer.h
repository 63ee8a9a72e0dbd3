/* GS_CDEF — the emulator's walking wearer, one tick at a time: the C twin of
 * devices/wearer.py (Winter's curves through a stance warp, speed-dependent cadence
 * and range, stride-to-stride variability, activation for stops and starts, GRF and
 * CoP per foot, J e'' + B e' + K e = tau on each actuated joint). Same operations in
 * the same order as the Python reference, so the same doubles come out; the Fourier
 * curves are tabulated once by Python (wearer._TABLES) and read here.
 */
#ifndef GS_EMU_WEARER_H
#define GS_EMU_WEARER_H

#include <stdint.h>

#include "gs_emu_rng.h"

#define GS_EMU_LEGS 2
#define GS_EMU_JOINTS 3                /* hip, knee, ankle */
#define GS_EMU_TABLE_N 4096            /* wearer.TABLE_N */
#define GS_EMU_FACTOR_SLOTS 8          /* per-stride factors kept (keys floor(p) .. +2 used) */

/* Per-stride random factor table (wearer._factor's dict). */
typedef struct {
    int64_t key[GS_EMU_FACTOR_SLOTS];  /* stride index of each slot */
    double value[GS_EMU_FACTOR_SLOTS]; /* its factor */
    uint8_t used[GS_EMU_FACTOR_SLOTS]; /* 1: slot holds key */
} gs_emu_factors_t;

typedef struct {
    /* parameters (Python computes them as wearer.Wearer does) */
    double bw_n;                       /* body weight [N] */
    double foot_mm;                    /* insole length [mm] */
    double stride_cv, amp_cv;          /* stride-to-stride CVs of period and amplitude */
    int32_t toe_off_event;             /* 1: phase 0 at toe off, 0: at heel strike */
    double J, K, B;                    /* interaction inertia [kg m^2], stiffness, damping */
    uint8_t actuated[GS_EMU_JOINTS];   /* 1: q = nominal + e on this joint */
    double a0[GS_EMU_JOINTS];          /* Fourier mean [deg] */
    double rom_gain[GS_EMU_JOINTS];    /* range-of-motion gain per m/s */
    double stand_deg[GS_EMU_JOINTS];   /* standing pose [deg] */
    const double *table;               /* [joint][deriv 0..2][TABLE_N + 1], caller-owned */
    int32_t n_profile;                 /* speed profile points */
    const double *profile_t;           /* [n_profile] times [s], caller-owned */
    const double *profile_v;           /* [n_profile] speeds [m/s] */
    int32_t profile_i;                 /* SpeedProfile._i: cached segment */
    gs_emu_rng_t rng;                  /* Wearer.rng */
    gs_emu_factors_t period, amp;      /* _period, _amp */
    /* state */
    double t;                          /* time [s] */
    double p, pd, pdd;                 /* left-leg gait cycles, per s, per s^2 */
    double speed, v_gait, act_lin;     /* m/s, gait speed, linear activation */
    int32_t stopped;                   /* wearer_stop fault */
    int32_t has_pd_prev;
    double pd_prev;
    double e[GS_EMU_LEGS][GS_EMU_JOINTS], ed[GS_EMU_LEGS][GS_EMU_JOINTS],
        edd[GS_EMU_LEGS][GS_EMU_JOINTS];   /* interaction deviation [rad, /s, /s^2] */
    int32_t has_m_prev;
    double m_prev[GS_EMU_LEGS][GS_EMU_JOINTS], md_prev[GS_EMU_LEGS][GS_EMU_JOINTS];
    /* outputs at t */
    double q[GS_EMU_LEGS][GS_EMU_JOINTS];    /* joint angle [rad] */
    double qd[GS_EMU_LEGS][GS_EMU_JOINTS];   /* [rad/s] */
    double qdd[GS_EMU_LEGS][GS_EMU_JOINTS];  /* [rad/s^2] */
    double phase[GS_EMU_LEGS];         /* true gait phase [rad] */
    double grf[GS_EMU_LEGS];           /* vertical force [N] */
    double cop[GS_EMU_LEGS];           /* CoP from the heel [mm], NaN = no contact */
    uint8_t contact[GS_EMU_LEGS];
    double stance;                     /* stance fraction */
} gs_emu_wearer_t;

/* After the parameters are set: clears the state and takes the dt = 0 step of
 * Wearer.__init__. Returns GS_OK or GS_E_PARAM. */
int gs_emu_wearer_init(gs_emu_wearer_t *w);
/* Wearer.step: advance by dt_s with the torques [Nm] on each leg's joints. */
void gs_emu_wearer_step(gs_emu_wearer_t *w, double dt_s,
                        const double tau_nm[GS_EMU_LEGS][GS_EMU_JOINTS]);

#endif
