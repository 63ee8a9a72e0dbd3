/* The real-time loop (see gs_loop.h). */
#include "gs_loop.h"

#include <errno.h>
#include <math.h>
#include <pthread.h>
#include <sched.h>
#include <signal.h>
#include <stdatomic.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/prctl.h>
#include <time.h>

#include "gs_can.h"
#include "gs_ring.h"
#include "gs_ring_impl.h"

#define PREFAULT_STACK 65536

struct gs_loop {
    gs_loop_params_t p;                   /* parameters (validated copy) */
    gs_can_bus_t bus;                     /* the open bus */
    gs_protocol_t proto;                  /* codec with the configured ids */
    gs_gait_t gait[GS_MAX_JOINTS];        /* estimators */
    gs_gait_out_t gout[GS_MAX_JOINTS];    /* estimator outputs of the last tick */
    gs_assist_t assist[GS_MAX_JOINTS];    /* assistance */
    gs_assist_output_t aout[GS_MAX_JOINTS]; /* assistance outputs of the last tick */
    gs_switch_t sw[GS_MAX_JOINTS];        /* bumpless parameter switch per joint */
    gs_assist_params_t req_assist[GS_MAX_JOINTS]; /* posted change: assist params */
    gs_gait_params_t req_gait;            /* posted change: estimator gains */
    uint32_t req_mask;                    /* posted change: joints whose assist changes */
    int32_t req_gait_set;                 /* posted change: 1 if the gains change */
    uint32_t param_changes_n;             /* changes applied */
    gs_supervisor_t sup;                  /* supervisor */
    gs_sup_input_t sin;                   /* supervisor input being built */
    gs_sup_output_t sout;                 /* supervisor output of the last tick */
    double angle[GS_MAX_JOINTS];          /* last decoded angle, rad */
    double force[GS_MAX_JOINTS];          /* last decoded force, N */
    double grf[2];                        /* last insole force per side, N (NaN: none yet) */
    double prev_angle[GS_MAX_JOINTS];     /* previous finite angle sample, rad (NaN: none) */
    double prev_age_s[GS_MAX_JOINTS];     /* its age, s (gs_sup_angle_plausible) */
    int32_t contact[2];                   /* last insole contact per side (-1: unknown) */
    uint32_t hb_op_mask;                  /* nodes last reporting OPERATIONAL */
    uint32_t emcy_mask;                   /* nodes that sent a non-zero EMCY this tick */
    uint32_t emcy_code;                   /* the last such EMCY's error code */
    uint32_t spoof_rx;                    /* frames received this tick on our own ids */
    int bus_gone;                         /* the hub went away: rejoin every GS_LOOP_REJOIN_NS */
    int32_t prev_state;                   /* supervisor state of the last tick (first: WAITING) */
    uint64_t rejoin_ns;                   /* when the last rejoin was tried, CLOCK_MONOTONIC ns */
    uint64_t index;                       /* index of the next tick */
    uint64_t executed_n;                  /* ticks executed */
    uint64_t overruns_n;                  /* overruns */
    uint64_t skipped_n;                   /* skipped ticks */
    uint32_t overrun_run;                 /* consecutive overruns */
    uint8_t sync_counter;                 /* last SYNC counter sent */
    uint8_t valve_counter[GS_MAX_JOINTS]; /* last RPDO counter per joint */
    uint64_t t_prev_exec;                 /* wake-up of the previous executed tick, ns */
    gs_tick_t rec;                        /* the tick record being built */
    gs_frame_rec_t frec;                  /* a frame record being built */
    gs_event_t erec;                      /* an event record being built */
    struct gs_ring tick_ring;             /* tick records -> Python */
    struct gs_ring frame_ring;            /* frame records -> Python */
    struct gs_ring event_ring;            /* event records -> Python */
    gs_tick_t tick_buf[GS_MAX_TICK_RING];         /* tick ring storage */
    gs_frame_rec_t frame_buf[GS_MAX_FRAME_RING];  /* frame ring storage */
    gs_event_t event_buf[GS_MAX_EVENT_RING];      /* event ring storage */
    pthread_t thread;                     /* the RT thread */
    int started;                          /* thread created and not joined */
    int bus_open;                         /* bus open */
    _Atomic uint32_t cmd;                 /* GS_CMD_* bits from Python */
    _Atomic uint64_t level_bits;          /* support ratio target (double bits) */
    _Atomic int running;                  /* 1 while the thread should run */
    _Atomic int alive;                    /* 1 while the thread runs */
    _Atomic uint64_t a_ticks;             /* published tick index */
    _Atomic uint64_t a_executed;          /* published executed count */
    _Atomic uint64_t a_overruns;          /* published overruns */
    _Atomic uint64_t a_skipped;           /* published skipped */
    _Atomic int64_t a_max_latency;        /* published max latency, ns */
    _Atomic int a_state;                  /* published supervisor state */
    _Atomic int exit_reason;              /* why the thread ended */
    _Atomic int req_posted;               /* 1: req_* written by Python, not yet taken */
    _Atomic uint32_t a_param_changes;     /* published changes applied */
    _Atomic uint64_t a_param_tick;        /* published tick of the last change */
    _Atomic uint32_t a_fading;            /* published mask of joints cross-fading */
    _Atomic uint32_t vent_req;            /* tare vent mask from Python */
    _Atomic uint32_t a_vent;              /* published vent mask in force */
    _Atomic uint64_t offset_bits[GS_MAX_JOINTS][2]; /* angle (rad), force (N) offsets (double bits) */
    int rt_ok, rt_errno, mlock_ok, mlock_errno, affinity_errno; /* start-up results */
};

