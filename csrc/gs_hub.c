/* The userspace CAN hub (see gs_hub.h): epoll over an AF_UNIX SOCK_SEQPACKET
 * listening socket and its members; batched recvmmsg/sendmmsg; never blocks on a
 * member; optional wire mode that serialises frames in arbitration order. */
#include "gs_hub.h"

#include <errno.h>
#include <string.h>
#include <stdio.h>
#include <sys/epoll.h>
#include <sys/eventfd.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/timerfd.h>
#include <sys/un.h>
#include <unistd.h>

#include <linux/can/error.h>

#include "gs_can_transport.h"

#define BATCH 32                   /* datagrams per recvmmsg / sendmmsg */
#define ROUNDS 4                   /* recvmmsg batches per member per wake-up (fairness) */
#define RXBUF sizeof(gs_hub_hello_t)
#define TAG_LISTEN (-1)
#define TAG_STOP (-2)
#define TAG_TIMER (-3)
/* A member's queue by default: what the kernel gives a CAN_RAW socket, its receive buffer
 * net.core.rmem_default (setsockopt doubles what it is given, hence the half; 212992 B on
 * Debian: ~280 frames of ~768 B truesize, 35 ms of all the demo's traffic). The queue of a member
 * that stops reading is freed by the kernel when it closes, without a preemption point:
 * measured on this VM's kernel (PREEMPT_DYNAMIC, voluntary), closing a full member took
 * 6.3 ms with the 8 MiB this hub asked before (10923 frames; the faultcheck's flooding
 * member left the emulator and the RT loop on its CPU unserved for 6-7 ms: stale), 1.8 ms
 * with 2 MiB, 0.3 ms with this default (`gaitsync bench bus` prints it; the frames a queue
 * holds are bounded by tests/bus/test_hub.py). A member that needs more asks the hub's
 * --sndbuf, as a SocketCAN reader raises SO_RCVBUF. */
#define RMEM_DEFAULT_PATH "/proc/sys/net/core/rmem_default"
#define FALLBACK_RMEM 212992u

static uint32_t default_sndbuf(void)
{
    unsigned long v = 0;
    FILE *f = fopen(RMEM_DEFAULT_PATH, "r");
    if (f) {
        if (fscanf(f, "%lu", &v) != 1) v = 0;
        fclose(f);
    }
    if (v < 4096 || v > (1ul << 30)) v = FALLBACK_RMEM;
    return (uint32_t)(v / 2);
}

size_t gs_hub_hello_make(gs_hub_hello_t *hello, const gs_can_filter_t *filters,
                         size_t n_filters, int own_echo)
{
    memset(hello, 0, sizeof(*hello));
    if (n_filters > GS_MAX_CAN_FILTERS)
        n_filters = GS_MAX_CAN_FILTERS;
    hello->magic = GS_HUB_HELLO_MAGIC;
    hello->version = GS_HUB_HELLO_VERSION;
    hello->flags = own_echo ? GS_HUB_HELLO_OWN_ECHO : 0;
    hello->n_filters = (uint32_t)n_filters;
    if (n_filters)
        memcpy(hello->filters, filters, n_filters * sizeof(filters[0]));
    return GS_HUB_HELLO_HEAD + n_filters * sizeof(gs_can_filter_t);
}

int gs_hub_is_welcome(const void *buf, size_t len)
{
    gs_hub_welcome_t w;
    if (len != sizeof w)
        return 0;
    memcpy(&w, buf, sizeof w);
    return w.magic == GS_HUB_WELCOME_MAGIC;
}

int gs_hub_refusal_reason(const void *buf, size_t len)
{
    gs_hub_refusal_t r;
    if (len != sizeof r)
        return 0;
    memcpy(&r, buf, sizeof r);
    return r.magic == GS_HUB_REFUSAL_MAGIC ? (r.reason ? r.reason : -1) : 0;
}

