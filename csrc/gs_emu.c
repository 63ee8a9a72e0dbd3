/* The emulator's node engine; see gs_emu.h. Each function names the Python
 * reference it follows (devices/nodes.py, devices/emulator.py, devices/faults.py). */
#include "gs_emu.h"

#include <errno.h>
#include <math.h>
#include <sched.h>
#include <signal.h>
#include <string.h>
#include <time.h>

#include "gs_emu_json.h"
#include "gs_error.h"
#include "gs_math.h"

#define SYNC_ID 0x080
#define NMT_ID 0x000
#define NMT_START 1
#define NMT_STOP 2
#define NMT_PREOP 128
#define NMT_RESET_NODE 129
#define NMT_RESET_COMM 130
#define MAX_SYNC_GAP 10
#define EMCY_RESET 0x0000
#define EMCY_HARDWARE 0x5000
#define EMCY_RPDO_TIMEOUT 0x8250
#define EMCY_HEARTBEAT 0x8130
#define EMCY_PDO_LENGTH 0x8210
#define ERR_GENERIC 0x01
#define ERR_COMM 0x10
#define ERR_DEVICE 0x80
#define ERR_FRAME_ID (0x20000000U | 0x00000004U | 0x00000200U)  /* CAN_ERR_FLAG|CRTL|CNT */
#define I16_INVALID (-32768)
#define TWO_PI (2.0 * 3.141592653589793)


static const gs_emu_fault_t *active(const gs_emu_t *emu, const gs_emu_node_t *n, int type)
{
    int i = n->fault[type];
    return i < 0 ? NULL : &emu->faults[i];
}

static int64_t realtime_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_REALTIME, &ts);
    return (int64_t)ts.tv_sec * 1000000000 + ts.tv_nsec;
}

/* -- events and output ---------------------------------------------------------- */
static gs_emu_event_t *event(gs_emu_t *emu, int kind, int node)
{
    if (emu->n_events >= GS_EMU_MAX_EVENTS) {
        emu->events_dropped++;
        return &emu->event_sink;
    }
    gs_emu_event_t *e = &emu->events[emu->n_events++];
    memset(e, 0, sizeof *e);
    e->kind = kind;
    e->node = node;
    return e;
}

static void stamp_events(gs_emu_t *emu)
{
    int64_t wall = emu->n_stamped < emu->n_events ? realtime_ns() : 0;
    for (int i = emu->n_stamped; i < emu->n_events; i++) {
        emu->events[i].log_time_ns = wall;
        if (emu->events[i].stamped != -1) {    /* fault events keep their own time */
            emu->events[i].t_s = emu->t_s;
            emu->events[i].tick = emu->tick;
        }
        emu->events[i].stamped = 1;
    }
    emu->n_stamped = emu->n_events;
}

static void events_consumed(gs_emu_t *emu, int n)
{
    if (n <= 0)
        return;
    if (n > emu->n_events)
        n = emu->n_events;
    memmove(emu->events, emu->events + n, (size_t)(emu->n_events - n) * sizeof emu->events[0]);
    emu->n_events -= n;
    emu->n_stamped = emu->n_stamped > n ? emu->n_stamped - n : 0;
}

static void out_append(gs_emu_t *emu, uint32_t can_id, const uint8_t *data, int len)
{
    if (emu->n_out >= GS_EMU_OUTBOX) {
        emu->out_dropped++;
        return;
    }
    gs_emu_frame_t *f = &emu->out[emu->n_out++];
    f->can_id = can_id;
    f->len = (uint8_t)len;
    memset(f->data, 0, sizeof f->data);
    if (len > 0)
        memcpy(f->data, data, (size_t)len);
}

/* Node.emit: nothing while silenced */
static void emit(gs_emu_t *emu, gs_emu_node_t *n, uint32_t can_id, const uint8_t *data, int len)
{
    if (n->fault[GS_EMU_F_SILENCE] >= 0)
        return;
    out_append(emu, can_id, data, len);
}

/* Node.emcy */
static void emcy(gs_emu_t *emu, int idx, int code, int reg, uint32_t detail)
{
    gs_emu_node_t *n = &emu->nodes[idx];
    if (n->state == GS_EMU_HB_STOPPED)
        return;
    uint8_t d[8] = {(uint8_t)(code & 0xFF), (uint8_t)((code >> 8) & 0xFF), (uint8_t)(reg & 0xFF),
                    (uint8_t)(detail & 0xFF), (uint8_t)((detail >> 8) & 0xFF),
                    (uint8_t)((detail >> 16) & 0xFF), (uint8_t)((detail >> 24) & 0xFF), 0};
    emit(emu, n, n->emcy_id, d, 8);
    n->emcy_sent++;
    gs_emu_event_t *e = event(emu, GS_EMU_EV_EMCY, idx);
    e->a = code;
    e->b = reg;
    e->c = detail;
}

/* Node._set_state, with ValveNode's override (leaving OPERATIONAL vents) */
static void set_state(gs_emu_t *emu, int idx, int state)
{
    gs_emu_node_t *n = &emu->nodes[idx];
    if (n->kind == GS_EMU_VALVE && n->state == GS_EMU_HB_OPERATIONAL &&
        state != GS_EMU_HB_OPERATIONAL) {
        gs_emu_muscle_command(&emu->muscle[n->muscle], GS_EMU_MODE_VENT, 0);
        n->has_valid = 0;
    }
    if (state != n->state) {
        gs_emu_event_t *e = event(emu, GS_EMU_EV_NMT, idx);
        e->a = n->state;
        e->b = state;
    }
    n->state = state;
}

/* ValveNode.on_reset */
static void valve_reset(gs_emu_t *emu, gs_emu_node_t *n)
{
    n->latched = 0;
    n->has_counter = 0;
    n->has_valid = 0;
    gs_emu_muscle_command(&emu->muscle[n->muscle], GS_EMU_MODE_VENT, 0);
}

/* Node.boot */
static void boot(gs_emu_t *emu, int idx, double now)
{
    gs_emu_node_t *n = &emu->nodes[idx];
    set_state(emu, idx, GS_EMU_HB_BOOTUP);
    if (n->kind == GS_EMU_VALVE)
        valve_reset(emu, n);
    if (n->fault[GS_EMU_F_SILENCE] < 0 && n->fault[GS_EMU_F_HEARTBEAT_LOSS] < 0) {
        uint8_t b = GS_EMU_HB_BOOTUP;
        out_append(emu, n->hb_id, &b, 1);
    }
    set_state(emu, idx, emu->autostart ? GS_EMU_HB_OPERATIONAL : GS_EMU_HB_PREOP);
    n->next_hb = now + emu->hb_period_s;
}

static void boot_all(gs_emu_t *emu, double now)
{
    for (int i = 0; i < emu->n_nodes; i++) {
        boot(emu, i, now);
        emu->nodes[i].next_hb = now + emu->hb_period_s * (double)(i + 1) / (double)emu->n_nodes;
    }
    stamp_events(emu);
}

