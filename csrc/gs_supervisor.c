/* The safety supervisor (see gs_supervisor.h for states, faults, bounds). */
#include "gs_supervisor.h"

#include <math.h>
#include <string.h>

#include "gs_can.h"

#define PI 3.14159265358979323846

/* Faults that make the estimator input unusable: the joint runs on memory. */
#define INPUT_FAULTS (GS_FAULT_STALE | GS_FAULT_INVALID | GS_FAULT_STUCK | GS_FAULT_RATE | \
                      GS_FAULT_RANGE)
/* Faults whose active state is held until an operator reset. */
#define HELD_FAULTS (GS_FAULT_OP_STOP | GS_FAULT_TERM)
/* the estimator's own faults: while resuming they only delay the ramp-in (header) */
#define EST_FAULTS (GS_FAULT_EST_OMEGA | GS_FAULT_EST_AMPL | GS_FAULT_EST_TRACK)

uint32_t gs_sup_reaction(uint32_t fault, int32_t valve_node)
{
    switch (fault) {
    case GS_FAULT_HB_LOST:
    case GS_FAULT_EMCY:
        return valve_node ? GS_REACT_SAFE_STOP : GS_REACT_FADE;
    case GS_FAULT_RANGE:
    case GS_FAULT_FORCE:
    case GS_FAULT_BUS_OFF:
    case GS_FAULT_OP_STOP:
    case GS_FAULT_SPOOF:
        return GS_REACT_SAFE_STOP;
    case GS_FAULT_STALE:
    case GS_FAULT_INVALID:
    case GS_FAULT_STUCK:
    case GS_FAULT_RATE:
    case GS_FAULT_EST_OMEGA:
    case GS_FAULT_EST_AMPL:
    case GS_FAULT_EST_TRACK:
    case GS_FAULT_STOPPED:
    case GS_FAULT_OVERRUN:
    case GS_FAULT_BUS_ERROR:
    case GS_FAULT_TERM:
        return GS_REACT_FADE;
    default:
        return GS_REACT_NONE;
    }
}

int32_t gs_sup_bound_ticks(const gs_sup_params_t *p, uint32_t fault)
{
    switch (fault) {
    case GS_FAULT_HB_LOST: return p->hb_timeout_ticks + 1;
    case GS_FAULT_STALE: {
        int32_t ins = p->insole_used ? p->stale_ticks * p->insole_period_ticks : 0;
        return ins > p->stale_ticks ? ins : p->stale_ticks;
    }
    case GS_FAULT_INVALID: return p->invalid_ticks;
    case GS_FAULT_RANGE: return p->range_ticks;
    case GS_FAULT_STUCK: return p->stuck_ticks + 1;   /* counted from the last change */
    case GS_FAULT_RATE: return p->rate_ticks;
    case GS_FAULT_EST_OMEGA:
    case GS_FAULT_EST_AMPL:
    case GS_FAULT_EST_TRACK: return p->est_ticks;
    case GS_FAULT_STOPPED: return p->stop_ticks;
    case GS_FAULT_FORCE: return p->force_ticks;
    case GS_FAULT_OVERRUN: return p->overrun_ticks;
    case GS_FAULT_BUS_ERROR:
    case GS_FAULT_BUS_OFF:
    case GS_FAULT_OP_STOP:
    case GS_FAULT_TERM:
    case GS_FAULT_EMCY:
    case GS_FAULT_SPOOF: return 1;
    default: return -1;
    }
}