int gs_hub_classify(const void *buf, size_t len, int truncated, struct can_frame *frame,
                    gs_hub_hello_t *hello)
{
    if (truncated || len == 0)
        return GS_HUB_DG_GARBAGE;
    if (len == sizeof(struct can_frame)) {
        memcpy(frame, buf, sizeof *frame);
        return frame->len <= CAN_MAX_DLEN ? GS_HUB_DG_FRAME : GS_HUB_DG_GARBAGE;
    }
    /* a hello is valid when its size matches its filter count */
    if (len < GS_HUB_HELLO_HEAD || len > sizeof *hello)
        return GS_HUB_DG_GARBAGE;
    memset(hello, 0, sizeof *hello);
    memcpy(hello, buf, len);
    if (hello->magic != GS_HUB_HELLO_MAGIC || hello->version != GS_HUB_HELLO_VERSION ||
        hello->n_filters > GS_MAX_CAN_FILTERS ||
        len != GS_HUB_HELLO_HEAD + hello->n_filters * sizeof(gs_can_filter_t) ||
        (hello->flags & ~GS_HUB_HELLO_OWN_ECHO))
        return GS_HUB_DG_GARBAGE;
    return GS_HUB_DG_HELLO;
}

uint32_t gs_hub_frame_bits(const struct can_frame *frame)
{
    uint32_t n = (frame->can_id & CAN_RTR_FLAG) ? 0u : (frame->len > 8 ? 8u : frame->len);
    if (frame->can_id & CAN_EFF_FLAG)
        return 67u + 8u * n + (54u + 8u * n - 1u) / 4u;
    return 47u + 8u * n + (34u + 8u * n - 1u) / 4u;
}

void gs_hub_params_default(gs_hub_params_t *params)
{
    memset(params, 0, sizeof(*params));
    params->mode = 0660;
    params->group_gid = -1;
}

static uint64_t now_ns(void) { return gs_can_now_ns(); }

static int ep_add(gs_hub_t *hub, int fd, int tag)
{
    struct epoll_event ev = {.events = EPOLLIN, .data.u64 = (uint64_t)(int64_t)tag};
    return epoll_ctl(hub->epoll_fd, EPOLL_CTL_ADD, fd, &ev);
}

static void close_fds(gs_hub_t *hub)
{
    int *fds[4] = {&hub->listen_fd, &hub->epoll_fd, &hub->stop_fd, &hub->timer_fd};
    for (int i = 0; i < 4; i++) {
        if (*fds[i] >= 0)
            close(*fds[i]);
        *fds[i] = -1;
    }
}

/* A stale socket file is replaced; a live hub or a non-socket is an error. */
static int check_path(const char *path)
{
    struct stat st;
    if (lstat(path, &st) < 0)
        return errno == ENOENT ? GS_OK : GS_E_IO;
    if (!S_ISSOCK(st.st_mode)) {
        errno = EEXIST;
        return GS_E_STATE;
    }
    int fd = socket(AF_UNIX, SOCK_SEQPACKET | SOCK_CLOEXEC, 0);
    if (fd < 0)
        return GS_E_IO;
    struct sockaddr_un a;
    memset(&a, 0, sizeof a);
    a.sun_family = AF_UNIX;
    memcpy(a.sun_path, path, strlen(path) + 1);
    int rc = connect(fd, (struct sockaddr *)&a, sizeof a);
    int err = errno;
    close(fd);
    if (rc == 0) {
        errno = EADDRINUSE;
        return GS_E_STATE;
    }
    if (err != ECONNREFUSED) {
        errno = err;
        return GS_E_IO;
    }
    return unlink(path) < 0 ? GS_E_IO : GS_OK;
}

