/* The C core's CAN frame path, checked end to end through the gs_can.h contract
 * against one bus URL: the kernel's vcan0 ("socketcan:vcan0", in the QEMU VM of
 * run-can-vm.sh or natively where the host has AF_CAN) or the userspace hub
 * ("unix:PATH", on any host). Every check opens its own members on that URL.
 *
 *   can_frame_path_test URL [--frames N] [--only NAME]
 *
 * Prints one line per check, `TEST <name> PASS|FAIL|SKIP <detail>`, then
 * `SUMMARY passed=P failed=F skipped=S`; exit status = min(F, 100).
 *
 * Frames are canonical (bytes past len and the padding are zero) so a received
 * frame must equal the sent one in all sizeof(struct can_frame) bytes. Identifier
 * 0x7FF is reserved for probe frames that establish membership before a check
 * (the hub registers a member asynchronously); checks never send it otherwise and
 * receivers skip it.
 *
 * Built static (gcc -static) with csrc/gs_can*.c, gs_hub.c, gs_protocol.c and gs_orthosis.c;
 * see tests/bus/test_socketcan_vm.py.
 */
#include <errno.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <time.h>

#include <linux/can.h>
#include <linux/can/error.h>

#include "gs_can.h"
#include "gs_orthosis.h"
#include "gs_protocol.h"

#define PROBE_ID 0x7FFu
#define RX_TIMEOUT_NS 2000000000ll /* a frame that is coming arrives within 2 s */
/* Receive stamps may step back by this much: SocketCAN's kernel stamps are
 * CLOCK_REALTIME moved to CLOCK_MONOTONIC by an offset read at each receive
 * (gs_can_socketcan.c), whose error grows when the reader is preempted. */
#define STAMP_TOL_NS 50000ll

static const char *g_url;
static int g_socketcan;            /* URL is socketcan:... */
static long g_frames = 10000;      /* frames in the round-trip check */
static int g_passed, g_failed, g_skipped;

static uint64_t now_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000000ull + (uint64_t)ts.tv_nsec;
}

/* What a member received: data frames in order, from its first probe frame on (a
 * member joining a busy hub may get some frames that were in flight before it was
 * known to be a member: those are only counted). Probes are only counted. */
typedef struct {
    gs_can_bus_t *bus;
    struct can_frame *frames;      /* received data frames, in order */
    gs_can_rx_t *meta;             /* their receive records (may be NULL) */
    long n, cap;                   /* count, capacity */
    long probes;                   /* probe frames skipped */
    long early;                    /* data frames before the first probe, not kept */
} sink_t;

#define MAX_MEMBERS 3
#define MA 1u /* member bit masks: a, b, c */
#define MB 2u
#define MC 4u
/* One check's members and verdict text; the runner closes the members. */
typedef struct {
    gs_can_bus_t bus[MAX_MEMBERS]; /* members a, b, c */
    sink_t sink[MAX_MEMBERS];      /* what each received */
    struct can_frame *buf[MAX_MEMBERS]; /* receive buffers (owned, freed by the runner) */
    char text[512];                /* failure reason, pass detail or skip reason */
    const char *url;               /* the members' bus URL (the program's, unless a check says) */
} ctx_t;

static int say(ctx_t *c, int verdict, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(c->text, sizeof c->text, fmt, ap);
    va_end(ap);
    return verdict;
}
#define PASSED 0
#define FAILED -1
#define SKIPPED 1
/* Leave the check as failed, with the reason, unless cond holds. */
#define CHECK(cond, ...)                                                                  \
    do {                                                                                  \
        if (!(cond))                                                                      \
            return say(c, FAILED, __VA_ARGS__);                                           \
    } while (0)
/* Leave the check as failed when a helper check (returning PASSED / FAILED) fails;
 * the helper has said why. */
#define TRY(call)                                                                         \
    do {                                                                                  \
        if ((call) != PASSED)                                                             \
            return FAILED;                                                                \
    } while (0)

/* Open member i on the check's URL with a receive buffer of cap frames. */
static int member(ctx_t *c, int i, const gs_can_filter_t *filters, size_t n, int echo, long cap,
                  gs_can_rx_t *meta)
{
    c->buf[i] = calloc((size_t)cap, sizeof(struct can_frame));
    if (c->buf[i] == NULL)
        return say(c, FAILED, "out of memory");
    c->sink[i] = (sink_t){&c->bus[i], c->buf[i], meta, 0, cap, 0, 0};
    int rc = gs_can_open(&c->bus[i], c->url, filters, n, echo);
    if (rc != GS_OK)
        return say(c, FAILED, "gs_can_open(%s) = %d (errno %d %s)", c->url, rc, errno,
                   strerror(errno));
    return PASSED;
}

/* Frame number k of a deterministic stream: every third an extended id, the others
 * base ids 0x000..0x7FE; len 0..8; every 50th a remote frame (no data); data from
 * an xorshift of k; canonical (zero past len). */