int gs_supervisor_init(gs_supervisor_t *s, const gs_sup_params_t *p)
{
    if (!s || !p)
        return GS_E_PARAM;
    if (!(p->tick_s > 0) || !(p->ramp_s > 0) || !(p->fade_s > 0) || !(p->level_max >= 0) ||
        !(p->level_rate_per_s > 0))
        return GS_E_PARAM;
    if (p->n_joints < 1 || p->n_joints > GS_MAX_JOINTS || p->n_nodes < 1 ||
        p->n_nodes > GS_MAX_NODES)
        return GS_E_RANGE;
    if (p->hb_timeout_ticks < 1 || p->hb_boot_ticks < 0 || p->stale_ticks < 1 ||
        p->invalid_ticks < 1 || p->range_ticks < 1 || p->stuck_ticks < 2 || p->rate_ticks < 1 ||
        p->est_ticks < 1 || p->stop_ticks < 1 || p->force_ticks < 1 || p->overrun_ticks < 1 ||
        p->converge_ticks < 1 || (p->insole_used && p->insole_period_ticks < 1))
        return GS_E_PARAM;
    if (!(p->angle_max_rad > p->angle_min_rad) || !(p->rate_max_rad_s > 0) ||
        !(p->force_max_n > 0) || !(p->force_err_n > 0) ||
        !(p->omega_max_rad_s > p->omega_min_rad_s) || !(p->omega_min_rad_s >= 0) ||
        !(p->amp_min_rad >= 0) || !(p->stop_range_rad > 0))
        return GS_E_PARAM;
    if (p->track_window_ticks < GS_SUP_TRACK_BLOCKS || !(p->track_ratio > 0) ||
        (p->resume_after_stop != 0 && p->resume_after_stop != 1))
        return GS_E_PARAM;
    memset(s, 0, sizeof(*s));
    s->p = *p;
    gs_supervisor_reset(s);
    return GS_OK;
}

void gs_supervisor_reset(gs_supervisor_t *s)
{
    gs_sup_params_t p = s->p;
    memset(s, 0, sizeof(*s));
    s->p = p;
    s->state = GS_SUP_WAITING;
    for (int n = 0; n < GS_MAX_NODES; n++)
        s->hb_last[n] = -1;
}

static void push_event(gs_sup_output_t *out, uint64_t tick, int32_t kind, int32_t from,
                       int32_t to, int32_t joint, uint32_t fault, uint32_t reaction, double value)
{
    if (out->n_events >= GS_SUP_MAX_EVENTS)
        return;
    gs_sup_event_t *e = &out->events[out->n_events++];
    e->tick = tick;
    e->kind = kind;
    e->from_state = from;
    e->to_state = to;
    e->joint = joint;
    e->fault = fault;
    e->reaction = reaction;
    e->value = value;
}

static void set_state(gs_supervisor_t *s, gs_sup_output_t *out, int32_t to)
{
    if (s->state == to)
        return;
    push_event(out, s->tick, GS_EV_STATE, s->state, to, -1, 0, GS_REACT_NONE, s->scale);
    if (to == GS_SUP_FADE_OUT) {
        s->fade_from = s->scale;
        s->progress = 0.0;
    } else if (to == GS_SUP_RAMP_IN) {
        s->progress = 0.0;
        s->resuming = 0;
    }
    s->state = to;
}

int gs_sup_assisting(int32_t state)
{
    return state == GS_SUP_RAMP_IN || state == GS_SUP_ASSIST || state == GS_SUP_FADE_OUT;
}

int gs_sup_angle_plausible(const gs_sup_params_t *p, double prev_rad, double age_s,
                           double angle_rad)
{
    if (!isfinite(angle_rad) || angle_rad < p->angle_min_rad || angle_rad > p->angle_max_rad)
        return 0;
    return !isfinite(prev_rad) || fabs(angle_rad - prev_rad) <= p->rate_max_rad_s * age_s;
}

/* One tick of the motion window with the tick's valid angle (NaN: none); then j->moving:
 * the joint moved by stop_range within the last stuck_ticks (header: STUCK), the range of
 * its samples over the window's blocks. */
