/* GS_CDEF — the emulator's node engine: every emulated CAN node of the orthosis, the
 * fault schedule and the truth records in C, with batched frame I/O on a gs_can bus.
 *
 * The C twin of devices/emulator.py + nodes.py (the Python reference): NMT state
 * machines, heartbeats and EMCY; sensor nodes that answer each SYNC with a TPDO
 * (encoders, load cells, the insole gateway); valves with RPDO checks and watchdogs;
 * every fault type of devices/faults.py; the wearer (gs_emu_wearer.h) and the muscles
 * (gs_emu_muscle.h). Same random draws in the same order, same doubles, so one seed
 * gives the same frames and the same truth bytes on both paths (tests/devices/
 * test_emu_engine.py replays every scenario through both).
 *
 * Python (devices/engine.py) fills the parameters, boots the nodes, adds faults
 * (FaultSchedule's rules: pending by start_s, started / ended at each tick), drains
 * the events and truth records into the truth MCAP, and either
 * - calls gs_emu_handle / gs_emu_tick / gs_emu_housekeeping and sends the outbox
 *   itself (any python-can bus), or
 * - lets the serve loop run on a gs_can bus (unix: hub, socketcan:): wait, read every
 *   pending frame, handle them, send every answer, heartbeats and watchdogs each
 *   millisecond, free-run ticks. Either for a slice of wall time in the caller's
 *   thread (gs_emu_serve), or continuously in a thread of its own
 *   (gs_emu_serve_start / gs_emu_serve_stop), so that answers never wait for Python:
 *   Python then takes the events, truth records and counters with gs_emu_take every
 *   few milliseconds and writes the truth MCAP without holding anything.
 * Locking: the engine's lock (emu->lock) guards everything in gs_emu_t. Every public
 * function below takes it itself, except gs_emu_init (before anything else) and the
 * serve functions (which take it around each batch of frames and release it while they
 * wait on the bus). So Python can add, clear and start faults, take the truth and read
 * the status while the serve thread runs; it never holds the lock across a return to
 * Python (which could wait for the GIL). What the serve thread owns while it runs: the
 * bus (no gs_can_* call on it from elsewhere) and the outbox (no gs_emu_flush).
 * Times: now_s = CLOCK_MONOTONIC seconds (Python's time.monotonic); t_s = tick x
 * tick_s (emulator time).
 */
#ifndef GS_EMU_H
#define GS_EMU_H

#include <pthread.h>
#include <stdint.h>

#include "gs_can.h"
#include "gs_emu_muscle.h"
#include "gs_emu_rng.h"
#include "gs_emu_wearer.h"

#define GS_EMU_MAX_NODES 40
#define GS_EMU_MAX_MUSCLES 16
#define GS_EMU_MAX_FAULTS 512
#define GS_EMU_MAX_LATE 128            /* late fault: TPDOs held per node */
#define GS_EMU_OUTBOX 4096             /* frames queued between two sends */
#define GS_EMU_MAX_EVENTS 4096
/* truth records buffered for Python, 1.1 kB each at 7 nodes, 3.4 kB at 32, one a tick
 * by default: 2 s of them at 7 nodes, 1.2 s at 32, well over Python's worst lateness
 * (the serve thread does not wait for Python; a record that does not fit is dropped
 * and counted: truth_dropped) */
#define GS_EMU_TRUTH_BYTES 4194304
#define GS_EMU_TRUTH_RECORDS 2048
#define GS_EMU_MAX_TRUTH_FIELDS 192
#define GS_EMU_KEY_MAX 40
#define GS_EMU_MCAP_HEAD 31
#define GS_EMU_SERVE_POLL_NS 5000000   /* the serve thread looks at its stop flag this often */            /* MCAP Message record header before each truth JSON */

/* node kinds */
#define GS_EMU_ENCODER 1
#define GS_EMU_LOAD_CELL 2
#define GS_EMU_INSOLE 3
#define GS_EMU_VALVE 4