size_t gs_loop_sizeof(void) { return sizeof(struct gs_loop); }

static uint64_t now_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000000ull + (uint64_t)ts.tv_nsec;
}

static uint64_t dbits(double x)
{
    uint64_t b;
    memcpy(&b, &x, sizeof b);
    return b;
}

static double bitsd(uint64_t b)
{
    double x;
    memcpy(&x, &b, sizeof x);
    return x;
}

static int pow2_le(uint32_t n, uint32_t max) { return n >= 2 && n <= max && !(n & (n - 1)); }

int gs_loop_init(gs_loop_t *L, const gs_loop_params_t *p)
{
    int rc;
    if (!L || !p)
        return GS_E_PARAM;
    if (p->tick_ns < 100000 || p->tick_ns > 100000000 || p->n_joints < 1 ||
        p->n_joints > GS_MAX_JOINTS || p->hb_period_ticks < 1 || p->nmt_period_ticks < 1 ||
        p->priority < 0 || p->priority > 99 || p->sup.n_joints != p->n_joints ||
        p->phase_ns < -1 || p->phase_ns >= p->tick_ns)
        return GS_E_PARAM;
    if (!pow2_le(p->tick_ring, GS_MAX_TICK_RING) || !pow2_le(p->frame_ring, GS_MAX_FRAME_RING) ||
        !pow2_le(p->event_ring, GS_MAX_EVENT_RING))
        return GS_E_RANGE;
    for (int j = 0; j < p->n_joints; j++) {
        if (p->joint_side[j] != GS_SIDE_LEFT && p->joint_side[j] != GS_SIDE_RIGHT)
            return GS_E_PARAM;
        for (int k = 0; k < j; k++)
            if (p->joint_side[k] == p->joint_side[j])
                return GS_E_PARAM;
    }
    memset(L, 0, sizeof(*L));
    L->p = *p;
    L->p.url[sizeof L->p.url - 1] = 0;
    if ((rc = gs_protocol_init(&L->proto, &p->nodes)) != GS_OK)
        return rc;
    for (int j = 0; j < p->n_joints; j++) {
        if ((rc = gs_gait_init(&L->gait[j], &p->gait[j])) != GS_OK)
            return rc;
        if ((rc = gs_assist_init(&L->assist[j], &p->assist[j])) != GS_OK)
            return rc;
        if ((rc = gs_switch_init(&L->sw[j], p->switch_fade_s)) != GS_OK)
            return rc;
        L->angle[j] = L->force[j] = L->prev_angle[j] = NAN;
    }
    if ((rc = gs_supervisor_init(&L->sup, &p->sup)) != GS_OK)
        return rc;
    L->grf[0] = L->grf[1] = NAN;
    L->contact[0] = L->contact[1] = -1;
    gs_ring_init(&L->tick_ring, L->tick_buf, sizeof(gs_tick_t), p->tick_ring);
    gs_ring_init(&L->frame_ring, L->frame_buf, sizeof(gs_frame_rec_t), p->frame_ring);
    gs_ring_init(&L->event_ring, L->event_buf, sizeof(gs_event_t), p->event_ring);
    double level = 0.0;
    uint64_t bits;
    memcpy(&bits, &level, sizeof bits);
    atomic_store(&L->level_bits, bits);
    if ((rc = gs_can_open(&L->bus, L->p.url, NULL, 0, 0)) != GS_OK)
        return rc;
    L->bus_open = 1;
    return GS_OK;
}