static void motion_window(const gs_sup_params_t *p, gs_sup_joint_state_t *j, double v)
{
    /* at most stuck_ticks: two joints that stop together are both still by the time a
     * frozen one's count reaches stuck_ticks */
    int32_t len = p->stuck_ticks / GS_SUP_MOVE_BLOCKS;
    if (len < 1) len = 1;
    if (++j->move_age > len) {
        j->move_blk = (j->move_blk + 1) % GS_SUP_MOVE_BLOCKS;
        j->move_cnt[j->move_blk] = 0;
        j->move_age = 1;
    }
    const int b = j->move_blk;
    if (!isnan(v)) {
        if (j->move_cnt[b] == 0 || v < j->move_min[b]) j->move_min[b] = v;
        if (j->move_cnt[b] == 0 || v > j->move_max[b]) j->move_max[b] = v;
        j->move_cnt[b]++;
    }
    double lo = INFINITY, hi = -INFINITY;
    for (int k = 0; k < GS_SUP_MOVE_BLOCKS; k++) {
        if (j->move_cnt[k] <= 0) continue;
        if (j->move_min[k] < lo) lo = j->move_min[k];
        if (j->move_max[k] > hi) hi = j->move_max[k];
    }
    j->moving = hi - lo >= p->stop_range_rad;
}

/* One tick of EST_TRACK's window with the tick's valid angle (NaN: none), the estimate and
 * the amplitude; then t->ratio: the RMS of the angle's motion over the window that the
 * estimate does not explain, over the window's smallest amplitude (at least amp_min)
 * (header: EST_TRACK). Fewer valid pairs than half the window: no evidence, 0. */
static void track_window(const gs_sup_params_t *p, gs_sup_track_t *t, double x, double y,
                         double amp)
{
    int32_t len = p->track_window_ticks / GS_SUP_TRACK_BLOCKS;
    if (++t->age > len) {
        t->blk = (t->blk + 1) % GS_SUP_TRACK_BLOCKS;
        const int b = t->blk;
        t->sx[b] = t->sy[b] = t->sxx[b] = t->syy[b] = t->sxy[b] = 0.0;
        t->n[b] = t->ticks[b] = 0;
        t->age = 1;
    }
    const int b = t->blk;
    if (t->ticks[b] == 0 || !(amp >= t->amp_min[b]))
        t->amp_min[b] = isnan(amp) ? 0.0 : amp;
    t->ticks[b]++;
    if (isfinite(x) && isfinite(y)) {
        t->sx[b] += x;
        t->sy[b] += y;
        t->sxx[b] += x * x;
        t->syy[b] += y * y;
        t->sxy[b] += x * y;
        t->n[b]++;
    }
    double sx = 0, sy = 0, sxx = 0, syy = 0, sxy = 0, a = INFINITY;
    int32_t n = 0;
    for (int k = 0; k < GS_SUP_TRACK_BLOCKS; k++) {
        if (t->ticks[k] <= 0) continue;
        sx += t->sx[k]; sy += t->sy[k];
        sxx += t->sxx[k]; syy += t->syy[k]; sxy += t->sxy[k];
        n += t->n[k];
        if (t->amp_min[k] < a) a = t->amp_min[k];
    }
    if (a < p->amp_min_rad) a = p->amp_min_rad;
    t->ratio = 0.0;
    if (2 * n < p->track_window_ticks || !(a > 0))
        return;
    const double mx = sx / n, my = sy / n;
    const double vx = sxx / n - mx * mx, vy = syy / n - my * my, cxy = sxy / n - mx * my;
    double vu = cxy > 0 && vy > 0 ? vx - cxy * cxy / vy : vx;   /* unexplained, rad^2 */
    t->ratio = sqrt(vu > 0 ? vu : 0.0) / a;
}