static struct can_frame stream_frame(uint32_t k)
{
    struct can_frame f;
    memset(&f, 0, sizeof f);
    uint32_t x = k * 2654435761u + 0x9e3779b9u;
    x ^= x << 13;
    x ^= x >> 17;
    x ^= x << 5;
    f.can_id = k % 3 == 2 ? (x & CAN_EFF_MASK) | CAN_EFF_FLAG : x % PROBE_ID;
    f.len = (uint8_t)(k % 9);
    if (k % 50 == 49) {
        f.can_id |= CAN_RTR_FLAG;
        return f;
    }
    for (int i = 0; i < f.len; i++)
        f.data[i] = (uint8_t)(x >> (8 * (i % 4))) ^ (uint8_t)(k >> (i / 4 * 8));
    return f;
}

static struct can_frame make_frame(uint32_t id, uint8_t len, const uint8_t *data)
{
    struct can_frame f;
    memset(&f, 0, sizeof f);
    f.can_id = id;
    f.len = len;
    if (len)
        memcpy(f.data, data, len);
    return f;
}

/* Read everything pending into s; returns frames added or a negative error. */
static int sink_poll(sink_t *s)
{
    gs_can_rx_t rx;
    int got = 0;
    for (;;) {
        int rc = gs_can_read(s->bus, &rx);
        if (rc != 1)
            return rc < 0 ? rc : got;
        if (rx.frame.can_id == PROBE_ID) {
            s->probes++;
            continue;
        }
        if (s->probes == 0) {
            s->early++;
            continue;
        }
        if (s->n < s->cap) {
            s->frames[s->n] = rx.frame;
            if (s->meta)
                s->meta[s->n] = rx;
        }
        s->n++;
        got++;
    }
}

/* Read until `want` data frames are in s or timeout_ns passes without progress. */
static int sink_until(sink_t *s, long want, int64_t timeout_ns)
{
    uint64_t last = now_ns();
    while (s->n < want) {
        int rc = sink_poll(s);
        if (rc < 0)
            return rc;
        if (rc > 0) {
            last = now_ns();
            continue;
        }
        int64_t left = timeout_ns - (int64_t)(now_ns() - last);
        if (left <= 0)
            return 0;
        if (gs_can_wait(s->bus, left < 10000000 ? left : 10000000) < 0)
            return GS_E_IO;
    }
    return 1;
}

/* Read every member in bit mask `mask` (bit i = member i) that is open. */
static void poll_members(ctx_t *c, unsigned mask)
{
    for (int i = 0; i < MAX_MEMBERS; i++)
        if ((mask & (1u << i)) && c->bus[i].fd >= 0)
            sink_poll(&c->sink[i]);
}

/* Write, retrying while the transport is full (GS_E_AGAIN); the members in `mask`
 * are read meanwhile so a full receiver cannot stall the sender. */
static int send_retry(ctx_t *c, int from, const struct can_frame *f, unsigned mask)
{
    uint64_t t0 = now_ns();
    for (;;) {
        int rc = gs_can_write(&c->bus[from], f);
        if (rc != GS_E_AGAIN)
            return rc;
        poll_members(c, mask);
        if (now_ns() - t0 > (uint64_t)RX_TIMEOUT_NS)
            return GS_E_AGAIN;
        struct timespec ts = {0, 50000};
        nanosleep(&ts, NULL);
    }
}

/* Membership barrier: member `from` sends probes until members first..last (their
 * sinks) have each seen one. */
static int settle(ctx_t *c, int from, int first, int last)
{
    struct can_frame probe = make_frame(PROBE_ID, 1, (const uint8_t[]){0xA5});
    uint64_t t0 = now_ns();
    for (;;) {
        int all = 1;
        for (int i = first; i <= last; i++) {
            sink_poll(&c->sink[i]);
            if (c->sink[i].probes == 0)
                all = 0;
        }
        if (all)
            return 1;
        if (now_ns() - t0 > (uint64_t)RX_TIMEOUT_NS)
            return 0;
        if (send_retry(c, from, &probe, 0) != GS_OK)
            return 0;
        struct timespec ts = {0, 1000000};
        nanosleep(&ts, NULL);
    }
}

/* Send stream frames first..first+n-1 from member `from`, reading the members in
 * bit mask `mask` now and then (0: never). */
static int send_stream(ctx_t *c, int from, uint32_t first, long n, unsigned mask)
{
    for (long k = 0; k < n; k++) {
        struct can_frame f = stream_frame(first + (uint32_t)k);
        int rc = send_retry(c, from, &f, mask);
        CHECK(rc == GS_OK, "gs_can_write of stream frame %ld = %d (errno %d %s)", k, rc, errno,
              strerror(errno));
        if ((k & 31) == 31)
            poll_members(c, mask);
    }
    return PASSED;
}

static void describe(char *buf, size_t len, const struct can_frame *f)
{
    int o = snprintf(buf, len, "%s%X#%s", f->can_id & CAN_EFF_FLAG ? "x" : "",
                     (unsigned)(f->can_id & CAN_EFF_MASK), f->can_id & CAN_RTR_FLAG ? "R" : "");
    for (int i = 0; i < f->len && i < 8 && o > 0 && (size_t)o < len; i++)
        o += snprintf(buf + o, len - (size_t)o, "%02X", f->data[i]);
}

/* Member i's frames at..at+n-1 must equal stream frames first..first+n-1 in all
 * sizeof(struct can_frame) bytes. */