static void log_frame(gs_loop_t *L, const struct can_frame *f, uint64_t t_ns, uint8_t dir)
{
    if (!L->p.log_frames)
        return;
    gs_frame_rec_t *r = &L->frec;
    r->t_ns = t_ns;
    r->tick = L->rec.tick;
    r->can_id = f->can_id;
    r->dir = dir;
    r->len = f->len > 8 ? 8 : f->len;
    memcpy(r->data, f->data, 8);
    r->pad[0] = r->pad[1] = 0;
    gs_ring_push(&L->frame_ring, r);
}

static void send_frame(gs_loop_t *L, const struct can_frame *f)
{
    int rc = gs_can_write(&L->bus, f);
    if (rc == GS_OK) {
        L->rec.tx_count++;
        log_frame(L, f, now_ns(), 1);
    }
}

/* Supervisor node index of a GS_NODE_* (controller excluded): enc L/R, load L/R,
 * valve L/R, insole -> bits 0..6. */
static uint32_t node_bit(int node) { return node >= 1 && node <= 7 ? 1u << (node - 1) : 0; }

static void drain(gs_loop_t *L, int32_t *angle_fresh, int32_t *force_fresh, int32_t *insole_fresh,
                  uint32_t *hb_rx, uint32_t *bus_err)
{
    gs_can_rx_t rx;
    gs_pd_t pd;
    for (int i = 0; i < GS_MAX_RX_PER_TICK; i++) {
        int rc = gs_can_read(&L->bus, &rx);
        if (rc == 0)
            break;
        if (rc < 0) {
            if (rc == GS_E_CLOSED) {
                *bus_err |= GS_CAN_ERR_PEER_GONE;
                L->bus_gone = 1;
            }
            else
                *bus_err |= GS_CAN_ERR_OTHER;
            break;
        }
        L->rec.rx_count++;
        log_frame(L, &rx.frame, rx.t_ns, 0);
        if (gs_protocol_is_own_id(&L->proto, &rx.frame)) {
            L->spoof_rx++;            /* someone else sends on our ids (SPOOF) */
            continue;
        }
        if (gs_protocol_decode(&L->proto, &rx.frame, &pd) != 1)
            continue;
        switch (pd.kind) {
        case GS_MSG_ENC:
        case GS_MSG_LOAD:
            for (int j = 0; j < L->p.n_joints; j++) {
                if (L->p.joint_side[j] != pd.side)
                    continue;
                /* calibration offsets (NaN, an invalid sample, stays NaN) */
                int k = pd.kind == GS_MSG_ENC ? 0 : 1;
                double off = bitsd(atomic_load_explicit(&L->offset_bits[j][k], memory_order_relaxed));
                if (k == 0) {
                    L->angle[j] = pd.value - off;
                    angle_fresh[j] = 1;
                } else {
                    L->force[j] = pd.value - off;
                    force_fresh[j] = 1;
                }
            }
            break;
        case GS_MSG_INSOLE:
            for (int s = 0; s < 2; s++) {
                L->grf[s] = pd.force_n[s];
                L->contact[s] = pd.contact[s];
            }
            *insole_fresh = 1;
            break;
        case GS_MSG_EMCY:
            if (pd.emcy_code != 0) {      /* 0x0000 is "error reset", not an error */
                L->emcy_mask |= node_bit(pd.node);
                L->emcy_code = pd.emcy_code;
            }
            break;
        case GS_MSG_HB: {
            uint32_t bit = node_bit(pd.node);
            *hb_rx |= bit;
            if (pd.nmt_state == GS_NMT_STATE_OPERATIONAL)
                L->hb_op_mask |= bit;
            else
                L->hb_op_mask &= ~bit;
            break;
        }
        default:
            break;
        }
    }
    *bus_err |= L->bus.err_flags;
    L->bus.err_flags = 0;
}

static void push_events(gs_loop_t *L, uint64_t t_wake)
{
    for (int i = 0; i < L->sout.n_events; i++) {
        const gs_sup_event_t *e = &L->sout.events[i];
        gs_event_t *r = &L->erec;
        r->tick = L->rec.tick;
        r->t_ns = t_wake;
        r->kind = e->kind;
        r->from_state = e->from_state;
        r->to_state = e->to_state;
        r->joint = e->joint;
        r->fault = e->fault;
        r->reaction = e->reaction;
        r->value = e->value;
        gs_ring_push(&L->event_ring, r);
    }
}

