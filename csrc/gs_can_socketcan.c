/* SocketCAN transport of the gs_can.h contract: one CAN_RAW socket bound to one
 * interface (can0, vcan0). candump's receive loop is the model: non-blocking fd,
 * kernel filters (CAN_RAW_FILTER), error frames (CAN_RAW_ERR_FILTER), drop counting
 * (SO_RXQ_OVFL) and kernel receive timestamps (SO_TIMESTAMPNS), all read from the
 * control messages of one recvmsg() per datagram.
 *
 * Receive timestamps: the kernel stamps each frame with CLOCK_REALTIME when it is
 * queued (SO_TIMESTAMPNS). gs_can_rx_t.t_ns is CLOCK_MONOTONIC, so the stamp is
 * moved by the REALTIME - MONOTONIC offset read at recvmsg() time. That is exact
 * unless the wall clock is stepped between queueing and reading (NTP slewing only
 * changes it by parts per million); a converted stamp is never later than "now".
 * A datagram without a stamp gets the monotonic time of the read.
 */
#include <errno.h>
#include <stdint.h>
#include <net/if.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/time.h>
#include <time.h>
#include <unistd.h>

#include <linux/can.h>
#include <linux/can/error.h>
#include <linux/can/raw.h>

#include "gs_can.h"
#include "gs_can_transport.h"

#ifndef SO_RXQ_OVFL
#define SO_RXQ_OVFL 40
#endif

_Static_assert(GS_CAN_ERR_CLASSES ==
                   (CAN_ERR_BUSOFF | CAN_ERR_CRTL | CAN_ERR_RESTARTED | CAN_ERR_TX_TIMEOUT),
               "GS_CAN_ERR_CLASSES must name the subscribed linux/can/error.h classes");

/* Non-data datagrams (error frames, malformed) one read skips before it returns 0,
 * so an error flood cannot hold the caller's cycle. */
#define GS_CAN_SOCKETCAN_SKIP_MAX 16

static int64_t ts_ns(const struct timespec *ts)
{
    return (int64_t)ts->tv_sec * 1000000000ll + (int64_t)ts->tv_nsec;
}

/* CLOCK_REALTIME stamp -> CLOCK_MONOTONIC ns (see the top of the file). The offset
 * between the clocks is read as REALTIME bracketed by two MONOTONIC reads, the
 * tightest of three tries, so its error is at most half that bracket (well under a
 * microsecond on an idle core; more when the reading thread is preempted). */
uint64_t gs_can_realtime_to_mono_ns(const struct timespec *stamp)
{
    int64_t best_gap = INT64_MAX, offset = 0, now = 0;
    for (int i = 0; i < 3; i++) {
        struct timespec m1, r, m2;
        clock_gettime(CLOCK_MONOTONIC, &m1);
        clock_gettime(CLOCK_REALTIME, &r);
        clock_gettime(CLOCK_MONOTONIC, &m2);
        int64_t gap = ts_ns(&m2) - ts_ns(&m1);
        if (gap < best_gap) {
            best_gap = gap;
            offset = ts_ns(&r) - (ts_ns(&m1) + gap / 2);
        }
        now = ts_ns(&m2);
    }
    int64_t t = ts_ns(stamp) - offset;
    if (t > now)
        return (uint64_t)now;
    return t < 0 ? 0 : (uint64_t)t;
}

uint32_t gs_can_err_flags_of(const struct can_frame *frame)
{
    uint32_t cls = frame->can_id & CAN_ERR_MASK;
    uint32_t flags = 0;
    if (cls & CAN_ERR_BUSOFF)
        flags |= GS_CAN_ERR_BUSOFF;
    if (cls & CAN_ERR_CRTL)
        flags |= GS_CAN_ERR_CONTROLLER;
    if (cls & CAN_ERR_RESTARTED)
        flags |= GS_CAN_ERR_RESTARTED;
    if (cls & ~(uint32_t)(CAN_ERR_BUSOFF | CAN_ERR_CRTL | CAN_ERR_RESTARTED))
        flags |= GS_CAN_ERR_OTHER;
    if (flags == 0)
        flags = GS_CAN_ERR_OTHER; /* an error frame with no class bit set */
    return flags;
}

