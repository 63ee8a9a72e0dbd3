/* Process-data codec of the orthosis protocol, on top of the cantools-generated
 * gs_orthosis codec (config/orthosis.dbc). See gs_protocol.h. */
#include "gs_protocol.h"

#include <math.h>
#include <string.h>

#include "gs_orthosis.h"

#define DEG_TO_RAD (3.14159265358979323846 / 180.0)

/* CANopen function codes */
#define FC_NMT 0x000u
#define FC_SYNC 0x080u
#define FC_EMCY 0x080u
#define FC_TPDO 0x180u
#define FC_RPDO 0x200u
#define FC_HB 0x700u

void gs_protocol_nodes_default(gs_protocol_nodes_t *nodes)
{
    nodes->controller = 0x01;
    nodes->enc[0] = 0x11;
    nodes->enc[1] = 0x12;
    nodes->load[0] = 0x21;
    nodes->load[1] = 0x22;
    nodes->valve[0] = 0x31;
    nodes->valve[1] = 0x32;
    nodes->insole = 0x40;
}

static void node_ids(const gs_protocol_nodes_t *n, uint8_t ids[GS_NODE_COUNT])
{
    ids[GS_NODE_CONTROLLER] = n->controller;
    ids[GS_NODE_ENC_L] = n->enc[0];
    ids[GS_NODE_ENC_R] = n->enc[1];
    ids[GS_NODE_LOAD_L] = n->load[0];
    ids[GS_NODE_LOAD_R] = n->load[1];
    ids[GS_NODE_VALVE_L] = n->valve[0];
    ids[GS_NODE_VALVE_R] = n->valve[1];
    ids[GS_NODE_INSOLE] = n->insole;
}

int gs_protocol_frame_id(const gs_protocol_t *p, int kind, int node)
{
    uint8_t ids[GS_NODE_COUNT];
    if (node < 0 || node >= GS_NODE_COUNT)
        return -1;
    node_ids(&p->nodes, ids);
    switch (kind) {
    case GS_MSG_NMT: return node == GS_NODE_CONTROLLER ? (int)FC_NMT : -1;
    case GS_MSG_SYNC: return node == GS_NODE_CONTROLLER ? (int)FC_SYNC : -1;
    case GS_MSG_ENC: return (node == GS_NODE_ENC_L || node == GS_NODE_ENC_R) ? (int)(FC_TPDO + ids[node]) : -1;
    case GS_MSG_LOAD: return (node == GS_NODE_LOAD_L || node == GS_NODE_LOAD_R) ? (int)(FC_TPDO + ids[node]) : -1;
    case GS_MSG_INSOLE: return node == GS_NODE_INSOLE ? (int)(FC_TPDO + ids[node]) : -1;
    case GS_MSG_VALVE: return (node == GS_NODE_VALVE_L || node == GS_NODE_VALVE_R) ? (int)(FC_RPDO + ids[node]) : -1;
    case GS_MSG_EMCY: return (int)(FC_EMCY + ids[node]);
    case GS_MSG_HB: return (int)(FC_HB + ids[node]);
    default: return -1;
    }
}

static void put(gs_protocol_t *p, int kind, int node)
{
    int id = gs_protocol_frame_id(p, kind, node);
    if (id >= 0) {
        p->kind_of_id[id] = (uint8_t)kind;
        p->node_of_id[id] = (uint8_t)node;
    }
}

int gs_protocol_init(gs_protocol_t *p, const gs_protocol_nodes_t *nodes)
{
    uint8_t ids[GS_NODE_COUNT];
    node_ids(nodes, ids);
    for (int i = 0; i < GS_NODE_COUNT; i++) {
        if (ids[i] < 1 || ids[i] > 127)
            return GS_E_PARAM;
        for (int j = 0; j < i; j++)
            if (ids[i] == ids[j])
                return GS_E_PARAM;
    }
    memset(p, 0, sizeof(*p));
    p->nodes = *nodes;
    put(p, GS_MSG_NMT, GS_NODE_CONTROLLER);
    put(p, GS_MSG_SYNC, GS_NODE_CONTROLLER);
    for (int n = 0; n < GS_NODE_COUNT; n++) {
        put(p, GS_MSG_ENC, n);
        put(p, GS_MSG_LOAD, n);
        put(p, GS_MSG_INSOLE, n);
        put(p, GS_MSG_VALVE, n);
        put(p, GS_MSG_EMCY, n);
        put(p, GS_MSG_HB, n);
    }
    return GS_OK;
}

void gs_protocol_reset(gs_protocol_t *p)
{
    p->decoded = 0;
    p->foreign = 0;
    p->malformed = 0;
}