/* Node.nmt, with ValveNode's re-enable */
static void nmt(gs_emu_t *emu, int idx, int cmd, double now)
{
    gs_emu_node_t *n = &emu->nodes[idx];
    if (n->kind == GS_EMU_VALVE && n->latched &&
        (cmd == NMT_START || cmd == NMT_RESET_NODE || cmd == NMT_RESET_COMM)) {
        gs_emu_event_t *e = event(emu, GS_EMU_EV_WATCHDOG_REENABLED, idx);
        e->a = n->latched;
        n->latched = 0;
        n->has_valid = 0;
        n->has_counter = 0;
        if (n->has_ctrl_hb)
            n->last_ctrl_hb = now;
        emcy(emu, idx, EMCY_RESET, 0, 0);
    }
    if (cmd == NMT_START)
        set_state(emu, idx, GS_EMU_HB_OPERATIONAL);
    else if (cmd == NMT_STOP)
        set_state(emu, idx, GS_EMU_HB_STOPPED);
    else if (cmd == NMT_PREOP)
        set_state(emu, idx, GS_EMU_HB_PREOP);
    else if (cmd == NMT_RESET_NODE || cmd == NMT_RESET_COMM)
        boot(emu, idx, now);
}

/* Node.heartbeat */
static void heartbeat(gs_emu_t *emu, gs_emu_node_t *n, double now)
{
    if (now < n->next_hb)
        return;
    n->next_hb += emu->hb_period_s;
    if (n->next_hb <= now)
        n->next_hb = now + emu->hb_period_s;
    if (n->fault[GS_EMU_F_HEARTBEAT_LOSS] < 0) {
        uint8_t b = (uint8_t)n->state;
        emit(emu, n, n->hb_id, &b, 1);
    }
}

/* Node._bus_error */
static void bus_error(gs_emu_t *emu, int idx, const gs_emu_fault_t *f)
{
    gs_emu_node_t *n = &emu->nodes[idx];
    int k = n->bus_error_ticks++;
    int every = (int)f->p[0];
    if (k && !(every && k % every == 0))
        return;
    uint8_t d[8] = {0, 0x10 | 0x20, 0, 0, 0, 0, (uint8_t)f->p[1], (uint8_t)f->p[2]};
    out_append(emu, ERR_FRAME_ID, d, 8);
    gs_emu_event_t *e = event(emu, GS_EMU_EV_BUS_ERROR, idx);
    memcpy(e->data, d, 8);
}

/* Node.babble */
static void babble(gs_emu_t *emu, int idx)
{
    gs_emu_node_t *n = &emu->nodes[idx];
    const gs_emu_fault_t *f = active(emu, n, GS_EMU_F_BUS_ERROR);
    if (f)
        bus_error(emu, idx, f);
    f = active(emu, n, GS_EMU_F_BABBLING);
    if (f == NULL || n->fault[GS_EMU_F_SILENCE] >= 0)
        return;
    uint32_t can_id = (uint32_t)f->p[1];
    int dlc = n->kind == GS_EMU_VALVE ? 8 : n->dlc;
    for (int i = 0; i < (int)f->p[0]; i++) {
        uint64_t r = gs_emu_rng_bits64(&emu->rng);
        uint8_t d[8];
        for (int b = 0; b < 8; b++)
            d[b] = (uint8_t)(r >> (8 * b));
        out_append(emu, can_id, d, dlc);
    }
}

/* -- sensor values ----------------------------------------------------------------- */
static void pack_i16_raw(uint8_t *d, int v)
{
    d[0] = (uint8_t)(v & 0xFF);
    d[1] = (uint8_t)((v >> 8) & 0xFF);
}

/* frames.pack_i16 */
static void pack_i16(uint8_t *d, double value, double scale)
{
    if (value != value) {
        pack_i16_raw(d, I16_INVALID);
        return;
    }
    double x = value / scale;
    if (x >= 32767.0)
        pack_i16_raw(d, 32767);
    else if (x <= -32767.0)
        pack_i16_raw(d, -32767);
    else
        pack_i16_raw(d, (int)nearbyint(x));
}

/* frames.insole_raw */
static void insole_raw(double force, double cop, int *f, int *c)
{
    *f = force != force ? 4095 : (int)gs_pymin(gs_pymax(force + 0.5, 0.0), 4094);
    *c = cop != cop ? 1023 : (int)gs_pymin(gs_pymax(cop + 0.5, 0.0), 1022);
}

/* frames.pack_insole */
static void pack_insole(uint8_t *d, int64_t fl, int64_t fr, int64_t cl, int64_t cr, int kl, int kr)
{
    uint64_t v = ((uint64_t)fl & 0xFFF) | ((uint64_t)fr & 0xFFF) << 12 |
                 ((uint64_t)cl & 0x3FF) << 24 | ((uint64_t)cr & 0x3FF) << 34 |
                 ((uint64_t)kl & 1) << 44 | ((uint64_t)kr & 1) << 45;
    for (int b = 0; b < 6; b++)
        d[b] = (uint8_t)(v >> (8 * b));
}

/* SensorNode._value_faults; the per-kind defaults are resolved in the parameters */
static double value_faults(gs_emu_t *emu, gs_emu_node_t *n, double v, double dt)
{
    if (n->n_faults == 0)
        return v;
    const gs_emu_fault_t *f;
    if (n->fault[GS_EMU_F_INVALID] >= 0)
        return NAN;
    if ((f = active(emu, n, GS_EMU_F_GAIN)))
        v *= f->p[0];
    if ((f = active(emu, n, GS_EMU_F_VIBRATION))) {
        n->vib_t += dt;
        v += f->p[0] * sin(TWO_PI * f->p[1] * n->vib_t);
    }
    if ((f = active(emu, n, GS_EMU_F_CHATTER))) {
        n->samples++;
        if (n->samples % 2)
            v += f->p[0];
    }
    if ((f = active(emu, n, GS_EMU_F_OUT_OF_RANGE)) && !f->p[2])
        return f->p[0];
    if ((f = active(emu, n, GS_EMU_F_NOISE_BURST)))
        v += gs_emu_rng_gauss(&emu->rng, 0.0, f->p[0]);
    if ((f = active(emu, n, GS_EMU_F_SPIKE))) {
        if (gs_emu_rng_random(&emu->rng) < f->p[1] * dt)
            v += f->p[0];
    }
    return v;
}