static int expect_stream(ctx_t *c, int i, long at, uint32_t first, long n)
{
    CHECK(c->sink[i].n >= at + n, "member %c received %ld frames, expected %ld", 'a' + i,
          c->sink[i].n, at + n);
    for (long k = 0; k < n; k++) {
        struct can_frame want = stream_frame(first + (uint32_t)k);
        const struct can_frame *got = &c->sink[i].frames[at + k];
        if (memcmp(got, &want, sizeof want) != 0) {
            char w[40], g[40];
            describe(w, sizeof w, &want);
            describe(g, sizeof g, got);
            return say(c, FAILED, "member %c frame %ld differs: sent %s received %s", 'a' + i,
                       at + k, w, g);
        }
    }
    return PASSED;
}

static int same_frame(const struct can_frame *a, const struct can_frame *b)
{
    return memcmp(a, b, sizeof *a) == 0;
}

/* Member i received exactly frames want[0..n), in order, all bytes identical. */
static int expect_frames(ctx_t *c, int i, const struct can_frame *want, long n)
{
    CHECK(c->sink[i].n == n, "member %c received %ld frames, expected %ld", 'a' + i, c->sink[i].n,
          n);
    for (long k = 0; k < n; k++) {
        char w[40], g[40];
        describe(w, sizeof w, &want[k]);
        describe(g, sizeof g, &c->sink[i].frames[k]);
        CHECK(same_frame(&c->sink[i].frames[k], &want[k]), "member %c frame %ld: expected %s "
              "got %s", 'a' + i, k, w, g);
    }
    return PASSED;
}

/* Every frame arrives, in order, bytes identical, with monotonic stamps inside the
 * send/receive window; a member without own-echo gets none of its own frames. */
static int check_roundtrip(ctx_t *c)
{
    static gs_can_rx_t *meta;
    free(meta);
    meta = calloc((size_t)g_frames, sizeof *meta);
    CHECK(meta != NULL, "out of memory");
    TRY(member(c, 0, NULL, 0, 0, 4, NULL));
    TRY(member(c, 1, NULL, 0, 0, g_frames, meta));
    CHECK(settle(c, 0, 1, 1), "member b never saw a probe frame");
    uint64_t t_start = now_ns();
    TRY(send_stream(c, 0, 0, g_frames, MB));
    int rc = sink_until(&c->sink[1], g_frames, RX_TIMEOUT_NS);
    uint64_t t_end = now_ns();
    CHECK(rc >= 0, "gs_can_read = %d (errno %d)", rc, errno);
    CHECK(c->sink[1].n == g_frames, "received %ld of %ld frames (rx_dropped %llu)",
          c->sink[1].n, g_frames, (unsigned long long)c->bus[1].rx_dropped);
    TRY(expect_stream(c, 1, 0, 0, g_frames));
    int64_t back_max = 0;          /* largest step back between consecutive stamps, ns */
    long n_back = 0;
    for (long k = 0; k < g_frames; k++) {
        CHECK(meta[k].t_ns + STAMP_TOL_NS >= t_start && meta[k].t_ns <= t_end,
              "frame %ld stamp %llu outside [%llu, %llu]", k, (unsigned long long)meta[k].t_ns,
              (unsigned long long)t_start, (unsigned long long)t_end);
        int64_t back = k ? (int64_t)(meta[k - 1].t_ns - meta[k].t_ns) : 0;
        if (back > 0) {
            n_back++;
            back_max = back > back_max ? back : back_max;
        }
    }
    CHECK(back_max <= STAMP_TOL_NS, "stamps go back by up to %.1f us (%ld times), tolerance "
          "%.0f us",
          back_max / 1e3, n_back, STAMP_TOL_NS / 1e3);
    sink_poll(&c->sink[0]);
    CHECK(c->sink[0].n + c->sink[0].early == 0, "member a without own-echo received %ld data "
          "frames", c->sink[0].n + c->sink[0].early);
    CHECK(c->bus[1].rx_dropped == 0, "rx_dropped %llu on an uncongested bus",
          (unsigned long long)c->bus[1].rx_dropped);
    CHECK(c->bus[0].tx_frames >= (uint64_t)g_frames && c->bus[1].rx_frames >= (uint64_t)g_frames,
          "counters tx_frames %llu rx_frames %llu", (unsigned long long)c->bus[0].tx_frames,
          (unsigned long long)c->bus[1].rx_frames);
    double s = (double)(t_end - t_start) / 1e9;
    return say(c, PASSED, "frames=%ld identical in order, %.0f frames/s, stamps in window, "
                          "stamp steps back %ld (max %.2f us), tx_dropped(retried)=%llu",
               g_frames, (double)g_frames / s, n_back, back_max / 1e3,
               (unsigned long long)c->bus[0].tx_dropped);
}

/* Receive filters (SocketCAN semantics, applied by the kernel or the hub): a member
 * sees exactly the matching identifiers, in order; an unfiltered member sees all. */
