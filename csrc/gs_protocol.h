/* GS_CDEF — process-data codec of the orthosis CAN protocol (config/orthosis.dbc).
 * Built on the cantools-generated gs_orthosis codec; node ids come from config.
 * Identifiers are CANopen function code + node id: NMT 0x000, SYNC 0x080,
 * EMCY 0x080+n, TPDO 0x180+n, RPDO 0x200+n, heartbeat 0x700+n.
 *
 *   gs_protocol_t p;  gs_protocol_nodes_t ids;
 *   gs_protocol_nodes_default(&ids);  ids.enc[0] = 0x15;   (from config)
 *   gs_protocol_init(&p, &ids);
 *   gs_pd_t pd;  rc = gs_protocol_decode(&p, &frame, &pd);   1 ours / 0 foreign / <0 bad
 */
#ifndef GS_PROTOCOL_H
#define GS_PROTOCOL_H

#include <stdint.h>
#include <stddef.h>
#include <linux/can.h>

#include "gs_error.h"
#include "gs_limits.h"
#include "gs_can.h"

/* Message kinds (gs_pd_t.kind). */
#define GS_MSG_FOREIGN 0
#define GS_MSG_NMT 1
#define GS_MSG_SYNC 2
#define GS_MSG_ENC 3      /* encoder TPDO */
#define GS_MSG_LOAD 4     /* load-cell TPDO */
#define GS_MSG_INSOLE 5   /* insole gateway TPDO, both feet */
#define GS_MSG_VALVE 6    /* valve RPDO (sent by the controller; decoded for logs/tools) */
#define GS_MSG_EMCY 7
#define GS_MSG_HB 8       /* heartbeat */

/* Nodes (gs_pd_t.node, index into per-node tables). */
#define GS_NODE_CONTROLLER 0
#define GS_NODE_ENC_L 1
#define GS_NODE_ENC_R 2
#define GS_NODE_LOAD_L 3
#define GS_NODE_LOAD_R 4
#define GS_NODE_VALVE_L 5
#define GS_NODE_VALVE_R 6
#define GS_NODE_INSOLE 7
#define GS_NODE_COUNT 8

#define GS_SIDE_LEFT 0
#define GS_SIDE_RIGHT 1

/* Status flags (gs_pd_t.status). */
#define GS_PD_INVALID 1           /* ENC/LOAD: sensor sent the invalid sentinel (value NaN) */
#define GS_PD_INVALID_L 2         /* INSOLE: left force invalid (force_n[0] NaN) */
#define GS_PD_INVALID_R 4         /* INSOLE: right force invalid (force_n[1] NaN) */
#define GS_PD_NO_CONTACT_L 8      /* INSOLE: left CoP "no contact" (cop_m[0] NaN) */
#define GS_PD_NO_CONTACT_R 16     /* INSOLE: right CoP "no contact" (cop_m[1] NaN) */
#define GS_PD_OUT_OF_RANGE 32     /* a raw value outside its DBC range (e.g. SYNC counter 0) */

/* NMT commands and states (CANopen). */
#define GS_NMT_START 1
#define GS_NMT_STOP 2
#define GS_NMT_PRE_OPERATIONAL 128
#define GS_NMT_RESET_NODE 129
#define GS_NMT_RESET_COMMUNICATION 130
#define GS_NMT_STATE_BOOTUP 0
#define GS_NMT_STATE_STOPPED 4
#define GS_NMT_STATE_OPERATIONAL 5
#define GS_NMT_STATE_PRE_OPERATIONAL 127

/* Valve modes. */
#define GS_VALVE_VENT 0
#define GS_VALVE_HOLD 1
#define GS_VALVE_PROPORTIONAL 2

#define GS_SYNC_COUNTER_MAX 240   /* SYNC counter runs 1..240 */

/* Node ids (1..127, distinct), from config; defaults are the DBC's. */
typedef struct {
    uint8_t controller;            /* controller node id (heartbeat, EMCY) */
    uint8_t enc[2];                /* joint encoder node id per leg [L, R] */
    uint8_t load[2];               /* load cell node id per leg [L, R] */
    uint8_t valve[2];              /* proportional valve node id per leg [L, R] */
    uint8_t insole;                /* insole gateway node id (both feet) */
} gs_protocol_nodes_t;