/* EncoderNode / LoadCellNode / InsoleNode.encode: the TPDO of one sample */
static int encode(gs_emu_t *emu, gs_emu_node_t *n, double dt, uint8_t *d)
{
    const gs_emu_fault_t *f;
    if (n->kind == GS_EMU_ENCODER) {
        if ((f = active(emu, n, GS_EMU_F_OFFSET_DRIFT)))
            n->drift += f->p[0] * dt;
        double deg = emu->wearer.q[n->leg][n->joint] * (180.0 / 3.141592653589793) + n->offset +
                     n->drift;
        if ((f = active(emu, n, GS_EMU_F_OFFSET)))
            deg += f->p[0];
        double meas = nearbyint(deg / n->lsb_deg) * n->lsb_deg;
        pack_i16(d, value_faults(emu, n, meas, dt), 0.01);
        return 2;
    }
    if (n->kind == GS_EMU_LOAD_CELL) {
        if ((f = active(emu, n, GS_EMU_F_OFFSET_DRIFT)))
            n->drift += f->p[0] * dt;
        double v = emu->muscle[n->muscle].force_n + n->offset + n->drift;
        if ((f = active(emu, n, GS_EMU_F_OFFSET)))
            v += f->p[0];
        if (n->noise)
            v += gs_emu_rng_gauss(&emu->rng, 0.0, n->noise);
        pack_i16(d, value_faults(emu, n, v, dt), 0.1);
        return 2;
    }
    /* insole gateway: both feet */
    const gs_emu_wearer_t *w = &emu->wearer;
    double fl = w->grf[0], frr = w->grf[1];
    if (n->noise) {
        fl = fl > 0 ? gs_pymax(0.0, fl + gs_emu_rng_gauss(&emu->rng, 0.0, n->noise)) : 0.0;
        frr = frr > 0 ? gs_pymax(0.0, frr + gs_emu_rng_gauss(&emu->rng, 0.0, n->noise)) : 0.0;
    }
    double cl = w->cop[0], cr = w->cop[1];
    if (n->n_faults) {
        fl = value_faults(emu, n, fl, dt);
        frr = value_faults(emu, n, frr, dt);
    }
    int kl = (fl == fl && fl > n->threshold_n) ? 1 : 0;
    int kr = (frr == frr && frr > n->threshold_n) ? 1 : 0;
    int rfl, rcl, rfr, rcr;
    insole_raw(fl, kl ? cl : NAN, &rfl, &rcl);
    insole_raw(frr, kr ? cr : NAN, &rfr, &rcr);
    pack_insole(d, rfl, rfr, rcl, rcr, kl, kr);
    return 6;
}

/* SensorNode.raw_data / InsoleNode.raw_data */
static int raw_data(const gs_emu_node_t *n, int64_t raw, uint8_t *d)
{
    if (n->kind == GS_EMU_INSOLE) {
        raw &= 0xFFF;
        pack_insole(d, raw, raw, 1023, 1023, 0, 0);
        return 6;
    }
    pack_i16_raw(d, (int)(raw < -32768 ? -32768 : raw > 32767 ? 32767 : raw));
    return 2;
}

/* SensorNode.sync */
static void sensor_sync(gs_emu_t *emu, int idx, double dt, int counter)
{
    gs_emu_node_t *n = &emu->nodes[idx];
    n->sync_count++;
    if (n->n_late) {
        int keep = 0;
        for (int i = 0; i < n->n_late; i++) {
            gs_emu_late_t l = n->late[i];
            if (l.n <= 1) {
                emit(emu, n, n->tpdo_id, l.data, l.len);
            } else {
                l.n--;
                n->late[keep++] = l;
            }
        }
        n->n_late = keep;
    }
    if (n->state != GS_EMU_HB_OPERATIONAL)
        return;
    if (n->divider > 1) {
        int64_t k = (counter && 240 % n->divider == 0) ? counter : n->sync_count;
        if (k % n->divider)
            return;
    }
    uint8_t d[8] = {0};
    int len = encode(emu, n, dt * n->divider, d);
    if (n->n_faults) {
        const gs_emu_fault_t *f;
        if ((f = active(emu, n, GS_EMU_F_OUT_OF_RANGE)) && f->p[2])
            len = raw_data(n, (int64_t)f->p[1], d);
        if (n->fault[GS_EMU_F_STUCK] >= 0) {
            if (n->stuck_len < 0) {
                if (n->last_len > 0) {
                    memcpy(n->stuck_data, n->last_data, 8);
                    n->stuck_len = n->last_len;
                } else {
                    memcpy(n->stuck_data, d, 8);
                    n->stuck_len = len;
                }
            }
            memcpy(d, n->stuck_data, 8);
            len = n->stuck_len;
        }
        if ((f = active(emu, n, GS_EMU_F_WRONG_DLC))) {
            int dlc = (int)f->p[0];
            for (int i = len; i < 8; i++)
                d[i] = 0;
            len = dlc;
        }
        if ((f = active(emu, n, GS_EMU_F_DROP)) &&
            gs_emu_rng_random(&emu->rng) * 100.0 < f->p[0]) {
            memcpy(n->last_data, d, 8);
            n->last_len = len;
            return;
        }
        if ((f = active(emu, n, GS_EMU_F_LATE)) &&
            gs_emu_rng_random(&emu->rng) * 100.0 < f->p[0]) {
            if (n->n_late < GS_EMU_MAX_LATE) {
                gs_emu_late_t *l = &n->late[n->n_late++];
                l->n = (int32_t)f->p[1];
                l->len = len;
                memcpy(l->data, d, 8);
            } else {
                emu->out_dropped++;
            }
            memcpy(n->last_data, d, 8);
            n->last_len = len;
            return;
        }
    }
    memcpy(n->last_data, d, 8);
    n->last_len = len;
    n->sent_tpdo++;
    emit(emu, n, n->tpdo_id, d, len);
}

/* -- valves -------------------------------------------------------------------------- */
/* ValveNode.on_rpdo */
static void valve_rpdo(gs_emu_t *emu, int idx, const uint8_t *data, int len, double now)
{
    gs_emu_node_t *n = &emu->nodes[idx];
    if (n->state != GS_EMU_HB_OPERATIONAL)
        return;
    if (len != 3) {
        n->rpdo_bad++;
        emcy(emu, idx, EMCY_PDO_LENGTH, ERR_GENERIC | ERR_COMM, (uint32_t)len);
        return;
    }
    int sp = data[0] | data[1] << 8, mode = data[2] & 0xF, counter = data[2] >> 4;
    if ((n->has_counter && counter == n->last_counter) || sp > 10000 || mode > 2) {
        n->rpdo_bad++;
        return;
    }
    n->has_counter = 1;
    n->last_counter = counter;
    if (n->latched)
        return;
    /* a valid set-point feeds the watchdog even while the spool is stuck (the node's
     * electronics still hear the controller; only the spool ignores them) */
    n->rpdo_ok++;
    n->has_valid = 1;
    n->last_valid = now;
    if (n->fault[GS_EMU_F_STUCK_VALVE] < 0)
        gs_emu_muscle_command(&emu->muscle[n->muscle], mode, (double)sp);
}