int gs_can_socketcan_open(gs_can_bus_t *bus, const char *ifname,
                          const gs_can_filter_t *filters, size_t n_filters, int own_echo)
{
    bus->fd = -1;
    bus->kind = GS_CAN_KIND_SOCKETCAN;
    bus->own_echo = own_echo ? 1 : 0;
    bus->rx_frames = bus->tx_frames = 0;
    bus->rx_dropped = bus->tx_dropped = 0;
    bus->rx_error_frames = bus->rx_malformed = 0;
    bus->err_flags = 0;

    if (ifname == NULL || ifname[0] == '\0' || strlen(ifname) >= IFNAMSIZ)
        return GS_E_URL;
    if (n_filters > GS_MAX_CAN_FILTERS)
        return GS_E_RANGE;
    if (n_filters > 0 && filters == NULL)
        return GS_E_PARAM;

    int fd = socket(PF_CAN, SOCK_RAW | SOCK_NONBLOCK | SOCK_CLOEXEC, CAN_RAW);
    if (fd < 0)
        return GS_E_IO;

    struct can_filter kf[GS_MAX_CAN_FILTERS];
    for (size_t i = 0; i < n_filters; i++) {
        kf[i].can_id = filters[i].can_id;
        kf[i].can_mask = filters[i].can_mask;
    }
    can_err_mask_t err_mask = GS_CAN_ERR_CLASSES;
    int on = 1;
    int echo = bus->own_echo;
    unsigned int ifindex = if_nametoindex(ifname);
    if (ifindex == 0)
        goto fail;
    /* Filters before bind, so no unfiltered frame is queued in between. */
    if (n_filters > 0 &&
        setsockopt(fd, SOL_CAN_RAW, CAN_RAW_FILTER, kf,
                   (socklen_t)(n_filters * sizeof kf[0])) < 0)
        goto fail;
    if (setsockopt(fd, SOL_CAN_RAW, CAN_RAW_ERR_FILTER, &err_mask, sizeof err_mask) < 0 ||
        setsockopt(fd, SOL_CAN_RAW, CAN_RAW_RECV_OWN_MSGS, &echo, sizeof echo) < 0 ||
        setsockopt(fd, SOL_SOCKET, SO_RXQ_OVFL, &on, sizeof on) < 0 ||
        setsockopt(fd, SOL_SOCKET, SO_TIMESTAMPNS, &on, sizeof on) < 0)
        goto fail;

    struct sockaddr_can addr;
    memset(&addr, 0, sizeof addr);
    addr.can_family = AF_CAN;
    addr.can_ifindex = (int)ifindex;
    if (bind(fd, (struct sockaddr *)&addr, sizeof addr) < 0)
        goto fail;
    bus->fd = fd;
    return GS_OK;

fail:;
    int saved = errno;
    close(fd);
    errno = saved;
    return GS_E_IO;
}

int gs_can_socketcan_read(gs_can_bus_t *bus, gs_can_rx_t *out)
{
    if (bus->fd < 0)
        return GS_E_STATE;
    for (int skipped = 0; skipped < GS_CAN_SOCKETCAN_SKIP_MAX; skipped++) {
        struct can_frame frame;
        struct iovec iov = {.iov_base = &frame, .iov_len = sizeof frame};
        /* Room for SCM_TIMESTAMPNS and SO_RXQ_OVFL together (candump sizes it so). */
        union {
            char buf[CMSG_SPACE(sizeof(struct timespec)) + CMSG_SPACE(sizeof(uint32_t))];
            struct cmsghdr align;
        } ctrl;
        struct msghdr msg;
        memset(&msg, 0, sizeof msg);
        msg.msg_iov = &iov;
        msg.msg_iovlen = 1;
        msg.msg_control = ctrl.buf;
        msg.msg_controllen = sizeof ctrl.buf;

        ssize_t n = recvmsg(bus->fd, &msg, MSG_DONTWAIT);
        if (n < 0) {
            if (errno == EAGAIN || errno == EWOULDBLOCK)
                return 0;
            if (errno == EINTR)
                continue;
            if (errno == ENODEV) {
                /* The interface is gone (USB adapter unplugged, vcan deleted): the
                 * kernel unbinds the socket, so nothing will come again until the
                 * bus is reopened, like a hub that went away. */
                bus->err_flags |= GS_CAN_ERR_PEER_GONE;
                return GS_E_CLOSED;
            }
            if (errno == ENETDOWN)       /* link set down; reported once, then it resumes when up */
                bus->err_flags |= GS_CAN_ERR_OTHER;
            return GS_E_IO;
        }

        const struct timespec *stamp = NULL;
        for (struct cmsghdr *c = CMSG_FIRSTHDR(&msg); c != NULL; c = CMSG_NXTHDR(&msg, c)) {
            if (c->cmsg_level != SOL_SOCKET)
                continue;
            if (c->cmsg_type == SCM_TIMESTAMPNS) {
                stamp = (const struct timespec *)(void *)CMSG_DATA(c);
            } else if (c->cmsg_type == SO_RXQ_OVFL) {
                /* The socket's cumulative drop count (uint32, wraps). rx_dropped is
                 * only fed from here on this transport, so its low 32 bits are the
                 * last value seen. */
                uint32_t total;
                memcpy(&total, CMSG_DATA(c), sizeof total);
                bus->rx_dropped += (uint32_t)(total - (uint32_t)bus->rx_dropped);
            }
        }

        if ((size_t)n != sizeof frame || (msg.msg_flags & MSG_TRUNC) || frame.len > CAN_MAX_DLEN) {
            bus->rx_malformed++;
            continue;
        }
        if (frame.can_id & CAN_ERR_FLAG) {
            bus->rx_error_frames++;
            bus->err_flags |= gs_can_err_flags_of(&frame);
            continue;
        }
        struct timespec ts_copy;
        if (stamp != NULL) {
            memcpy(&ts_copy, stamp, sizeof ts_copy);
            out->t_ns = gs_can_realtime_to_mono_ns(&ts_copy);
        } else {
            out->t_ns = gs_can_now_ns();
        }
        out->frame = frame;
        bus->rx_frames++;
        return 1;
    }
    return 0;
}
