/* GS_CDEF — the userspace CAN bus: a hub on an AF_UNIX SOCK_SEQPACKET socket.
 *
 * Wire format (what members send and receive):
 *   - optionally, a hello datagram (gs_hub_hello_t, 12 + 8 * n_filters bytes):
 *     receive filters (SocketCAN semantics, applied by the hub like kernel filters;
 *     none = everything) and GS_HUB_HELLO_OWN_ECHO; may be re-sent to change them;
 *     the hub answers each hello with a gs_hub_welcome_t (12 bytes): frames before
 *     it were routed under the old settings, frames after it under the new ones, so
 *     gs_can_open returns only once the member is subscribed (as a bound vcan socket
 *     is) and drops whatever came before the welcome;
 *   - otherwise only exact `struct can_frame` datagrams (CAN_MTU = 16 bytes).
 * Anything else (another size, len > 8, a bad hello) is garbage: the member is
 * disconnected and counted, the others carry on (gs_hub_classify says which is which).
 *
 * Who may join (peer credentials, SO_PEERCRED / SO_PEERGROUPS, on top of the socket
 * file's mode): root, the hub's own uid and, when params.group_gid >= 0, members of
 * that group (primary or supplementary; the socket file gets that group). Anyone
 * else may connect (if the file mode lets it) but is refused: its first datagram is
 * answered with a gs_hub_refusal_t (GS_HUB_REFUSED_CREDENTIALS) and it is
 * disconnected, counted in refused_cred; it never sees or sends a frame. Every
 * member can move the orthosis (valve set-points are frames), so the bus has no
 * read-only class.
 *
 * vcan semantics: a frame goes to every other member whose filters match (and back
 * to its sender when it asked for own echo). Error frames pass a member's filters
 * only in the classes a gs_can SocketCAN socket subscribes to (GS_CAN_ERR_CLASSES),
 * so members see the same error frames on both transports. The hub never blocks on a member: when
 * a member's socket is full its frame is dropped and counted; before the next frame
 * it gets, the member receives one error frame CAN_ERR_FLAG | CAN_ERR_CRTL with
 * data[1] = CAN_ERR_CRTL_RX_OVERFLOW and data[4..7] = frames dropped since the last
 * such notice (uint32, little-endian) — gs_can_read adds it to rx_dropped.
 *
 * Wire mode (params.bitrate > 0): the hub behaves like a cable. Each member has a
 * FIFO transmit queue (GS_HUB_QUEUE frames, then drops counted in wire_dropped);
 * whenever the bus is idle the heads of all queues arbitrate (lowest identifier
 * wins, base before extended), the winner occupies the bus for its worst-case
 * stuffed length (gs_hub_frame_bits) at the bit rate and is delivered when its last
 * bit is "sent". wire_busy_ns / elapsed time is the bus load.
 */
#ifndef GS_HUB_H
#define GS_HUB_H

#include <stddef.h>
#include <stdint.h>
#include <linux/can.h>

#include "gs_error.h"
#include "gs_limits.h"
#include "gs_can.h"

#define GS_HUB_HELLO_MAGIC 0x42485347    /* "GSHB" little-endian */
#define GS_HUB_HELLO_VERSION 1
#define GS_HUB_HELLO_OWN_ECHO 1
#define GS_HUB_HELLO_HEAD 12             /* bytes before the filters */
#define GS_HUB_PATH_MAX 108              /* sizeof sun_path */
#define GS_HUB_WELCOME_MAGIC 0x57485347  /* "GSHW" little-endian */
#define GS_HUB_REFUSAL_MAGIC 0x52485347  /* "GSHR" little-endian */
#define GS_HUB_REFUSED_CREDENTIALS 1     /* the peer's uid / groups may not join */
#define GS_HUB_PEER_GROUPS 256           /* supplementary groups of a peer looked at */

/* What gs_hub_classify makes of one datagram from a member. */
#define GS_HUB_DG_GARBAGE 0              /* neither: the member is disconnected */
#define GS_HUB_DG_FRAME 1                /* an exact struct can_frame, len <= 8 */
#define GS_HUB_DG_HELLO 2                /* a valid hello */