/* ValveNode._trip */
static void trip(gs_emu_t *emu, int idx, int cause, int code, double silent_s)
{
    gs_emu_node_t *n = &emu->nodes[idx];
    n->latched = cause;
    if (n->fault[GS_EMU_F_STUCK_VALVE] < 0)
        gs_emu_muscle_command(&emu->muscle[n->muscle], GS_EMU_MODE_VENT, 0);
    gs_emu_event_t *e = event(emu, GS_EMU_EV_WATCHDOG_VENT, idx);
    e->a = cause;
    e->x = silent_s;
    emcy(emu, idx, code, ERR_GENERIC | ERR_COMM, (uint32_t)(int64_t)(silent_s * 1e6));
}

/* ValveNode.check */
static void valve_check(gs_emu_t *emu, int idx, double now)
{
    gs_emu_node_t *n = &emu->nodes[idx];
    if (n->latched || n->state != GS_EMU_HB_OPERATIONAL)
        return;
    if (n->has_valid && now - n->last_valid > n->watchdog_s)
        trip(emu, idx, GS_EMU_CAUSE_RPDO_TIMEOUT, EMCY_RPDO_TIMEOUT, now - n->last_valid);
    else if (n->has_ctrl_hb && now - n->last_ctrl_hb > n->hb_timeout_s)
        trip(emu, idx, GS_EMU_CAUSE_CONTROLLER_HB, EMCY_HEARTBEAT, now - n->last_ctrl_hb);
}

/* -- faults (FaultSchedule + Node.fault_started / fault_ended) ------------------------- */
/* The truth event of a fault's start or end, at this tick. */
static gs_emu_event_t *fault_event(gs_emu_t *emu, int kind, const gs_emu_fault_t *f)
{
    gs_emu_event_t *e = event(emu, kind, f->node);
    e->fault = f->id;
    e->t_s = emu->t_s;
    e->tick = emu->tick;
    e->stamped = -1;       /* written at once, like the Python path; stamped in order below */
    return e;
}

static void fault_started(gs_emu_t *emu, int fi)
{
    gs_emu_fault_t *f = &emu->faults[fi];
    fault_event(emu, GS_EMU_EV_FAULT_START, f);
    if (f->node == GS_EMU_WEARER) {
        if (f->type == GS_EMU_F_WEARER_STOP)
            emu->wearer.stopped = 1;
        return;
    }
    gs_emu_node_t *n = &emu->nodes[f->node];
    if (n->fault[f->type] < 0)
        n->n_faults++;
    n->fault[f->type] = fi;
    if (f->type == GS_EMU_F_BUS_ERROR)
        n->bus_error_ticks = 0;
    if (n->kind != GS_EMU_VALVE) {
        if (f->type == GS_EMU_F_STUCK) {
            if (n->last_len > 0) {
                memcpy(n->stuck_data, n->last_data, 8);
                n->stuck_len = n->last_len;
            } else {
                n->stuck_len = -1;
            }
        } else if (f->type == GS_EMU_F_INVALID && n->state != GS_EMU_HB_BOOTUP) {
            emcy(emu, f->node, EMCY_HARDWARE, ERR_GENERIC | ERR_DEVICE, 1);
        }
    } else {
        gs_emu_muscle_t *m = &emu->muscle[n->muscle];
        if (f->type == GS_EMU_F_SLOW_VALVE) {
            m->slow_factor = f->p[0];
        } else if (f->type == GS_EMU_F_LEAK) {
            m->leak_per_s = f->p[0];
        } else if (f->type == GS_EMU_F_STUCK_VALVE) {
            double opening = f->p[0];
            double mv = GS_EMU_CLOSED_MV + opening * (GS_EMU_CLOSED_MV - m->deadband_mv);
            mv += opening ? copysign(m->deadband_mv, opening) : 0;
            gs_emu_muscle_command(m, GS_EMU_MODE_PROPORTIONAL, mv);
        }
    }
}

static void fault_ended(gs_emu_t *emu, int fi)
{
    gs_emu_fault_t *f = &emu->faults[fi];
    fault_event(emu, GS_EMU_EV_FAULT_END, f)->x = f->end_s;
    if (f->node == GS_EMU_WEARER) {
        if (f->type == GS_EMU_F_WEARER_STOP)
            emu->wearer.stopped = 0;
        return;
    }
    gs_emu_node_t *n = &emu->nodes[f->node];
    if (n->fault[f->type] == fi) {
        n->fault[f->type] = -1;
        n->n_faults--;
    }
    if (n->kind != GS_EMU_VALVE) {
        if (f->type == GS_EMU_F_STUCK)
            n->stuck_len = -1;
        else if (f->type == GS_EMU_F_INVALID)
            emcy(emu, f->node, EMCY_RESET, 0, 0);
    } else {
        gs_emu_muscle_t *m = &emu->muscle[n->muscle];
        if (f->type == GS_EMU_F_SLOW_VALVE)
            m->slow_factor = 1.0;
        else if (f->type == GS_EMU_F_LEAK)
            m->leak_per_s = 0.0;
    }
}

static int fault_add(gs_emu_t *emu, const gs_emu_fault_t *f)
{
    if (emu->n_faults >= GS_EMU_MAX_FAULTS || f->type < 0 || f->type >= GS_EMU_N_FAULT_TYPES ||
        f->node < GS_EMU_WEARER || f->node >= emu->n_nodes)
        return GS_E_RANGE;
    int fi = emu->n_faults++;
    emu->faults[fi] = *f;
    emu->faults[fi].state = 0;
    /* stable insertion by start_s (list.append + sort) */
    int pos = emu->n_pending;
    while (pos > 0 && emu->faults[emu->pending[pos - 1]].start_s > f->start_s)
        pos--;
    memmove(emu->pending + pos + 1, emu->pending + pos,
            (size_t)(emu->n_pending - pos) * sizeof emu->pending[0]);
    emu->pending[pos] = fi;
    emu->n_pending++;
    return fi;
}

static void fault_update(gs_emu_t *emu)
{
    double t = emu->t_s;
    int started[GS_EMU_MAX_FAULTS], n_started = 0;
    int ended[GS_EMU_MAX_FAULTS], n_ended = 0;
    int k = 0;
    while (k < emu->n_pending && emu->faults[emu->pending[k]].start_s <= t) {
        int fi = emu->pending[k++];
        emu->faults[fi].state = 1;
        emu->active[emu->n_active++] = fi;
        started[n_started++] = fi;
    }
    if (k) {
        memmove(emu->pending, emu->pending + k, (size_t)(emu->n_pending - k) * sizeof(int32_t));
        emu->n_pending -= k;
    }
    if (emu->n_active) {
        int keep = 0;
        for (int i = 0; i < emu->n_active; i++) {
            int fi = emu->active[i];
            if (emu->faults[fi].end_s <= t) {
                emu->faults[fi].state = 2;
                ended[n_ended++] = fi;
            } else {
                emu->active[keep++] = fi;
            }
        }
        emu->n_active = keep;
    }
    for (int i = 0; i < n_started; i++)
        fault_started(emu, started[i]);
    for (int i = 0; i < n_ended; i++)
        fault_ended(emu, ended[i]);
}

