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
 * Built static (gcc -static) with csrc/gs_can*.c; see tests/bus/test_socketcan_vm.py.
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

#define PROBE_ID 0x7FFu
#define RX_TIMEOUT_NS 2000000000ll /* a frame that is coming arrives within 2 s */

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

static void result(const char *name, const char *verdict, const char *fmt, ...)
{
    char detail[512];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(detail, sizeof detail, fmt, ap);
    va_end(ap);
    printf("TEST %s %s %s\n", name, verdict, detail);
    fflush(stdout);
    if (verdict[0] == 'P')
        g_passed++;
    else if (verdict[0] == 'F')
        g_failed++;
    else
        g_skipped++;
}

/* Failure reporting inside a check: record the first reason, return from the check. */
#define CHECK(cond, ...)                                                                  \
    do {                                                                                  \
        if (!(cond)) {                                                                    \
            snprintf(why, sizeof why, __VA_ARGS__);                                       \
            goto out;                                                                     \
        }                                                                                 \
    } while (0)

/* Open a member on the check's URL, or record why not and leave the check. */
#define OPEN(bus, filters, n, echo)                                                       \
    do {                                                                                  \
        if (open_member(bus, filters, n, echo, why, sizeof why) != GS_OK)                 \
            goto out;                                                                     \
    } while (0)

/* Frame number k of a deterministic stream: id in 0x000..0x7FE, len 0..8, data from
 * an xorshift of k; canonical (zero past len). */