static int check_filters(ctx_t *c)
{
    const gs_can_filter_t filters[] = {
        {0x100, 0x7F0},                /* 0x100..0x10F (and EFF ones: no EFF bit in mask) */
        {0x181, CAN_SFF_MASK},         /* 0x181 (likewise) */
        {0x200 | CAN_EFF_FLAG, CAN_EFF_FLAG | CAN_EFF_MASK}, /* only the extended 0x200 */
        {PROBE_ID, CAN_SFF_MASK | CAN_EFF_FLAG},
    };
    const uint32_t eff_ids[] = {0x181 | CAN_EFF_FLAG, 0x200 | CAN_EFF_FLAG, 0x201 | CAN_EFF_FLAG,
                                0x1ABCDEF | CAN_EFF_FLAG};
    const long n_sent = PROBE_ID + 4;
    struct can_frame want[32];
    long n_want = 0;
    TRY(member(c, 0, NULL, 0, 0, 4, NULL));
    TRY(member(c, 1, filters, sizeof filters / sizeof filters[0], 0, n_sent, NULL));
    TRY(member(c, 2, NULL, 0, 0, n_sent, NULL));
    CHECK(settle(c, 0, 1, 2), "a member never saw a probe frame");
    for (long k = 0; k < n_sent; k++) {
        uint32_t id = k < PROBE_ID ? (uint32_t)k : eff_ids[k - PROBE_ID];
        struct can_frame f = make_frame(id, 2, (const uint8_t[]){(uint8_t)(k >> 8), (uint8_t)k});
        if ((id & 0x7F0) == 0x100 || (id & CAN_SFF_MASK) == 0x181 ||
            id == (0x200 | CAN_EFF_FLAG))
            want[n_want++] = f;
        CHECK(send_retry(c, 0, &f, MB | MC) == GS_OK, "gs_can_write id %X failed", (unsigned)id);
        if ((k & 31) == 31)
            poll_members(c, MB | MC);
    }
    sink_until(&c->sink[2], n_sent, RX_TIMEOUT_NS);
    sink_until(&c->sink[1], n_want, RX_TIMEOUT_NS);
    sink_poll(&c->sink[1]); /* an extra frame would have arrived before c's last one */
    CHECK(c->sink[2].n == n_sent, "unfiltered member received %ld of %ld", c->sink[2].n, n_sent);
    TRY(expect_frames(c, 1, want, n_want));
    return say(c, PASSED, "sent=%ld matched=%ld (0x100/0x7F0, 0x181, EFF 0x200 exact)", n_sent,
               n_want);
}

/* The controller's own receive filters (gs_protocol_controller_filters, default node
 * ids): of every base id, the controller member gets exactly the sensor TPDOs and
 * the nodes' heartbeats and EMCYs, in order, and each decodes (gs_protocol_decode
 * = 1); remote and extended frames with those ids, SYNC, NMT, valve RPDOs, its own
 * heartbeat / EMCY and foreign ids stay out. */
static int check_controller_filters(ctx_t *c)
{
    static gs_protocol_t p;
    gs_protocol_nodes_t nodes;
    gs_protocol_nodes_default(&nodes);
    CHECK(gs_protocol_init(&p, &nodes) == GS_OK, "gs_protocol_init failed");
    gs_can_filter_t filters[GS_MAX_CAN_FILTERS];
    int n_filters = gs_protocol_controller_filters(&p, filters, GS_MAX_CAN_FILTERS - 1);
    CHECK(n_filters > 0, "gs_protocol_controller_filters = %d", n_filters);
    filters[n_filters++] = (gs_can_filter_t){PROBE_ID, CAN_SFF_MASK | CAN_EFF_FLAG | CAN_RTR_FLAG};
    const long n_sent = 3 * PROBE_ID;
    struct can_frame want[64];
    long n_want = 0;
    TRY(member(c, 0, NULL, 0, 0, 4, NULL));
    TRY(member(c, 1, filters, (size_t)n_filters, 0, n_sent, NULL));
    CHECK(settle(c, 0, 1, 1), "the controller member never saw a probe frame");
    for (long k = 0; k < n_sent; k++) {
        uint32_t sid = (uint32_t)(k / 3);
        int kind = p.kind_of_id[sid], node = p.node_of_id[sid];
        uint8_t len = kind == GS_MSG_ENC      ? GS_ORTHOSIS_ENC_L_TPDO_LENGTH
                      : kind == GS_MSG_LOAD   ? GS_ORTHOSIS_LOAD_L_TPDO_LENGTH
                      : kind == GS_MSG_INSOLE ? GS_ORTHOSIS_INSOLE_TPDO_LENGTH
                      : kind == GS_MSG_EMCY   ? GS_ORTHOSIS_EMCY_CONTROLLER_LENGTH
                                              : GS_ORTHOSIS_HB_CONTROLLER_LENGTH;
        uint32_t flags = k % 3 == 1 ? CAN_RTR_FLAG : k % 3 == 2 ? CAN_EFF_FLAG : 0;
        struct can_frame f = make_frame(sid | flags, len, (const uint8_t[8]){(uint8_t)k, 1, 2, 3});
        int consumed = kind == GS_MSG_ENC || kind == GS_MSG_LOAD || kind == GS_MSG_INSOLE ||
                       ((kind == GS_MSG_HB || kind == GS_MSG_EMCY) && node != GS_NODE_CONTROLLER);
        if (consumed && flags == 0) {
            CHECK(n_want < 64, "more consumed ids than expected");
            want[n_want++] = f;
        }
        CHECK(send_retry(c, 0, &f, MB) == GS_OK, "gs_can_write id %X failed", (unsigned)f.can_id);
        if ((k & 31) == 31)
            poll_members(c, MB);
    }
    sink_until(&c->sink[1], n_want, RX_TIMEOUT_NS);
    /* Anything extra would have come before the last wanted frame or right after. */
    struct timespec pause = {0, 50000000};
    nanosleep(&pause, NULL);
    sink_poll(&c->sink[1]);
    TRY(expect_frames(c, 1, want, n_want));
    for (long i = 0; i < n_want; i++) {
        gs_pd_t pd;
        char g[40];
        describe(g, sizeof g, &want[i]);
        CHECK(gs_protocol_decode(&p, &want[i], &pd) == 1, "frame %s does not decode", g);
    }
    return say(c, PASSED, "sent=%ld (every base id as data, remote and extended) filters=%d "
                          "received=%ld consumed frames, all decoded", n_sent, n_filters - 1,
               n_want);
}