static void fault_clear(gs_emu_t *emu, int node)
{
    int ended[GS_EMU_MAX_FAULTS], n_ended = 0, keep = 0;
    for (int i = 0; i < emu->n_active; i++) {
        int fi = emu->active[i];
        if (node == GS_EMU_ALL || emu->faults[fi].node == node) {
            emu->faults[fi].end_s = emu->t_s;
            emu->faults[fi].state = 2;
            ended[n_ended++] = fi;
        } else {
            emu->active[keep++] = fi;
        }
    }
    emu->n_active = keep;
    keep = 0;
    for (int i = 0; i < emu->n_pending; i++) {
        int fi = emu->pending[i];
        if (node == GS_EMU_ALL || emu->faults[fi].node == node)
            emu->faults[fi].state = 2;
        else
            emu->pending[keep++] = fi;
    }
    emu->n_pending = keep;
    for (int i = 0; i < n_ended; i++)
        fault_ended(emu, ended[i]);
}

/* -- truth ------------------------------------------------------------------------------ */

static char *put_bool(char *o, int v)
{
    memcpy(o, v ? "true" : "false", v ? 4 : 5);
    return o + (v ? 4 : 5);
}

/* Emulator._snapshot + _write_truth: one /truth/tick record, json.dumps' bytes */
static void truth_record(gs_emu_t *emu, int sync)
{
    if (emu->n_truth >= GS_EMU_TRUTH_RECORDS ||
        emu->truth_used + 96 * (uint32_t)emu->n_truth_fields + 64 > GS_EMU_TRUTH_BYTES) {
        emu->truth_dropped++;
        return;
    }
    const gs_emu_wearer_t *w = &emu->wearer;
    char *rec = emu->truth_buf + emu->truth_used;
    char *start = rec + GS_EMU_MCAP_HEAD, *o = start;   /* the JSON after the header */
    *o++ = '{';
    for (int i = 0; i < emu->n_truth_fields; i++) {
        const gs_emu_truth_field_t *fd = &emu->truth_fields[i];
        if (i)
            *o++ = ',';
        size_t kl = strlen(fd->key);
        memcpy(o, fd->key, kl);
        o += kl;
        int leg = fd->leg, j = fd->index;
        switch (fd->src) {
        case GS_EMU_T_T_S: o += gs_emu_json_double(o, emu->t_s); break;
        case GS_EMU_T_TICK: o += gs_emu_json_int(o, emu->tick); break;
        case GS_EMU_T_SYNC: o += gs_emu_json_int(o, sync); break;
        case GS_EMU_T_Q: o += gs_emu_json_double(o, w->q[leg][j]); break;
        case GS_EMU_T_QD: o += gs_emu_json_double(o, w->qd[leg][j]); break;
        case GS_EMU_T_QDD: o += gs_emu_json_double(o, w->qdd[leg][j]); break;
        case GS_EMU_T_PHASE: o += gs_emu_json_double(o, w->phase[leg]); break;
        case GS_EMU_T_STRIDE: o += gs_emu_json_int(o, (int64_t)floor(w->p + 0.5 * leg)); break;
        case GS_EMU_T_FREQ: o += gs_emu_json_double(o, w->pd); break;
        case GS_EMU_T_SPEED: o += gs_emu_json_double(o, w->speed); break;
        case GS_EMU_T_WALKING: o = put_bool(o, w->act_lin > 0.0); break;
        case GS_EMU_T_STANCE: o += gs_emu_json_double(o, w->stance); break;
        case GS_EMU_T_GRF: o += gs_emu_json_double(o, w->grf[leg]); break;
        case GS_EMU_T_COP: o += gs_emu_json_double(o, w->cop[leg]); break;
        case GS_EMU_T_CONTACT: o = put_bool(o, w->contact[leg]); break;
        case GS_EMU_T_CMD: o += gs_emu_json_double(o, emu->muscle[j].command_mv); break;
        case GS_EMU_T_SPOOL: o += gs_emu_json_double(o, emu->muscle[j].y); break;
        case GS_EMU_T_PRESSURE: o += gs_emu_json_double(o, emu->muscle[j].p_kpa); break;
        case GS_EMU_T_FORCE: o += gs_emu_json_double(o, emu->muscle[j].force_n); break;
        case GS_EMU_T_TORQUE: o += gs_emu_json_double(o, emu->muscle[j].torque_nm); break;
        case GS_EMU_T_DEV:
            o += gs_emu_json_double(o, w->e[emu->muscle_leg[j]][emu->muscle_joint[j]]);
            break;
        case GS_EMU_T_VENTED:
            o = put_bool(o, emu->nodes[emu->muscle_valve[j]].latched != 0);
            break;
        case GS_EMU_T_OFFSET: {
            const gs_emu_node_t *n = &emu->nodes[j];
            const gs_emu_fault_t *f = active(emu, n, GS_EMU_F_OFFSET);
            o += gs_emu_json_double(o, n->offset + n->drift + (f ? f->p[0] : 0.0));
            break;
        }
        default: memcpy(o, "null", 4); o += 4; break;
        }
    }
    *o++ = '}';
    gs_emu_truth_rec_t *r = &emu->truth[emu->n_truth++];
    r->offset = emu->truth_used;
    r->len = (uint32_t)(o - rec);
    r->log_time_ns = realtime_ns();
    /* the MCAP Message record: opcode, record length, channel id, sequence, log and
     * publish time (little-endian), then the JSON */
    uint64_t body = (uint64_t)(o - start) + 22, t = (uint64_t)r->log_time_ns;
    uint32_t seq = emu->truth_seq++;
    rec[0] = 0x05;
    for (int i = 0; i < 8; i++) {
        rec[1 + i] = (char)(body >> (8 * i));
        rec[15 + i] = rec[23 + i] = (char)(t >> (8 * i));
    }
    rec[9] = (char)(emu->truth_channel & 0xFF);
    rec[10] = (char)(emu->truth_channel >> 8);
    for (int i = 0; i < 4; i++)
        rec[11 + i] = (char)(seq >> (8 * i));
    emu->truth_used += r->len;
}

static void truth_consumed(gs_emu_t *emu)
{
    emu->n_truth = 0;
    emu->truth_used = 0;
}