/* Per-joint detectors; returns the joint's active fault bits and the offending value. */
static uint32_t joint_detect(gs_supervisor_t *s, gs_sup_joint_state_t *j,
                             const gs_sup_joint_in_t *in, double dt, int check_est,
                             int commanding, int others_moving, double *value)
{
    const gs_sup_params_t *p = &s->p;
    uint32_t f = 0;
    j->stale_run = in->angle_fresh ? 0 : j->stale_run + 1;
    j->fstale_run = in->force_fresh ? 0 : j->fstale_run + 1;
    j->prev_age_s += dt;
    if (j->stale_run >= p->stale_ticks)
        j->stuck_run = -1;           /* no samples: STALE, not STUCK */
    if (in->angle_fresh) {
        double v = in->angle_rad;
        if (isnan(v) || isinf(v)) {
            j->invalid_run++;
            j->stuck_run = -1;       /* an invalid sample: INVALID, not STUCK */
        } else {
            j->invalid_run = 0;
            int out_of_range = v < p->angle_min_rad || v > p->angle_max_rad;
            j->range_run = out_of_range ? j->range_run + 1 : 0;
            if (j->have_prev) {
                if (memcmp(&v, &j->prev_angle, sizeof v) != 0)
                    j->stuck_run = -1;   /* counted up to 0 below: ticks since the last change */
                double rate = fabs(v - j->prev_angle) / j->prev_age_s;
                j->rate_run = rate > p->rate_max_rad_s ? j->rate_run + 1 : 0;
            }
            j->prev_age_s = 0.0;
            if (fabs(v - j->anchor_angle) > p->stop_range_rad || !j->have_prev) {
                j->anchor_angle = v;
                j->still_run = 0;
            }
            j->prev_angle = v;
            j->have_prev = 1;
        }
    }
    motion_window(p, j, in->angle_fresh && isfinite(in->angle_rad) ? in->angle_rad : NAN);
    track_window(p, &j->track, in->angle_fresh ? in->angle_rad : NAN, in->theta_hat_rad,
                 in->amplitude_rad);
    j->still_run++;
    j->stuck_run++;
    if (in->force_fresh && !isnan(in->force_n)) {
        j->finvalid_run = 0;
        j->frange_run = fabs(in->force_n) > p->force_max_n ? j->frange_run + 1 : 0;
        int bad = commanding && fabs(in->force_n - in->force_cmd_n) > p->force_err_n;
        j->force_run = bad ? j->force_run + 1 : 0;
    } else if (in->force_fresh) {
        j->finvalid_run++;
    }
    if (check_est) {
        /* a joint that has not moved by stop_range within stuck_ticks holds the counts:
         * the estimator of a still wearer is not diverging (STOPPED covers standing) */
        int moving = j->moving;
        int bad_omega = in->omega_rad_s < p->omega_min_rad_s ||
                        in->omega_rad_s > p->omega_max_rad_s || isnan(in->omega_rad_s);
        int bad_ampl = !(in->amplitude_rad >= p->amp_min_rad);
        j->omega_run = !bad_omega ? 0 : j->omega_run + moving;
        j->ampl_run = !bad_ampl ? 0 : j->ampl_run + moving;
        j->track_run = !(j->track.ratio > p->track_ratio) ? 0 : j->track_run + moving;
    } else {
        j->omega_run = j->ampl_run = j->track_run = 0;
    }
    if (j->stale_run >= p->stale_ticks || j->fstale_run >= p->stale_ticks) { f |= GS_FAULT_STALE; *value = j->stale_run; }
    if (j->invalid_run >= p->invalid_ticks) { f |= GS_FAULT_INVALID; *value = in->angle_rad; }
    if (j->finvalid_run >= p->invalid_ticks) { f |= GS_FAULT_INVALID; *value = in->force_n; }
    if (j->range_run >= p->range_ticks) { f |= GS_FAULT_RANGE; *value = in->angle_rad; }
    if (j->frange_run >= p->range_ticks) { f |= GS_FAULT_RANGE; *value = in->force_n; }
    if (check_est && others_moving && j->stuck_run >= p->stuck_ticks) { f |= GS_FAULT_STUCK; *value = j->prev_angle; }
    if (j->rate_run >= p->rate_ticks) { f |= GS_FAULT_RATE; *value = in->angle_rad; }
    if (j->omega_run >= p->est_ticks) { f |= GS_FAULT_EST_OMEGA; *value = in->omega_rad_s; }
    if (j->ampl_run >= p->est_ticks) { f |= GS_FAULT_EST_AMPL; *value = in->amplitude_rad; }
    if (j->track_run >= p->est_ticks) { f |= GS_FAULT_EST_TRACK; *value = j->track.ratio; }
    if (check_est && j->still_run >= p->stop_ticks) { f |= GS_FAULT_STOPPED; *value = j->still_run; }
    if (j->force_run >= p->force_ticks) { f |= GS_FAULT_FORCE; *value = in->force_n; }

    /* ready only as EST_* would let it assist: the angle must also follow the estimate
     * (a "converged" estimate that does not yet explain the joint's motion ramped in and
     * was faded EST_TRACK 0.2 s later) */
    int in_band = in->converged && in->omega_rad_s >= p->omega_min_rad_s &&
                  in->omega_rad_s <= p->omega_max_rad_s && in->amplitude_rad >= p->amp_min_rad &&
                  !(j->track.ratio > p->track_ratio) &&
                  j->still_run < p->stop_ticks && !(f & INPUT_FAULTS);
    j->conv_run = in_band ? j->conv_run + 1 : 0;
    return f;
}