static size_t length_of(int kind)
{
    switch (kind) {
    case GS_MSG_NMT: return GS_ORTHOSIS_NMT_LENGTH;
    case GS_MSG_SYNC: return GS_ORTHOSIS_SYNC_LENGTH;
    case GS_MSG_ENC: return GS_ORTHOSIS_ENC_L_TPDO_LENGTH;
    case GS_MSG_LOAD: return GS_ORTHOSIS_LOAD_L_TPDO_LENGTH;
    case GS_MSG_INSOLE: return GS_ORTHOSIS_INSOLE_TPDO_LENGTH;
    case GS_MSG_VALVE: return GS_ORTHOSIS_VALVE_L_RPDO_LENGTH;
    case GS_MSG_EMCY: return GS_ORTHOSIS_EMCY_CONTROLLER_LENGTH;
    default: return GS_ORTHOSIS_HB_CONTROLLER_LENGTH;
    }
}

static void clear_pd(gs_pd_t *out)
{
    memset(out, 0, sizeof(*out));
    out->side = -1;
    out->value = NAN;
    out->force_n[0] = out->force_n[1] = NAN;
    out->cop_m[0] = out->cop_m[1] = NAN;
    out->valve_setpoint_v = NAN;
}

/* The layouts of the L and R (and per-node EMCY / HB) messages are identical in the
 * DBC (tests/bus/test_codec.py checks it), so the left / controller variant of the
 * generated codec decodes all of them. */
static void decode_body(gs_pd_t *out, const uint8_t *d, size_t n)
{
    switch (out->kind) {
    case GS_MSG_NMT: {
        struct gs_orthosis_nmt_t m;
        gs_orthosis_nmt_unpack(&m, d, n);
        out->nmt_command = m.nmt_command;
        out->nmt_node_id = m.nmt_node_id;
        if (!gs_orthosis_nmt_nmt_node_id_is_in_range(m.nmt_node_id))
            out->status |= GS_PD_OUT_OF_RANGE;
        break;
    }
    case GS_MSG_SYNC: {
        struct gs_orthosis_sync_t m;
        gs_orthosis_sync_unpack(&m, d, n);
        out->sync_counter = m.sync_counter;
        if (!gs_orthosis_sync_sync_counter_is_in_range(m.sync_counter))
            out->status |= GS_PD_OUT_OF_RANGE;
        break;
    }
    case GS_MSG_ENC: {
        struct gs_orthosis_enc_l_tpdo_t m;
        gs_orthosis_enc_l_tpdo_unpack(&m, d, n);
        if (m.enc_l_angle == GS_ORTHOSIS_ENC_L_TPDO_ENC_L_ANGLE_INVALID_CHOICE)
            out->status |= GS_PD_INVALID;
        else
            out->value = gs_orthosis_enc_l_tpdo_enc_l_angle_decode(m.enc_l_angle) * DEG_TO_RAD;
        break;
    }
    case GS_MSG_LOAD: {
        struct gs_orthosis_load_l_tpdo_t m;
        gs_orthosis_load_l_tpdo_unpack(&m, d, n);
        if (m.load_l_force == GS_ORTHOSIS_LOAD_L_TPDO_LOAD_L_FORCE_INVALID_CHOICE)
            out->status |= GS_PD_INVALID;
        else
            out->value = gs_orthosis_load_l_tpdo_load_l_force_decode(m.load_l_force);
        break;
    }
    case GS_MSG_INSOLE: {
        struct gs_orthosis_insole_tpdo_t m;
        gs_orthosis_insole_tpdo_unpack(&m, d, n);
        if (m.insole_force_l == GS_ORTHOSIS_INSOLE_TPDO_INSOLE_FORCE_L_INVALID_CHOICE)
            out->status |= GS_PD_INVALID_L;
        else
            out->force_n[0] = gs_orthosis_insole_tpdo_insole_force_l_decode(m.insole_force_l);
        if (m.insole_force_r == GS_ORTHOSIS_INSOLE_TPDO_INSOLE_FORCE_R_INVALID_CHOICE)
            out->status |= GS_PD_INVALID_R;
        else
            out->force_n[1] = gs_orthosis_insole_tpdo_insole_force_r_decode(m.insole_force_r);
        if (m.insole_cop_l == GS_ORTHOSIS_INSOLE_TPDO_INSOLE_COP_L_NO_CONTACT_CHOICE)
            out->status |= GS_PD_NO_CONTACT_L;
        else
            out->cop_m[0] = gs_orthosis_insole_tpdo_insole_cop_l_decode(m.insole_cop_l) * 1e-3;
        if (m.insole_cop_r == GS_ORTHOSIS_INSOLE_TPDO_INSOLE_COP_R_NO_CONTACT_CHOICE)
            out->status |= GS_PD_NO_CONTACT_R;
        else
            out->cop_m[1] = gs_orthosis_insole_tpdo_insole_cop_r_decode(m.insole_cop_r) * 1e-3;
        out->contact[0] = m.insole_contact_l;
        out->contact[1] = m.insole_contact_r;
        break;
    }
    case GS_MSG_VALVE: {
        struct gs_orthosis_valve_l_rpdo_t m;
        gs_orthosis_valve_l_rpdo_unpack(&m, d, n);
        out->valve_setpoint_v = gs_orthosis_valve_l_rpdo_valve_l_setpoint_decode(m.valve_l_setpoint) * 1e-3;
        out->valve_mode = m.valve_l_mode;
        out->valve_counter = m.valve_l_counter;
        if (!gs_orthosis_valve_l_rpdo_valve_l_setpoint_is_in_range(m.valve_l_setpoint) ||
            !gs_orthosis_valve_l_rpdo_valve_l_mode_is_in_range(m.valve_l_mode))
            out->status |= GS_PD_OUT_OF_RANGE;
        break;
    }
    case GS_MSG_EMCY: {
        struct gs_orthosis_emcy_controller_t m;
        gs_orthosis_emcy_controller_unpack(&m, d, n);
        out->emcy_code = m.emcy_controller_code;
        out->emcy_register = m.emcy_controller_register;
        out->emcy_detail = m.emcy_controller_detail;
        break;
    }
    default: {  /* GS_MSG_HB */
        struct gs_orthosis_hb_controller_t m;
        gs_orthosis_hb_controller_unpack(&m, d, n);
        out->nmt_state = m.hb_controller_state;
        if (!gs_orthosis_hb_controller_hb_controller_state_is_in_range(m.hb_controller_state))
            out->status |= GS_PD_OUT_OF_RANGE;
        break;
    }
    }
}

