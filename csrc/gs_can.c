/* gs_can.h: URL parsing and dispatch, and the frame path shared by the transports
 * (non-blocking read/write of exact struct can_frame datagrams on bus->fd, receive
 * timestamps, drop counters, error frames). SocketCAN has its own read
 * (gs_can_socketcan_read: kernel stamps + SO_RXQ_OVFL); everything else is here. */
#include "gs_can.h"

#include <errno.h>
#include <poll.h>
#include <string.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#include <linux/can/error.h>

#include "gs_can_transport.h"
#include "gs_hub.h"

/* Non-frame datagrams (error frames, malformed) one read skips before returning 0,
 * so a flood cannot hold the caller's cycle (same bound as the SocketCAN read). */
#define GS_CAN_SKIP_MAX 16

uint64_t gs_can_now_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000000ull + (uint64_t)ts.tv_nsec;
}

static void bus_clear(gs_can_bus_t *bus)
{
    memset(bus, 0, sizeof(*bus));
    bus->fd = -1;
}

int gs_can_open(gs_can_bus_t *bus, const char *url, const gs_can_filter_t *filters,
                size_t n_filters, int own_echo)
{
    bus_clear(bus);
    if (url == NULL || strlen(url) >= sizeof(bus->url))
        return GS_E_URL;
    if (n_filters > GS_MAX_CAN_FILTERS)
        return GS_E_RANGE;
    if (n_filters > 0 && filters == NULL)
        return GS_E_PARAM;
    static const char sc[] = "socketcan:", ux[] = "unix:";
    int rc;
    if (strncmp(url, sc, sizeof(sc) - 1) == 0)
        rc = gs_can_socketcan_open(bus, url + sizeof(sc) - 1, filters, n_filters, own_echo);
    else if (strncmp(url, ux, sizeof(ux) - 1) == 0)
        rc = gs_can_unix_open(bus, url + sizeof(ux) - 1, filters, n_filters, own_echo);
    else
        return GS_E_URL;
    if (rc != GS_OK) {
        int saved = errno;
        bus_clear(bus);
        errno = saved;
        return rc;
    }
    memcpy(bus->url, url, strlen(url) + 1);
    bus->n_filters = (uint32_t)n_filters;
    if (n_filters)
        memcpy(bus->filters, filters, n_filters * sizeof(filters[0]));
    return GS_OK;
}

int gs_can_reopen(gs_can_bus_t *bus)
{
    char url[sizeof(bus->url)];
    gs_can_filter_t filters[GS_MAX_CAN_FILTERS];
    size_t n = bus->n_filters > GS_MAX_CAN_FILTERS ? GS_MAX_CAN_FILTERS : bus->n_filters;
    int own_echo = bus->own_echo;
    memcpy(url, bus->url, sizeof url);
    url[sizeof url - 1] = '\0';
    memcpy(filters, bus->filters, sizeof filters);
    gs_can_close(bus);
    int rc = gs_can_open(bus, url, n ? filters : NULL, n, own_echo);
    if (rc != GS_OK) {
        /* keep what a later reopen needs */
        memcpy(bus->url, url, sizeof url);
        memcpy(bus->filters, filters, sizeof filters);
        bus->n_filters = (uint32_t)n;
        bus->own_echo = own_echo;
    }
    return rc;
}

static int peer_gone(gs_can_bus_t *bus)
{
    bus->err_flags |= GS_CAN_ERR_PEER_GONE;
    return GS_E_CLOSED;
}

/* An error frame from the hub or the kernel: latch flags; the hub's overflow
 * notice carries the number of frames it dropped for us in data[4..7] (LE). */
static void on_error_frame(gs_can_bus_t *bus, const struct can_frame *f)
{
    bus->rx_error_frames++;
    bus->err_flags |= gs_can_err_flags_of(f);
    if (bus->kind == GS_CAN_KIND_UNIX && (f->can_id & CAN_ERR_CRTL) && f->len == CAN_ERR_DLC &&
        (f->data[1] & CAN_ERR_CRTL_RX_OVERFLOW)) {
        uint32_t n = (uint32_t)f->data[4] | (uint32_t)f->data[5] << 8 |
                     (uint32_t)f->data[6] << 16 | (uint32_t)f->data[7] << 24;
        bus->rx_dropped += n;
    }
}

