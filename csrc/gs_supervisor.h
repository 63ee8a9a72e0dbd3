/* GS_CDEF — the safety supervisor (DESIGN.md §5): the state machine
 *   waiting for nodes -> learning -> ramp-in -> assist -> fade-out -> transparent
 * plus a latched safe stop (valves vented) that only an operator reset clears; the
 * fault detectors, each a run of consecutive bad ticks with a stated bound; and the
 * torque scale (raised-cosine ramp and fade, bounded dscale/dt).
 *
 * Detection bounds (ticks after the first bad sample, with the params below):
 *   HB_LOST      hb_timeout_ticks since the node's last heartbeat (or since start when
 *                never seen, after the boot grace hb_boot_ticks)
 *   STALE        stale_ticks consecutive ticks without a fresh sample (insole:
 *                stale_ticks * insole_period_ticks)
 *   INVALID      invalid_ticks consecutive NaN / invalid-marker samples
 *   RANGE        range_ticks consecutive samples outside [angle_min, angle_max] or
 *                |force| > force_max
 *   STUCK        stuck_ticks since the angle last changed (bit-identical samples; while
 *                assisting), once another joint has moved by stop_range within the last
 *                stuck_ticks (max - min of its samples over that window, kept in
 *                GS_SUP_MOVE_BLOCKS blocks: the window is stuck_ticks or up to one block
 *                of stuck_ticks / GS_SUP_MOVE_BLOCKS fewer):
 *                a joint that reads a constant while every joint is still is a wearer
 *                standing (STOPPED), not a stuck sensor (a real encoder on a still joint
 *                reads a constant). A posture that creeps after a stop (2 deg in 2 s on
 *                the emulated ankle) is not motion: measured over the window, not from
 *                the last anchor. With one joint: stuck_ticks alone. Missing samples
 *                count; an invalid sample or an active STALE restarts the count.
 *   RATE         rate_ticks consecutive samples with |change / time since the previous
 *                sample| > rate_max (a missed sample does not double the rate)
 *   EST_OMEGA    est_ticks consecutive omega outside [omega_min, omega_max] (while assisting)
 *   EST_AMPL     est_ticks consecutive amplitude < amp_min (while assisting)
 *   EST_TRACK    est_ticks consecutive ticks (while assisting) in which the angle does not
 *                follow the estimate: over the last track_window_ticks (GS_SUP_TRACK_BLOCKS
 *                blocks; up to one block fewer, as the motion window) the RMS of the
 *                measured angle's motion that the estimate theta_hat does not explain,
 *                sqrt(var theta - cov(theta, theta_hat)^2 / var theta_hat) (all of
 *                var theta when the two are not positively correlated), exceeds
 *                track_ratio x the learnt amplitude (the smallest |alpha1| over the window,
 *                at least amp_min). The reconstruction at the joint's own phase no longer
 *                explains how the joint moves: an encoder loose on the cuff, a cable
 *                that reads a sway, a joint the oscillators follow on a phase it no longer
 *                has -- while the heel strikes can keep omega in band (EST_OMEGA) and the
 *                angle stays large (EST_AMPL). Invariant to the angle's offset and scale
 *                (a tare or a strap that slips to a fraction of the motion is EST_AMPL's),
 *                and a joint that stops moves no unexplained motion (STOPPED's). The
 *                window's smallest amplitude: an oscillator that starts learning the wrong
 *                signal grows its alpha1 and must not hide the fault it learns. Reaction:
 *                a fade (the assistance's phase is the estimate's; the oscillators' memory
 *                keeps the reference running, as for EST_OMEGA). The default ratio and its
 *                basis: config/gaitsync.toml [supervisor] track_ratio.
 *                For EST_OMEGA, EST_AMPL and EST_TRACK, ticks where the joint has not moved
 *                by stop_range within the last stuck_ticks hold the count (neither add nor
 *                reset): a still wearer's oscillator decays without diverging; that is
 *                STOPPED.
 *   STOPPED      stop_ticks without the angle moving by stop_range (while assisting)
 *   FORCE        force_ticks consecutive |force - command| > force_err while commanding
 *   OVERRUN      overrun_ticks missed deadlines in a row: ticks whose work ran past the
 *                next deadline (overrun_run from the loop) plus ticks skipped after a late
 *                wake-up (dt_s / tick_s - 1, e.g. the loop preempted); raised on the first
 *                tick the loop runs after the overrun_ticks-th miss
 *   BUS_ERROR    1 tick (controller error flags)   BUS_OFF  1 tick (bus-off / hub gone)
 *   OP_STOP      1 tick                              TERM     1 tick (SIGTERM fade request)
 *   EMCY         1 tick: a node sent an emergency message with a non-zero error code
 *                (e.g. a valve that vented on its own RPDO or heartbeat watchdog and now
 *                ignores set-points until an NMT start; error-reset code 0 is not a fault)
 *   SPOOF        1 tick: a frame arrived on an identifier the controller itself sends
 *                (NMT, SYNC, valve RPDO, its heartbeat or EMCY): another master on the
 *                bus, or a node spoofing the controller; the valves may follow it
 * Reactions (GS_REACT_*): FADE (smooth fade to transparent, phase reference kept
 * running on the oscillators' memory for joints whose input is bad, Yan 2017 §4.3)
 * or SAFE_STOP (vent now, latched). Per fault (gs_sup_reaction(); "(valve)" / "(sensor)":
 * raised for a valve node / any other node):
 *   SAFE_STOP  RANGE FORCE BUS_OFF OP_STOP SPOOF HB_LOST(valve) EMCY(valve)
 *   FADE       STALE INVALID STUCK RATE EST_OMEGA EST_AMPL EST_TRACK STOPPED OVERRUN
 *              BUS_ERROR TERM
 *              HB_LOST(sensor) EMCY(sensor)
 * After a fade only the operator's ``assist on`` asks for assistance again, except, with
 * resume_after_stop, after the wearer's stand: a fade whose only raised fault is STOPPED
 * keeps the operator's request (``resuming``), and the supervisor ramps in again once the
 * estimators are ready, i.e. once the wearer walks again and the estimate has been in band
 * for converge_ticks -- the same check an operator's ``assist on`` waits for. A stand is
 * the wearer's choice, not the device's fault: without it a wearer who stands for
 * longer than stop_ticks gets no assistance again until someone asks (the issue's
 * stop-and-go walks). Any other fault raised while resuming takes the request back, as
 * it would while assisting, except the estimator's own (EST_OMEGA, EST_AMPL, EST_TRACK):
 * a wearer who walks on during the stand's fade moves the joint before the estimate has
 * caught up (faultcheck's wearer_stop rows: EST_TRACK 0.6-0.9 s into the fade, in 4 of
 * 6), and the ramp-in waits for that estimate to be in band for converge_ticks anyway.
 * The operator's commands end the resumption. */
