/* libFuzzer harness for the controller's CAN frame decoder (gs_protocol_decode in
 * csrc/gs_protocol.c, on the cantools-generated gs_orthosis codec).
 *
 * Input: 8 bytes of node ids (controller, enc L/R, load L/R, valve L/R, insole;
 * an invalid set falls back to the DBC defaults), then raw 16-byte
 * `struct can_frame` images, exactly as a transport would hand them over: any
 * can_id flags, any len (also > 8), any padding and data.
 *
 * Checked for every frame, beyond memory safety (ASan) and undefined behaviour
 * (UBSan, no recovery):
 *   - the return is 1, 0 or GS_E_FRAME, and the counters add up;
 *   - 1 only for a standard data frame whose id is gs_protocol_frame_id(kind, node)
 *     of the decoded kind and node, with the configured length; 0 exactly for
 *     extended / error frames and ids of no message; GS_E_FRAME for RTR or a wrong
 *     length, with kind GS_MSG_FOREIGN;
 *   - decoded values are in their DBC ranges, NaN exactly when a sentinel flag says so;
 *   - messages the controller sends (SYNC, NMT, valve RPDO, its heartbeat and EMCY)
 *     re-encode, when in range, to a frame that decodes to the same values;
 *   - gs_protocol_is_own_id is 1 exactly for those ids (what SPOOF watches).
 * A violated property aborts (a finding), like a sanitizer report.
 *
 * Build and run: csrc/fuzz/run-fuzz.sh SECONDS (tests/fuzz/test_fuzz_protocol.py).
 */
#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "gs_protocol.h"

#define NODE_BYTES 8