/* fault types: the order of devices/faults.py FAULT_TYPES (engine.py checks it) */
#define GS_EMU_F_SILENCE 0
#define GS_EMU_F_HEARTBEAT_LOSS 1
#define GS_EMU_F_STUCK 2
#define GS_EMU_F_INVALID 3
#define GS_EMU_F_OUT_OF_RANGE 4
#define GS_EMU_F_SPIKE 5
#define GS_EMU_F_NOISE_BURST 6
#define GS_EMU_F_DROP 7
#define GS_EMU_F_LATE 8
#define GS_EMU_F_WRONG_DLC 9
#define GS_EMU_F_BABBLING 10
#define GS_EMU_F_SLOW_VALVE 11
#define GS_EMU_F_LEAK 12
#define GS_EMU_F_OFFSET 13
#define GS_EMU_F_OFFSET_DRIFT 14
#define GS_EMU_F_CHATTER 15
#define GS_EMU_F_VIBRATION 16
#define GS_EMU_F_GAIN 17
#define GS_EMU_F_STUCK_VALVE 18
#define GS_EMU_F_BUS_ERROR 19
#define GS_EMU_F_WEARER_STOP 20
#define GS_EMU_N_FAULT_TYPES 21
#define GS_EMU_WEARER (-1)             /* fault target: the wearer */
#define GS_EMU_ALL (-2)                /* clear target: every node */

/* events for the truth log (/truth/nodes, /truth/faults) */
#define GS_EMU_EV_NMT 1                /* a = from, b = to */
#define GS_EMU_EV_EMCY 2               /* a = code, b = register, c = detail */
#define GS_EMU_EV_WATCHDOG_VENT 3      /* a = cause, x = silent_s */
#define GS_EMU_EV_WATCHDOG_REENABLED 4 /* a = cause */
#define GS_EMU_EV_BUS_ERROR 5          /* data[8] */
#define GS_EMU_EV_FAULT_START 6        /* fault = its id */
#define GS_EMU_EV_FAULT_END 7          /* fault = its id, x = end_s */
#define GS_EMU_CAUSE_RPDO_TIMEOUT 1
#define GS_EMU_CAUSE_CONTROLLER_HB 2

/* truth field sources (gs_emu_truth_field_t.src) */
#define GS_EMU_T_T_S 1
#define GS_EMU_T_TICK 2
#define GS_EMU_T_SYNC 3
#define GS_EMU_T_Q 4                   /* leg, index = joint */
#define GS_EMU_T_QD 5
#define GS_EMU_T_QDD 6
#define GS_EMU_T_PHASE 7               /* leg */
#define GS_EMU_T_STRIDE 8              /* leg: floor(p + 0.5 leg), integer */
#define GS_EMU_T_FREQ 9
#define GS_EMU_T_SPEED 10
#define GS_EMU_T_WALKING 11
#define GS_EMU_T_STANCE 12
#define GS_EMU_T_GRF 13                /* leg */
#define GS_EMU_T_COP 14                /* leg (null = no contact) */
#define GS_EMU_T_CONTACT 15            /* leg */
#define GS_EMU_T_CMD 16                /* index = muscle */
#define GS_EMU_T_SPOOL 17
#define GS_EMU_T_PRESSURE 18
#define GS_EMU_T_FORCE 19
#define GS_EMU_T_TORQUE 20
#define GS_EMU_T_DEV 21
#define GS_EMU_T_VENTED 22
#define GS_EMU_T_OFFSET 23             /* index = node */

#define GS_EMU_HB_BOOTUP 0
#define GS_EMU_HB_STOPPED 4
#define GS_EMU_HB_OPERATIONAL 5
#define GS_EMU_HB_PREOP 127

typedef struct {
    int32_t id;                    /* FaultSchedule id */
    int32_t node;                  /* node index, GS_EMU_WEARER */
    int32_t type;                  /* GS_EMU_F_* */
    int32_t state;                 /* 0 pending, 1 active, 2 over */
    double start_s, end_s;         /* emulator time; end_s may be +inf */
    double p[4];                   /* parameters, defaults resolved (engine.py _params) */
} gs_emu_fault_t;

typedef struct {
    int32_t n;                     /* SYNCs still to wait */
    int32_t len;
    uint8_t data[8];
} gs_emu_late_t;