/* Take a parameter change posted by gs_loop_set_params (checked there). */
static void take_params(gs_loop_t *L)
{
    if (!atomic_load_explicit(&L->req_posted, memory_order_acquire))
        return;
    for (int j = 0; j < L->p.n_joints; j++)
        if ((L->req_mask >> j) & 1u)
            gs_switch_start(&L->sw[j], &L->assist[j], &L->req_assist[j]);
    if (L->req_gait_set) {
        for (int j = 0; j < L->p.n_joints; j++) {
            gs_switch_gait_gains(&L->gait[j], &L->req_gait);
            gs_switch_merge_gains(&L->p.gait[j], &L->req_gait);
        }
    }
    L->param_changes_n++;
    atomic_store_explicit(&L->a_param_tick, L->index, memory_order_relaxed);
    atomic_store_explicit(&L->a_param_changes, L->param_changes_n, memory_order_relaxed);
    atomic_store_explicit(&L->req_posted, 0, memory_order_release);
}

/* One tick of work (see gs_loop.h); t_sched is the deadline slept to. */
static void tick_once(gs_loop_t *L, uint64_t t_sched, uint64_t t_wake, uint32_t skipped_now)
{
    const gs_loop_params_t *p = &L->p;
    gs_tick_t *rec = &L->rec;
    double dt = (double)p->tick_ns * 1e-9 * (double)(1 + skipped_now);
    int32_t angle_fresh[GS_MAX_JOINTS] = {0}, force_fresh[GS_MAX_JOINTS] = {0};
    int32_t insole_fresh = 0;
    uint32_t hb_rx = 0, bus_err = 0;

    L->emcy_mask = L->emcy_code = L->spoof_rx = 0;
    L->index += skipped_now;
    memset(rec, 0, sizeof *rec);
    rec->tick = L->index;
    rec->t_sched_ns = t_sched;
    rec->t_wake_ns = t_wake;
    rec->latency_ns = (int64_t)(t_wake - t_sched);
    rec->skipped_now = skipped_now;
    rec->dt_s = dt;
    rec->n_joints = p->n_joints;

    /* 0. slow path: the hub went away; a non-blocking reconnect now and then (the
     * supervisor is in a latched safe stop meanwhile: BUS_OFF) */
    if (L->bus_gone && t_wake - L->rejoin_ns >= GS_LOOP_REJOIN_NS) {
        L->rejoin_ns = t_wake;
        if (gs_can_rejoin(&L->bus) == GS_OK)
            L->bus_gone = 0;
        else
            bus_err |= GS_CAN_ERR_PEER_GONE;
    }

    /* 1. receive the answers to the previous SYNC */
    drain(L, angle_fresh, force_fresh, &insole_fresh, &hb_rx, &bus_err);
    double angle[GS_MAX_JOINTS], force[GS_MAX_JOINTS];   /* this tick's samples, NaN if none */
    for (int j = 0; j < p->n_joints; j++) {
        angle[j] = angle_fresh[j] ? L->angle[j] : NAN;
        force[j] = force_fresh[j] ? L->force[j] : NAN;
    }

    /* 2. a posted parameter change takes effect before this tick's estimators */
    take_params(L);

    /* estimators, fed tick k-1's process data (NaN: run on the oscillators' memory):
     * nothing while the joint has an input fault, nor a sample the range or rate test
     * already rejects before its run is a fault (gs_sup_angle_plausible) */
    for (int j = 0; j < p->n_joints; j++) {
        int side = p->joint_side[j];
        L->prev_age_s[j] += dt;
        const int plausible = gs_sup_angle_plausible(&p->sup, L->prev_angle[j],
                                                     L->prev_age_s[j], angle[j]);
        if (isfinite(angle[j])) {             /* the supervisor's RATE reference too */
            L->prev_angle[j] = angle[j];
            L->prev_age_s[j] = 0.0;
        }
        double theta = L->sout.use_memory[j] || !plausible ? NAN : angle[j];
        double ev = L->grf[side];
        gs_gait_step(&L->gait[j], theta, ev, dt, &L->gout[j]);
        gs_tick_joint_t *tj = &rec->joints[j];
        tj->meas_angle_rad = angle[j];
        tj->force_n = force[j];
        tj->grf_n = L->grf[side];
        tj->fed_angle_rad = theta;
        tj->fed_ev = ev;
        tj->fed_dt_s = dt;
        tj->contact = L->contact[side];
    }

    /* 3. supervise */
    gs_sup_input_t *in = &L->sin;
    uint64_t bits = atomic_load_explicit(&L->level_bits, memory_order_relaxed);
    memcpy(&in->level_target, &bits, sizeof bits);
    in->dt_s = dt;
    in->hb_rx_mask = hb_rx;
    in->hb_op_mask = L->hb_op_mask;
    in->emcy_mask = L->emcy_mask;
    in->emcy_code = L->emcy_code;
    in->spoof_rx = L->spoof_rx;
    in->insole_fresh = insole_fresh;
    in->bus_err_flags = bus_err;
    in->overrun_run = L->overrun_run;
    in->cmd = atomic_exchange_explicit(&L->cmd, 0, memory_order_acq_rel);
    for (int j = 0; j < p->n_joints; j++) {
        gs_sup_joint_in_t *ji = &in->joints[j];
        ji->angle_rad = angle[j];
        ji->force_n = force[j];
        ji->force_cmd_n = L->aout[j].force_cmd_n;
        ji->omega_rad_s = L->gout[j].omega;
        ji->amplitude_rad = fabs(L->gout[j].alpha1);
        ji->angle_fresh = angle_fresh[j];
        ji->force_fresh = force_fresh[j];
        ji->converged = L->gout[j].converged;
        ji->theta_hat_rad = L->gout[j].theta_hat;
    }
    gs_supervisor_step(&L->sup, in, &L->sout);
    push_events(L, t_wake);

    /* 4. assist (through the bumpless switch); a tare vents while not assisting */
    uint32_t vent = gs_sup_assisting(L->sout.state)
                    ? 0 : atomic_load_explicit(&L->vent_req, memory_order_relaxed);
    uint32_t fading = 0;
    for (int j = 0; j < p->n_joints; j++) {
        const gs_gait_out_t *g = &L->gout[j];
        gs_assist_input_t ai;
        ai.dt_s = dt;
        ai.angle_rad = angle[j];
        ai.force_n = force[j];
        ai.contact = L->contact[p->joint_side[j]];
        ai.theta_hat_rad = g->theta_hat;
        ai.dtheta_hat_rad_s = g->dtheta;
        ai.ddtheta_hat_rad_s2 = g->ddtheta;
        ai.phase_rad = g->phase;
        ai.omega_rad_s = g->omega;
        ai.amplitude_rad = g->alpha1;
        ai.gait = &L->gait[j];
        ai.level = L->sout.level;
        ai.scale = L->sout.scale;
        ai.vent = L->sout.vent || ((vent >> j) & 1u);
        ai.fading = L->sout.state == GS_SUP_FADE_OUT;
        ai.still = g->still;
        gs_switch_step(&L->sw[j], &L->assist[j], &ai, &L->aout[j]);
        if (L->sw[j].active)
            fading |= 1u << j;
    }
    atomic_store_explicit(&L->a_fading, fading, memory_order_relaxed);
    atomic_store_explicit(&L->a_vent, vent, memory_order_relaxed);

    /* 5. encode and send: SYNC, valve RPDOs, heartbeat, NMT START while waiting */
    struct can_frame f;
    for (uint32_t s = 0; s <= skipped_now; s++)
        L->sync_counter = gs_protocol_sync_next(L->sync_counter);
    if (gs_protocol_encode_sync(&L->proto, L->sync_counter, &f) == GS_OK)
        send_frame(L, &f);
    for (int j = 0; j < p->n_joints; j++) {
        L->valve_counter[j] = (uint8_t)((L->valve_counter[j] + 1) & 15);
        double v = L->aout[j].valve_mv / 1000.0;
        if (gs_protocol_encode_valve(&L->proto, p->joint_side[j], v, L->aout[j].valve_mode,
                                     L->valve_counter[j], &f) == GS_OK)
            send_frame(L, &f);
    }
    if (L->index % (uint64_t)p->hb_period_ticks == 0 &&
        gs_protocol_encode_heartbeat(&L->proto, GS_NMT_STATE_OPERATIONAL, &f) == GS_OK)
        send_frame(L, &f);
    /* NMT START in each tick the supervisor waited for the nodes (it starts waiting, so
     * prev_state is WAITING before the first tick): at once when the wait begins or ends,
     * and every period during it. A valve that vented itself (its watchdog, while no
     * controller ran or during a safe stop) ignores set-points until started again, and
     * the wait can end in the tick it began (heartbeats queued while the daemon started:
     * a daemon restarted by systemd left waiting at tick 0 and assisted through vented
     * valves, found by the HIL guest). */
    int waited = L->prev_state == GS_SUP_WAITING || L->sout.state == GS_SUP_WAITING;
    if (waited && (L->prev_state != L->sout.state ||
                   L->index % (uint64_t)p->nmt_period_ticks == 0) &&
        gs_protocol_encode_nmt(&L->proto, GS_NMT_START, 0, &f) == GS_OK)
        send_frame(L, &f);
    L->prev_state = L->sout.state;

    /* 6. record */
    rec->sync_counter = L->sync_counter;
    rec->bus_err_flags = bus_err;
    for (int j = 0; j < p->n_joints; j++) {
        uint32_t enc = node_bit(p->joint_side[j] ? GS_NODE_ENC_R : GS_NODE_ENC_L);
        uint32_t load = node_bit(p->joint_side[j] ? GS_NODE_LOAD_R : GS_NODE_LOAD_L);
        if (!angle_fresh[j])
            rec->missing_mask |= enc;
        if (!force_fresh[j])
            rec->missing_mask |= load;
        const gs_gait_out_t *g = &L->gout[j];
        gs_tick_joint_t *tj = &rec->joints[j];
        tj->converged = g->converged;
        tj->theta_hat_rad = g->theta_hat;
        tj->dtheta_hat_rad_s = g->dtheta;
        tj->ddtheta_hat_rad_s2 = g->ddtheta;
        tj->omega_rad_s = g->omega;
        tj->phase_rad = g->phase;
        tj->amplitude_rad = g->alpha1;
        tj->q_ref_rad = L->aout[j].q_ref_rad;
        tj->dq_ref_rad_s = L->aout[j].dq_ref_rad_s;
        tj->kernel_weight = g->kernel_weight;
        tj->tau_raw_nm = L->aout[j].tau_raw_nm;
        tj->tau_cmd_nm = L->aout[j].tau_cmd_nm;
        tj->tau_meas_nm = L->assist[j].p.pull_sign * force[j] * L->assist[j].p.lever_m;
        tj->force_cmd_n = L->aout[j].force_cmd_n;
        tj->valve_mv = L->aout[j].valve_mv;
        tj->valve_mode = L->aout[j].valve_mode;
        tj->faults = L->sout.joint_faults[j];
    }
    rec->state = L->sout.state;
    rec->faults = L->sout.faults;
    rec->faults_latched = L->sout.faults_latched;
    rec->scale = L->sout.scale;
    rec->level = L->sout.level;
    rec->assist_requested = L->sout.assist_requested;
    rec->ready = L->sout.ready;

    L->executed_n++;
    L->skipped_n += skipped_now;
    uint64_t t_end = now_ns();
    rec->compute_ns = (int64_t)(t_end - t_wake);
    if (t_end > t_sched + (uint64_t)p->tick_ns * (1 + skipped_now)) {
        L->overruns_n++;
        L->overrun_run++;
    } else {
        L->overrun_run = 0;
    }
    rec->overruns = L->overruns_n;
    rec->overrun_run = L->overrun_run;
    rec->skipped = L->skipped_n;
    rec->ring_dropped = gs_ring_dropped(&L->tick_ring);
    rec->frames_dropped = gs_ring_dropped(&L->frame_ring);
    gs_ring_push(&L->tick_ring, rec);

    L->t_prev_exec = t_wake;
    atomic_store_explicit(&L->a_ticks, L->index, memory_order_release);
    atomic_store_explicit(&L->a_executed, L->executed_n, memory_order_relaxed);
    atomic_store_explicit(&L->a_overruns, L->overruns_n, memory_order_relaxed);
    atomic_store_explicit(&L->a_skipped, L->skipped_n, memory_order_relaxed);
    atomic_store_explicit(&L->a_state, L->sout.state, memory_order_relaxed);
    if (rec->latency_ns > atomic_load_explicit(&L->a_max_latency, memory_order_relaxed))
        atomic_store_explicit(&L->a_max_latency, rec->latency_ns, memory_order_relaxed);
    L->index++;
}

