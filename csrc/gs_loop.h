/* GS_CDEF — the real-time loop: a pthread started by the C core that runs the
 * controller at a fixed tick on absolute deadlines (clock_nanosleep CLOCK_MONOTONIC
 * TIMER_ABSTIME). Per tick k:
 *   drain received frames -> decode (gs_protocol) -> estimators with tick k-1's
 *   process data (gs_gait) -> supervise (gs_supervisor) -> assist (gs_assist) ->
 *   encode -> send SYNC + valve RPDOs (+ controller heartbeat, NMT START while
 *   waiting for nodes) -> push the tick record, frame and event records into rings.
 * It never calls Python, never allocates, never blocks except on its timer; all
 * signals are blocked in it. A late wake-up keeps the schedule: the ticks whose
 * deadlines passed are skipped and counted (tick index, SYNC counter and the
 * estimators' dt advance by 1 + skipped), never run twice, never burst. Python sets
 * commands through atomics (gs_loop_command, gs_loop_set_level) and drains the rings
 * in batches (gs_loop_pop_*). When the bus goes away (the hub stopped: BUS_OFF, a
 * latched safe stop), the loop tries a non-blocking rejoin (gs_can_rejoin: socket,
 * connect, hello) every GS_LOOP_REJOIN_NS and ticks on meanwhile; an operator reset
 * after the bus is back starts over from waiting for nodes. The loop object is
 * opaque (C11 atomics, pthread): allocate gs_loop_sizeof() bytes, zeroed. */
#ifndef GS_LOOP_H
#define GS_LOOP_H

#include <stddef.h>
#include <stdint.h>

#include "gs_error.h"
#include "gs_limits.h"
#include "gs_assist.h"
#include "gs_gait.h"
#include "gs_protocol.h"
#include "gs_supervisor.h"
#include "gs_switch.h"
#include "gs_tick.h"

typedef struct gs_loop gs_loop_t;

#define GS_LOOP_REJOIN_NS 100000000   /* rejoin a bus that went away this often, ns */

typedef struct {
    char url[128];             /* bus URL ("unix:PATH", "socketcan:IFNAME") */
    int64_t tick_ns;           /* tick period, ns */
    int64_t phase_ns;          /* deadlines at k * tick_ns + phase_ns on CLOCK_MONOTONIC, ns,
                                  0..tick_ns-1 (-1: every tick_ns from start-up) */
    int32_t priority;          /* SCHED_FIFO priority (0: do not ask) */
    int32_t cpu;               /* CPU to pin the thread to (-1: none) */
    int32_t lock_memory;       /* 1: mlockall(MCL_CURRENT | MCL_FUTURE) */
    int32_t n_joints;          /* joints, 1..GS_MAX_JOINTS */
    int32_t joint_side[GS_MAX_JOINTS]; /* leg of each joint: GS_SIDE_LEFT / GS_SIDE_RIGHT */
    int32_t hb_period_ticks;   /* controller heartbeat period, ticks */
    int32_t nmt_period_ticks;  /* NMT START repeat period while waiting for nodes, ticks */
    int32_t log_frames;        /* 1: push every frame into the frame ring */
    uint32_t tick_ring;        /* tick ring capacity, power of two <= GS_MAX_TICK_RING */
    uint32_t frame_ring;       /* frame ring capacity, power of two <= GS_MAX_FRAME_RING */
    uint32_t event_ring;       /* event ring capacity, power of two <= GS_MAX_EVENT_RING */
    gs_protocol_nodes_t nodes; /* node ids */
    gs_gait_params_t gait[GS_MAX_JOINTS]; /* estimator per joint ([estimator] + [estimator.JOINT]) */
    gs_assist_params_t assist[GS_MAX_JOINTS]; /* assistance per joint */
    gs_sup_params_t sup;       /* supervisor */
    double switch_fade_s;      /* cross-fade of a runtime parameter change (gs_switch), s */
} gs_loop_params_t;