int gs_supervisor_step(gs_supervisor_t *s, const gs_sup_input_t *in, gs_sup_output_t *out)
{
    const gs_sup_params_t *p = &s->p;
    double dt = in->dt_s > 0 ? in->dt_s : p->tick_s;
    uint32_t prev_faults = s->faults;
    uint32_t faults = s->faults & HELD_FAULTS;
    double values[GS_N_FAULTS] = {0};
    out->n_events = 0;
    s->tick++;

    /* Commands. */
    if (in->cmd & GS_CMD_RESET) {
        push_event(out, s->tick, GS_EV_COMMAND, s->state, s->state, -1, GS_CMD_RESET, 0, 0);
        s->faults_latched = 0;
        faults &= ~HELD_FAULTS;
        prev_faults &= ~HELD_FAULTS;
        s->term = 0;
        if (s->state == GS_SUP_SAFE_STOP) {
            set_state(s, out, GS_SUP_WAITING);
            s->scale = 0;
            for (int n = 0; n < GS_MAX_NODES; n++)
                s->hb_last[n] = -1;
            s->node_seen_mask = 0;
            s->boot_tick = s->tick;
            memset(s->j, 0, sizeof s->j);
        }
        s->assist_requested = 0;
        s->resuming = 0;
        s->faults = faults;
        prev_faults = faults;
    }
    if (in->cmd & GS_CMD_STOP)
        faults |= GS_FAULT_OP_STOP;
    if (in->cmd & GS_CMD_TERM) {
        faults |= GS_FAULT_TERM;
        s->term = 1;
        s->assist_requested = 0;
        s->resuming = 0;
    }
    if (in->cmd & GS_CMD_ASSIST_OFF) {
        push_event(out, s->tick, GS_EV_COMMAND, s->state, s->state, -1, GS_CMD_ASSIST_OFF, 0, 0);
        s->assist_requested = 0;
        s->resuming = 0;
    }
    if (in->cmd & GS_CMD_ASSIST_ON) {
        int refuse = s->term || s->state == GS_SUP_SAFE_STOP || (faults & GS_FAULT_OP_STOP);
        push_event(out, s->tick, refuse ? GS_EV_REFUSED : GS_EV_COMMAND, s->state, s->state, -1,
                   GS_CMD_ASSIST_ON, 0, 0);
        if (!refuse) {
            s->assist_requested = 1;
            s->resuming = 0;
        }
    }

    /* Heartbeats. */
    int all_up = 1;
    uint32_t lost_valve = 0;
    for (int n = 0; n < p->n_nodes; n++) {
        uint32_t bit = 1u << n;
        if (in->hb_rx_mask & bit) {
            s->hb_last[n] = (int64_t)s->tick;
            s->node_seen_mask |= bit;
        }
        int lost;
        if (s->hb_last[n] < 0)
            lost = s->tick - s->boot_tick > (uint64_t)p->hb_boot_ticks;
        else
            lost = (int64_t)s->tick - s->hb_last[n] > p->hb_timeout_ticks;
        if (lost) {
            faults |= GS_FAULT_HB_LOST;
            values[0] = n;
            if (p->valve_node_mask & bit)
                lost_valve = 1;
        }
        if (s->hb_last[n] < 0 || lost || !(in->hb_op_mask & bit))
            all_up = 0;
    }

    /* Emergency messages: a node reporting its own error (a valve that vented itself
     * cannot assist until it is started again: safe stop, then an operator reset, whose
     * WAITING state sends NMT START). */
    uint32_t emcy_valve = 0;
    uint32_t nodes = p->n_nodes >= 32 ? 0xFFFFFFFFu : (1u << p->n_nodes) - 1;
    if (in->emcy_mask & nodes) {
        faults |= GS_FAULT_EMCY;
        values[15] = in->emcy_code;
        emcy_valve = (in->emcy_mask & p->valve_node_mask) != 0;
    }

    /* Process data and estimator, per joint (not while waiting for the nodes). */
    int ready = 1;
    uint32_t jf_all = 0;
    int check_est = gs_sup_assisting(s->state);
    int commanding = s->state != GS_SUP_WAITING && s->state != GS_SUP_SAFE_STOP;
    uint32_t moving = 0;   /* joints that moved by stop_range within the last stuck_ticks */
    for (int k = 0; k < p->n_joints; k++)
        if (s->j[k].moving)
            moving |= 1u << k;
    for (int k = 0; k < p->n_joints; k++) {
        double v = 0;
        uint32_t jf = 0;
        int others_moving = p->n_joints == 1 || (moving & ~(1u << k)) != 0;
        if (s->state != GS_SUP_WAITING)
            jf = joint_detect(s, &s->j[k], &in->joints[k], dt, check_est, commanding,
                              others_moving, &v);
        out->joint_faults[k] = jf;
        jf_all |= jf;
        for (int b = 0; b < GS_N_FAULTS; b++)
            if (jf & (1u << b))
                values[b] = v;
        if (s->j[k].conv_run < p->converge_ticks)
            ready = 0;
        out->use_memory[k] = (jf & INPUT_FAULTS) != 0;
    }
    faults |= jf_all;
    if (s->state != GS_SUP_WAITING && p->insole_used) {
        s->insole_stale_run = in->insole_fresh ? 0 : s->insole_stale_run + 1;
        if (s->insole_stale_run >= p->stale_ticks * p->insole_period_ticks)
            faults |= GS_FAULT_STALE;
    }
    if (in->bus_err_flags & (GS_CAN_ERR_BUSOFF | GS_CAN_ERR_PEER_GONE))
        faults |= GS_FAULT_BUS_OFF;
    if (in->spoof_rx) {
        faults |= GS_FAULT_SPOOF;
        values[16] = in->spoof_rx;
    }
    if (in->bus_err_flags & (GS_CAN_ERR_CONTROLLER | GS_CAN_ERR_OTHER | GS_CAN_ERR_RESTARTED))
        faults |= GS_FAULT_BUS_ERROR;
    /* missed deadlines: the previous tick overran, or ticks were skipped before this one */
    int32_t skipped = (int32_t)floor(dt / p->tick_s + 0.5) - 1;
    int32_t missed = (skipped > 0 ? skipped : 0) + (in->overrun_run > 0);
    s->miss_run = missed ? s->miss_run + missed : 0;
    if ((int64_t)in->overrun_run >= p->overrun_ticks || s->miss_run >= p->overrun_ticks) {
        faults |= GS_FAULT_OVERRUN;
        values[10] = s->miss_run > (int32_t)in->overrun_run ? s->miss_run : (int32_t)in->overrun_run;
    }

    /* Edges and reactions. */
    uint32_t raised = faults & ~prev_faults;
    uint32_t react = GS_REACT_NONE;
    for (int b = 0; b < GS_N_FAULTS; b++) {
        uint32_t bit = 1u << b;
        if (raised & bit) {
            int32_t valve = bit == GS_FAULT_HB_LOST ? (int32_t)lost_valve
                          : bit == GS_FAULT_EMCY ? (int32_t)emcy_valve : 0;
            uint32_t r = gs_sup_reaction(bit, valve);
            int joint = -1;
            for (int k = 0; k < p->n_joints; k++)
                if (out->joint_faults[k] & bit) { joint = k; break; }
            push_event(out, s->tick, GS_EV_FAULT, s->state, s->state, joint, bit, r, values[b]);
            if (r > react)
                react = r;
        } else if ((prev_faults & bit) && !(faults & bit)) {
            push_event(out, s->tick, GS_EV_CLEARED, s->state, s->state, -1, bit, 0, 0);
        }
    }
    /* A lost valve node keeps demanding a safe stop while it stays lost. */
    if (lost_valve && s->state != GS_SUP_WAITING)
        react = GS_REACT_SAFE_STOP;
    s->faults = faults;
    s->faults_latched |= faults;
    uint32_t blocking = faults & ~GS_FAULT_STOPPED;   /* STOPPED only shows in ready */
    if (blocking)
        ready = 0;

    /* State machine. A kept request (header: resume_after_stop) is taken back by any
     * fault but the estimator's. */
    if (s->resuming && (raised & ~(GS_FAULT_STOPPED | EST_FAULTS)))
        s->assist_requested = s->resuming = 0;
    if (react == GS_REACT_SAFE_STOP && (s->state != GS_SUP_WAITING || (faults & GS_FAULT_OP_STOP))) {
        set_state(s, out, GS_SUP_SAFE_STOP);
        s->assist_requested = s->resuming = 0;
    }
    switch (s->state) {
    case GS_SUP_WAITING:
        if (all_up) {
            set_state(s, out, GS_SUP_LEARNING);
            /* the insole's staleness counts from here: what it was before a reset
             * (e.g. through a bus outage) is not this start's */
            s->insole_stale_run = 0;
        }
        break;
    case GS_SUP_LEARNING:
    case GS_SUP_TRANSPARENT:
        if (ready && s->assist_requested)
            set_state(s, out, GS_SUP_RAMP_IN);
        break;
    case GS_SUP_RAMP_IN:
    case GS_SUP_ASSIST:
        if (react == GS_REACT_FADE) {
            /* the wearer's stand alone keeps the request: ramp in again once ready;
             * after any other fault only the operator re-enables */
            if (p->resume_after_stop && !(raised & ~GS_FAULT_STOPPED) && s->assist_requested)
                s->resuming = 1;
            else
                s->assist_requested = 0;
        }
        if (!s->assist_requested || s->term || s->resuming)
            set_state(s, out, GS_SUP_FADE_OUT);
        break;
    default:
        break;
    }
    switch (s->state) {
    case GS_SUP_RAMP_IN:
        s->progress += dt / p->ramp_s;
        if (s->progress >= 1.0) {
            s->scale = 1.0;
            set_state(s, out, GS_SUP_ASSIST);
        } else {
            s->scale = 0.5 * (1.0 - cos(PI * s->progress));
        }
        break;
    case GS_SUP_ASSIST:
        s->scale = 1.0;
        break;
    case GS_SUP_FADE_OUT:
        s->progress += dt / p->fade_s;
        if (s->progress >= 1.0) {
            s->scale = 0.0;
            set_state(s, out, GS_SUP_TRANSPARENT);
        } else {
            s->scale = s->fade_from * 0.5 * (1.0 + cos(PI * s->progress));
        }
        break;
    default:
        s->scale = 0.0;
        break;
    }

    /* Support ratio, rate-limited towards the operator's target. */
    double target = in->level_target;
    if (!(target >= 0))
        target = 0;
    if (target > p->level_max)
        target = p->level_max;
    double step = p->level_rate_per_s * dt;
    if (target > s->level + step)
        s->level += step;
    else if (target < s->level - step)
        s->level -= step;
    else
        s->level = target;

    out->state = s->state;
    out->scale = s->scale;
    out->level = s->level;
    out->vent = s->state == GS_SUP_SAFE_STOP;
    out->ready = ready;
    out->assist_requested = s->assist_requested;
    out->resuming = s->resuming;
    out->faults = s->faults;
    out->faults_latched = s->faults_latched;
    return GS_OK;
}