/* -- the tick (Emulator.tick / on_sync / handle / housekeeping) --------------------------- */
static void tick_once(gs_emu_t *emu, int sync)
{
    double dt = emu->tick_s;
    emu->tick++;
    emu->t_s = (double)emu->tick * dt;
    fault_update(emu);
    gs_emu_wearer_t *w = &emu->wearer;
    double tau[GS_EMU_LEGS][GS_EMU_JOINTS];
    uint8_t have[GS_EMU_LEGS][GS_EMU_JOINTS];
    memset(tau, 0, sizeof tau);
    memset(have, 0, sizeof have);
    for (int i = 0; i < emu->n_muscles; i++) {
        int leg = emu->muscle_leg[i], j = emu->muscle_joint[i];
        double t = gs_emu_muscle_step(&emu->muscle[i], dt, w->q[leg][j]);
        tau[leg][j] = have[leg][j] ? tau[leg][j] + t : t;
        have[leg][j] = 1;
    }
    gs_emu_wearer_step(w, dt, (const double(*)[GS_EMU_JOINTS])tau);
    for (int i = 0; i < emu->n_nodes; i++) {
        if (emu->nodes[i].kind == GS_EMU_VALVE)
            continue;
        sensor_sync(emu, i, dt, sync);
        if (emu->nodes[i].n_faults)
            babble(emu, i);
    }
    for (int i = 0; i < emu->n_nodes; i++)
        if (emu->nodes[i].kind == GS_EMU_VALVE && emu->nodes[i].n_faults)
            babble(emu, i);
    if (emu->truth_every > 0 && emu->tick % emu->truth_every == 0)
        truth_record(emu, sync);
    stamp_events(emu);
}

static void on_sync(gs_emu_t *emu, int counter)
{
    emu->n_sync++;
    int n = 1;
    if (emu->has_last_sync) {
        int gap = ((counter - emu->last_sync) % 240 + 240) % 240;
        if (1 < gap && gap <= MAX_SYNC_GAP) {
            n = gap;
            emu->sync_gaps++;
        }
    }
    emu->has_last_sync = 1;
    emu->last_sync = counter;
    for (int i = 0; i < n; i++)
        tick_once(emu, counter);
}

static void handle_frame(gs_emu_t *emu, uint32_t can_id, const uint8_t *data, int len, double now)
{
    emu->rx++;
    if (can_id == SYNC_ID) {
        if (emu->free_run) {
            emu->foreign_sync++;
            return;
        }
        on_sync(emu, len > 0 ? data[0] : 0);
        return;
    }
    for (int i = 0; i < emu->n_nodes; i++) {
        gs_emu_node_t *n = &emu->nodes[i];
        if (n->kind == GS_EMU_VALVE && n->rpdo_id == can_id) {
            valve_rpdo(emu, i, data, len, now);
            return;
        }
    }
    if (can_id == emu->ctrl_hb_id) {
        for (int i = 0; i < emu->n_nodes; i++)
            if (emu->nodes[i].kind == GS_EMU_VALVE) {
                emu->nodes[i].has_ctrl_hb = 1;
                emu->nodes[i].last_ctrl_hb = now;
            }
        return;
    }
    if (can_id == NMT_ID && len == 2) {
        int cmd = data[0], target = data[1];
        for (int i = 0; i < emu->n_nodes; i++)
            if (target == 0 || emu->nodes[i].node_id == target)
                nmt(emu, i, cmd, now);
        stamp_events(emu);
    }
}

static void housekeeping(gs_emu_t *emu, double now)
{
    for (int i = 0; i < emu->n_nodes; i++)
        if (emu->nodes[i].kind == GS_EMU_VALVE)
            valve_check(emu, i, now);
    for (int i = 0; i < emu->n_nodes; i++)
        if (now >= emu->nodes[i].next_hb)
            heartbeat(emu, &emu->nodes[i], now);
    stamp_events(emu);
}

/* -- set-up -------------------------------------------------------------------------------- */
int gs_emu_init(gs_emu_t *emu)
{
    if (emu->lock_ready && emu->serve_state != 0)
        return GS_E_STATE;
    if (!(emu->tick_s > 0) || emu->n_nodes < 1 || emu->n_nodes > GS_EMU_MAX_NODES ||
        emu->n_muscles < 0 || emu->n_muscles > GS_EMU_MAX_MUSCLES ||
        emu->n_truth_fields < 0 || emu->n_truth_fields > GS_EMU_MAX_TRUTH_FIELDS)
        return GS_E_PARAM;
    for (int i = 0; i < emu->n_muscles; i++) {
        if (emu->muscle_leg[i] < 0 || emu->muscle_leg[i] >= GS_EMU_LEGS ||
            emu->muscle_joint[i] < 0 || emu->muscle_joint[i] >= GS_EMU_JOINTS ||
            emu->muscle_valve[i] < 0 || emu->muscle_valve[i] >= emu->n_nodes)
            return GS_E_PARAM;
        gs_emu_muscle_reset(&emu->muscle[i]);
    }
    for (int i = 0; i < emu->n_nodes; i++) {
        gs_emu_node_t *n = &emu->nodes[i];
        if (n->kind < GS_EMU_ENCODER || n->kind > GS_EMU_VALVE || n->divider < 1)
            return GS_E_PARAM;
        if ((n->kind == GS_EMU_LOAD_CELL || n->kind == GS_EMU_VALVE) &&
            (n->muscle < 0 || n->muscle >= emu->n_muscles))
            return GS_E_PARAM;
        if (n->kind == GS_EMU_ENCODER && (n->leg < 0 || n->leg >= GS_EMU_LEGS || n->joint < 0 ||
                                          n->joint >= GS_EMU_JOINTS || !(n->lsb_deg > 0)))
            return GS_E_PARAM;
        n->state = GS_EMU_HB_BOOTUP;
        for (int k = 0; k < GS_EMU_N_FAULT_TYPES; k++)
            n->fault[k] = -1;
        n->n_faults = 0;
        n->emcy_sent = n->sent_tpdo = 0;
        n->bus_error_ticks = 0;
        n->last_len = 0;
        n->stuck_len = -1;
        n->n_late = 0;
        n->sync_count = n->samples = 0;
        n->vib_t = n->drift = 0.0;
        n->latched = n->has_counter = n->has_valid = n->has_ctrl_hb = 0;
        n->rpdo_ok = n->rpdo_bad = 0;
        if (n->kind == GS_EMU_VALVE)
            valve_reset(emu, n);
    }
    int rc = gs_emu_wearer_init(&emu->wearer);
    if (rc)
        return rc;
    emu->tick = 0;
    emu->t_s = 0.0;
    emu->has_last_sync = 0;
    emu->next_tick_s = emu->next_hk_s = 0.0;
    emu->n_faults = emu->n_pending = emu->n_active = 0;
    emu->n_out = emu->n_events = emu->n_stamped = emu->n_truth = 0;
    emu->truth_used = 0;
    emu->n_sync = emu->sync_gaps = emu->send_errors = emu->sent = emu->rx = 0;
    emu->foreign_sync = emu->out_dropped = emu->events_dropped = emu->truth_dropped = 0;
    emu->sync_late = 0;
    emu->sync_lag_max_s = 0.0;
    if (!emu->lock_ready) {
        /* priority inheritance: with the serve thread at SCHED_FIFO (--rt-priority), a
         * Python thread holding the lock for its few-us copy runs at the thread's
         * priority until it lets go, instead of being preempted while holding it */
        pthread_mutexattr_t a;
        if (pthread_mutexattr_init(&a))
            return GS_E_IO;
        pthread_mutexattr_setprotocol(&a, PTHREAD_PRIO_INHERIT);
        int rc = pthread_mutex_init(&emu->lock, &a);
        pthread_mutexattr_destroy(&a);
        if (rc) {
            errno = rc;
            return GS_E_IO;
        }
        emu->lock_ready = 1;
    }
    emu->serve_state = emu->serve_stop = emu->serve_rc = 0;
    return GS_OK;
}