int gs_can_read(gs_can_bus_t *bus, gs_can_rx_t *out)
{
    if (bus->fd < 0)
        return GS_E_CLOSED;
    if (bus->kind == GS_CAN_KIND_SOCKETCAN)
        return gs_can_socketcan_read(bus, out);
    for (int skipped = 0; skipped < GS_CAN_SKIP_MAX; skipped++) {
        union {
            struct can_frame f;
            unsigned char raw[sizeof(gs_hub_welcome_t)];
        } u;
        struct iovec iov = {.iov_base = &u, .iov_len = sizeof u.f};
        union {
            char buf[CMSG_SPACE(sizeof(struct timespec))];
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
            if (errno == EINTR) {
                skipped--;
                continue;
            }
            if (errno == ECONNRESET || errno == ENOTCONN || errno == EPIPE)
                return peer_gone(bus);
            return GS_E_IO;
        }
        if (n == 0)
            return peer_gone(bus);     /* SOCK_SEQPACKET: orderly close of the hub */
        if (gs_hub_is_welcome(u.raw, (size_t)n))
            continue;                  /* the hub's answer to a hello: not a frame */
        struct can_frame f = u.f;
        if ((size_t)n != sizeof f || (msg.msg_flags & MSG_TRUNC) || f.len > CAN_MAX_DLEN) {
            bus->rx_malformed++;
            continue;
        }
        if (f.can_id & CAN_ERR_FLAG) {
            on_error_frame(bus, &f);
            continue;
        }
        /* the kernel's stamp of when the hub queued the frame for us */
        out->t_ns = 0;
        for (struct cmsghdr *c = CMSG_FIRSTHDR(&msg); c != NULL; c = CMSG_NXTHDR(&msg, c)) {
            if (c->cmsg_level == SOL_SOCKET && c->cmsg_type == SCM_TIMESTAMPNS) {
                struct timespec ts;
                memcpy(&ts, CMSG_DATA(c), sizeof ts);
                out->t_ns = gs_can_realtime_to_mono_ns(&ts);
            }
        }
        if (out->t_ns == 0)
            out->t_ns = gs_can_now_ns();
        out->frame = f;
        bus->rx_frames++;
        return 1;
    }
    return 0;
}

int gs_can_read_batch(gs_can_bus_t *bus, gs_can_rx_t *out, size_t max)
{
    size_t n = 0;
    while (n < max) {
        int rc = gs_can_read(bus, &out[n]);
        if (rc == 1) {
            n++;
            continue;
        }
        if (rc < 0 && n == 0)
            return rc;
        break;
    }
    return (int)n;
}

int gs_can_write(gs_can_bus_t *bus, const struct can_frame *frame)
{
    if (bus->fd < 0)
        return GS_E_CLOSED;
    if (frame->len > CAN_MAX_DLEN)
        return GS_E_FRAME;
    for (;;) {
        ssize_t n = send(bus->fd, frame, sizeof *frame, MSG_DONTWAIT | MSG_NOSIGNAL);
        if (n == (ssize_t)sizeof *frame) {
            bus->tx_frames++;
            return GS_OK;
        }
        if (n >= 0)
            return GS_E_IO;
        if (errno == EINTR)
            continue;
        if (errno == EAGAIN || errno == EWOULDBLOCK || errno == ENOBUFS) {
            bus->tx_dropped++;
            return GS_E_AGAIN;
        }
        if (errno == EPIPE || errno == ECONNRESET || errno == ENOTCONN)
            return peer_gone(bus);
        return GS_E_IO;
    }
}

int gs_can_write_batch(gs_can_bus_t *bus, const struct can_frame *frames, size_t n)
{
    enum { BATCH = 64 };
    size_t i = 0;
    int accepted = 0;
    while (i < n) {
        if (bus->fd < 0)
            return GS_E_CLOSED;
        struct mmsghdr mm[BATCH];
        struct iovec iov[BATCH];
        unsigned k = 0;
        while (k < BATCH && i + k < n && frames[i + k].len <= CAN_MAX_DLEN) {
            iov[k].iov_base = (void *)&frames[i + k];
            iov[k].iov_len = sizeof frames[0];
            memset(&mm[k], 0, sizeof mm[k]);
            mm[k].msg_hdr.msg_iov = &iov[k];
            mm[k].msg_hdr.msg_iovlen = 1;
            k++;
        }
        int sent = k ? sendmmsg(bus->fd, mm, k, MSG_DONTWAIT | MSG_NOSIGNAL) : 0;
        if (sent > 0) {
            bus->tx_frames += (uint64_t)sent;
            accepted += sent;
            i += (size_t)sent;
            continue;
        }
        /* frame i did not go: gs_can_write retries, counts and classifies it */
        int rc = gs_can_write(bus, &frames[i]);
        if (rc == GS_OK)
            accepted++;
        else if (rc != GS_E_AGAIN && rc != GS_E_FRAME)
            return rc;
        i++;
    }
    return accepted;
}

int gs_can_wait(gs_can_bus_t *bus, int64_t timeout_ns)
{
    if (bus->fd < 0)
        return GS_E_CLOSED;
    struct pollfd p = {.fd = bus->fd, .events = POLLIN};
    struct timespec ts;
    if (timeout_ns < 0)
        timeout_ns = 0;
    ts.tv_sec = (time_t)(timeout_ns / 1000000000);
    ts.tv_nsec = (long)(timeout_ns % 1000000000);
    for (;;) {
        int rc = ppoll(&p, 1, &ts, NULL);
        if (rc < 0 && errno == EINTR)
            return 0;
        if (rc < 0)
            return GS_E_IO;
        return rc > 0 ? 1 : 0;   /* POLLHUP counts as readable: the read reports it */
    }
}

void gs_can_close(gs_can_bus_t *bus)
{
    if (bus->fd >= 0)
        close(bus->fd);
    bus->fd = -1;
}
