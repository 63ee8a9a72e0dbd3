/* GS_CDEF — the records the RT loop hands to Python through gs_ring (one per tick,
 * one per CAN frame, one per supervisor event). Plain data, fixed size, no pointers:
 * the bytes are logged as they are (daemon/logschema.py documents every field and
 * the /tick/packed channel carries these exact bytes). */
#ifndef GS_TICK_H
#define GS_TICK_H

#include <stdint.h>

#include "gs_limits.h"

/* One assisted joint in one tick. */
typedef struct {
    double meas_angle_rad;     /* decoded encoder angle, rad, NaN when invalid or missing */
    double force_n;            /* decoded load-cell force, N, NaN when invalid or missing */
    double grf_n;              /* insole vertical force of this foot, N, NaN when invalid */
    double fed_angle_rad;      /* angle fed to the estimator this tick, rad (as fed) */
    double fed_dt_s;           /* dt fed to the estimator this tick, s (as fed) */
    double fed_ev;             /* event signal fed to the estimator (insole force, N; NaN none) */
    int32_t contact;           /* insole contact of this foot: 1 stance, 0 swing, -1 unknown */
    int32_t converged;         /* estimator converged flag (0/1) */
    double theta_hat_rad;      /* the estimate of the angle ([estimator.derivatives] source: kernel filter handed over from the oscillators, or Kalman), rad */
    double dtheta_hat_rad_s;   /* the estimate of the angular velocity (same source; what assistance uses), rad/s */
    double ddtheta_hat_rad_s2; /* the estimate of the angular acceleration (same source), rad/s^2 */
    double omega_rad_s;        /* estimated gait frequency, rad/s */
    double phase_rad;          /* gait phase in [0, 2pi), rad */
    double amplitude_rad;      /* first-harmonic amplitude, rad */
    double q_ref_rad;          /* the assistance mode's reference (Lintzen eq 11) or predicted angle, else theta_hat, rad */
    double dq_ref_rad_s;       /* its angular velocity, rad/s */
    double tau_raw_nm;         /* assistance torque of the mode at level 1 before supervision, N m */
    double tau_cmd_nm;         /* torque commanded after level, supervisor scale and slew, N m */
    double tau_meas_nm;        /* torque delivered: pull_sign x load-cell force x lever, N m (NaN: no sample) */
    double force_cmd_n;        /* muscle force set-point of the force loop, N */
    double valve_mv;           /* valve set-point sent, mV (5000 closed) */
    int32_t valve_mode;        /* valve mode sent: 0 vent, 1 hold, 2 proportional */
    uint32_t faults;           /* GS_FAULT_* bits active on this joint */
    double kernel_weight;      /* hand-over weight of the estimate: 0 oscillators' harmonics, 1 kernel filter */
} gs_tick_joint_t;

/* One tick of the RT loop. */
typedef struct {
    uint64_t tick;             /* tick index since start (skipped ticks are counted in it) */
    uint64_t t_sched_ns;       /* scheduled wake-up, CLOCK_MONOTONIC, ns */
    uint64_t t_wake_ns;        /* actual wake-up, CLOCK_MONOTONIC, ns */
    int64_t latency_ns;        /* t_wake - t_sched, ns */
    int64_t compute_ns;        /* time from wake-up to the end of the tick's work, ns */
    uint64_t overruns;         /* ticks whose work ended after the next deadline, total */
    uint64_t skipped;          /* ticks skipped after late wake-ups, total */
    uint64_t ring_dropped;     /* tick records dropped because the ring was full, total */
    uint64_t frames_dropped;   /* frame records dropped because the frame ring was full, total */
    uint32_t skipped_now;      /* ticks skipped just before this one */
    uint32_t overrun_run;      /* consecutive overruns up to this tick */
    double dt_s;               /* time since the previous executed tick, s (nominal * (1 + skipped_now)) */
    uint32_t sync_counter;     /* SYNC counter sent this tick (1..240) */
    uint32_t rx_count;         /* frames received since the previous tick */
    uint32_t tx_count;         /* frames sent this tick */
    uint32_t missing_mask;     /* bit n: cyclic node n did not answer the previous SYNC */
    uint32_t bus_err_flags;    /* GS_CAN_ERR_* seen this tick */
    int32_t state;             /* GS_SUP_* supervisor state after this tick */
    uint32_t faults;           /* GS_FAULT_* bits active (any joint or global) */
    uint32_t faults_latched;   /* GS_FAULT_* bits seen since the last operator reset */
    double scale;              /* supervisor torque scale in [0, 1] (ramp / fade) */
    double level;              /* support ratio (kappa / kf) in use, rate-limited */
    int32_t assist_requested;  /* operator assist on (1) / off (0) */
    int32_t ready;             /* estimators converged by the supervisor's criterion, no fault */
    int32_t n_joints;          /* joints in use */
    gs_tick_joint_t joints[GS_MAX_JOINTS]; /* per joint: 0 left, 1 right */
} gs_tick_t;

/* One CAN frame, received or sent. */
typedef struct {
    uint64_t t_ns;             /* receive time (rx) or send time (tx), CLOCK_MONOTONIC, ns */
    uint64_t tick;             /* tick that handled (rx) or sent (tx) it */
    uint32_t can_id;           /* identifier with SocketCAN flag bits */
    uint8_t dir;               /* 0 received, 1 sent */
    uint8_t len;               /* data length 0..8 */
    uint8_t data[8];           /* payload */
    uint8_t pad[2];            /* zero */
} gs_frame_rec_t;

/* One supervisor event: a state change or a fault raised. */
typedef struct {
    uint64_t tick;             /* tick of the event */
    uint64_t t_ns;             /* CLOCK_MONOTONIC wake-up of that tick, ns */
    int32_t kind;              /* GS_EV_* */
    int32_t from_state;        /* GS_SUP_* before (state change) */
    int32_t to_state;          /* GS_SUP_* after (state change) */
    int32_t joint;             /* joint index, -1 for global */
    uint32_t fault;            /* GS_FAULT_* bit (fault events) */
    uint32_t reaction;         /* GS_REACT_* taken */
    double value;              /* the offending value (fault) or scale (state change) */
} gs_event_t;

#endif