static void vent_all(gs_loop_t *L)
{
    struct can_frame f;
    for (int j = 0; j < L->p.n_joints; j++) {
        L->valve_counter[j] = (uint8_t)((L->valve_counter[j] + 1) & 15);
        if (gs_protocol_encode_valve(&L->proto, L->p.joint_side[j], 0.0, GS_VALVE_VENT,
                                     L->valve_counter[j], &f) == GS_OK)
            gs_can_write(&L->bus, &f);
    }
}

/* Touch PREFAULT_STACK bytes of stack below the caller's frame, where tick_once's
 * frames will live, so the first ticks take no page fault even without mlockall.
 * noinline: the pages must lie below loop_main's frame, not inside it. */
__attribute__((noinline)) static void prefault_stack(void)
{
    volatile unsigned char stack[PREFAULT_STACK];
    for (size_t i = 0; i < sizeof stack; i += 4096)
        stack[i] = 0;
    stack[sizeof stack - 1] = 0;
}

/* First deadline: with phase_ns >= 0, the first k * period + phase_ns at least one
 * period after now, so that every deadline has a known phase on CLOCK_MONOTONIC (a
 * reference thread such as cyclictest --secaligned can be placed half a period
 * away, another RT task on the same CPU interleaved); else now + period. */
static uint64_t first_deadline(uint64_t now, uint64_t period, int64_t phase_ns)
{
    if (phase_ns < 0)
        return now + period;
    uint64_t phase = (uint64_t)phase_ns;
    uint64_t t = (now / period) * period + phase;
    while (t < now + period)
        t += period;
    return t;
}

