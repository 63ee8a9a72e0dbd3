/* Member side of the userspace bus: connect to the hub's AF_UNIX SOCK_SEQPACKET
 * socket, send the hello (filters, own echo; see gs_hub.h), then the shared frame
 * path of gs_can.c works on the fd. */
#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#include "gs_can.h"
#include "gs_can_transport.h"
#include "gs_hub.h"

/* How long open waits for the hub's welcome. */
#define GS_CAN_UNIX_WELCOME_MS 2000

/* Read until the hub's welcome: what comes before it predates our filters. */
static int wait_welcome(int fd)
{
    for (;;) {
        struct pollfd p = {.fd = fd, .events = POLLIN};
        int rc = poll(&p, 1, GS_CAN_UNIX_WELCOME_MS);
        if (rc < 0 && errno == EINTR)
            continue;
        if (rc == 0) {
            errno = ETIMEDOUT;
            return -1;
        }
        if (rc < 0)
            return -1;
        unsigned char buf[sizeof(gs_hub_hello_t)];
        ssize_t n = recv(fd, buf, sizeof buf, 0);
        if (n == 0) {
            errno = ECONNRESET;
            return -1;
        }
        if (n < 0)
            return -1;
        if (gs_hub_is_welcome(buf, (size_t)n))
            return 0;
        if (gs_hub_refusal_reason(buf, (size_t)n)) {
            errno = EACCES;   /* the hub's peer-credential check refused us */
            return -1;
        }
    }
}

/* Send buffer of a member socket: with SOCK_SEQPACKET it bounds the frames queued
 * at the hub from this member (the hub drains them at once). */
#define GS_CAN_UNIX_SNDBUF (256 * 1024)

/* Connect, send the hello; wait for the welcome (wait) or leave it to gs_can_read. */
static int unix_connect(gs_can_bus_t *bus, const char *path, const gs_can_filter_t *filters,
                        size_t n_filters, int own_echo, int wait)
{
    struct sockaddr_un addr;
    bus->fd = -1;
    if (path == NULL || path[0] == '\0' || strlen(path) >= sizeof(addr.sun_path))
        return GS_E_URL;
    if (n_filters > GS_MAX_CAN_FILTERS)
        return GS_E_RANGE;
    gs_hub_hello_t hello;
    size_t hello_len = gs_hub_hello_make(&hello, filters, n_filters, own_echo);

    int fd = socket(AF_UNIX, SOCK_SEQPACKET | SOCK_CLOEXEC | (wait ? 0 : SOCK_NONBLOCK), 0);
    if (fd < 0)
        return GS_E_IO;
    memset(&addr, 0, sizeof addr);
    addr.sun_family = AF_UNIX;
    memcpy(addr.sun_path, path, strlen(path) + 1);
    int sndbuf = GS_CAN_UNIX_SNDBUF, on = 1;
    setsockopt(fd, SOL_SOCKET, SO_SNDBUF, &sndbuf, sizeof sndbuf);
    /* receive stamps: when the hub queued each frame for us (gs_can_read) */
    if (setsockopt(fd, SOL_SOCKET, SO_TIMESTAMPNS, &on, sizeof on) < 0)
        goto fail;
    /* AF_UNIX connects at once (or fails: no hub, EAGAIN when its backlog is full) */
    if (connect(fd, (struct sockaddr *)&addr, sizeof addr) < 0)
        goto fail;
    /* the hello: the connection is new, its queue is empty */
    if (send(fd, &hello, hello_len, MSG_NOSIGNAL | (wait ? 0 : MSG_DONTWAIT)) !=
        (ssize_t)hello_len)
        goto fail;
    if (wait) {
        if (wait_welcome(fd) < 0)
            goto fail;
        int fl = fcntl(fd, F_GETFL);
        if (fl < 0 || fcntl(fd, F_SETFL, fl | O_NONBLOCK) < 0)
            goto fail;
    }
    bus->fd = fd;
    bus->kind = GS_CAN_KIND_UNIX;
    bus->own_echo = own_echo ? 1 : 0;
    bus->joining = wait ? 0 : 1;
    return GS_OK;

fail:;
    int saved = errno;
    close(fd);
    errno = saved;
    return GS_E_IO;
}

int gs_can_unix_open(gs_can_bus_t *bus, const char *path,
                     const gs_can_filter_t *filters, size_t n_filters, int own_echo)
{
    return unix_connect(bus, path, filters, n_filters, own_echo, 1);
}

int gs_can_unix_join(gs_can_bus_t *bus, const char *path,
                     const gs_can_filter_t *filters, size_t n_filters, int own_echo)
{
    return unix_connect(bus, path, filters, n_filters, own_echo, 0);
}