typedef struct {
    /* parameters */
    int32_t kind;                  /* GS_EMU_ENCODER .. GS_EMU_VALVE */
    int32_t node_id;               /* CANopen node id */
    uint32_t hb_id, emcy_id, tpdo_id, rpdo_id;   /* frame ids */
    int32_t leg, joint;            /* encoder: what it measures */
    int32_t muscle;                /* load cell, valve: its muscle */
    int32_t divider;               /* sensor: answers every divider-th SYNC */
    int32_t dlc;                   /* sensor: TPDO length */
    double lsb_deg;                /* encoder: one count [deg] */
    double offset;                 /* encoder zero_offset_deg [deg], load cell offset_n [N] */
    double noise;                  /* load cell / insole noise sigma [N] */
    double threshold_n;            /* insole contact threshold [N] */
    double watchdog_s, hb_timeout_s;   /* valve */
    /* state */
    int32_t state;                 /* NMT state (heartbeat byte) */
    double next_hb;                /* wall time of the next heartbeat [s] */
    int32_t fault[GS_EMU_N_FAULT_TYPES];   /* active fault index per type, -1 none */
    int32_t n_faults;              /* types with an active fault */
    uint64_t emcy_sent, sent_tpdo;
    int32_t bus_error_ticks;
    uint8_t last_data[8];
    int32_t last_len;
    uint8_t stuck_data[8];
    int32_t stuck_len;             /* -1: None */
    int32_t n_late;
    gs_emu_late_t late[GS_EMU_MAX_LATE];
    int64_t sync_count, samples;
    double vib_t;
    double drift;                  /* offset_drift [deg | N] */
    int32_t latched;               /* valve: GS_EMU_CAUSE_* or 0 */
    int32_t has_counter, last_counter;
    int32_t has_valid;
    double last_valid;
    int32_t has_ctrl_hb;
    double last_ctrl_hb;
    uint64_t rpdo_ok, rpdo_bad;
} gs_emu_node_t;

typedef struct {
    int32_t kind;                  /* GS_EMU_EV_* */
    int32_t node;                  /* node index (-1: none) */
    int32_t a, b;
    uint32_t c;
    int32_t fault;                 /* fault id */
    double x;
    double t_s;                    /* emulator time when it was logged */
    int64_t tick;
    uint8_t data[8];
    int32_t stamped;               /* 1: t_s / tick set (the old path's drain points) */
    int64_t log_time_ns;           /* CLOCK_REALTIME when stamped: the truth record's log
                                    * time (not when Python took it out, up to DRAIN_S later) */
} gs_emu_event_t;

typedef struct {
    uint32_t can_id;               /* with CAN_ERR_FLAG for error frames */
    uint8_t len;
    uint8_t data[8];
} gs_emu_frame_t;

typedef struct {
    int32_t src;                   /* GS_EMU_T_* */
    int32_t leg, index;
    char key[GS_EMU_KEY_MAX];      /* "name": with quotes and colon */
} gs_emu_truth_field_t;

typedef struct {
    uint32_t offset, len;          /* the MCAP Message record (header + JSON) in truth_buf */
    int64_t log_time_ns;           /* CLOCK_REALTIME when made */
} gs_emu_truth_rec_t;