static void *loop_main(void *arg)
{
    gs_loop_t *L = arg;
    sigset_t all;
    sigfillset(&all);
    pthread_sigmask(SIG_BLOCK, &all, NULL);
    /* a name for ps -L, top -H, chrt -p and the tests reading /proc/PID/task/TID */
    pthread_setname_np(pthread_self(), GS_LOOP_THREAD_NAME);
    if (L->p.cpu >= 0) {
        cpu_set_t set;
        CPU_ZERO(&set);
        CPU_SET(L->p.cpu, &set);
        L->affinity_errno = pthread_setaffinity_np(pthread_self(), sizeof set, &set);
    }
    if (L->p.priority > 0) {
        struct sched_param sp = {.sched_priority = L->p.priority};
        int rc = pthread_setschedparam(pthread_self(), SCHED_FIFO, &sp);
        L->rt_ok = rc == 0;
        L->rt_errno = rc;
    }
    if (L->p.lock_memory) {
        L->mlock_ok = mlockall(MCL_CURRENT | MCL_FUTURE) == 0;
        L->mlock_errno = L->mlock_ok ? 0 : errno;
    }
    /* 1 ns timer slack: matters only when SCHED_FIFO was refused (the kernel
     * ignores slack for RT threads); the default 50 us would be added to every
     * wake-up of a SCHED_OTHER loop. */
    prctl(PR_SET_TIMERSLACK, 1UL, 0UL, 0UL, 0UL);
    prefault_stack();

    const uint64_t period = (uint64_t)L->p.tick_ns;
    uint64_t t_next = first_deadline(now_ns(), period, L->p.phase_ns);
    atomic_store(&L->alive, 1);
    while (atomic_load_explicit(&L->running, memory_order_acquire)) {
        struct timespec ts = {.tv_sec = (time_t)(t_next / 1000000000ull),
                              .tv_nsec = (long)(t_next % 1000000000ull)};
        while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL) == EINTR) {
        }
        uint64_t t_wake = now_ns();
        uint64_t late = t_wake > t_next ? t_wake - t_next : 0;
        uint32_t skipped = (uint32_t)(late / period);
        tick_once(L, t_next, t_wake, skipped);
        t_next += period * (1 + (uint64_t)skipped);
    }
    vent_all(L);
    atomic_store(&L->alive, 0);
    return NULL;
}