/* The hello datagram (only the first GS_HUB_HELLO_HEAD + 8 * n_filters bytes are sent). */
typedef struct {
    uint32_t magic;                        /* GS_HUB_HELLO_MAGIC */
    uint16_t version;                      /* GS_HUB_HELLO_VERSION */
    uint16_t flags;                        /* GS_HUB_HELLO_OWN_ECHO */
    uint32_t n_filters;                    /* filters that follow, <= GS_MAX_CAN_FILTERS */
    gs_can_filter_t filters[GS_MAX_CAN_FILTERS]; /* receive filters */
} gs_hub_hello_t;

/* The hub's answer to a hello. */
typedef struct {
    uint32_t magic;                        /* GS_HUB_WELCOME_MAGIC */
    uint16_t version;                      /* GS_HUB_HELLO_VERSION */
    uint16_t reserved;                     /* 0 */
    uint32_t serial;                       /* the member's join number at the hub */
} gs_hub_welcome_t;

/* The hub's answer to a member it refuses (sent once, then the connection closes). */
typedef struct {
    uint32_t magic;                        /* GS_HUB_REFUSAL_MAGIC */
    uint16_t version;                      /* GS_HUB_HELLO_VERSION */
    uint16_t reason;                       /* GS_HUB_REFUSED_* */
    uint32_t uid;                          /* the refused peer's uid, as the hub saw it */
} gs_hub_refusal_t;

typedef struct {
    char path[GS_HUB_PATH_MAX];            /* socket path */
    uint32_t mode;                         /* socket file permission bits (default 0660) */
    uint32_t bitrate;                      /* wire mode bit rate, bit/s; 0 = vcan (no timing) */
    uint32_t sndbuf;                       /* send buffer per member socket, bytes (0: net.core.rmem_default / 2, a CAN_RAW socket's queue; gs_hub.c) */
    int64_t group_gid;                     /* members of this group may join too; -1: nobody else */
} gs_hub_params_t;

typedef struct {
    int fd;                                /* connection, -1 = free slot */
    uint32_t serial;                       /* join number (1, 2, ...), for reports */
    int refused;                           /* GS_HUB_REFUSED_* (0: a member): told on its first datagram, then dropped */
    uint32_t peer_uid;                     /* uid of the connected process (SO_PEERCRED) */
    int own_echo;                          /* 1: gets its own frames back */
    uint32_t n_filters;                    /* receive filters (0 = all) */
    gs_can_filter_t filters[GS_MAX_CAN_FILTERS]; /* SocketCAN semantics */
    uint64_t rx_frames;                    /* frames received from this member */
    uint64_t tx_frames;                    /* frames delivered to this member */
    uint64_t dropped;                      /* frames dropped for it (its socket was full) */
    uint64_t unreported;                   /* of those, not yet told by an overflow error frame */
    uint64_t wire_dropped;                 /* wire mode: its frames dropped (its queue was full) */
    uint32_t q_head;                       /* wire mode: index of the queue head */
    uint32_t q_len;                        /* wire mode: frames queued */
    struct can_frame q[GS_HUB_QUEUE];      /* wire mode: transmit queue */
    uint64_t q_t_ns[GS_HUB_QUEUE];         /* wire mode: arrival time per queued frame, ns */
} gs_hub_member_t;