typedef struct {
    uint64_t ticks;            /* tick index reached (advances while the loop runs) */
    uint64_t executed;         /* ticks executed */
    uint64_t overruns;         /* ticks whose work ended after the next deadline */
    uint64_t skipped;          /* ticks skipped after late wake-ups */
    uint64_t tick_dropped;     /* tick records dropped (ring full) */
    uint64_t frame_dropped;    /* frame records dropped (ring full) */
    uint64_t event_dropped;    /* event records dropped (ring full) */
    int64_t max_latency_ns;    /* largest wake-up latency, ns */
    int32_t running;           /* 1 while the thread runs */
    int32_t state;             /* supervisor state of the last tick */
    int32_t rt_ok;             /* 1: SCHED_FIFO granted */
    int32_t rt_errno;          /* errno of the refused SCHED_FIFO request (0: none) */
    int32_t mlock_ok;          /* 1: mlockall succeeded */
    int32_t mlock_errno;       /* errno of the refused mlockall (0: none) */
    int32_t affinity_errno;    /* errno of a refused CPU pinning (0: none) */
    int32_t exit_reason;       /* 0 running / stopped by gs_loop_stop, else a gs_err_t */
    uint32_t param_changes;    /* parameter changes (gs_loop_set_params) applied */
    uint64_t param_tick;       /* tick whose step first used the last change */
    uint32_t fading_mask;      /* bit j: joint j's assistance is cross-fading (gs_switch) */
    uint32_t vent_mask;        /* bit j: joint j's valve vented for a tare (gs_loop_set_vent) */
} gs_loop_status_t;

/* The RT thread's name (ps -L, top -H, /proc/PID/task/TID/comm); gaitsync.rtloop
 * RT_THREAD_NAME. */
#define GS_LOOP_THREAD_NAME "gaitsync-rt"

/* Bytes to allocate for one gs_loop_t (zeroed). */
size_t gs_loop_sizeof(void);

/* Validate params, initialise every object, open the bus. Not started yet.
 * GS_OK, GS_E_PARAM / GS_E_RANGE (params), GS_E_URL / GS_E_IO (bus). */
int gs_loop_init(gs_loop_t *loop, const gs_loop_params_t *p);

/* Start the RT thread (all signals blocked in it). GS_OK, GS_E_STATE, GS_E_IO. */
int gs_loop_start(gs_loop_t *loop);

/* Stop and join the thread (idempotent). Vents the valves once on the way out. */
int gs_loop_stop(gs_loop_t *loop);

/* Close the bus (after stop). */
void gs_loop_close(gs_loop_t *loop);

/* Queue GS_CMD_* bits for the next tick (atomic OR). */
void gs_loop_command(gs_loop_t *loop, uint32_t cmd);

/* Set the support ratio target (atomic). */
void gs_loop_set_level(gs_loop_t *loop, double level);

/* Sensor offsets of joint j (calibration), subtracted from every decoded sample from
 * the next tick on (atomic): encoder angle - angle_offset_rad, load cell - force_offset_n.
 * The logged meas_angle_rad / force_n are the corrected values; /can/rx keeps the raw. */
void gs_loop_set_offsets(gs_loop_t *loop, int32_t joint, double angle_offset_rad,
                         double force_offset_n);

/* Vent the valves of the joints in mask (bit j) for a load-cell tare, from the next
 * tick on (atomic; 0 ends it). Honoured only while the supervisor is not assisting
 * (waiting, learning, transparent, safe stop): once it ramps in, the valves follow
 * the assistance again and the status shows the mask cleared. */
void gs_loop_set_vent(gs_loop_t *loop, uint32_t mask);

/* Post a parameter change for the next tick: the joints in joint_mask take assist[j]
 * through a cross-fade (gs_switch), and, when gait is not NULL, every joint's
 * estimator takes its no-re-learning gains (gs_switch_gait_gains). Parameters are
 * checked here (GS_E_PARAM / GS_E_RANGE, nothing posted). GS_E_STATE while the
 * previous change is not yet taken or a joint still cross-fades. The status's
 * param_changes / param_tick tell when it was applied. */
int gs_loop_set_params(gs_loop_t *loop, uint32_t joint_mask, const gs_assist_params_t *assist,
                       const gs_gait_params_t *gait);

/* Snapshot of the counters and flags. */
void gs_loop_status(gs_loop_t *loop, gs_loop_status_t *out);

/* Drain up to max records (one call copies many). Return the number copied. */
size_t gs_loop_pop_ticks(gs_loop_t *loop, gs_tick_t *out, size_t max);
size_t gs_loop_pop_frames(gs_loop_t *loop, gs_frame_rec_t *out, size_t max);
size_t gs_loop_pop_events(gs_loop_t *loop, gs_event_t *out, size_t max);

/* Run n ticks synchronously in the caller's thread without sleeping (tests and
 * benchmarks of the per-tick work; not while the thread runs). GS_OK or GS_E_STATE. */
int gs_loop_run_ticks(gs_loop_t *loop, uint64_t n);

#endif