int gs_protocol_decode(gs_protocol_t *p, const struct can_frame *frame, gs_pd_t *out)
{
    clear_pd(out);
    canid_t id = frame->can_id;
    if ((id & (CAN_EFF_FLAG | CAN_ERR_FLAG)) || (id & CAN_SFF_MASK) != (id & ~CAN_RTR_FLAG)) {
        p->foreign++;
        return 0;
    }
    unsigned sid = id & CAN_SFF_MASK;
    int kind = p->kind_of_id[sid];
    if (kind == GS_MSG_FOREIGN) {
        p->foreign++;
        return 0;
    }
    if ((id & CAN_RTR_FLAG) || frame->len != length_of(kind)) {
        p->malformed++;
        return GS_E_FRAME;
    }
    out->kind = kind;
    out->node = p->node_of_id[sid];
    switch (out->node) {
    case GS_NODE_ENC_L: case GS_NODE_LOAD_L: case GS_NODE_VALVE_L: out->side = GS_SIDE_LEFT; break;
    case GS_NODE_ENC_R: case GS_NODE_LOAD_R: case GS_NODE_VALVE_R: out->side = GS_SIDE_RIGHT; break;
    default: break;
    }
    decode_body(out, frame->data, frame->len);
    p->decoded++;
    return 1;
}

static int add_filter(gs_can_filter_t *out, size_t max, int *n, int id)
{
    if (id < 0)
        return GS_OK;
    if ((size_t)*n >= max)
        return GS_E_RANGE;
    out[*n].can_id = (uint32_t)id;
    out[*n].can_mask = CAN_SFF_MASK | CAN_EFF_FLAG | CAN_RTR_FLAG;
    (*n)++;
    return GS_OK;
}

int gs_protocol_controller_filters(const gs_protocol_t *p, gs_can_filter_t *out, size_t max)
{
    int n = 0;
    static const int tpdo_nodes[5] = {GS_NODE_ENC_L, GS_NODE_ENC_R, GS_NODE_LOAD_L,
                                      GS_NODE_LOAD_R, GS_NODE_INSOLE};
    static const int tpdo_kinds[5] = {GS_MSG_ENC, GS_MSG_ENC, GS_MSG_LOAD, GS_MSG_LOAD,
                                      GS_MSG_INSOLE};
    for (int i = 0; i < 5; i++)
        if (add_filter(out, max, &n, gs_protocol_frame_id(p, tpdo_kinds[i], tpdo_nodes[i])))
            return GS_E_RANGE;
    for (int node = 1; node < GS_NODE_COUNT; node++) {
        if (add_filter(out, max, &n, gs_protocol_frame_id(p, GS_MSG_HB, node)) ||
            add_filter(out, max, &n, gs_protocol_frame_id(p, GS_MSG_EMCY, node)))
            return GS_E_RANGE;
    }
    return n;
}