/* Own-echo on request: the sender gets its own frames back, in order, identical;
 * the other members get them too. */
static int check_own_echo(ctx_t *c)
{
    const long m = 500;
    TRY(member(c, 0, NULL, 0, 1, m, NULL));
    TRY(member(c, 1, NULL, 0, 0, m, NULL));
    CHECK(settle(c, 0, 0, 1), "probe never came back (own echo) or never reached b");
    TRY(send_stream(c, 0, 77777u, m, MA | MB));
    sink_until(&c->sink[0], m, RX_TIMEOUT_NS);
    sink_until(&c->sink[1], m, RX_TIMEOUT_NS);
    TRY(expect_stream(c, 0, 0, 77777u, m));
    TRY(expect_stream(c, 1, 0, 77777u, m));
    return say(c, PASSED, "frames=%ld echoed in order and delivered to the other member", m);
}

/* Members joining and leaving do not disturb the others: b gets all three phases
 * in order; c, open for the middle phase only, gets exactly that phase. */
static int check_join_leave(ctx_t *c)
{
    const long phase = 200;
    TRY(member(c, 0, NULL, 0, 0, 4, NULL));
    TRY(member(c, 1, NULL, 0, 0, 3 * phase, NULL));
    CHECK(settle(c, 0, 1, 1), "b never saw a probe");
    TRY(send_stream(c, 0, 5000u, phase, MB));
    TRY(member(c, 2, NULL, 0, 0, 3 * phase, NULL));
    CHECK(settle(c, 0, 2, 2), "joining member c never saw a probe");
    TRY(send_stream(c, 0, 5000u + (uint32_t)phase, phase, MB | MC));
    sink_until(&c->sink[2], phase, RX_TIMEOUT_NS);
    gs_can_close(&c->bus[2]);
    TRY(send_stream(c, 0, 5000u + 2 * (uint32_t)phase, phase, MB));
    sink_until(&c->sink[1], 3 * phase, RX_TIMEOUT_NS);
    CHECK(c->sink[1].n == 3 * phase, "b received %ld of %ld across c joining and leaving",
          c->sink[1].n, 3 * phase);
    CHECK(c->sink[2].n == phase, "c received %ld frames while a member, expected %ld",
          c->sink[2].n, phase);
    TRY(expect_stream(c, 1, 0, 5000u, 3 * phase));
    TRY(expect_stream(c, 2, 0, 5000u + (uint32_t)phase, phase));
    return say(c, PASSED, "b got %ld in order while c joined and left; c got its %ld", 3 * phase,
               phase);
}

/* Overflow is counted exactly: b does not read while a sends k frames, so b's
 * queue (a tiny kernel receive buffer on SocketCAN; the hub's per-member send
 * buffer on the userspace bus) fills and b keeps part of the stream, in order
 * (the kernel: a prefix; the hub, still forwarding while b drains: gaps). The drops
 * are reported with what b receives next (SO_RXQ_OVFL with the next frame; the
 * hub's overflow error frame before it), so after a marker frame
 * received + rx_dropped == sent. */