#ifndef GS_SUPERVISOR_H
#define GS_SUPERVISOR_H

#include <stdint.h>

#include "gs_error.h"
#include "gs_limits.h"

#define GS_SUP_WAITING 0
#define GS_SUP_LEARNING 1
#define GS_SUP_RAMP_IN 2
#define GS_SUP_ASSIST 3
#define GS_SUP_FADE_OUT 4
#define GS_SUP_TRANSPARENT 5
#define GS_SUP_SAFE_STOP 6
#define GS_SUP_N_STATES 7

#define GS_FAULT_HB_LOST 1
#define GS_FAULT_STALE 2
#define GS_FAULT_INVALID 4
#define GS_FAULT_RANGE 8
#define GS_FAULT_STUCK 16
#define GS_FAULT_RATE 32
#define GS_FAULT_EST_OMEGA 64
#define GS_FAULT_EST_AMPL 128
#define GS_FAULT_STOPPED 256
#define GS_FAULT_FORCE 512
#define GS_FAULT_OVERRUN 1024
#define GS_FAULT_BUS_ERROR 2048
#define GS_FAULT_BUS_OFF 4096
#define GS_FAULT_OP_STOP 8192
#define GS_FAULT_TERM 16384
#define GS_FAULT_EMCY 32768
#define GS_FAULT_SPOOF 65536
#define GS_FAULT_EST_TRACK 131072
#define GS_N_FAULTS 18

#define GS_REACT_NONE 0
#define GS_REACT_FADE 1
#define GS_REACT_SAFE_STOP 2

#define GS_EV_STATE 1           /* state change */
#define GS_EV_FAULT 2           /* fault raised (rising edge) */
#define GS_EV_CLEARED 3         /* fault no longer active */
#define GS_EV_COMMAND 4         /* operator command taken (value = command bit) */
#define GS_EV_REFUSED 5         /* operator command refused (value = command bit) */