/* -- frame I/O ------------------------------------------------------------------------------ */
static int flush_out(gs_emu_t *emu, gs_can_bus_t *bus)
{
    struct can_frame f[64];
    int sent = 0;
    for (int i = 0; i < emu->n_out; i += 64) {
        int k = emu->n_out - i < 64 ? emu->n_out - i : 64;
        memset(f, 0, sizeof f[0] * (size_t)k);
        for (int j = 0; j < k; j++) {
            f[j].can_id = emu->out[i + j].can_id;
            f[j].len = emu->out[i + j].len;
            memcpy(f[j].data, emu->out[i + j].data, 8);
        }
        int rc = gs_can_write_batch(bus, f, (size_t)k);
        if (rc < 0) {
            emu->n_out = 0;
            return rc;
        }
        emu->sent += (uint64_t)rc;
        emu->send_errors += (uint64_t)(k - rc);
        sent += rc;
    }
    emu->n_out = 0;
    return sent;
}

static double mono_s(uint64_t ns) { return (double)ns * 1e-9; }

/* When housekeeping has something to do next: a heartbeat, or a valve watchdog
 * (ValveNode.check trips once now - last > bound: just after the bound). */
static double next_due(const gs_emu_t *emu)
{
    double due = INFINITY;
    for (int i = 0; i < emu->n_nodes; i++) {
        const gs_emu_node_t *n = &emu->nodes[i];
        if (n->next_hb < due)
            due = n->next_hb;
        if (n->kind != GS_EMU_VALVE || n->latched || n->state != GS_EMU_HB_OPERATIONAL)
            continue;
        if (n->has_valid && n->last_valid + n->watchdog_s < due)
            due = n->last_valid + n->watchdog_s;
        if (n->has_ctrl_hb && n->last_ctrl_hb + n->hb_timeout_s < due)
            due = n->last_ctrl_hb + n->hb_timeout_s;
    }
    return due + 1e-6;
}

#define RX_BATCH 64

/* The SYNCs of a batch just answered: how long after reaching the socket (its receive
 * stamp), counted when over a tick (the emulator's own part of a late answer). */
static void sync_lag(gs_emu_t *emu, const gs_can_rx_t *rx, int n, uint64_t sent_ns)
{
    for (int i = 0; i < n; i++) {
        uint32_t id = rx[i].frame.can_id;
        if ((id & (CAN_RTR_FLAG | CAN_EFF_FLAG)) || (id & CAN_SFF_MASK) != SYNC_ID ||
            rx[i].t_ns > sent_ns)
            continue;
        double lag = (double)(sent_ns - rx[i].t_ns) * 1e-9;
        if (lag > emu->tick_s)
            emu->sync_late++;
        if (lag > emu->sync_lag_max_s)
            emu->sync_lag_max_s = lag;
    }
}

/* The serve loop, with emu->lock held except while it waits on the bus. threaded: the
 * serve thread's (runs until serve_stop; never returns for Python), else gs_emu_serve's
 * slice (returns when events or truth records wait for Python). */
static int serve_loop(gs_emu_t *emu, gs_can_bus_t *bus, uint64_t until_ns, int64_t max_ticks,
                      int threaded)
{
    gs_can_rx_t rx[RX_BATCH];
    int rc = 0;
    pthread_mutex_lock(&emu->lock);
    if (emu->n_out && (rc = flush_out(emu, bus)) < 0)
        goto out;
    for (;;) {
        uint64_t now_ns = gs_can_now_ns();
        double now = mono_s(now_ns);
        rc = 0;
        if (now_ns >= until_ns || (max_ticks >= 0 && emu->tick >= max_ticks) ||
            emu->serve_stop)
            goto out;
        if (!threaded && (emu->n_stamped > 0 || emu->n_truth >= GS_EMU_TRUTH_RECORDS / 2 ||
                          emu->truth_used >= GS_EMU_TRUTH_BYTES / 2))
            goto out;                          /* Python writes them to the truth log */
        double wake = mono_s(until_ns);
        double due = next_due(emu);
        if (due < wake)
            wake = due;
        if (emu->free_run && emu->next_tick_s < wake)
            wake = emu->next_tick_s;
        if (threaded && wake > now + GS_EMU_SERVE_POLL_NS * 1e-9)
            wake = now + GS_EMU_SERVE_POLL_NS * 1e-9;     /* look at serve_stop again */
        if (wake > now) {
            pthread_mutex_unlock(&emu->lock);
            rc = gs_can_wait(bus, (int64_t)((wake - now) * 1e9) + 1);
            pthread_mutex_lock(&emu->lock);
            if (rc < 0)
                goto out;
        }
        for (;;) {
            int n = gs_can_read_batch(bus, rx, RX_BATCH);
            if (n < 0) {
                rc = n;
                goto out;
            }
            if (n == 0)
                break;
            now = mono_s(gs_can_now_ns());
            uint64_t first_sync_ns = 0;
            for (int i = 0; i < n; i++) {
                uint32_t id = rx[i].frame.can_id;
                if (id & CAN_RTR_FLAG)
                    continue;
                id &= (id & CAN_EFF_FLAG) ? CAN_EFF_MASK : CAN_SFF_MASK;
                if (id == SYNC_ID && !first_sync_ns)
                    first_sync_ns = rx[i].t_ns;
                handle_frame(emu, id, rx[i].frame.data, rx[i].frame.len, now);
            }
            if (emu->n_out && (rc = flush_out(emu, bus)) < 0)
                goto out;
            if (first_sync_ns)
                sync_lag(emu, rx, n, gs_can_now_ns());
            if (n < RX_BATCH)
                break;
        }
        now = mono_s(gs_can_now_ns());
        if (emu->free_run && now >= emu->next_tick_s) {
            tick_once(emu, 0);
            emu->next_tick_s += emu->tick_s;
            if (emu->next_tick_s < now - 0.1)
                emu->next_tick_s = now + emu->tick_s;
        }
        if (now >= next_due(emu))
            housekeeping(emu, now);
        if (emu->n_out && (rc = flush_out(emu, bus)) < 0)
            goto out;
    }
out:
    pthread_mutex_unlock(&emu->lock);
    return rc < 0 ? rc : 0;
}

