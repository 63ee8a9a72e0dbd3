/* GS_CDEF — one proportional valve + pneumatic muscle + moment arm: the C twin of
 * devices/pneumatics.py (first-order spool, fill / exhaust pressure dynamics,
 * Tondu & Lopez 2000 static force F = pi r0^2 P [a (1 - k eps)^2 - b], torque =
 * sign r_m F). Same operations in the same order as the Python reference.
 */
#ifndef GS_EMU_MUSCLE_H
#define GS_EMU_MUSCLE_H

#define GS_EMU_MODE_VENT 0
#define GS_EMU_MODE_HOLD 1
#define GS_EMU_MODE_PROPORTIONAL 2
#define GS_EMU_CLOSED_MV 5000.0

typedef struct {
    /* parameters (as pneumatics.Actuator computes them) */
    double ps_kpa;                 /* supply pressure [kPa] */
    double t_fill_s, t_exh_s;      /* fill / exhaust time constants [s] */
    double tau_v_s;                /* spool time constant [s] */
    double deadband_mv;            /* closed band around 5000 mV */
    double area_m2;                /* pi r0^2 */
    double a, b, k;                /* Tondu-Lopez 3/tan^2, 1/sin^2, contraction gain */
    double eps_max, eps0;          /* maximum and rest contraction */
    double r_m, l0_m;              /* moment arm, muscle rest length [m] */
    double sign;                   /* torque_sign, +1 / -1 */
    /* faults */
    double slow_factor;            /* slow_valve: spool time constant factor */
    double leak_per_s;             /* leak: pressure fraction lost per second */
    /* state */
    double command_mv;             /* what the valve drives the spool to */
    double y;                      /* spool opening [-1, 1] */
    double p_kpa;                  /* muscle pressure, gauge */
    double force_n, torque_nm, eps;
} gs_emu_muscle_t;

void gs_emu_muscle_reset(gs_emu_muscle_t *m);
/* Actuator.set_command: mode VENT / HOLD / PROPORTIONAL. */
void gs_emu_muscle_command(gs_emu_muscle_t *m, int mode, double setpoint_mv);
/* Actuator.step: advance by dt_s at joint angle q_rad; returns the torque [Nm]. */
double gs_emu_muscle_step(gs_emu_muscle_t *m, double dt_s, double q_rad);

#endif