/* Decoded process data of one frame. Fields not used by `kind` are zero / NaN. */
typedef struct {
    int32_t kind;                  /* GS_MSG_* */
    int32_t node;                  /* GS_NODE_* of the sender; NMT, SYNC: CONTROLLER; VALVE: the valve addressed */
    int32_t side;                  /* GS_SIDE_* for per-leg messages, -1 otherwise */
    uint32_t status;               /* GS_PD_* flags */
    double value;                  /* ENC: joint angle, rad; LOAD: muscle force, N; NaN if invalid */
    double force_n[2];             /* INSOLE: vertical ground reaction force [L, R], N; NaN if invalid */
    double cop_m[2];               /* INSOLE: centre of pressure from the heel [L, R], m; NaN if no contact */
    uint8_t contact[2];            /* INSOLE: contact flag [L, R], 0/1 */
    uint8_t sync_counter;          /* SYNC: counter, 1..240 */
    uint8_t nmt_state;             /* HB: NMT state of `node` (GS_NMT_STATE_*) */
    uint8_t nmt_command;           /* NMT: command (GS_NMT_*) */
    uint8_t nmt_node_id;           /* NMT: addressed node id, 0 = all */
    uint8_t emcy_register;         /* EMCY: error register */
    uint8_t valve_mode;            /* VALVE: GS_VALVE_* (node = the valve addressed) */
    uint8_t valve_counter;         /* VALVE: RPDO counter, 0..15 */
    uint16_t emcy_code;            /* EMCY: error code */
    uint32_t emcy_detail;          /* EMCY: manufacturer-specific detail */
    double valve_setpoint_v;       /* VALVE: command, V (0..10, 5 = closed) */
} gs_pd_t;

/* Decoder state: configured ids, id lookup table, counters. Caller-owned. */
typedef struct {
    gs_protocol_nodes_t nodes;     /* configured node ids */
    uint8_t kind_of_id[2048];      /* GS_MSG_* per 11-bit id (0 = foreign) */
    uint8_t node_of_id[2048];      /* GS_NODE_* per 11-bit id */
    uint64_t decoded;              /* frames decoded (return 1) */
    uint64_t foreign;              /* frames with ids not in the protocol (return 0) */
    uint64_t malformed;            /* protocol ids with wrong DLC / RTR (GS_E_FRAME) */
} gs_protocol_t;

/* The DBC's default node ids. */
void gs_protocol_nodes_default(gs_protocol_nodes_t *nodes);

/* Validate the ids (1..127, pairwise distinct) and build the lookup table.
 * GS_OK or GS_E_PARAM. */
int gs_protocol_init(gs_protocol_t *p, const gs_protocol_nodes_t *nodes);

/* Clear the counters, keep the ids. */
void gs_protocol_reset(gs_protocol_t *p);

/* 11-bit identifier of message kind for node (GS_NODE_*); -1 if that pair has no
 * message (e.g. GS_MSG_ENC for a valve). */
int gs_protocol_frame_id(const gs_protocol_t *p, int kind, int node);

/* Decode one received frame. Returns 1 (ours, *out filled), 0 (foreign: extended,
 * error frame or unknown id; counted in foreign) or GS_E_FRAME (a protocol id with
 * the wrong DLC or RTR; counted in malformed, *out kind GS_MSG_FOREIGN).
 * Sentinels give NaN plus a status flag; values are in SI units (rad, N, m, V). */
int gs_protocol_decode(gs_protocol_t *p, const struct can_frame *frame, gs_pd_t *out);

/* 1 when frame is a standard frame on an identifier the controller itself sends
 * (NMT, SYNC, the valve RPDOs, its own heartbeat and EMCY), else 0. Received, it was
 * sent by someone else: another master, or a node spoofing the controller. */
int gs_protocol_is_own_id(const gs_protocol_t *p, const struct can_frame *frame);

/* Receive filters (exact ids) for what the controller consumes: sensor TPDOs,
 * heartbeats and EMCYs of all nodes. Returns the number written (<= max) or
 * GS_E_RANGE if max is too small. (The RT loop itself opens the bus unfiltered: it
 * also watches its own transmit ids, gs_protocol_is_own_id.) */
int gs_protocol_controller_filters(const gs_protocol_t *p, gs_can_filter_t *out, size_t max);

/* Next SYNC counter: 1..240, 240 wraps to 1 (0 gives 1). */
uint8_t gs_protocol_sync_next(uint8_t counter);

/* Encoders; each fills *out (id, len, data). GS_OK or GS_E_PARAM (out of range, NaN). */
int gs_protocol_encode_sync(const gs_protocol_t *p, uint8_t counter, struct can_frame *out);
int gs_protocol_encode_valve(const gs_protocol_t *p, int side, double setpoint_v, int mode,
                             uint8_t counter, struct can_frame *out);
int gs_protocol_encode_nmt(const gs_protocol_t *p, uint8_t command, uint8_t node_id,
                           struct can_frame *out);
int gs_protocol_encode_heartbeat(const gs_protocol_t *p, uint8_t state, struct can_frame *out);
int gs_protocol_encode_emcy(const gs_protocol_t *p, uint16_t code, uint8_t reg,
                            uint32_t detail, struct can_frame *out);

#endif