int gs_loop_start(gs_loop_t *L)
{
    if (!L->bus_open || L->started)
        return GS_E_STATE;
    sigset_t all, old;
    sigfillset(&all);
    pthread_sigmask(SIG_BLOCK, &all, &old);   /* the thread inherits the full mask */
    atomic_store(&L->running, 1);
    int rc = pthread_create(&L->thread, NULL, loop_main, L);
    pthread_sigmask(SIG_SETMASK, &old, NULL);
    if (rc != 0) {
        atomic_store(&L->running, 0);
        errno = rc;
        return GS_E_IO;
    }
    L->started = 1;
    return GS_OK;
}

int gs_loop_stop(gs_loop_t *L)
{
    if (!L->started)
        return GS_OK;
    atomic_store(&L->running, 0);
    pthread_join(L->thread, NULL);
    L->started = 0;
    return GS_OK;
}

void gs_loop_close(gs_loop_t *L)
{
    gs_loop_stop(L);
    if (L->bus_open) {
        gs_can_close(&L->bus);
        L->bus_open = 0;
    }
}

void gs_loop_command(gs_loop_t *L, uint32_t cmd)
{
    atomic_fetch_or_explicit(&L->cmd, cmd, memory_order_acq_rel);
}

void gs_loop_set_level(gs_loop_t *L, double level)
{
    uint64_t bits;
    memcpy(&bits, &level, sizeof bits);
    atomic_store_explicit(&L->level_bits, bits, memory_order_relaxed);
}