static struct can_frame stream_frame(uint32_t k)
{
    struct can_frame f;
    memset(&f, 0, sizeof f);
    uint32_t x = k * 2654435761u + 0x9e3779b9u;
    x ^= x << 13;
    x ^= x >> 17;
    x ^= x << 5;
    f.can_id = x % PROBE_ID;
    f.len = (uint8_t)(k % 9);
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

static int open_member(gs_can_bus_t *bus, const gs_can_filter_t *filters, size_t n, int echo,
                       char *why, size_t why_len)
{
    int rc = gs_can_open(bus, g_url, filters, n, echo);
    if (rc != GS_OK)
        snprintf(why, why_len, "gs_can_open(%s) = %d (errno %d %s)", g_url, rc, errno,
                 strerror(errno));
    return rc;
}

/* Write, retrying while the transport is full (GS_E_AGAIN). `drain` (may be NULL)
 * is read meanwhile into the caller's sink so a full receiver cannot stall us. */
typedef struct {
    gs_can_bus_t *bus;
    struct can_frame *frames;      /* received data frames, in order */
    gs_can_rx_t *meta;             /* their receive records (may be NULL) */
    long n, cap;                   /* count, capacity */
    long probes;                   /* probe frames skipped */
} sink_t;

static int sink_poll(sink_t *s)
{
    gs_can_rx_t rx;
    int got = 0;
    for (;;) {
        int rc = gs_can_read(s->bus, &rx);
        if (rc != 1)
            return rc < 0 ? rc : got;
        if ((rx.frame.can_id & CAN_SFF_MASK) == PROBE_ID && !(rx.frame.can_id & CAN_EFF_FLAG)) {
            s->probes++;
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

static int send_retry(gs_can_bus_t *bus, const struct can_frame *f, sink_t *drain)
{
    uint64_t t0 = now_ns();
    for (;;) {
        int rc = gs_can_write(bus, f);
        if (rc != GS_E_AGAIN)
            return rc;
        if (drain)
            sink_poll(drain);
        if (now_ns() - t0 > (uint64_t)RX_TIMEOUT_NS)
            return GS_E_AGAIN;
        struct timespec ts = {0, 50000};
        nanosleep(&ts, NULL);
    }
}

/* Membership barrier: `from` sends probes until every sink has seen one. */
static int settle(gs_can_bus_t *from, sink_t **sinks, int n_sinks)
{
    struct can_frame probe = make_frame(PROBE_ID, 1, (const uint8_t[]){0xA5});
    uint64_t t0 = now_ns();
    for (;;) {
        int all = 1;
        for (int i = 0; i < n_sinks; i++) {
            sink_poll(sinks[i]);
            if (sinks[i]->probes == 0)
                all = 0;
        }
        if (all)
            return 1;
        if (now_ns() - t0 > (uint64_t)RX_TIMEOUT_NS)
            return 0;
        if (send_retry(from, &probe, NULL) != GS_OK)
            return 0;
        struct timespec ts = {0, 1000000};
        nanosleep(&ts, NULL);
    }
}

static int same_frame(const struct can_frame *a, const struct can_frame *b)
{
    return memcmp(a, b, sizeof *a) == 0;
}

static void describe(char *buf, size_t len, const struct can_frame *f)
{
    int o = snprintf(buf, len, "%03X#", (unsigned)f->can_id);
    for (int i = 0; i < f->len && i < 8 && o > 0 && (size_t)o < len; i++)
        o += snprintf(buf + o, len - (size_t)o, "%02X", f->data[i]);
}

/* Every frame arrives, in order, bytes identical, with monotonic stamps inside the
 * send/receive window; a member without own-echo gets none of its own frames. */
static void check_roundtrip(void)
{
    const char *name = "roundtrip";
    char why[400] = "";
    gs_can_bus_t a = {.fd = -1}, b = {.fd = -1};
    struct can_frame *got = calloc((size_t)g_frames, sizeof *got);
    gs_can_rx_t *meta = calloc((size_t)g_frames, sizeof *meta);
    struct can_frame own[4];
    sink_t sa = {&a, own, NULL, 0, 4, 0};
    sink_t sb = {&b, got, meta, 0, g_frames, 0};
    CHECK(got && meta, "out of memory");
    OPEN(&a, NULL, 0, 0);
    OPEN(&b, NULL, 0, 0);
    sink_t *sinks[] = {&sb};
    CHECK(settle(&a, sinks, 1), "member b never saw a probe frame");
    uint64_t t_start = now_ns();
    for (long k = 0; k < g_frames; k++) {
        struct can_frame f = stream_frame((uint32_t)k);
        int rc = send_retry(&a, &f, &sb);
        CHECK(rc == GS_OK, "gs_can_write frame %ld = %d (errno %d)", k, rc, errno);
        if ((k & 63) == 63)
            sink_poll(&sb);
    }
    int rc = sink_until(&sb, g_frames, RX_TIMEOUT_NS);
    uint64_t t_end = now_ns();
    CHECK(rc >= 0, "gs_can_read = %d (errno %d)", rc, errno);
    CHECK(sb.n == g_frames, "received %ld of %ld frames (rx_dropped %llu)", sb.n, g_frames,
          (unsigned long long)b.rx_dropped);
    for (long k = 0; k < g_frames; k++) {
        struct can_frame want = stream_frame((uint32_t)k);
        if (!same_frame(&got[k], &want)) {
            char w[40], g[40];
            describe(w, sizeof w, &want);
            describe(g, sizeof g, &got[k]);
            CHECK(0, "frame %ld differs: sent %s received %s", k, w, g);
        }
        CHECK(meta[k].t_ns >= t_start && meta[k].t_ns <= t_end,
              "frame %ld stamp %llu outside [%llu, %llu]", k, (unsigned long long)meta[k].t_ns,
              (unsigned long long)t_start, (unsigned long long)t_end);
        CHECK(k == 0 || meta[k].t_ns >= meta[k - 1].t_ns, "frame %ld stamp goes backwards", k);
    }
    sink_poll(&sa);
    CHECK(sa.n == 0, "member a without own-echo received %ld data frames", sa.n);
    CHECK(b.rx_dropped == 0, "rx_dropped %llu on an uncongested bus",
          (unsigned long long)b.rx_dropped);
    CHECK(a.tx_frames >= (uint64_t)g_frames && b.rx_frames >= (uint64_t)g_frames,
          "counters tx_frames %llu rx_frames %llu", (unsigned long long)a.tx_frames,
          (unsigned long long)b.rx_frames);
    double s = (double)(t_end - t_start) / 1e9;
    result(name, "PASS", "frames=%ld identical in order, %.0f frames/s, tx_dropped(retried)=%llu",
           g_frames, (double)g_frames / s, (unsigned long long)a.tx_dropped);
    goto done;
out:
    result(name, "FAIL", "%s", why);
done:
    gs_can_close(&a);
    gs_can_close(&b);
    free(got);
    free(meta);
}

/* Receive filters (SocketCAN semantics, applied by the kernel or the hub): a member
 * sees exactly the matching identifiers, in order; an unfiltered member sees all. */
static void check_filters(void)
{
    const char *name = "filters";
    char why[400] = "";
    gs_can_bus_t a = {.fd = -1}, b = {.fd = -1}, c = {.fd = -1};
    const gs_can_filter_t filters[] = {
        {0x100, 0x7F0},                       /* 0x100..0x10F */
        {0x181, CAN_SFF_MASK},                /* exactly 0x181 (and 0x181|EFF: mask has no EFF bit) */
        {0x0200 | CAN_EFF_FLAG, CAN_EFF_FLAG | CAN_EFF_MASK}, /* only the extended 0x200 */
        {PROBE_ID, CAN_SFF_MASK | CAN_EFF_FLAG},
    };
    enum { N_SENT = 0x7FF + 3 };
    struct can_frame want[64];
    long n_want = 0;
    struct can_frame *got_b = calloc(N_SENT, sizeof *got_b);
    struct can_frame *got_c = calloc(N_SENT, sizeof *got_c);
    sink_t sb = {&b, got_b, NULL, 0, N_SENT, 0};
    sink_t sc = {&c, got_c, NULL, 0, N_SENT, 0};
    CHECK(got_b && got_c, "out of memory");
    OPEN(&a, NULL, 0, 0);
    OPEN(&b, filters, sizeof filters / sizeof filters[0], 0);
    OPEN(&c, NULL, 0, 0);
    sink_t *sinks[] = {&sb, &sc};
    CHECK(settle(&a, sinks, 2), "a member never saw a probe frame");
    long sent = 0;
    for (uint32_t id = 0; id < PROBE_ID; id++, sent++) {
        struct can_frame f = make_frame(id, 2, (const uint8_t[]){(uint8_t)(id >> 8), (uint8_t)id});
        if ((id & 0x7F0) == 0x100 || id == 0x181)
            want[n_want++] = f;
        CHECK(send_retry(&a, &f, &sb) == GS_OK, "gs_can_write id %03X failed", (unsigned)id);
        if ((id & 31) == 31) {
            sink_poll(&sb);
            sink_poll(&sc);
        }
    }
    const uint32_t eff_ids[] = {0x181 | CAN_EFF_FLAG, 0x200 | CAN_EFF_FLAG, 0x201 | CAN_EFF_FLAG,
                                0x1ABCDEF | CAN_EFF_FLAG};
    for (size_t i = 0; i < 4; i++, sent++) {
        struct can_frame f = make_frame(eff_ids[i], 1, (const uint8_t[]){(uint8_t)i});
        if (i < 2)
            want[n_want++] = f;
        CHECK(send_retry(&a, &f, &sb) == GS_OK, "gs_can_write EFF %08X failed",
              (unsigned)eff_ids[i]);
    }
    sink_until(&sc, sent, RX_TIMEOUT_NS);
    sink_until(&sb, n_want, RX_TIMEOUT_NS);
    /* Anything more would have arrived behind the last frame c got. */
    sink_poll(&sb);
    CHECK(sc.n == sent, "unfiltered member received %ld of %ld", sc.n, sent);
    CHECK(sb.n == n_want, "filtered member received %ld frames, expected %ld", sb.n, n_want);
    for (long i = 0; i < n_want; i++) {
        char w[40], g[40];
        describe(w, sizeof w, &want[i]);
        describe(g, sizeof g, &got_b[i]);
        CHECK(same_frame(&got_b[i], &want[i]), "filtered frame %ld: expected %s got %s", i, w, g);
    }
    result(name, "PASS", "sent=%ld matched=%ld (0x100/0x7F0, 0x181, EFF 0x200 exact)", sent,
           n_want);
    goto done;
out:
    result(name, "FAIL", "%s", why);
done:
    gs_can_close(&a);
    gs_can_close(&b);
    gs_can_close(&c);
    free(got_b);
    free(got_c);
}

/* Own-echo on request: the sender gets its own frames back, in order, identical;
 * the other members get them too. */
static void check_own_echo(void)
{
    const char *name = "own_echo";
    char why[400] = "";
    enum { M = 500 };
    static struct can_frame got_a[M], got_b[M];
    gs_can_bus_t a = {.fd = -1}, b = {.fd = -1};
    sink_t sa = {&a, got_a, NULL, 0, M, 0};
    sink_t sb = {&b, got_b, NULL, 0, M, 0};
    OPEN(&a, NULL, 0, 1);
    OPEN(&b, NULL, 0, 0);
    sink_t *sinks[] = {&sa, &sb};
    CHECK(settle(&a, sinks, 2), "probe never came back (own echo) or never reached b");
    for (uint32_t k = 0; k < M; k++) {
        struct can_frame f = stream_frame(k + 77777u);
        CHECK(send_retry(&a, &f, &sa) == GS_OK, "gs_can_write %u failed", (unsigned)k);
        if ((k & 31) == 31) {
            sink_poll(&sa);
            sink_poll(&sb);
        }
    }
    sink_until(&sa, M, RX_TIMEOUT_NS);
    sink_until(&sb, M, RX_TIMEOUT_NS);
    CHECK(sa.n == M, "sender got %ld of %d own frames back", sa.n, M);
    CHECK(sb.n == M, "other member got %ld of %d", sb.n, M);
    for (uint32_t k = 0; k < M; k++) {
        struct can_frame want = stream_frame(k + 77777u);
        CHECK(same_frame(&got_a[k], &want), "echoed frame %u differs", (unsigned)k);
        CHECK(same_frame(&got_b[k], &want), "frame %u at b differs", (unsigned)k);
    }
    result(name, "PASS", "frames=%d echoed in order and delivered to the other member", M);
    goto done;
out:
    result(name, "FAIL", "%s", why);
done:
    gs_can_close(&a);
    gs_can_close(&b);
}

/* Members joining and leaving do not disturb the others: b gets all three phases
 * in order; c, open for the middle phase only, gets exactly that phase. */
static void check_join_leave(void)
{
    const char *name = "join_leave";
    char why[400] = "";
    enum { PHASE = 200 };
    static struct can_frame got_b[3 * PHASE], got_c[3 * PHASE];
    gs_can_bus_t a = {.fd = -1}, b = {.fd = -1}, c = {.fd = -1};
    sink_t sb = {&b, got_b, NULL, 0, 3 * PHASE, 0};
    sink_t sc = {&c, got_c, NULL, 0, 3 * PHASE, 0};
    OPEN(&a, NULL, 0, 0);
    OPEN(&b, NULL, 0, 0);
    sink_t *sinks_b[] = {&sb};
    CHECK(settle(&a, sinks_b, 1), "b never saw a probe");
    for (uint32_t k = 0; k < 3 * PHASE; k++) {
        if (k == PHASE) {
            OPEN(&c, NULL, 0, 0);
            sink_t *sinks_c[] = {&sc};
            CHECK(settle(&a, sinks_c, 1), "joining member c never saw a probe");
        }
        if (k == 2 * PHASE) {
            sink_until(&sc, PHASE, RX_TIMEOUT_NS);
            gs_can_close(&c);
        }
        struct can_frame f = stream_frame(k + 5000u);
        CHECK(send_retry(&a, &f, &sb) == GS_OK, "gs_can_write %u failed", (unsigned)k);
        if ((k & 15) == 15)
            sink_poll(&sb);
    }
    sink_until(&sb, 3 * PHASE, RX_TIMEOUT_NS);
    CHECK(sb.n == 3 * PHASE, "b received %ld of %d across c joining and leaving", sb.n, 3 * PHASE);
    CHECK(sc.n == PHASE, "c received %ld frames while it was a member, expected %d", sc.n, PHASE);
    for (uint32_t k = 0; k < 3 * PHASE; k++) {
        struct can_frame want = stream_frame(k + 5000u);
        CHECK(same_frame(&got_b[k], &want), "b frame %u differs", (unsigned)k);
    }
    for (uint32_t k = 0; k < PHASE; k++) {
        struct can_frame want = stream_frame(k + PHASE + 5000u);
        CHECK(same_frame(&got_c[k], &want), "c frame %u differs", (unsigned)k);
    }
    result(name, "PASS", "b got %d in order while c joined and left; c got its %d", 3 * PHASE,
           PHASE);
    goto done;
out:
    result(name, "FAIL", "%s", why);
done:
    gs_can_close(&a);
    gs_can_close(&b);
    gs_can_close(&c);
}

/* Receive-queue overflow is counted exactly: with a tiny receive buffer and no
 * reading, b keeps a prefix of the stream; the kernel reports the drops with the
 * next frame b receives (SO_RXQ_OVFL), so after a marker frame
 * received + rx_dropped == sent. SocketCAN only (the hub's per-member drops and
 * their overflow error frames are the bus tests' part). */
static void check_drops(void)
{
    const char *name = "drops";
    char why[400] = "";
    enum { K = 3000 };
    static struct can_frame got[K + 1];
    gs_can_bus_t a = {.fd = -1}, b = {.fd = -1};
    sink_t sb = {&b, got, NULL, 0, K + 1, 0};
    if (!g_socketcan) {
        result(name, "SKIP", "kernel receive-queue overflow (SO_RXQ_OVFL) is SocketCAN only");
        return;
    }
    OPEN(&a, NULL, 0, 0);
    OPEN(&b, NULL, 0, 0);
    int rcvbuf = 4096;
    CHECK(setsockopt(b.fd, SOL_SOCKET, SO_RCVBUF, &rcvbuf, sizeof rcvbuf) == 0,
          "SO_RCVBUF: %s", strerror(errno));
    sink_t *sinks[] = {&sb};
    CHECK(settle(&a, sinks, 1), "b never saw a probe");
    long sent = 0;
    for (uint32_t k = 0; k < K; k++) {
        struct can_frame f = stream_frame(k + 900000u);
        CHECK(send_retry(&a, &f, NULL) == GS_OK, "gs_can_write %u failed", (unsigned)k);
        sent++;
    }
    sink_poll(&sb);
    long kept = sb.n;
    CHECK(kept > 0 && kept < K, "b kept %ld of %d: the queue did not overflow", kept, K);
    for (long i = 0; i < kept; i++) {
        struct can_frame want = stream_frame((uint32_t)i + 900000u);
        CHECK(same_frame(&got[i], &want), "kept frame %ld is not stream frame %ld", i, i);
    }
    struct can_frame marker = stream_frame(K + 900000u);
    CHECK(send_retry(&a, &marker, NULL) == GS_OK, "marker write failed");
    CHECK(sink_until(&sb, kept + 1, RX_TIMEOUT_NS) == 1, "marker frame not received");
    CHECK(same_frame(&got[kept], &marker), "frame after the overflow is not the marker");
    CHECK((long)b.rx_dropped == sent - kept, "rx_dropped %llu, expected sent %ld - kept %ld = %ld",
          (unsigned long long)b.rx_dropped, sent, kept, sent - kept);
    result(name, "PASS", "sent=%ld kept=%ld rx_dropped=%llu (exact, reported with the next frame)",
           sent, kept, (unsigned long long)b.rx_dropped);
    goto done;
out:
    result(name, "FAIL", "%s", why);
done:
    gs_can_close(&a);
    gs_can_close(&b);
}

/* Error frames: a frame with CAN_ERR_FLAG on the bus (on vcan any raw socket may
 * send one; on hardware the controller driver does) latches err_flags, counts in
 * rx_error_frames and is not returned by gs_can_read; classes outside the
 * subscribed mask (CAN_ERR_PROT bus errors) are filtered by the kernel. */
static void check_error_frames(void)
{
    const char *name = "error_frames";
    char why[400] = "";
    gs_can_bus_t a = {.fd = -1}, e = {.fd = -1};
    struct can_frame got[16];
    sink_t se = {&e, got, NULL, 0, 16, 0};
    if (!g_socketcan) {
        result(name, "SKIP", "controller error frames come from a SocketCAN driver; "
                             "the hub's own error frames are the bus tests' part");
        return;
    }
    OPEN(&a, NULL, 0, 0);
    OPEN(&e, NULL, 0, 0);
    sink_t *sinks[] = {&se};
    CHECK(settle(&a, sinks, 1), "e never saw a probe");
    struct {
        uint32_t cls;
        uint8_t d1;
        uint32_t flag;                 /* GS_CAN_ERR_* expected, 0 = filtered out */
        const char *what;
    } cases[] = {
        {CAN_ERR_BUSOFF, 0, GS_CAN_ERR_BUSOFF, "bus-off"},
        {CAN_ERR_CRTL, CAN_ERR_CRTL_RX_PASSIVE, GS_CAN_ERR_CONTROLLER, "controller error-passive"},
        {CAN_ERR_RESTARTED, 0, GS_CAN_ERR_RESTARTED, "restarted"},
        {CAN_ERR_TX_TIMEOUT, 0, GS_CAN_ERR_OTHER, "tx timeout"},
        {CAN_ERR_PROT, 0, 0, "protocol violation (not subscribed)"},
    };
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        e.err_flags = 0;
        uint64_t before = e.rx_error_frames;
        uint8_t d[8] = {0, cases[i].d1, 0, 0, 0, 0, 0, 0};
        struct can_frame ef = make_frame(CAN_ERR_FLAG | cases[i].cls, CAN_ERR_DLC, d);
        int rc = gs_can_write(&a, &ef);
        CHECK(rc == GS_OK, "injecting a %s error frame on %s: gs_can_write = %d (errno %d %s)",
              cases[i].what, g_url, rc, errno, strerror(errno));
        /* A data frame behind it: once that is read, the error frame was seen. */
        struct can_frame mark = make_frame(0x123, 1, (const uint8_t[]){(uint8_t)i});
        CHECK(send_retry(&a, &mark, NULL) == GS_OK, "marker write failed");
        long n0 = se.n;
        CHECK(sink_until(&se, n0 + 1, RX_TIMEOUT_NS) == 1, "marker after %s not received",
              cases[i].what);
        CHECK(se.n == n0 + 1 && same_frame(&got[n0], &mark),
              "gs_can_read returned the %s error frame as data", cases[i].what);
        if (cases[i].flag) {
            CHECK(e.rx_error_frames == before + 1, "%s: rx_error_frames %llu -> %llu",
                  cases[i].what, (unsigned long long)before,
                  (unsigned long long)e.rx_error_frames);
            CHECK(e.err_flags == cases[i].flag, "%s: err_flags 0x%x, expected 0x%x",
                  cases[i].what, (unsigned)e.err_flags, (unsigned)cases[i].flag);
        } else {
            CHECK(e.rx_error_frames == before && e.err_flags == 0,
                  "%s reached the reader (err_flags 0x%x)", cases[i].what, (unsigned)e.err_flags);
        }
    }
    result(name, "PASS", "bus-off, controller, restarted, tx-timeout latched; protocol "
                         "errors filtered by the kernel");
    goto done;
out:
    result(name, "FAIL", "%s", why);
done:
    gs_can_close(&a);
    gs_can_close(&e);
}

/* Waiting: a quiet bus times out after about the timeout; a pending frame wakes it. */
static void check_wait(void)
{
    const char *name = "wait";
    char why[400] = "";
    gs_can_bus_t a = {.fd = -1}, b = {.fd = -1};
    struct can_frame got[4];
    sink_t sb = {&b, got, NULL, 0, 4, 0};
    OPEN(&a, NULL, 0, 0);
    OPEN(&b, NULL, 0, 0);
    sink_t *sinks[] = {&sb};
    CHECK(settle(&a, sinks, 1), "b never saw a probe");
    struct timespec pause = {0, 20000000};
    nanosleep(&pause, NULL);
    sink_poll(&sb);
    uint64_t t0 = now_ns();
    int rc = gs_can_wait(&b, 30000000);
    uint64_t waited = now_ns() - t0;
    CHECK(rc == 0, "gs_can_wait on a quiet bus = %d", rc);
    CHECK(waited >= 25000000, "gs_can_wait(30 ms) returned after %.1f ms", waited / 1e6);
    struct can_frame f = make_frame(0x321, 3, (const uint8_t[]){1, 2, 3});
    CHECK(gs_can_write(&a, &f) == GS_OK, "write failed");
    rc = gs_can_wait(&b, RX_TIMEOUT_NS);
    CHECK(rc == 1, "gs_can_wait with a frame pending = %d", rc);
    gs_can_rx_t rx;
    CHECK(gs_can_read(&b, &rx) == 1 && same_frame(&rx.frame, &f), "pending frame not read");
    CHECK(gs_can_read(&b, &rx) == 0, "a second read of one frame did not return 0");
    result(name, "PASS", "timeout after %.1f ms of 30; woke on a pending frame", waited / 1e6);
    goto done;
out:
    result(name, "FAIL", "%s", why);
done:
    gs_can_close(&a);
    gs_can_close(&b);
}

/* Bad input gets a specific error and changes nothing. */
static void check_api_errors(void)
{
    const char *name = "api_errors";
    char why[400] = "";
    gs_can_bus_t a = {.fd = -1}, x = {.fd = -1};
    gs_can_filter_t many[GS_MAX_CAN_FILTERS + 1];
    memset(many, 0, sizeof many);
    OPEN(&a, NULL, 0, 0);
    struct can_frame bad = make_frame(0x100, 0, NULL);
    bad.len = 9;
    int rc = gs_can_write(&a, &bad);
    CHECK(rc == GS_E_FRAME, "write with len 9 = %d, expected GS_E_FRAME", rc);
    CHECK(a.tx_frames == 0, "a refused frame counted as sent");
    rc = gs_can_open(&x, g_url, many, GS_MAX_CAN_FILTERS + 1, 0);
    CHECK(rc == GS_E_RANGE, "open with %d filters = %d, expected GS_E_RANGE",
          GS_MAX_CAN_FILTERS + 1, rc);
    gs_can_close(&x);
    rc = gs_can_open(&x, "nosuchscheme:x", NULL, 0, 0);
    CHECK(rc == GS_E_URL, "open of an unknown scheme = %d, expected GS_E_URL", rc);
    gs_can_close(&x);
    if (g_socketcan) {
        rc = gs_can_open(&x, "socketcan:", NULL, 0, 0);
        CHECK(rc == GS_E_URL, "open socketcan: (no name) = %d, expected GS_E_URL", rc);
        gs_can_close(&x);
        rc = gs_can_open(&x, "socketcan:averyverylongname0", NULL, 0, 0);
        CHECK(rc == GS_E_URL, "open of a name longer than IFNAMSIZ = %d, expected GS_E_URL", rc);
        gs_can_close(&x);
        errno = 0;
        rc = gs_can_open(&x, "socketcan:nosuchcan9", NULL, 0, 0);
        CHECK(rc == GS_E_IO && errno == ENODEV, "open of a missing interface = %d errno %d (%s)",
              rc, errno, strerror(errno));
        CHECK(x.fd == -1, "failed open left fd %d", x.fd);
        gs_can_close(&x);
    } else {
        rc = gs_can_open(&x, "unix:", NULL, 0, 0);
        CHECK(rc == GS_E_URL, "open unix: (no path) = %d, expected GS_E_URL", rc);
        gs_can_close(&x);
        rc = gs_can_open(&x, "unix:/nonexistent-gaitsync-dir/bus.sock", NULL, 0, 0);
        CHECK(rc == GS_E_IO, "open of a missing hub socket = %d, expected GS_E_IO", rc);
        gs_can_close(&x);
    }
    gs_can_close(&a);
    gs_can_close(&a);
    CHECK(a.fd == -1, "close did not mark the bus closed");
    result(name, "PASS", "len 9 -> GS_E_FRAME, %d filters -> GS_E_RANGE, bad URLs -> GS_E_URL/"
                         "GS_E_IO, close idempotent", GS_MAX_CAN_FILTERS + 1);
    return;
out:
    result(name, "FAIL", "%s", why);
    gs_can_close(&a);
    gs_can_close(&x);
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
        else {
            fprintf(stderr, "usage: %s URL [--frames N] [--only NAME]\n"
                            "  URL: socketcan:vcan0 | unix:/path/to/hub.sock\n", argv[0]);
            return 100;
        }
    }
    if (g_url == NULL || g_frames < 1) {
        fprintf(stderr, "usage: %s URL [--frames N>0] [--only NAME]\n", argv[0]);
        return 100;
    }
    g_socketcan = strncmp(g_url, "socketcan:", 10) == 0;
    static const struct {
        const char *name;
        void (*fn)(void);
    } checks[] = {
        {"api_errors", check_api_errors}, {"roundtrip", check_roundtrip},
        {"filters", check_filters},       {"own_echo", check_own_echo},
        {"join_leave", check_join_leave}, {"wait", check_wait},
        {"error_frames", check_error_frames}, {"drops", check_drops},
    };
    for (size_t i = 0; i < sizeof checks / sizeof checks[0]; i++)
        if (only == NULL || strcmp(only, checks[i].name) == 0)
            checks[i].fn();
    printf("SUMMARY passed=%d failed=%d skipped=%d url=%s\n", g_passed, g_failed, g_skipped, g_url);
    return g_failed > 100 ? 100 : g_failed;
}