typedef struct {
    gs_hub_params_t params;                /* as given to gs_hub_init */
    int listen_fd;                         /* listening socket */
    int epoll_fd;                          /* epoll set */
    int stop_fd;                           /* eventfd written by gs_hub_stop */
    int timer_fd;                          /* wire mode: end of the frame on the wire */
    uint64_t sock_dev;                     /* bound socket file (unlinked at close if unchanged) */
    uint64_t sock_ino;                     /* bound socket file inode */
    uint32_t next_serial;                  /* serial of the next member */
    uint32_t n_members;                    /* members connected now */
    gs_hub_member_t members[GS_MAX_HUB_MEMBERS]; /* member slots */
    uint64_t t_start_ns;                   /* CLOCK_MONOTONIC at init, ns */
    uint64_t frames_in;                    /* frames received from members */
    uint64_t deliveries;                   /* frames delivered to members */
    uint64_t dropped;                      /* deliveries dropped (full member sockets) */
    uint64_t joined;                       /* members that connected */
    uint64_t left;                         /* members that disconnected (any reason) */
    uint64_t rejected;                     /* connections refused: GS_MAX_HUB_MEMBERS reached */
    uint64_t garbage;                      /* members disconnected for sending garbage */
    uint64_t refused_cred;                 /* connections refused: uid / groups may not join */
    uint32_t owner_uid;                    /* the hub's effective uid (may always join) */
    int wire_busy;                         /* wire mode: a frame is on the wire */
    int wire_from;                         /* wire mode: slot of its sender */
    uint32_t wire_from_serial;             /* wire mode: serial of its sender */
    struct can_frame wire_frame;           /* wire mode: the frame on the wire */
    uint64_t wire_end_ns;                  /* wire mode: when its last bit is sent, ns */
    uint64_t wire_frames;                  /* wire mode: frames sent on the wire */
    uint64_t wire_bits;                    /* wire mode: bits sent (worst-case stuffing) */
    uint64_t wire_busy_ns;                 /* wire mode: time the wire was busy, ns */
    uint64_t wire_dropped;                 /* wire mode: frames dropped, sender queue full */
} gs_hub_t;

/* Fill a hello; returns the number of bytes to send. */
size_t gs_hub_hello_make(gs_hub_hello_t *hello, const gs_can_filter_t *filters,
                         size_t n_filters, int own_echo);

/* 1 if buf[0..len) is a gs_hub_welcome_t (members skip it), else 0. */
int gs_hub_is_welcome(const void *buf, size_t len);

/* GS_HUB_REFUSED_* if buf[0..len) is a gs_hub_refusal_t, else 0. */
int gs_hub_refusal_reason(const void *buf, size_t len);

/* One datagram of len bytes from a member (truncated: the kernel cut it, MSG_TRUNC):
 * GS_HUB_DG_FRAME (copied to *frame), GS_HUB_DG_HELLO (parsed into *hello, unused
 * filters zeroed) or GS_HUB_DG_GARBAGE. Pure: no I/O, any bytes accepted. */
int gs_hub_classify(const void *buf, size_t len, int truncated, struct can_frame *frame,
                    gs_hub_hello_t *hello);

/* Worst-case length of a classic frame on the wire, stuff bits and intermission
 * included: base 47 + 8n + floor((34 + 8n - 1) / 4), extended 67 + 8n +
 * floor((54 + 8n - 1) / 4); n = 0 for remote frames (config/BUS_BUDGET.md). */
uint32_t gs_hub_frame_bits(const struct can_frame *frame);

/* Defaults: mode 0660, bitrate 0, sndbuf 0, group_gid -1; path empty. */
void gs_hub_params_default(gs_hub_params_t *params);

/* Create the socket at params->path with params->mode (and group params->group_gid).
 * A stale socket file (no hub answering) is replaced. GS_OK; GS_E_PARAM (empty/too long path, mode > 0777);
 * GS_E_STATE (a hub already answers there, or the path is not a socket; errno
 * EADDRINUSE / EEXIST); GS_E_IO (errno). */
int gs_hub_init(gs_hub_t *hub, const gs_hub_params_t *params);

/* Serve members for up to timeout_ns. Returns 0 (timeout, or a signal interrupted
 * the wait so the caller can handle it), 1 (gs_hub_stop was called) or GS_E_IO. */
int gs_hub_run(gs_hub_t *hub, int64_t timeout_ns);

/* Ask gs_hub_run to return 1 (async-signal-safe, any thread). */
int gs_hub_stop(gs_hub_t *hub);

/* Close every member and the socket; unlink the socket file if it is still ours. */
void gs_hub_close(gs_hub_t *hub);

#endif
