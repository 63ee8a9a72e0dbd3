/* The transport side of the gs_can.h contract: one open function per transport.
 * Internal to the C core (not exposed through cffi): gs_can_open() parses the URL
 * and calls one of these with the part after the scheme.
 *
 * Each open function fills *bus completely: fd (non-blocking, close-on-exec), kind,
 * own_echo, url left as gs_can_open set it, all counters zero. Reading, writing,
 * waiting and closing are shared code in gs_can.c working on bus->fd, because both
 * transports carry exactly one `struct can_frame` (sizeof == CAN_MTU) per datagram:
 *   - gs_can_read  uses recvmsg() with SO_TIMESTAMPNS stamps (kernel queueing time,
 *     moved to CLOCK_MONOTONIC by gs_can_realtime_to_mono_ns); a datagram whose size
 *     is not CAN_MTU counts in rx_malformed (the hub's 12-byte welcome is skipped
 *     silently); a frame with CAN_ERR_FLAG updates err_flags / rx_error_frames
 *     (linux/can/error.h classes), the hub sends the same error frames
 *     (CAN_ERR_CRTL_RX_OVERFLOW with the count in data[4..7] when it dropped frames
 *     for this member); recvmsg() == 0 means the peer is gone. SocketCAN has its own
 *     read (gs_can_socketcan_read, below) for SO_RXQ_OVFL -> rx_dropped.
 *   - gs_can_write uses send(..., MSG_DONTWAIT | MSG_NOSIGNAL); EAGAIN/ENOBUFS count
 *     in tx_dropped; EPIPE/ECONNRESET/ENOTCONN mean the peer is gone.
 * A transport that needs something else must say so here.
 */
#ifndef GS_CAN_TRANSPORT_H
#define GS_CAN_TRANSPORT_H

#include <stddef.h>

#include "gs_can.h"

/* SocketCAN raw socket on interface ifname ("can0", "vcan0"): CAN_RAW_FILTER from
 * filters (NULL / 0 = receive everything), CAN_RAW_ERR_FILTER for bus-off,
 * controller problems and restarts, SO_RXQ_OVFL for drop counting,
 * CAN_RAW_RECV_OWN_MSGS = own_echo. Returns GS_OK, GS_E_URL (empty or too long
 * name), GS_E_RANGE (n_filters > GS_MAX_CAN_FILTERS) or GS_E_IO (errno set:
 * no AF_CAN, no such interface). Implemented in gs_can_socketcan.c. */
int gs_can_socketcan_open(gs_can_bus_t *bus, const char *ifname,
                          const gs_can_filter_t *filters, size_t n_filters, int own_echo);

/* Member of the userspace hub (gs_hub.h) listening on the AF_UNIX SOCK_SEQPACKET
 * socket at path. Sends one gs_hub_hello_t first (filters and own_echo are applied
 * by the hub, like kernel filters), then only struct can_frame datagrams.
 * Returns GS_OK, GS_E_URL (empty or too long path), GS_E_RANGE or GS_E_IO (errno:
 * ENOENT / ECONNREFUSED when no hub runs there). Implemented in gs_can_unix.c. */
int gs_can_unix_open(gs_can_bus_t *bus, const char *path,
                     const gs_can_filter_t *filters, size_t n_filters, int own_echo);

/* gs_can_unix_open without waiting for the welcome: the hello is sent on a
 * non-blocking connection and bus->joining set (gs_can_read drops what comes before
 * the welcome). For gs_can_rejoin. Same returns. */
int gs_can_unix_join(gs_can_bus_t *bus, const char *path,
                     const gs_can_filter_t *filters, size_t n_filters, int own_echo);

/* SocketCAN read (implemented in gs_can_socketcan.c): the shared read rules above,
 * plus the kernel's receive timestamp (SO_TIMESTAMPNS, CLOCK_REALTIME converted to
 * CLOCK_MONOTONIC). The control buffer is sized for the timestamp and the
 * SO_RXQ_OVFL count together, so gs_can_read must call this for
 * GS_CAN_KIND_SOCKETCAN. Skips at most 16 error/malformed datagrams per call, then
 * returns 0. Same returns as gs_can_read; GS_E_STATE when the bus is closed.
 * The link set down: GS_E_IO once (errno ENETDOWN, GS_CAN_ERR_OTHER), and frames
 * again once it is up. The interface removed: GS_E_CLOSED with
 * GS_CAN_ERR_PEER_GONE (errno ENODEV); reopen to continue. */
int gs_can_socketcan_read(gs_can_bus_t *bus, gs_can_rx_t *out);

/* Error-frame classes (linux/can/error.h) a bus subscribes to: bus-off, controller
 * problems, restarts, TX timeouts. Bus errors (CAN_ERR_PROT, CAN_ERR_BUSERROR, ...)
 * are left out: they may flood. The SocketCAN socket sets this as
 * CAN_RAW_ERR_FILTER; the hub should deliver only these classes too, so both
 * transports surface the same error frames. */
#define GS_CAN_ERR_CLASSES 0x145u /* CAN_ERR_BUSOFF | CAN_ERR_CRTL | CAN_ERR_RESTARTED | CAN_ERR_TX_TIMEOUT */

/* A kernel receive stamp (SO_TIMESTAMPNS, CLOCK_REALTIME) as CLOCK_MONOTONIC ns,
 * never later than now. Implemented in gs_can_socketcan.c, used by both reads
 * (the member socket of the hub has SO_TIMESTAMPNS too). */
struct timespec;
uint64_t gs_can_realtime_to_mono_ns(const struct timespec *stamp);

/* GS_CAN_ERR_* flags of one error frame (can_id & CAN_ERR_FLAG set), from its
 * linux/can/error.h class bits; GS_CAN_ERR_OTHER for any class not named there.
 * Shared by both transports (the hub sends the same error frames). */
uint32_t gs_can_err_flags_of(const struct can_frame *frame);

#endif