typedef struct {
    /* parameters */
    double tick_s;                 /* 1 / loop.rate_hz */
    int32_t truth_every;           /* 0: no truth records */
    int32_t free_run;              /* tick on the wall clock, ignore SYNC */
    uint32_t ctrl_hb_id;           /* the controller's heartbeat id */
    double hb_period_s;
    int32_t autostart;
    int32_t n_nodes;               /* sensors first, then valves (emulator.py's order) */
    gs_emu_node_t nodes[GS_EMU_MAX_NODES];
    int32_t n_muscles;
    gs_emu_muscle_t muscle[GS_EMU_MAX_MUSCLES];
    int32_t muscle_leg[GS_EMU_MAX_MUSCLES], muscle_joint[GS_EMU_MAX_MUSCLES];
    int32_t muscle_valve[GS_EMU_MAX_MUSCLES];   /* node index of its valve */
    gs_emu_wearer_t wearer;
    gs_emu_rng_t rng;              /* the nodes' shared generator */
    int32_t n_truth_fields;
    gs_emu_truth_field_t truth_fields[GS_EMU_MAX_TRUTH_FIELDS];
    /* state */
    int64_t tick;                  /* ticks since start */
    double t_s;                    /* tick * tick_s */
    int32_t has_last_sync, last_sync;
    double next_tick_s, next_hk_s; /* free run / housekeeping, wall clock */
    int32_t n_faults;
    gs_emu_fault_t faults[GS_EMU_MAX_FAULTS];
    int32_t n_pending, n_active;
    int32_t pending[GS_EMU_MAX_FAULTS], active[GS_EMU_MAX_FAULTS];   /* fault indices */
    int32_t n_out;
    gs_emu_frame_t out[GS_EMU_OUTBOX];
    int32_t n_events, n_stamped;
    gs_emu_event_t events[GS_EMU_MAX_EVENTS];
    uint16_t truth_channel;        /* MCAP channel id of /truth/tick */
    uint32_t truth_seq;            /* its next message sequence number */
    int32_t n_truth;
    uint32_t truth_used;
    gs_emu_truth_rec_t truth[GS_EMU_TRUTH_RECORDS];
    char truth_buf[GS_EMU_TRUTH_BYTES];
    /* counters (Emulator.stats) */
    uint64_t n_sync, sync_gaps, send_errors, sent, rx, foreign_sync;
    uint64_t out_dropped, events_dropped, truth_dropped;
    uint64_t sync_late;            /* SYNCs answered > tick_s after they reached the bus socket */
    double sync_lag_max_s;         /* the longest of those lags (serve loop) [s] */
    gs_emu_event_t event_sink;     /* where an event goes when events[] is full */
    /* the serve thread (gs_emu_serve_start) */
    pthread_mutex_t lock;          /* guards all of the above (priority inheritance) */
    int32_t lock_ready;            /* 1: lock initialised (gs_emu_init) */
    int32_t serve_state;           /* 0 none, 1 running, 2 ended (rc in serve_rc), to be joined */
    int32_t serve_stop;            /* 1: asked to end (gs_emu_serve_stop) */
    int32_t serve_rc;              /* what the serve loop returned: 0 or a gs_err_t */
    int64_t serve_max_ticks;       /* the thread ends when tick reaches it (< 0: no limit) */
    int32_t serve_fifo;            /* the thread's SCHED_FIFO priority, 0: the caller's policy */
    gs_can_bus_t *serve_bus;       /* the bus it serves (its own while it runs) */
    pthread_t serve_thread;
} gs_emu_t;

/* The counters and the state Python reports (stats, the `truth` command), one
 * consistent copy (gs_emu_status). */
typedef struct {
    double t_s;                    /* emulator time [s] */
    int64_t tick;
    uint64_t n_sync, sync_gaps, send_errors, sent, rx, foreign_sync;
    uint64_t out_dropped, events_dropped, truth_dropped;
    uint64_t sync_late;
    double sync_lag_max_s;
    double phase_rad[GS_EMU_LEGS]; /* the wearer's gait phase per leg [rad] */
    double freq_hz;                /* its stride frequency [Hz] */
    double stance;                 /* stance fraction */
    int32_t walking;               /* 1: walking */
    int32_t serve_state;           /* as gs_emu_t.serve_state */
} gs_emu_status_t;

/* What gs_emu_take copies out for Python (a Python-owned buffer): the stamped events,
 * the truth records and the status, consumed in the engine. */
typedef struct {
    int32_t n_events;
    gs_emu_event_t events[GS_EMU_MAX_EVENTS];
    int32_t n_truth;
    uint32_t truth_used;           /* bytes of truth_buf in use */
    gs_emu_truth_rec_t truth[GS_EMU_TRUTH_RECORDS];
    char truth_buf[GS_EMU_TRUTH_BYTES];
    gs_emu_status_t status;
} gs_emu_take_t;