/* Operator / daemon commands (gs_sup_input_t.cmd, edge-triggered bits). */
#define GS_CMD_ASSIST_ON 1
#define GS_CMD_ASSIST_OFF 2
#define GS_CMD_STOP 4
#define GS_CMD_RESET 8
#define GS_CMD_TERM 16

#define GS_SUP_MAX_EVENTS 16    /* events one tick can report */

typedef struct {
    double tick_s;             /* nominal tick period, s */
    double ramp_s;             /* ramp-in duration, s (> 0) */
    double fade_s;             /* fade-out duration, s (> 0) */
    double level_max;          /* highest support ratio accepted, 1 */
    double level_rate_per_s;   /* support ratio slew limit, 1/s */
    int32_t n_joints;          /* assisted joints, 1..GS_MAX_JOINTS */
    int32_t n_nodes;           /* supervised nodes, 1..GS_MAX_NODES */
    uint32_t valve_node_mask;  /* bit n: node n is a valve (heartbeat loss, EMCY -> safe stop) */
    int32_t hb_timeout_ticks;  /* heartbeat timeout, ticks */
    int32_t hb_boot_ticks;     /* grace for a never-seen node after start, ticks */
    int32_t insole_used;       /* 1: the insole node is required for contact */
    int32_t insole_period_ticks; /* insole answers every this many ticks */
    int32_t stale_ticks;       /* missed samples in a row -> STALE */
    int32_t invalid_ticks;     /* invalid samples in a row -> INVALID */
    int32_t range_ticks;       /* out-of-range samples in a row -> RANGE */
    int32_t stuck_ticks;       /* identical samples in a row -> STUCK */
    int32_t rate_ticks;        /* implausible-rate samples in a row -> RATE */
    int32_t est_ticks;         /* estimator out of band in a row -> EST_* */
    int32_t stop_ticks;        /* ticks without motion -> STOPPED */
    int32_t force_ticks;       /* force-tracking errors in a row -> FORCE */
    int32_t overrun_ticks;     /* overruns in a row -> OVERRUN */
    int32_t converge_ticks;    /* converged and in band this long -> ready to assist (in band:
                                * omega and amplitude as EST_OMEGA / EST_AMPL want them, the
                                * angle following the estimate as EST_TRACK wants it) */
    double angle_min_rad;      /* joint angle lower limit, rad */
    double angle_max_rad;      /* joint angle upper limit, rad */
    double rate_max_rad_s;     /* plausible angular rate bound, rad/s */
    double force_max_n;        /* load-cell force limit, N */
    double force_err_n;        /* force-tracking error bound, N */
    double omega_min_rad_s;    /* gait frequency band low, rad/s */
    double omega_max_rad_s;    /* gait frequency band high, rad/s */
    double amp_min_rad;        /* smallest first-harmonic amplitude of walking, rad */
    double stop_range_rad;     /* motion below this is "not moving", rad */
    int32_t track_window_ticks; /* window of EST_TRACK's statistic, ticks (>= GS_SUP_TRACK_BLOCKS) */
    double track_ratio;        /* EST_TRACK: unexplained motion RMS above this x the learnt amplitude, 1 */
    int32_t resume_after_stop; /* 1: STOPPED's fade keeps the operator's request (header) */
} gs_sup_params_t;

typedef struct {
    double angle_rad;          /* decoded angle, rad, NaN when invalid */
    double force_n;            /* decoded load-cell force, N, NaN when invalid */
    double force_cmd_n;        /* force set-point of the previous tick, N */
    double omega_rad_s;        /* estimator frequency, rad/s */
    double amplitude_rad;      /* estimator first-harmonic amplitude, rad */
    int32_t angle_fresh;       /* 1: an angle sample arrived for the previous SYNC */
    int32_t force_fresh;       /* 1: a force sample arrived for the previous SYNC */
    int32_t converged;         /* estimator converged flag */
    double theta_hat_rad;      /* the estimator's estimate of this tick's angle (gs_gait theta_hat), rad */
} gs_sup_joint_in_t;