static int check_drops(ctx_t *c)
{
    const long k = g_socketcan ? 3000 : 40000;
    TRY(member(c, 0, NULL, 0, 0, 4, NULL));
    TRY(member(c, 1, NULL, 0, 0, k + 1, NULL));
    if (g_socketcan) {
        int rcvbuf = 4096;
        CHECK(setsockopt(c->bus[1].fd, SOL_SOCKET, SO_RCVBUF, &rcvbuf, sizeof rcvbuf) == 0,
              "SO_RCVBUF: %s", strerror(errno));
    }
    CHECK(settle(c, 0, 1, 1), "b never saw a probe");
    uint64_t dropped0 = c->bus[1].rx_dropped;
    TRY(send_stream(c, 0, 900000u, k, 0));
    sink_until(&c->sink[1], k, 200000000); /* until quiet for 200 ms */
    long kept = c->sink[1].n;
    CHECK(kept > 0 && kept < k, "b kept %ld of %ld: the queue did not overflow", kept, k);
    long j = 0;                    /* next stream index a kept frame may be */
    for (long i = 0; i < kept; i++) {
        const struct can_frame *got = &c->sink[1].frames[i];
        struct can_frame want;
        do
            want = stream_frame(900000u + (uint32_t)j++);
        while (j < k && !same_frame(got, &want));
        CHECK(same_frame(got, &want), "kept frame %ld is not one of the stream's later frames", i);
    }
    TRY(send_stream(c, 0, 900000u + (uint32_t)k, 1, 0)); /* the marker */
    CHECK(sink_until(&c->sink[1], kept + 1, RX_TIMEOUT_NS) == 1, "marker frame not received");
    TRY(expect_stream(c, 1, kept, 900000u + (uint32_t)k, 1));
    uint64_t dropped = c->bus[1].rx_dropped - dropped0;
    CHECK((long)dropped == k - kept, "rx_dropped %llu, expected sent %ld - kept %ld = %ld",
          (unsigned long long)dropped, k, kept, k - kept);
    return say(c, PASSED, "sent=%ld kept=%ld rx_dropped=%llu (exact, reported before the next "
                          "frame)", k, kept, (unsigned long long)dropped);
}

/* Error frames: a frame with CAN_ERR_FLAG on the bus (on vcan any raw socket may
 * send one; on hardware the controller driver does) latches err_flags, counts in
 * rx_error_frames and is not returned by gs_can_read; classes outside the
 * subscribed mask (CAN_ERR_PROT bus errors) are filtered by the kernel. */
static int check_error_frames(ctx_t *c)
{
    static const struct {
        uint32_t cls;                  /* error class (linux/can/error.h) */
        uint8_t d1;                    /* data[1]: controller status detail */
        uint32_t flag;                 /* GS_CAN_ERR_* expected, 0 = filtered out */
        const char *what;
    } cases[] = {
        {CAN_ERR_BUSOFF, 0, GS_CAN_ERR_BUSOFF, "bus-off"},
        {CAN_ERR_CRTL, CAN_ERR_CRTL_RX_PASSIVE, GS_CAN_ERR_CONTROLLER, "controller error-passive"},
        {CAN_ERR_RESTARTED, 0, GS_CAN_ERR_RESTARTED, "restarted"},
        {CAN_ERR_TX_TIMEOUT, 0, GS_CAN_ERR_OTHER, "tx timeout"},
        {CAN_ERR_PROT, 0, 0, "protocol violation (not subscribed)"},
    };
    const long n_cases = sizeof cases / sizeof cases[0];
    TRY(member(c, 0, NULL, 0, 0, 4, NULL));
    TRY(member(c, 1, NULL, 0, 0, n_cases, NULL));
    CHECK(settle(c, 0, 1, 1), "e never saw a probe");
    gs_can_bus_t *e = &c->bus[1];
    for (long i = 0; i < n_cases; i++) {
        e->err_flags = 0;
        uint64_t before = e->rx_error_frames;
        uint8_t d[8] = {0, cases[i].d1, 0, 0, 0, 0, 0, 0};
        struct can_frame ef = make_frame(CAN_ERR_FLAG | cases[i].cls, CAN_ERR_DLC, d);
        int rc = gs_can_write(&c->bus[0], &ef);
        CHECK(rc == GS_OK, "injecting a %s error frame on %s: gs_can_write = %d (errno %d %s)",
              cases[i].what, g_url, rc, errno, strerror(errno));
        /* A data frame behind it: once that is read, the error frame was seen. */
        TRY(send_stream(c, 0, 4242u + (uint32_t)i, 1, 0));
        CHECK(sink_until(&c->sink[1], i + 1, RX_TIMEOUT_NS) == 1 && c->sink[1].n == i + 1,
              "after the %s error frame b has %ld data frames, expected %ld", cases[i].what,
              c->sink[1].n, i + 1);
        TRY(expect_stream(c, 1, i, 4242u + (uint32_t)i, 1));
        if (cases[i].flag) {
            CHECK(e->rx_error_frames == before + 1, "%s: rx_error_frames %llu -> %llu",
                  cases[i].what, (unsigned long long)before,
                  (unsigned long long)e->rx_error_frames);
            CHECK(e->err_flags == cases[i].flag, "%s: err_flags 0x%x, expected 0x%x",
                  cases[i].what, (unsigned)e->err_flags, (unsigned)cases[i].flag);
        } else {
            CHECK(e->rx_error_frames == before && e->err_flags == 0,
                  "%s reached the reader (err_flags 0x%x)", cases[i].what, (unsigned)e->err_flags);
        }
    }
    return say(c, PASSED, "bus-off, controller, restarted, tx-timeout latched and not returned as "
                          "data; protocol errors filtered by the kernel");
}