#define REQUIRE(cond)                                                                     \
    do {                                                                                  \
        if (!(cond)) {                                                                    \
            fprintf(stderr, "fuzz_protocol_decode: property violated: %s (line %d)\n",   \
                    #cond, __LINE__);                                                     \
            abort();                                                                      \
        }                                                                                 \
    } while (0)

static int in(double v, double lo, double hi)
{
    return v >= lo && v <= hi;
}

/* Same decoded content (NaN equal to NaN). */
static int same_pd(const gs_pd_t *a, const gs_pd_t *b)
{
    gs_pd_t x = *a, y = *b;
    double *dx[] = {&x.value, &x.force_n[0], &x.force_n[1], &x.cop_m[0], &x.cop_m[1],
                    &x.valve_setpoint_v};
    double *dy[] = {&y.value, &y.force_n[0], &y.force_n[1], &y.cop_m[0], &y.cop_m[1],
                    &y.valve_setpoint_v};
    for (size_t i = 0; i < sizeof dx / sizeof dx[0]; i++) {
        if (isnan(*dx[i]) != isnan(*dy[i]))
            return 0;
        if (isnan(*dx[i]))
            *dx[i] = *dy[i] = 0.0;
        else if (*dx[i] != *dy[i])
            return 0;
    }
    return memcmp(&x, &y, sizeof x) == 0;
}

static void check_values(const gs_pd_t *pd)
{
    REQUIRE(pd->side >= -1 && pd->side <= 1);
    switch (pd->kind) {
    case GS_MSG_ENC:
        REQUIRE(isnan(pd->value) == !!(pd->status & GS_PD_INVALID));
        REQUIRE(isnan(pd->value) || in(pd->value, -327.68 * M_PI / 180, 327.68 * M_PI / 180));
        REQUIRE(pd->side >= 0);
        break;
    case GS_MSG_LOAD:
        REQUIRE(isnan(pd->value) == !!(pd->status & GS_PD_INVALID));
        REQUIRE(isnan(pd->value) || in(pd->value, -3276.8, 3276.8));
        REQUIRE(pd->side >= 0);
        break;
    case GS_MSG_INSOLE:
        REQUIRE(isnan(pd->force_n[0]) == !!(pd->status & GS_PD_INVALID_L));
        REQUIRE(isnan(pd->force_n[1]) == !!(pd->status & GS_PD_INVALID_R));
        REQUIRE(isnan(pd->cop_m[0]) == !!(pd->status & GS_PD_NO_CONTACT_L));
        REQUIRE(isnan(pd->cop_m[1]) == !!(pd->status & GS_PD_NO_CONTACT_R));
        for (int s = 0; s < 2; s++) {
            REQUIRE(isnan(pd->force_n[s]) || in(pd->force_n[s], 0.0, 4095.0));
            REQUIRE(isnan(pd->cop_m[s]) || in(pd->cop_m[s], 0.0, 1.023));
            REQUIRE(pd->contact[s] <= 1);
        }
        break;
    case GS_MSG_VALVE:
        REQUIRE(in(pd->valve_setpoint_v, 0.0, 65.535));
        REQUIRE(pd->valve_mode <= 15 && pd->valve_counter <= 15);
        REQUIRE(!!(pd->status & GS_PD_OUT_OF_RANGE) ==
                (pd->valve_setpoint_v > 10.0 || pd->valve_mode > GS_VALVE_PROPORTIONAL));
        REQUIRE(pd->side >= 0);
        break;
    case GS_MSG_SYNC:
        REQUIRE(!!(pd->status & GS_PD_OUT_OF_RANGE) ==
                !(pd->sync_counter >= 1 && pd->sync_counter <= GS_SYNC_COUNTER_MAX));
        break;
    default:
        break;
    }
}

/* Controller-sent messages: encode what was decoded, decode it again, same values. */
static void check_reencode(gs_protocol_t *p, const gs_pd_t *pd)
{
    struct can_frame f;
    int rc = 1;                    /* 1: nothing to re-encode */
    switch (pd->kind) {
    case GS_MSG_SYNC:
        rc = gs_protocol_encode_sync(p, pd->sync_counter, &f);
        REQUIRE((rc == GS_OK) == !(pd->status & GS_PD_OUT_OF_RANGE));
        break;
    case GS_MSG_NMT:
        rc = gs_protocol_encode_nmt(p, pd->nmt_command, pd->nmt_node_id, &f);
        break;
    case GS_MSG_VALVE:
        rc = gs_protocol_encode_valve(p, pd->side, pd->valve_setpoint_v, pd->valve_mode,
                                      pd->valve_counter, &f);
        REQUIRE((rc == GS_OK) == !(pd->status & GS_PD_OUT_OF_RANGE));
        break;
    case GS_MSG_HB:
        if (pd->node == GS_NODE_CONTROLLER)
            rc = gs_protocol_encode_heartbeat(p, pd->nmt_state, &f);
        break;
    case GS_MSG_EMCY:
        if (pd->node == GS_NODE_CONTROLLER)
            rc = gs_protocol_encode_emcy(p, pd->emcy_code, pd->emcy_register, pd->emcy_detail, &f);
        break;
    default:
        break;
    }
    if (rc != GS_OK)
        return;
    gs_protocol_t q = *p;          /* leave the counters under test alone */
    gs_pd_t again;
    REQUIRE(gs_protocol_decode(&q, &f, &again) == 1);
    REQUIRE(same_pd(pd, &again));
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    gs_protocol_nodes_t nodes;
    gs_protocol_nodes_default(&nodes);
    if (size >= NODE_BYTES) {
        gs_protocol_nodes_t n = {data[0], {data[1], data[2]}, {data[3], data[4]},
                                 {data[5], data[6]}, data[7]};
        gs_protocol_t probe;
        if (gs_protocol_init(&probe, &n) == GS_OK)
            nodes = n;
        data += NODE_BYTES;
        size -= NODE_BYTES;
    }
    static gs_protocol_t p;
    REQUIRE(gs_protocol_init(&p, &nodes) == GS_OK);

    uint64_t frames = 0;
    for (; size >= sizeof(struct can_frame); data += sizeof(struct can_frame),
                                              size -= sizeof(struct can_frame)) {
        struct can_frame f;
        memcpy(&f, data, sizeof f);
        gs_pd_t pd;
        int rc = gs_protocol_decode(&p, &f, &pd);
        frames++;
        REQUIRE(p.decoded + p.foreign + p.malformed == frames);
        canid_t id = f.can_id;
        int standard =
            !(id & (CAN_EFF_FLAG | CAN_ERR_FLAG)) && (id & ~CAN_RTR_FLAG) <= CAN_SFF_MASK;
        /* which message, if any, owns this 11-bit id */
        int owner_kind = GS_MSG_FOREIGN, owner_node = -1;
        for (int kind = GS_MSG_NMT; kind <= GS_MSG_HB && standard; kind++)
            for (int node = 0; node < GS_NODE_COUNT; node++)
                if (gs_protocol_frame_id(&p, kind, node) == (int)(id & CAN_SFF_MASK)) {
                    REQUIRE(owner_kind == GS_MSG_FOREIGN); /* ids are unique */
                    owner_kind = kind;
                    owner_node = node;
                }
        /* the controller's own transmit ids: what a spoofer would use (SPOOF) */
        int own = owner_kind == GS_MSG_NMT || owner_kind == GS_MSG_SYNC ||
                  owner_kind == GS_MSG_VALVE ||
                  ((owner_kind == GS_MSG_HB || owner_kind == GS_MSG_EMCY) &&
                   owner_node == GS_NODE_CONTROLLER);
        REQUIRE(gs_protocol_is_own_id(&p, &f) == own);
        if (rc == 0) {
            REQUIRE(owner_kind == GS_MSG_FOREIGN);
            continue;
        }
        REQUIRE(owner_kind != GS_MSG_FOREIGN);
        if (rc == GS_E_FRAME) {
            REQUIRE(pd.kind == GS_MSG_FOREIGN);
            continue;
        }
        REQUIRE(rc == 1);
        REQUIRE(!(id & CAN_RTR_FLAG) && f.len <= CAN_MAX_DLEN);
        REQUIRE(pd.kind == owner_kind && pd.node == owner_node);
        check_values(&pd);
        check_reencode(&p, &pd);
    }
    return 0;
}