typedef struct {
    double dt_s;               /* time since previous tick, s */
    uint32_t hb_rx_mask;       /* bit n: node n's heartbeat arrived this tick */
    uint32_t hb_op_mask;       /* bit n: node n last reported OPERATIONAL */
    uint32_t emcy_mask;        /* bit n: node n sent an EMCY with a non-zero code this tick */
    uint32_t emcy_code;        /* error code of the last such EMCY this tick */
    uint32_t spoof_rx;         /* frames received this tick on the controller's own ids */
    int32_t insole_fresh;      /* 1: insole frame arrived this tick */
    uint32_t bus_err_flags;    /* GS_CAN_ERR_* seen this tick */
    uint32_t overrun_run;      /* consecutive overruns so far */
    uint32_t cmd;              /* GS_CMD_* bits issued since the previous tick */
    double level_target;       /* support ratio requested by the operator, 1 */
    gs_sup_joint_in_t joints[GS_MAX_JOINTS]; /* per joint */
} gs_sup_input_t;

typedef struct {
    uint64_t tick;             /* tick of the event */
    int32_t kind;              /* GS_EV_* */
    int32_t from_state;        /* GS_SUP_* before */
    int32_t to_state;          /* GS_SUP_* after */
    int32_t joint;             /* joint index, -1 global */
    uint32_t fault;            /* GS_FAULT_* bit or GS_CMD_* bit */
    uint32_t reaction;         /* GS_REACT_* */
    double value;              /* offending value, or scale at a state change */
} gs_sup_event_t;

typedef struct {
    int32_t state;             /* GS_SUP_* */
    double scale;              /* torque scale in [0, 1] */
    double level;              /* support ratio in use, 1 */
    int32_t vent;              /* 1: valves must vent (safe stop) */
    int32_t ready;             /* 1: estimators converged by the criterion, no fault */
    int32_t assist_requested;  /* operator asked for assistance */
    int32_t resuming;          /* 1: the request was kept through STOPPED's fade (header) */
    uint32_t faults;           /* GS_FAULT_* active (any joint or global) */
    uint32_t faults_latched;   /* GS_FAULT_* since the last reset */
    uint32_t joint_faults[GS_MAX_JOINTS]; /* GS_FAULT_* active per joint */
    int32_t use_memory[GS_MAX_JOINTS]; /* 1: an input fault is active: feed the estimator NaN (run on memory) */
    int32_t n_events;          /* events in events[] this tick */
    gs_sup_event_t events[GS_SUP_MAX_EVENTS]; /* this tick's events */
} gs_sup_output_t;

#define GS_SUP_MOVE_BLOCKS 8
#define GS_SUP_TRACK_BLOCKS 8

/* EST_TRACK's window: per block the sums of the valid (angle, estimate) pairs and the
 * smallest amplitude (header: EST_TRACK). */
typedef struct {
    double sx[GS_SUP_TRACK_BLOCKS], sy[GS_SUP_TRACK_BLOCKS];    /* sum theta, theta_hat, rad */
    double sxx[GS_SUP_TRACK_BLOCKS], syy[GS_SUP_TRACK_BLOCKS]; /* sum theta^2, theta_hat^2, rad^2 */
    double sxy[GS_SUP_TRACK_BLOCKS];                            /* sum theta theta_hat, rad^2 */
    double amp_min[GS_SUP_TRACK_BLOCKS]; /* smallest amplitude in the block, rad */
    int32_t n[GS_SUP_TRACK_BLOCKS];      /* valid pairs per block */
    int32_t ticks[GS_SUP_TRACK_BLOCKS];  /* ticks per block (0: empty) */
    int32_t blk;               /* current block */
    int32_t age;               /* ticks into the current block */
    double ratio;              /* the statistic as of the last tick (unexplained RMS / amplitude), 1 */
} gs_sup_track_t;