/* Waiting: a quiet bus times out after about the timeout; a pending frame wakes it. */
static int check_wait(ctx_t *c)
{
    TRY(member(c, 0, NULL, 0, 0, 4, NULL));
    TRY(member(c, 1, NULL, 0, 0, 4, NULL));
    CHECK(settle(c, 0, 1, 1), "b never saw a probe");
    struct timespec pause = {0, 20000000};
    nanosleep(&pause, NULL);
    sink_poll(&c->sink[1]); /* late probes */
    gs_can_bus_t *b = &c->bus[1];
    uint64_t t0 = now_ns();
    int rc = gs_can_wait(b, 30000000);
    uint64_t waited = now_ns() - t0;
    CHECK(rc == 0, "gs_can_wait on a quiet bus = %d", rc);
    CHECK(waited >= 25000000, "gs_can_wait(30 ms) returned after %.1f ms", waited / 1e6);
    struct can_frame f = make_frame(0x321, 3, (const uint8_t[]){1, 2, 3});
    CHECK(gs_can_write(&c->bus[0], &f) == GS_OK, "write failed");
    rc = gs_can_wait(b, RX_TIMEOUT_NS);
    CHECK(rc == 1, "gs_can_wait with a frame pending = %d", rc);
    gs_can_rx_t rx;
    CHECK(gs_can_read(b, &rx) == 1 && same_frame(&rx.frame, &f), "pending frame not read");
    CHECK(gs_can_read(b, &rx) == 0, "a second read of one frame did not return 0");
    return say(c, PASSED, "timeout after %.1f ms of 30; woke on a pending frame", waited / 1e6);
}

#define OWN_IF "gsvcan9" /* the vcan a check creates and removes */

/* Run an `ip` command quietly; 0 when it succeeded. */
static int ip(const char *args)
{
    char cmd[160];
    snprintf(cmd, sizeof cmd, "ip %s >/dev/null 2>&1", args);
    return system(cmd);
}

/* The next read of member i (nothing else pending) must fail with want, errno
 * want_errno and err_flags bit flag. */
static int expect_read_error(ctx_t *c, int i, int want, int want_errno, uint32_t flag,
                             const char *what)
{
    gs_can_rx_t rx;
    int rc;
    uint64_t t0 = now_ns();
    errno = 0;
    while ((rc = gs_can_read(&c->bus[i], &rx)) == 0 && now_ns() - t0 < (uint64_t)RX_TIMEOUT_NS)
        gs_can_wait(&c->bus[i], 10000000);
    int err = errno;
    CHECK(rc == want && err == want_errno, "%s: read = %d errno %d (%s), expected %d errno %d",
          what, rc, err, strerror(err), want, want_errno);
    CHECK(c->bus[i].err_flags & flag, "%s: err_flags 0x%x lacks 0x%x", what,
          (unsigned)c->bus[i].err_flags, (unsigned)flag);
    return PASSED;
}

/* The interface going down, coming back and disappearing (an unplugged USB
 * adapter), on a vcan of its own: down is one GS_E_IO (ENETDOWN) and frames flow
 * again once it is up; removal is GS_E_CLOSED with GS_CAN_ERR_PEER_GONE. Needs the
 * right to create interfaces (root in the VM). */
static int check_link_events(ctx_t *c)
{
    if (!g_socketcan)
        return say(c, SKIPPED, "interface events are SocketCAN's (the hub's going away is the "
                               "bus tests' part)");
    ip("link del dev " OWN_IF);
    if (ip("link add dev " OWN_IF " type vcan") != 0 || ip("link set " OWN_IF " up") != 0)
        return say(c, SKIPPED, "cannot create a vcan interface here (needs root and `ip`)");
    c->url = "socketcan:" OWN_IF;
    TRY(member(c, 0, NULL, 0, 0, 4, NULL));
    TRY(member(c, 1, NULL, 0, 0, 30, NULL));
    CHECK(settle(c, 0, 1, 1), "b never saw a probe on %s", c->url);
    TRY(send_stream(c, 0, 600u, 10, MB));
    CHECK(ip("link set " OWN_IF " down") == 0, "ip link set down failed");
    TRY(expect_read_error(c, 1, GS_E_IO, ENETDOWN, GS_CAN_ERR_OTHER, "link down"));
    struct can_frame f = stream_frame(610u);
    CHECK(gs_can_write(&c->bus[0], &f) != GS_OK, "a write on a down link succeeded");
    CHECK(ip("link set " OWN_IF " up") == 0, "ip link set up failed");
    c->bus[1].err_flags = 0;
    TRY(send_stream(c, 0, 610u, 10, MB));
    sink_until(&c->sink[1], 20, RX_TIMEOUT_NS);
    TRY(expect_stream(c, 1, 0, 600u, 20));
    CHECK(c->bus[1].err_flags == 0, "frames after the link came back set err_flags 0x%x",
          (unsigned)c->bus[1].err_flags);
    CHECK(ip("link del dev " OWN_IF) == 0, "ip link del failed");
    TRY(expect_read_error(c, 1, GS_E_CLOSED, ENODEV, GS_CAN_ERR_PEER_GONE,
                          "interface removed"));
    return say(c, PASSED, "down: GS_E_IO ENETDOWN once, 10 frames after up; removed: "
                          "GS_E_CLOSED + PEER_GONE");
}

/* gs_can_open of url must fail with `want` (and leave the bus closed). */
static int expect_open_error(ctx_t *c, const char *url, const gs_can_filter_t *f, size_t n,
                             int want, const char *what)
{
    gs_can_bus_t x = {.fd = -1};
    errno = 0;
    int rc = gs_can_open(&x, url, f, n, 0);
    int err = errno;
    int fd = x.fd;
    gs_can_close(&x);
    CHECK(rc == want, "open of %s (%s) = %d (errno %d), expected %d", url, what, rc, err, want);
    CHECK(fd == -1, "failed open of %s left fd %d", url, fd);
    return PASSED;
}

