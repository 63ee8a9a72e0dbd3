/* libFuzzer harness for the hub's member input (gs_hub_classify in csrc/gs_hub.c):
 * every datagram a member sends is one of a struct can_frame, a hello, or garbage.
 *
 * Input: byte 0 = flags (bit 0: the kernel truncated the datagram, MSG_TRUNC), then
 * the datagram's bytes (any length, also longer than the hub's receive buffer).
 *
 * Checked, beyond memory safety (ASan) and undefined behaviour (UBSan):
 *   - a FRAME is exactly 16 bytes, not truncated, with len <= 8, copied unchanged;
 *   - a HELLO has the magic, the version, only known flags, at most
 *     GS_MAX_CAN_FILTERS filters and exactly 12 + 8 * n_filters bytes; remaking it
 *     with gs_hub_hello_make from what was parsed gives the same bytes (the parse
 *     loses nothing, keeps nothing extra); unused filter slots are zero;
 *   - everything else, and anything truncated or empty, is GARBAGE.
 * A violated property aborts (a finding).
 *
 * Build and run: csrc/fuzz/run-fuzz.sh --target hub_datagram (tests/fuzz). */
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "gs_hub.h"

#define REQUIRE(cond)                                                                     \
    do {                                                                                  \
        if (!(cond)) {                                                                    \
            fprintf(stderr, "fuzz_hub_datagram: property violated: %s (line %d)\n",      \
                    #cond, __LINE__);                                                     \
            abort();                                                                      \
        }                                                                                 \
    } while (0)

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    if (size < 1)
        return 0;
    int truncated = data[0] & 1;
    const uint8_t *dg = data + 1;
    size_t len = size - 1;
    /* the datagram in a buffer of its own size, so ASan sees any read past it */
    uint8_t *buf = malloc(len ? len : 1);
    REQUIRE(buf != NULL);
    memcpy(buf, dg, len);
    struct can_frame f;
    gs_hub_hello_t h;
    memset(&f, 0xA5, sizeof f);
    memset(&h, 0xA5, sizeof h);
    int kind = gs_hub_classify(buf, len, truncated, &f, &h);
    REQUIRE(kind == GS_HUB_DG_GARBAGE || kind == GS_HUB_DG_FRAME || kind == GS_HUB_DG_HELLO);
    if (truncated || len == 0)
        REQUIRE(kind == GS_HUB_DG_GARBAGE);
    if (kind == GS_HUB_DG_FRAME) {
        REQUIRE(len == sizeof(struct can_frame));
        REQUIRE(memcmp(&f, buf, len) == 0);
        REQUIRE(f.len <= CAN_MAX_DLEN);
    } else if (len == sizeof(struct can_frame) && !truncated) {
        struct can_frame g;
        memcpy(&g, buf, sizeof g);
        REQUIRE(g.len > CAN_MAX_DLEN);            /* the only 16-byte garbage */
    }
    if (kind == GS_HUB_DG_HELLO) {
        REQUIRE(h.magic == GS_HUB_HELLO_MAGIC && h.version == GS_HUB_HELLO_VERSION);
        REQUIRE((h.flags & ~GS_HUB_HELLO_OWN_ECHO) == 0);
        REQUIRE(h.n_filters <= GS_MAX_CAN_FILTERS);
        REQUIRE(len == GS_HUB_HELLO_HEAD + h.n_filters * sizeof(gs_can_filter_t));
        gs_hub_hello_t again;
        size_t n = gs_hub_hello_make(&again, h.filters, h.n_filters,
                                     h.flags & GS_HUB_HELLO_OWN_ECHO);
        REQUIRE(n == len && memcmp(&again, buf, len) == 0);
        for (uint32_t k = h.n_filters; k < GS_MAX_CAN_FILTERS; k++)
            REQUIRE(h.filters[k].can_id == 0 && h.filters[k].can_mask == 0);
    }
    /* the welcome and refusal recognisers take any bytes too */
    int w = gs_hub_is_welcome(buf, len);
    int r = gs_hub_refusal_reason(buf, len);
    REQUIRE(w == 0 || len == sizeof(gs_hub_welcome_t));
    REQUIRE(r == 0 || len == sizeof(gs_hub_refusal_t));
    free(buf);
    return 0;
}