void gs_loop_set_offsets(gs_loop_t *L, int32_t joint, double angle_offset_rad,
                         double force_offset_n)
{
    if (joint < 0 || joint >= GS_MAX_JOINTS)
        return;
    atomic_store_explicit(&L->offset_bits[joint][0], dbits(angle_offset_rad), memory_order_relaxed);
    atomic_store_explicit(&L->offset_bits[joint][1], dbits(force_offset_n), memory_order_relaxed);
}

void gs_loop_set_vent(gs_loop_t *L, uint32_t mask)
{
    atomic_store_explicit(&L->vent_req, mask, memory_order_relaxed);
}

int gs_loop_set_params(gs_loop_t *L, uint32_t joint_mask, const gs_assist_params_t *assist,
                       const gs_gait_params_t *gait)
{
    if (atomic_load_explicit(&L->req_posted, memory_order_acquire) ||
        atomic_load_explicit(&L->a_fading, memory_order_relaxed) & joint_mask)
        return GS_E_STATE;
    if (joint_mask >> L->p.n_joints)
        return GS_E_PARAM;
    for (int j = 0; j < L->p.n_joints; j++) {
        if (!((joint_mask >> j) & 1u))
            continue;
        int rc = gs_assist_check(&assist[j]);
        if (rc != GS_OK)
            return rc;
        L->req_assist[j] = assist[j];
    }
    if (gait) {
        /* L->p.gait holds the gains in force; the RT thread changes it only in
         * take_params, before its release of req_posted, which was acquired above */
        for (int j = 0; j < L->p.n_joints; j++)        /* each joint's own tables */
            if (gs_switch_check_gains(&L->p.gait[j], gait) != GS_OK)
                return GS_E_PARAM;
        L->req_gait = *gait;
    }
    L->req_mask = joint_mask;
    L->req_gait_set = gait != NULL;
    atomic_store_explicit(&L->req_posted, 1, memory_order_release);
    return GS_OK;
}

void gs_loop_status(gs_loop_t *L, gs_loop_status_t *out)
{
    out->ticks = atomic_load_explicit(&L->a_ticks, memory_order_acquire);
    out->executed = atomic_load_explicit(&L->a_executed, memory_order_relaxed);
    out->overruns = atomic_load_explicit(&L->a_overruns, memory_order_relaxed);
    out->skipped = atomic_load_explicit(&L->a_skipped, memory_order_relaxed);
    out->tick_dropped = gs_ring_dropped(&L->tick_ring);
    out->frame_dropped = gs_ring_dropped(&L->frame_ring);
    out->event_dropped = gs_ring_dropped(&L->event_ring);
    out->max_latency_ns = atomic_load_explicit(&L->a_max_latency, memory_order_relaxed);
    out->running = atomic_load(&L->alive);
    out->state = atomic_load_explicit(&L->a_state, memory_order_relaxed);
    out->rt_ok = L->rt_ok;
    out->rt_errno = L->rt_errno;
    out->mlock_ok = L->mlock_ok;
    out->mlock_errno = L->mlock_errno;
    out->affinity_errno = L->affinity_errno;
    out->exit_reason = atomic_load(&L->exit_reason);
    out->param_changes = atomic_load_explicit(&L->a_param_changes, memory_order_relaxed);
    out->param_tick = atomic_load_explicit(&L->a_param_tick, memory_order_relaxed);
    out->fading_mask = atomic_load_explicit(&L->a_fading, memory_order_relaxed);
    out->vent_mask = atomic_load_explicit(&L->a_vent, memory_order_relaxed);
}

size_t gs_loop_pop_ticks(gs_loop_t *L, gs_tick_t *out, size_t max)
{
    return gs_ring_pop(&L->tick_ring, out, max);
}

size_t gs_loop_pop_frames(gs_loop_t *L, gs_frame_rec_t *out, size_t max)
{
    return gs_ring_pop(&L->frame_ring, out, max);
}

size_t gs_loop_pop_events(gs_loop_t *L, gs_event_t *out, size_t max)
{
    return gs_ring_pop(&L->event_ring, out, max);
}

int gs_loop_run_ticks(gs_loop_t *L, uint64_t n)
{
    if (!L->bus_open || L->started)
        return GS_E_STATE;
    for (uint64_t i = 0; i < n; i++) {
        uint64_t t = now_ns();
        tick_once(L, t, t, 0);
    }
    return GS_OK;
}