int gs_protocol_is_own_id(const gs_protocol_t *p, const struct can_frame *frame)
{
    canid_t id = frame->can_id;
    if ((id & (CAN_EFF_FLAG | CAN_ERR_FLAG)) || (id & CAN_SFF_MASK) != (id & ~CAN_RTR_FLAG))
        return 0;
    unsigned sid = id & CAN_SFF_MASK;
    switch (p->kind_of_id[sid]) {
    case GS_MSG_NMT:
    case GS_MSG_SYNC:
    case GS_MSG_VALVE:
        return 1;
    case GS_MSG_HB:
    case GS_MSG_EMCY:
        return p->node_of_id[sid] == GS_NODE_CONTROLLER;
    default:
        return 0;
    }
}

uint8_t gs_protocol_sync_next(uint8_t counter)
{
    return (counter >= GS_SYNC_COUNTER_MAX || counter == 0) ? 1 : (uint8_t)(counter + 1);
}

static void frame_head(struct can_frame *out, int id, size_t len)
{
    memset(out, 0, sizeof(*out));
    out->can_id = (canid_t)id;
    out->len = (uint8_t)len;
}

int gs_protocol_encode_sync(const gs_protocol_t *p, uint8_t counter, struct can_frame *out)
{
    struct gs_orthosis_sync_t m = {.sync_counter = counter};
    if (!gs_orthosis_sync_sync_counter_is_in_range(counter))
        return GS_E_PARAM;
    frame_head(out, gs_protocol_frame_id(p, GS_MSG_SYNC, GS_NODE_CONTROLLER), GS_ORTHOSIS_SYNC_LENGTH);
    gs_orthosis_sync_pack(out->data, &m, sizeof(out->data));
    return GS_OK;
}

int gs_protocol_encode_valve(const gs_protocol_t *p, int side, double setpoint_v, int mode,
                             uint8_t counter, struct can_frame *out)
{
    if (side != GS_SIDE_LEFT && side != GS_SIDE_RIGHT)
        return GS_E_PARAM;
    double mv = setpoint_v * 1e3;
    if (!(mv >= 0.0 && mv <= 10000.0))   /* also refuses NaN */
        return GS_E_PARAM;
    if (mode < GS_VALVE_VENT || mode > GS_VALVE_PROPORTIONAL || counter > 15)
        return GS_E_PARAM;
    struct gs_orthosis_valve_l_rpdo_t m = {
        .valve_l_setpoint = gs_orthosis_valve_l_rpdo_valve_l_setpoint_encode(floor(mv + 0.5)),
        .valve_l_mode = (uint8_t)mode,
        .valve_l_counter = counter,
    };
    int node = side == GS_SIDE_LEFT ? GS_NODE_VALVE_L : GS_NODE_VALVE_R;
    frame_head(out, gs_protocol_frame_id(p, GS_MSG_VALVE, node), GS_ORTHOSIS_VALVE_L_RPDO_LENGTH);
    gs_orthosis_valve_l_rpdo_pack(out->data, &m, sizeof(out->data));
    return GS_OK;
}

int gs_protocol_encode_nmt(const gs_protocol_t *p, uint8_t command, uint8_t node_id,
                           struct can_frame *out)
{
    if (!(command == GS_NMT_START || command == GS_NMT_STOP ||
          command == GS_NMT_PRE_OPERATIONAL || command == GS_NMT_RESET_NODE ||
          command == GS_NMT_RESET_COMMUNICATION) || node_id > 127)
        return GS_E_PARAM;
    struct gs_orthosis_nmt_t m = {.nmt_command = command, .nmt_node_id = node_id};
    frame_head(out, gs_protocol_frame_id(p, GS_MSG_NMT, GS_NODE_CONTROLLER), GS_ORTHOSIS_NMT_LENGTH);
    gs_orthosis_nmt_pack(out->data, &m, sizeof(out->data));
    return GS_OK;
}

int gs_protocol_encode_heartbeat(const gs_protocol_t *p, uint8_t state, struct can_frame *out)
{
    if (!gs_orthosis_hb_controller_hb_controller_state_is_in_range(state))
        return GS_E_PARAM;
    struct gs_orthosis_hb_controller_t m = {.hb_controller_state = state};
    frame_head(out, gs_protocol_frame_id(p, GS_MSG_HB, GS_NODE_CONTROLLER), GS_ORTHOSIS_HB_CONTROLLER_LENGTH);
    gs_orthosis_hb_controller_pack(out->data, &m, sizeof(out->data));
    return GS_OK;
}

int gs_protocol_encode_emcy(const gs_protocol_t *p, uint16_t code, uint8_t reg,
                            uint32_t detail, struct can_frame *out)
{
    struct gs_orthosis_emcy_controller_t m = {
        .emcy_controller_code = code,
        .emcy_controller_register = reg,
        .emcy_controller_detail = detail,
    };
    frame_head(out, gs_protocol_frame_id(p, GS_MSG_EMCY, GS_NODE_CONTROLLER), GS_ORTHOSIS_EMCY_CONTROLLER_LENGTH);
    gs_orthosis_emcy_controller_pack(out->data, &m, sizeof(out->data));
    return GS_OK;
}