typedef struct {
    double prev_angle;         /* previous valid angle, rad */
    double anchor_angle;       /* angle at the last motion, rad */
    int32_t have_prev;         /* prev_angle valid */
    double prev_age_s;         /* time since prev_angle was sampled, s */
    int32_t stale_run;         /* consecutive missing angle samples */
    int32_t fstale_run;        /* consecutive missing force samples */
    int32_t invalid_run;       /* consecutive invalid samples */
    int32_t range_run;         /* consecutive out-of-range angle samples */
    int32_t frange_run;        /* consecutive out-of-range force samples */
    int32_t finvalid_run;      /* consecutive invalid force samples */
    int32_t stuck_run;         /* ticks since the angle last changed */
    int32_t rate_run;          /* consecutive implausible rates */
    int32_t omega_run;         /* consecutive omega out of band */
    int32_t ampl_run;          /* consecutive amplitude collapses */
    int32_t still_run;         /* ticks without motion */
    int32_t force_run;         /* consecutive force-tracking errors */
    int32_t conv_run;          /* consecutive converged-and-in-band ticks */
    /* the motion window (STUCK, EST_*): the last stuck_ticks in GS_SUP_MOVE_BLOCKS blocks
     * of floor(stuck_ticks / GS_SUP_MOVE_BLOCKS) ticks, the angle's min and max per block */
    double move_min[GS_SUP_MOVE_BLOCKS], move_max[GS_SUP_MOVE_BLOCKS]; /* rad */
    int32_t move_cnt[GS_SUP_MOVE_BLOCKS]; /* valid samples per block (0: empty) */
    int32_t move_blk;          /* current block */
    int32_t move_age;          /* ticks into the current block */
    int32_t moving;            /* the window's range >= stop_range, as of the last tick */
    gs_sup_track_t track;      /* EST_TRACK's window */
    int32_t track_run;         /* consecutive ticks of unexplained motion (moving ones counted) */
} gs_sup_joint_state_t;

typedef struct {
    gs_sup_params_t p;         /* parameters (validated copy) */
    uint64_t tick;             /* ticks stepped */
    uint64_t boot_tick;        /* tick of the start or of the last operator reset */
    int32_t state;             /* GS_SUP_* */
    double scale;              /* torque scale, 1 */
    double fade_from;          /* scale when the fade started, 1 */
    double progress;           /* ramp / fade progress in [0, 1] */
    double level;              /* support ratio in use, 1 */
    int32_t assist_requested;  /* operator assist on */
    int32_t resuming;          /* the request kept through STOPPED's fade (header) */
    int32_t term;              /* SIGTERM fade requested */
    uint32_t faults;           /* active fault bits */
    uint32_t faults_latched;   /* latched fault bits */
    uint32_t node_seen_mask;   /* nodes whose heartbeat was ever seen */
    int64_t hb_last[GS_MAX_NODES]; /* tick of each node's last heartbeat (-1 never) */
    int32_t insole_stale_run;  /* ticks without an insole frame */
    int32_t miss_run;          /* deadlines missed in a row (overruns + skipped ticks) */
    gs_sup_joint_state_t j[GS_MAX_JOINTS]; /* per-joint detector state */
} gs_supervisor_t;

/* Validate params and start in WAITING. GS_OK or GS_E_PARAM. */
int gs_supervisor_init(gs_supervisor_t *s, const gs_sup_params_t *p);

/* One tick: detectors, state machine, torque scale (raised-cosine ramp/fade,
 * |dscale/dt| <= pi / (2 ramp_s or fade_s)). */
int gs_supervisor_step(gs_supervisor_t *s, const gs_sup_input_t *in, gs_sup_output_t *out);

/* Back to WAITING with no assistance requested; keeps params. */
void gs_supervisor_reset(gs_supervisor_t *s);

/* The reaction of one fault bit (GS_REACT_*), for a joint-level or valve-node fault. */
uint32_t gs_sup_reaction(uint32_t fault, int32_t valve_node);

/* Detection bound of one fault bit in ticks with these params (documentation and tests). */
int32_t gs_sup_bound_ticks(const gs_sup_params_t *p, uint32_t fault);

/* 1 in the states that command torque: ramp-in, assist, fade-out. */
int gs_sup_assisting(int32_t state);

/* 1 if an angle sample is one the estimator may learn from: finite, inside
 * [angle_min, angle_max], and at most rate_max from the previous finite sample of the
 * joint (prev_rad, age_s before this one; NaN: none yet) -- the per-sample tests of
 * RANGE and RATE, applied to this one sample. RANGE and RATE need range_ticks /
 * rate_ticks such samples in a row before use_memory is set (a fault needs evidence),
 * but each of them is already implausible: fed to the oscillators it pulls the phase by
 * the whole error (faultcheck: 0.134 rad a tick for an encoder reading its 300-deg
 * limit). The loop feeds the estimator NaN for them (gs_loop.c): the oscillators bridge
 * them on their memory. */
int gs_sup_angle_plausible(const gs_sup_params_t *p, double prev_rad, double age_s,
                           double angle_rad);

#endif
