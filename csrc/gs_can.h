/* GS_CDEF — the CAN hardware contract: open a bus by URL, read and write
 * `struct can_frame` without blocking, with receive timestamps, drop counters and
 * latched error flags. One file per transport implements it:
 *   gs_can_socketcan.c  "socketcan:IFNAME"  (can0, vcan0; raw socket)
 *   gs_can_unix.c       "unix:PATH"         (the userspace hub, SOCK_SEQPACKET)
 * gs_can.c parses the URL and dispatches. The frame path (read/write) is the same
 * `struct can_frame` bytes on both, so callers cannot tell them apart.
 */
#ifndef GS_CAN_H
#define GS_CAN_H

#include <stddef.h>
#include <stdint.h>
#include <linux/can.h>

#include "gs_error.h"
#include "gs_limits.h"

#define GS_CAN_KIND_SOCKETCAN 1
#define GS_CAN_KIND_UNIX 2

/* Latched error flags (gs_can_bus_t.err_flags); the caller clears them. */
#define GS_CAN_ERR_BUSOFF 1       /* controller went bus-off (error frame) */
#define GS_CAN_ERR_CONTROLLER 2   /* controller problem: error passive/warning, overflow */
#define GS_CAN_ERR_RESTARTED 4    /* controller restarted after bus-off */
#define GS_CAN_ERR_OTHER 8        /* any other error frame class */
#define GS_CAN_ERR_PEER_GONE 16   /* the hub closed the connection */

/* One receive filter, SocketCAN semantics: match when (id & mask) == (can_id & mask). */
typedef struct {
    uint32_t can_id;               /* identifier to match (CAN_EFF_FLAG etc. allowed) */
    uint32_t can_mask;             /* bits that must match */
} gs_can_filter_t;

/* A received frame and when it arrived. */
typedef struct {
    struct can_frame frame;        /* exact SocketCAN frame bytes */
    uint64_t t_ns;                 /* receive time, CLOCK_MONOTONIC, ns (kernel stamp: when the frame was queued for this socket) */
} gs_can_rx_t;

/* An open bus. Caller-owned; gs_can_open fills it. */
typedef struct {
    int fd;                        /* non-blocking socket, -1 when closed */
    int kind;                      /* GS_CAN_KIND_* */
    int own_echo;                  /* 1: own frames are received back (vcan loopback) */
    char url[128];                 /* the URL it was opened with */
    uint64_t rx_frames;            /* frames delivered to the caller */
    uint64_t tx_frames;            /* frames accepted by the transport */
    uint64_t rx_dropped;           /* frames lost before the caller saw them (kernel overflow / hub) */
    uint64_t tx_dropped;           /* writes refused because the transport was full */
    uint64_t rx_error_frames;      /* error frames seen (SocketCAN) */
    uint64_t rx_malformed;         /* reads that were not a whole struct can_frame */
    uint32_t err_flags;            /* GS_CAN_ERR_* latched since last clear */
    uint32_t n_filters;            /* receive filters it was opened with (for gs_can_reopen) */
    gs_can_filter_t filters[GS_MAX_CAN_FILTERS]; /* those filters */
} gs_can_bus_t;

/* Open the bus named by url ("socketcan:can0", "unix:/run/gaitsync/can0.sock").
 * filters may be NULL (receive everything); n_filters <= GS_MAX_CAN_FILTERS.
 * own_echo: 1 to receive own frames back. Returns GS_OK, GS_E_URL, GS_E_RANGE or GS_E_IO. */
int gs_can_open(gs_can_bus_t *bus, const char *url, const gs_can_filter_t *filters,
                size_t n_filters, int own_echo);

/* Read one frame if one is pending. Returns 1 (frame in *out), 0 (nothing pending),
 * GS_E_CLOSED (peer gone; err_flags has GS_CAN_ERR_PEER_GONE) or GS_E_IO.
 * Error frames are not returned: they update err_flags and rx_error_frames. */
int gs_can_read(gs_can_bus_t *bus, gs_can_rx_t *out);

/* Drain up to max pending frames into out[0..). Returns the number read (0 when
 * none is pending) or, when nothing was read, the error gs_can_read gave. */
int gs_can_read_batch(gs_can_bus_t *bus, gs_can_rx_t *out, size_t max);

/* Write one frame without blocking. GS_OK, GS_E_AGAIN (full: dropped and counted
 * in tx_dropped), GS_E_FRAME (len > 8), GS_E_CLOSED or GS_E_IO. */
int gs_can_write(gs_can_bus_t *bus, const struct can_frame *frame);

/* Write frames[0..n) in order, up to 64 per system call (sendmmsg), for callers that
 * answer with several frames at once (the emulator's node engine). A frame the
 * transport refuses (full: counted in tx_dropped; len > 8) is skipped, as gs_can_write
 * would. Returns how many were accepted, or GS_E_CLOSED / GS_E_IO. */
int gs_can_write_batch(gs_can_bus_t *bus, const struct can_frame *frames, size_t n);

/* Wait up to timeout_ns for a frame to be readable (for tools and tests, never the
 * RT loop). Returns 1 readable, 0 timeout, GS_E_IO. */
int gs_can_wait(gs_can_bus_t *bus, int64_t timeout_ns);

/* Close and open again with the same URL, filters and own_echo (after the hub went
 * away: GS_E_CLOSED). Counters restart at zero (a new connection). Same returns as
 * gs_can_open; on failure the bus stays closed and can be reopened later. */
int gs_can_reopen(gs_can_bus_t *bus);

/* Close the bus (idempotent). */
void gs_can_close(gs_can_bus_t *bus);

/* CLOCK_MONOTONIC now, ns (the clock of gs_can_rx_t.t_ns). */
uint64_t gs_can_now_ns(void);

#endif