/* After the parameters (nodes, muscles, wearer, truth fields) are set: checks them,
 * initialises the wearer, the muscles and the lock and clears the state. GS_OK,
 * GS_E_PARAM, or GS_E_STATE while the serve thread runs. */
int gs_emu_init(gs_emu_t *emu);
/* Power on every node (boot-up heartbeat, NMT state) and stagger the heartbeats. */
void gs_emu_boot(gs_emu_t *emu, double now_s);
/* Dispatch one received frame (SYNC, valve RPDO, controller heartbeat, NMT). */
void gs_emu_handle(gs_emu_t *emu, uint32_t can_id, const uint8_t *data, int len, double now_s);
/* One tick (free run, or one SYNC with counter sync). */
void gs_emu_tick(gs_emu_t *emu, int sync);
/* Heartbeats and valve watchdogs at wall time now_s. */
void gs_emu_housekeeping(gs_emu_t *emu, double now_s);
/* Add a fault (pending until its start_s); returns its index or GS_E_RANGE. */
int gs_emu_fault_add(gs_emu_t *emu, const gs_emu_fault_t *f);
/* Start and end faults due at the current t_s (FaultSchedule.update). */
void gs_emu_fault_update(gs_emu_t *emu);
/* End now every active fault of node (or GS_EMU_WEARER, GS_EMU_ALL) and drop its
 * pending ones (FaultSchedule.clear). */
void gs_emu_fault_clear(gs_emu_t *emu, int node);
/* Stamp the unstamped events with the current t_s and tick (a drain point). */
void gs_emu_stamp_events(gs_emu_t *emu);
/* Drop the first n events / truth records (Python has written them). */
void gs_emu_events_consumed(gs_emu_t *emu, int n);
void gs_emu_truth_consumed(gs_emu_t *emu);
/* Send the outbox on bus (all of it, in order); returns frames sent or a gs_err_t
 * (GS_E_CLOSED, GS_E_IO) when the bus failed, GS_E_STATE while the serve thread runs. */
int gs_emu_flush(gs_emu_t *emu, gs_can_bus_t *bus);
/* Serve bus until CLOCK_MONOTONIC until_ns, or earlier when events or truth records
 * wait for Python, or tick reaches max_ticks (< 0: no limit), in the caller's thread.
 * Returns 0, or a gs_err_t from the bus (the hub went away: GS_E_CLOSED), GS_E_STATE
 * while the serve thread runs. */
int gs_emu_serve(gs_emu_t *emu, gs_can_bus_t *bus, uint64_t until_ns, int64_t max_ticks);
/* Start the serve loop in a thread of its own (all signals blocked in it): it serves
 * bus until gs_emu_serve_stop, until tick reaches max_ticks (< 0: no limit), or until
 * the bus fails (then it ends with that gs_err_t: GS_E_CLOSED when the hub went away).
 * It never waits for Python: events or truth records that do not fit are dropped and
 * counted. rt_priority 1..99: the thread alone runs SCHED_FIFO at it (the nodes are
 * hardware nobody delays; Python's thread stays below them), when permitted, else it
 * keeps the caller's policy (serve_fifo says which); 0: the caller's policy. GS_OK,
 * GS_E_PARAM (rt_priority), GS_E_STATE (already started), GS_E_IO (pthread_create;
 * errno). */
int gs_emu_serve_start(gs_emu_t *emu, gs_can_bus_t *bus, int64_t max_ticks, int rt_priority);
/* 1 while the serve thread runs, 0 when it has ended or was never started. */
int gs_emu_serve_running(gs_emu_t *emu);
/* Ask the serve thread to end (it sees that within GS_EMU_SERVE_POLL_NS), join it and
 * return what its loop returned (0 when stopped, or the bus's gs_err_t); GS_OK when
 * none was started. */
int gs_emu_serve_stop(gs_emu_t *emu);
/* Copy the stamped events, the truth records and the status into out and mark them
 * consumed, under the lock (a few us); Python writes them out afterwards. */
void gs_emu_take(gs_emu_t *emu, gs_emu_take_t *out);
/* The status alone. */
void gs_emu_status(gs_emu_t *emu, gs_emu_status_t *out);

#endif