int gs_hub_init(gs_hub_t *hub, const gs_hub_params_t *params)
{
    memset(hub, 0, sizeof(*hub));
    hub->listen_fd = hub->epoll_fd = hub->stop_fd = hub->timer_fd = -1;
    for (int i = 0; i < GS_MAX_HUB_MEMBERS; i++)
        hub->members[i].fd = -1;
    size_t len = strnlen(params->path, sizeof(params->path));
    if (len == 0 || len >= sizeof(params->path) || params->mode > 0777 ||
        params->group_gid > (int64_t)UINT32_MAX - 1)
        return GS_E_PARAM;
    hub->owner_uid = (uint32_t)geteuid();
    hub->params = *params;
    if (hub->params.sndbuf == 0)
        hub->params.sndbuf = default_sndbuf();
    hub->next_serial = 1;
    int rc = check_path(params->path);
    if (rc != GS_OK)
        return rc;

    hub->listen_fd = socket(AF_UNIX, SOCK_SEQPACKET | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
    hub->epoll_fd = epoll_create1(EPOLL_CLOEXEC);
    hub->stop_fd = eventfd(0, EFD_NONBLOCK | EFD_CLOEXEC);
    hub->timer_fd = timerfd_create(CLOCK_MONOTONIC, TFD_NONBLOCK | TFD_CLOEXEC);
    if (hub->listen_fd < 0 || hub->epoll_fd < 0 || hub->stop_fd < 0 || hub->timer_fd < 0)
        goto fail;
    struct sockaddr_un a;
    memset(&a, 0, sizeof a);
    a.sun_family = AF_UNIX;
    memcpy(a.sun_path, params->path, len + 1);
    /* the file gets its mode at creation: no window with wider permissions */
    mode_t old = umask((mode_t)(~params->mode & 0777));
    int brc = bind(hub->listen_fd, (struct sockaddr *)&a, sizeof a);
    umask(old);
    if (brc < 0)
        goto fail;
    struct stat st;
    if (params->group_gid >= 0 && chown(params->path, (uid_t)-1, (gid_t)params->group_gid) < 0)
        goto fail_unlink;
    if (chmod(params->path, (mode_t)params->mode) < 0 || stat(params->path, &st) < 0)
        goto fail_unlink;
    hub->sock_dev = (uint64_t)st.st_dev;
    hub->sock_ino = (uint64_t)st.st_ino;
    if (listen(hub->listen_fd, 64) < 0 || ep_add(hub, hub->listen_fd, TAG_LISTEN) < 0 ||
        ep_add(hub, hub->stop_fd, TAG_STOP) < 0 || ep_add(hub, hub->timer_fd, TAG_TIMER) < 0)
        goto fail_unlink;
    hub->t_start_ns = now_ns();
    return GS_OK;

fail_unlink:;
    int saved = errno;
    unlink(params->path);
    errno = saved;
fail:
    saved = errno;
    close_fds(hub);
    errno = saved;
    return GS_E_IO;
}

static void drop_member(gs_hub_t *hub, int i, int garbage)
{
    gs_hub_member_t *m = &hub->members[i];
    if (m->fd < 0)
        return;
    epoll_ctl(hub->epoll_fd, EPOLL_CTL_DEL, m->fd, NULL);
    close(m->fd);
    m->fd = -1;
    m->q_len = 0;
    hub->n_members--;
    hub->left++;
    if (garbage)
        hub->garbage++;
}

/* 0 when the connected peer may join, else GS_HUB_REFUSED_* (see gs_hub.h). */
static int peer_refused(const gs_hub_t *hub, int fd, uint32_t *uid)
{
    struct ucred cr;
    socklen_t n = sizeof cr;
    if (getsockopt(fd, SOL_SOCKET, SO_PEERCRED, &cr, &n) < 0)
        return GS_HUB_REFUSED_CREDENTIALS;
    *uid = (uint32_t)cr.uid;
    if (cr.uid == 0 || (uint32_t)cr.uid == hub->owner_uid)
        return 0;
    if (hub->params.group_gid < 0)
        return GS_HUB_REFUSED_CREDENTIALS;
    gid_t want = (gid_t)hub->params.group_gid;
    if (cr.gid == want)
        return 0;
    gid_t groups[GS_HUB_PEER_GROUPS];
    socklen_t gl = sizeof groups;
    if (getsockopt(fd, SOL_SOCKET, SO_PEERGROUPS, groups, &gl) < 0)
        return GS_HUB_REFUSED_CREDENTIALS;   /* also ERANGE: more groups than we look at */
    for (size_t k = 0; k < gl / sizeof groups[0]; k++)
        if (groups[k] == want)
            return 0;
    return GS_HUB_REFUSED_CREDENTIALS;
}

static void accept_all(gs_hub_t *hub)
{
    for (;;) {
        int fd = accept4(hub->listen_fd, NULL, NULL, SOCK_NONBLOCK | SOCK_CLOEXEC);
        if (fd < 0)
            return;
        int slot = -1;
        for (int i = 0; i < GS_MAX_HUB_MEMBERS; i++)
            if (hub->members[i].fd < 0) {
                slot = i;
                break;
            }
        if (slot < 0) {
            close(fd);
            hub->rejected++;
            continue;
        }
        int sndbuf = (int)hub->params.sndbuf;
        setsockopt(fd, SOL_SOCKET, SO_SNDBUF, &sndbuf, sizeof sndbuf);
        gs_hub_member_t *m = &hub->members[slot];
        memset(m, 0, sizeof(*m));
        m->fd = fd;
        m->serial = hub->next_serial++;
        m->refused = peer_refused(hub, fd, &m->peer_uid);
        if (m->refused)
            hub->refused_cred++;
        if (ep_add(hub, fd, slot) < 0) {
            close(fd);
            m->fd = -1;
            hub->rejected++;
            continue;
        }
        hub->n_members++;
        hub->joined++;
    }
}

static int matches(const gs_hub_member_t *m, const struct can_frame *f)
{
    if (f->can_id & CAN_ERR_FLAG)   /* as CAN_RAW_ERR_FILTER on a gs_can SocketCAN socket */
        return (f->can_id & CAN_ERR_MASK & GS_CAN_ERR_CLASSES) != 0;
    if (m->n_filters == 0)
        return 1;
    for (uint32_t k = 0; k < m->n_filters; k++) {
        const gs_can_filter_t *flt = &m->filters[k];
        if ((f->can_id & flt->can_mask) == (flt->can_id & flt->can_mask))
            return 1;
    }
    return 0;
}

/* Send frames[0..k) to member i without blocking; what does not fit is dropped. */
static void send_to(gs_hub_t *hub, int i, const struct can_frame *const *frames, unsigned k)
{
    gs_hub_member_t *m = &hub->members[i];
    struct mmsghdr vec[BATCH];
    struct iovec iov[BATCH];
    unsigned sent = 0;
    if (m->unreported) {
        struct can_frame note;
        memset(&note, 0, sizeof note);
        note.can_id = CAN_ERR_FLAG | CAN_ERR_CRTL;
        note.len = CAN_ERR_DLC;
        note.data[1] = CAN_ERR_CRTL_RX_OVERFLOW;
        uint32_t n = m->unreported > 0xffffffffu ? 0xffffffffu : (uint32_t)m->unreported;
        note.data[4] = (uint8_t)n;
        note.data[5] = (uint8_t)(n >> 8);
        note.data[6] = (uint8_t)(n >> 16);
        note.data[7] = (uint8_t)(n >> 24);
        if (send(m->fd, &note, sizeof note, MSG_DONTWAIT | MSG_NOSIGNAL) == (ssize_t)sizeof note)
            m->unreported -= n;
        else
            goto dropped;
    }
    memset(vec, 0, sizeof(vec[0]) * k);
    for (unsigned j = 0; j < k; j++) {
        iov[j].iov_base = (void *)frames[j];
        iov[j].iov_len = sizeof(struct can_frame);
        vec[j].msg_hdr.msg_iov = &iov[j];
        vec[j].msg_hdr.msg_iovlen = 1;
    }
    int rc = sendmmsg(m->fd, vec, k, MSG_DONTWAIT | MSG_NOSIGNAL);
    if (rc > 0)
        sent = (unsigned)rc;
    else if (rc < 0 && errno != EAGAIN && errno != EWOULDBLOCK && errno != ENOBUFS)
        return;   /* EPIPE etc.: the member is gone, its hang-up event removes it */
dropped:
    m->tx_frames += sent;
    hub->deliveries += sent;
    if (sent < k) {
        m->dropped += k - sent;
        m->unreported += k - sent;
        hub->dropped += k - sent;
    }
}

/* vcan semantics: frames of member src to every other member (and src on echo). */
static void route(gs_hub_t *hub, int src, const struct can_frame *frames, unsigned n)
{
    const struct can_frame *sel[BATCH];
    for (int i = 0; i < GS_MAX_HUB_MEMBERS; i++) {
        gs_hub_member_t *m = &hub->members[i];
        if (m->fd < 0 || m->refused || (i == src && !m->own_echo))
            continue;
        unsigned k = 0;
        for (unsigned j = 0; j < n; j++)
            if (matches(m, &frames[j]))
                sel[k++] = &frames[j];
        if (k)
            send_to(hub, i, sel, k);
    }
}

/* Arbitration key: lower wins. Base id bits first; then RTR/SRR, IDE (base frames
 * win over extended frames with the same base id), extended bits, RTR. */
static uint64_t arb_key(const struct can_frame *f)
{
    uint32_t id = f->can_id;
    uint64_t rtr = (id & CAN_RTR_FLAG) ? 1u : 0u;
    if (id & CAN_EFF_FLAG) {
        uint64_t eid = id & CAN_EFF_MASK;
        return ((eid >> 18) << 21) | (1ull << 20) | (1ull << 19) | ((eid & 0x3ffffu) << 1) | rtr;
    }
    return ((uint64_t)(id & CAN_SFF_MASK) << 21) | (rtr << 20);
}

static void arm_timer(gs_hub_t *hub, uint64_t t_ns)
{
    struct itimerspec its;
    memset(&its, 0, sizeof its);
    its.it_value.tv_sec = (time_t)(t_ns / 1000000000u);
    its.it_value.tv_nsec = (long)(t_ns % 1000000000u);
    timerfd_settime(hub->timer_fd, TFD_TIMER_ABSTIME, &its, NULL);
}

/* Wire mode, a discrete-event model of the cable: deliver what has finished by
 * now, arbitrate the next frame among the queue heads present when the bus
 * became free, and arm the timer for the end of the frame on the wire. */
static void wire_advance(gs_hub_t *hub, uint64_t now)
{
    for (;;) {
        if (hub->wire_busy) {
            if (hub->wire_end_ns > now) {
                arm_timer(hub, hub->wire_end_ns);
                return;
            }
            int src = hub->wire_from;
            if (hub->members[src].fd < 0 || hub->members[src].serial != hub->wire_from_serial)
                src = -1;
            route(hub, src, &hub->wire_frame, 1);
            hub->wire_busy = 0;
        }
        uint64_t free_at = hub->wire_end_ns;
        uint64_t first = UINT64_MAX;
        for (int i = 0; i < GS_MAX_HUB_MEMBERS; i++) {
            gs_hub_member_t *m = &hub->members[i];
            if (m->fd >= 0 && m->q_len && m->q_t_ns[m->q_head] < first)
                first = m->q_t_ns[m->q_head];
        }
        if (first == UINT64_MAX)
            return;
        uint64_t t = first > free_at ? first : free_at;
        int win = -1;
        uint64_t best = UINT64_MAX;
        for (int i = 0; i < GS_MAX_HUB_MEMBERS; i++) {
            gs_hub_member_t *m = &hub->members[i];
            if (m->fd < 0 || !m->q_len || m->q_t_ns[m->q_head] > t)
                continue;
            uint64_t key = arb_key(&m->q[m->q_head]);
            if (key < best) {
                best = key;
                win = i;
            }
        }
        gs_hub_member_t *w = &hub->members[win];
        hub->wire_frame = w->q[w->q_head];
        w->q_head = (w->q_head + 1) % GS_HUB_QUEUE;
        w->q_len--;
        uint32_t bits = gs_hub_frame_bits(&hub->wire_frame);
        uint64_t dur = (uint64_t)bits * 1000000000ull / hub->params.bitrate;
        hub->wire_busy = 1;
        hub->wire_from = win;
        hub->wire_from_serial = w->serial;
        hub->wire_end_ns = t + dur;
        hub->wire_frames++;
        hub->wire_bits += bits;
        hub->wire_busy_ns += dur;
    }
}

static void enqueue(gs_hub_t *hub, int i, const struct can_frame *frames, unsigned n,
                    uint64_t t)
{
    gs_hub_member_t *m = &hub->members[i];
    for (unsigned j = 0; j < n; j++) {
        if (m->q_len == GS_HUB_QUEUE) {
            m->wire_dropped++;
            hub->wire_dropped++;
            continue;
        }
        uint32_t slot = (m->q_head + m->q_len) % GS_HUB_QUEUE;
        m->q[slot] = frames[j];
        m->q_t_ns[slot] = t;
        m->q_len++;
    }
}

/* Frames received from member i: on the wire queue (wire mode) or to the others. */
static void accept_frames(gs_hub_t *hub, int i, const struct can_frame *frames, unsigned nf)
{
    if (!nf)
        return;
    hub->members[i].rx_frames += nf;
    hub->frames_in += nf;
    if (hub->params.bitrate)
        enqueue(hub, i, frames, nf, now_ns());
    else
        route(hub, i, frames, nf);
}

/* Read what member i sent (bounded, for fairness) and route it. */
static void serve_member(gs_hub_t *hub, int i, uint32_t events)
{
    unsigned char bufs[BATCH][RXBUF];
    struct can_frame frames[BATCH];
    struct mmsghdr vec[BATCH];
    struct iovec iov[BATCH];
    gs_hub_member_t *m = &hub->members[i];
    for (int round = 0; round < ROUNDS && m->fd >= 0; round++) {
        memset(vec, 0, sizeof vec);
        for (int j = 0; j < BATCH; j++) {
            iov[j].iov_base = bufs[j];
            iov[j].iov_len = RXBUF;
            vec[j].msg_hdr.msg_iov = &iov[j];
            vec[j].msg_hdr.msg_iovlen = 1;
        }
        int n = recvmmsg(m->fd, vec, BATCH, MSG_DONTWAIT, NULL);
        if (n < 0) {
            if (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR) {
                if (events & (EPOLLHUP | EPOLLERR))
                    drop_member(hub, i, 0);
                return;
            }
            drop_member(hub, i, 0);
            return;
        }
        if (m->refused) {
            /* its first datagram (the hello, usually) has been read: tell it why, then
             * close (closing with it unread would reset the connection first) */
            gs_hub_refusal_t r = {GS_HUB_REFUSAL_MAGIC, GS_HUB_HELLO_VERSION,
                                  (uint16_t)m->refused, m->peer_uid};
            if (n > 0 && send(m->fd, &r, sizeof r, MSG_DONTWAIT | MSG_NOSIGNAL) < 0) {
                /* it does not read: nothing more to tell it */
            }
            drop_member(hub, i, 0);
            return;
        }
        unsigned nf = 0;
        int bad = 0, eof = 0;
        for (int j = 0; j < n && !bad && !eof; j++) {
            size_t len = vec[j].msg_len;
            gs_hub_hello_t hello;
            int kind = len == 0 ? -1 : gs_hub_classify(bufs[j], len,
                                                       (vec[j].msg_hdr.msg_flags & MSG_TRUNC) != 0,
                                                       &frames[nf], &hello);
            if (kind < 0) {
                eof = 1;
            } else if (kind == GS_HUB_DG_FRAME) {
                nf++;
            } else if (kind == GS_HUB_DG_GARBAGE) {
                bad = 1;
            } else {
                /* a hello changes what this member receives from now on: route what
                 * came before it under the old settings */
                accept_frames(hub, i, frames, nf);
                nf = 0;
                m->own_echo = (hello.flags & GS_HUB_HELLO_OWN_ECHO) ? 1 : 0;
                m->n_filters = hello.n_filters;
                memcpy(m->filters, hello.filters, sizeof hello.filters);
                {
                    gs_hub_welcome_t w = {GS_HUB_WELCOME_MAGIC, GS_HUB_HELLO_VERSION, 0,
                                          m->serial};
                    if (send(m->fd, &w, sizeof w, MSG_DONTWAIT | MSG_NOSIGNAL) < 0) {
                        /* full: the member re-sent a hello while not reading; its
                         * open() is not waiting for this one */
                    }
                }
            }
        }
        accept_frames(hub, i, frames, nf);
        if (bad || eof) {
            drop_member(hub, i, bad);
            return;
        }
        if (n < BATCH)
            return;
    }
}

int gs_hub_run(gs_hub_t *hub, int64_t timeout_ns)
{
    if (hub->epoll_fd < 0)
        return GS_E_STATE;
    uint64_t deadline = now_ns() + (uint64_t)(timeout_ns > 0 ? timeout_ns : 0);
    struct epoll_event evs[GS_MAX_HUB_MEMBERS + 3];
    for (;;) {
        uint64_t now = now_ns();
        int wait_ms = now >= deadline ? 0 : (int)((deadline - now + 999999u) / 1000000u);
        int n = epoll_wait(hub->epoll_fd, evs, GS_MAX_HUB_MEMBERS + 3, wait_ms);
        if (n < 0)
            return errno == EINTR ? 0 : GS_E_IO;
        int stopped = 0;
        for (int e = 0; e < n; e++) {
            int tag = (int)(int64_t)evs[e].data.u64;
            if (tag == TAG_LISTEN) {
                accept_all(hub);
            } else if (tag == TAG_STOP) {
                uint64_t v;
                if (read(hub->stop_fd, &v, sizeof v) < 0) { /* nothing to do */ }
                stopped = 1;
            } else if (tag == TAG_TIMER) {
                uint64_t v;
                if (read(hub->timer_fd, &v, sizeof v) < 0) { /* spurious */ }
            } else if (tag >= 0 && tag < GS_MAX_HUB_MEMBERS) {
                serve_member(hub, tag, evs[e].events);
            }
        }
        if (hub->params.bitrate)
            wire_advance(hub, now_ns());
        if (stopped)
            return 1;
        if (now_ns() >= deadline)
            return 0;
    }
}

int gs_hub_stop(gs_hub_t *hub)
{
    uint64_t one = 1;
    return write(hub->stop_fd, &one, sizeof one) == (ssize_t)sizeof one ? GS_OK : GS_E_IO;
}

void gs_hub_close(gs_hub_t *hub)
{
    for (int i = 0; i < GS_MAX_HUB_MEMBERS; i++)
        drop_member(hub, i, 0);
    if (hub->listen_fd >= 0) {
        struct stat st;
        if (stat(hub->params.path, &st) == 0 && (uint64_t)st.st_ino == hub->sock_ino &&
            (uint64_t)st.st_dev == hub->sock_dev)
            unlink(hub->params.path);
    }
    close_fds(hub);
}