/* Bad input gets a specific error and changes nothing. */
static int check_api_errors(ctx_t *c)
{
    static gs_can_filter_t many[GS_MAX_CAN_FILTERS + 1];
    TRY(member(c, 0, NULL, 0, 0, 4, NULL));
    gs_can_bus_t *a = &c->bus[0];
    struct can_frame bad = make_frame(0x100, 0, NULL);
    bad.len = 9;
    int rc = gs_can_write(a, &bad);
    CHECK(rc == GS_E_FRAME, "write with len 9 = %d, expected GS_E_FRAME", rc);
    CHECK(a->tx_frames == 0, "a refused frame counted as sent");
    TRY(expect_open_error(c, g_url, many, GS_MAX_CAN_FILTERS + 1, GS_E_RANGE,
                          "too many filters"));
    TRY(expect_open_error(c, "nosuchscheme:x", NULL, 0, GS_E_URL, "unknown scheme"));
    if (g_socketcan) {
        TRY(expect_open_error(c, "socketcan:", NULL, 0, GS_E_URL, "no name"));
        TRY(expect_open_error(c, "socketcan:averyverylongname0", NULL, 0, GS_E_URL,
                              "> IFNAMSIZ"));
        TRY(expect_open_error(c, "socketcan:nosuchcan9", NULL, 0, GS_E_IO, "no such interface"));
    } else {
        TRY(expect_open_error(c, "unix:", NULL, 0, GS_E_URL, "no path"));
        TRY(expect_open_error(c, "unix:/nonexistent-gaitsync-dir/bus.sock", NULL, 0, GS_E_IO,
                              "no hub"));
    }
    gs_can_close(a);
    gs_can_close(a);
    CHECK(a->fd == -1, "close did not mark the bus closed");
    return say(c, PASSED, "len 9 -> GS_E_FRAME, %d filters -> GS_E_RANGE, bad URLs -> GS_E_URL / "
                          "GS_E_IO, close idempotent", GS_MAX_CAN_FILTERS + 1);
}

static void run_check(const char *name, int (*fn)(ctx_t *))
{
    static ctx_t ctx;
    memset(&ctx, 0, sizeof ctx);
    for (int i = 0; i < MAX_MEMBERS; i++)
        ctx.bus[i].fd = -1;
    ctx.url = g_url;
    int verdict = fn(&ctx);
    for (int i = 0; i < MAX_MEMBERS; i++) {
        gs_can_close(&ctx.bus[i]);
        free(ctx.buf[i]);
    }
    if (strcmp(ctx.url, "socketcan:" OWN_IF) == 0)
        ip("link del dev " OWN_IF);    /* a check's own interface, if still there */
    const char *word = verdict == PASSED ? "PASS" : verdict == SKIPPED ? "SKIP" : "FAIL";
    printf("TEST %s %s %s\n", name, word, ctx.text);
    fflush(stdout);
    if (verdict == PASSED)
        g_passed++;
    else if (verdict == SKIPPED)
        g_skipped++;
    else
        g_failed++;
}

int main(int argc, char **argv)
{
    const char *only = NULL;
    for (int i = 1; i < argc; i++) {
        if (strcmp(argv[i], "--frames") == 0 && i + 1 < argc)
            g_frames = strtol(argv[++i], NULL, 10);
        else if (strcmp(argv[i], "--only") == 0 && i + 1 < argc)
            only = argv[++i];
        else if (argv[i][0] != '-' && g_url == NULL)
            g_url = argv[i];
        else
            g_url = NULL, i = argc;
    }
    if (g_url == NULL || g_frames < 1) {
        fprintf(stderr, "usage: %s URL [--frames N>0] [--only NAME]\n"
                        "  URL: socketcan:vcan0 | unix:/path/to/hub.sock\n", argv[0]);
        return 100;
    }
    g_socketcan = strncmp(g_url, "socketcan:", 10) == 0;
    static const struct {
        const char *name;
        int (*fn)(ctx_t *);
    } checks[] = {
        {"api_errors", check_api_errors}, {"roundtrip", check_roundtrip},
        {"filters", check_filters},       {"controller_filters", check_controller_filters},
        {"own_echo", check_own_echo},
        {"join_leave", check_join_leave}, {"wait", check_wait},
        {"error_frames", check_error_frames}, {"drops", check_drops},
        {"link_events", check_link_events},
    };
    int ran = 0;
    for (size_t i = 0; i < sizeof checks / sizeof checks[0]; i++)
        if (only == NULL || strcmp(only, checks[i].name) == 0) {
            run_check(checks[i].name, checks[i].fn);
            ran++;
        }
    if (ran == 0) {
        fprintf(stderr, "%s: no check named %s\n", argv[0], only);
        return 100;
    }
    printf("SUMMARY passed=%d failed=%d skipped=%d url=%s\n", g_passed, g_failed, g_skipped, g_url);
    return g_failed > 100 ? 100 : g_failed;
}