int gs_emu_serve(gs_emu_t *emu, gs_can_bus_t *bus, uint64_t until_ns, int64_t max_ticks)
{
    if (emu->serve_state != 0)
        return GS_E_STATE;
    return serve_loop(emu, bus, until_ns, max_ticks, 0);
}

/* -- the serve thread ------------------------------------------------------------------------- */
static void *serve_thread(void *arg)
{
    gs_emu_t *emu = arg;
    int rc = serve_loop(emu, emu->serve_bus, UINT64_MAX, emu->serve_max_ticks, 1);
    pthread_mutex_lock(&emu->lock);
    emu->serve_rc = rc;
    emu->serve_state = 2;
    pthread_mutex_unlock(&emu->lock);
    return NULL;
}

int gs_emu_serve_start(gs_emu_t *emu, gs_can_bus_t *bus, int64_t max_ticks, int rt_priority)
{
    if (!emu->lock_ready || emu->serve_state != 0)
        return GS_E_STATE;
    if (rt_priority < 0 || rt_priority > 99)
        return GS_E_PARAM;
    emu->serve_bus = bus;
    emu->serve_max_ticks = max_ticks;
    emu->serve_stop = 0;
    emu->serve_rc = 0;
    emu->serve_state = 1;
    /* signals stay with Python's main thread: the new thread starts with all blocked */
    sigset_t all, old;
    sigfillset(&all);
    pthread_sigmask(SIG_SETMASK, &all, &old);
    int rc = pthread_create(&emu->serve_thread, NULL, serve_thread, emu);
    pthread_sigmask(SIG_SETMASK, &old, NULL);
    if (rc) {
        emu->serve_state = 0;
        errno = rc;
        return GS_E_IO;
    }
    emu->serve_fifo = 0;
    if (rt_priority > 0) {           /* EPERM without CAP_SYS_NICE / RLIMIT_RTPRIO: as is */
        struct sched_param sp = {.sched_priority = rt_priority};
        if (pthread_setschedparam(emu->serve_thread, SCHED_FIFO, &sp) == 0)
            emu->serve_fifo = rt_priority;
    }
    return GS_OK;
}

int gs_emu_serve_running(gs_emu_t *emu)
{
    pthread_mutex_lock(&emu->lock);
    int running = emu->serve_state == 1;
    pthread_mutex_unlock(&emu->lock);
    return running;
}

int gs_emu_serve_stop(gs_emu_t *emu)
{
    if (!emu->lock_ready || emu->serve_state == 0)   /* only this caller sets it non-zero */
        return GS_OK;
    pthread_mutex_lock(&emu->lock);
    emu->serve_stop = 1;
    pthread_mutex_unlock(&emu->lock);
    pthread_join(emu->serve_thread, NULL);
    emu->serve_state = 0;
    emu->serve_stop = 0;
    return emu->serve_rc;
}

/* -- Python's entry points: each takes the lock --------------------------------------------- */
static void status(const gs_emu_t *emu, gs_emu_status_t *st)
{
    const gs_emu_wearer_t *w = &emu->wearer;
    st->t_s = emu->t_s;
    st->tick = emu->tick;
    st->n_sync = emu->n_sync;
    st->sync_gaps = emu->sync_gaps;
    st->send_errors = emu->send_errors;
    st->sent = emu->sent;
    st->rx = emu->rx;
    st->foreign_sync = emu->foreign_sync;
    st->out_dropped = emu->out_dropped;
    st->events_dropped = emu->events_dropped;
    st->truth_dropped = emu->truth_dropped;
    st->sync_late = emu->sync_late;
    st->sync_lag_max_s = emu->sync_lag_max_s;
    for (int leg = 0; leg < GS_EMU_LEGS; leg++)
        st->phase_rad[leg] = w->phase[leg];
    st->freq_hz = w->pd;
    st->stance = w->stance;
    st->walking = w->act_lin > 0.0;
    st->serve_state = emu->serve_state;
}

void gs_emu_status(gs_emu_t *emu, gs_emu_status_t *out)
{
    pthread_mutex_lock(&emu->lock);
    status(emu, out);
    pthread_mutex_unlock(&emu->lock);
}

void gs_emu_take(gs_emu_t *emu, gs_emu_take_t *out)
{
    pthread_mutex_lock(&emu->lock);
    int n = emu->n_stamped;
    memcpy(out->events, emu->events, (size_t)n * sizeof emu->events[0]);
    out->n_events = n;
    events_consumed(emu, n);
    out->n_truth = emu->n_truth;
    out->truth_used = emu->truth_used;
    memcpy(out->truth, emu->truth, (size_t)emu->n_truth * sizeof emu->truth[0]);
    memcpy(out->truth_buf, emu->truth_buf, emu->truth_used);
    truth_consumed(emu);
    status(emu, &out->status);
    pthread_mutex_unlock(&emu->lock);
}

#define LOCKED(call)                        \
    do {                                    \
        pthread_mutex_lock(&emu->lock);     \
        call;                               \
        pthread_mutex_unlock(&emu->lock);   \
    } while (0)

void gs_emu_boot(gs_emu_t *emu, double now_s) { LOCKED(boot_all(emu, now_s)); }

void gs_emu_handle(gs_emu_t *emu, uint32_t can_id, const uint8_t *data, int len, double now_s)
{
    LOCKED(handle_frame(emu, can_id, data, len, now_s));
}

void gs_emu_tick(gs_emu_t *emu, int sync) { LOCKED(tick_once(emu, sync)); }

void gs_emu_housekeeping(gs_emu_t *emu, double now_s) { LOCKED(housekeeping(emu, now_s)); }

int gs_emu_fault_add(gs_emu_t *emu, const gs_emu_fault_t *f)
{
    int rc;
    LOCKED(rc = fault_add(emu, f));
    return rc;
}

void gs_emu_fault_update(gs_emu_t *emu) { LOCKED(fault_update(emu)); }

void gs_emu_fault_clear(gs_emu_t *emu, int node) { LOCKED(fault_clear(emu, node)); }

void gs_emu_stamp_events(gs_emu_t *emu) { LOCKED(stamp_events(emu)); }

void gs_emu_events_consumed(gs_emu_t *emu, int n) { LOCKED(events_consumed(emu, n)); }

void gs_emu_truth_consumed(gs_emu_t *emu) { LOCKED(truth_consumed(emu)); }

int gs_emu_flush(gs_emu_t *emu, gs_can_bus_t *bus)
{
    pthread_mutex_lock(&emu->lock);
    /* while the serve thread runs, it owns the bus and the outbox */
    int rc = emu->serve_state == 1 ? GS_E_STATE : flush_out(emu, bus);
    pthread_mutex_unlock(&emu->lock);
    return rc;
}
