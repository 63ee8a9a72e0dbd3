/* Lock-free SPSC ring (see gs_ring.h). head is written by the producer only, tail
 * by the consumer only; each side reads the other's index with acquire and
 * publishes its own with release, so record bytes are visible before the index. */
#include "gs_ring.h"
#include "gs_ring_impl.h"

#include <string.h>


size_t gs_ring_sizeof(void) { return sizeof(struct gs_ring); }

int gs_ring_init(gs_ring_t *ring, void *buf, size_t rec_size, size_t capacity)
{
    if (!ring || !buf || rec_size == 0 || capacity < 2 || (capacity & (capacity - 1)))
        return GS_E_PARAM;
    ring->buf = buf;
    ring->rec_size = rec_size;
    ring->capacity = capacity;
    ring->mask = capacity - 1;
    gs_ring_reset(ring);
    return GS_OK;
}

int gs_ring_push(gs_ring_t *ring, const void *rec)
{
    uint64_t head = atomic_load_explicit(&ring->head, memory_order_relaxed);
    uint64_t tail = atomic_load_explicit(&ring->tail, memory_order_acquire);
    if (head - tail >= ring->capacity) {
        atomic_fetch_add_explicit(&ring->dropped, 1, memory_order_relaxed);
        return GS_E_AGAIN;
    }
    memcpy(ring->buf + (head & ring->mask) * ring->rec_size, rec, ring->rec_size);
    atomic_store_explicit(&ring->head, head + 1, memory_order_release);
    return GS_OK;
}

size_t gs_ring_pop(gs_ring_t *ring, void *out, size_t max)
{
    uint64_t tail = atomic_load_explicit(&ring->tail, memory_order_relaxed);
    uint64_t head = atomic_load_explicit(&ring->head, memory_order_acquire);
    uint64_t avail = head - tail;
    size_t n = avail < max ? (size_t)avail : max;
    unsigned char *dst = out;
    for (size_t done = 0; done < n;) {
        size_t idx = (size_t)((tail + done) & ring->mask);
        size_t run = ring->capacity - idx;   /* contiguous records before the wrap */
        if (run > n - done)
            run = n - done;
        memcpy(dst + done * ring->rec_size, ring->buf + idx * ring->rec_size,
               run * ring->rec_size);
        done += run;
    }
    atomic_store_explicit(&ring->tail, tail + n, memory_order_release);
    return n;
}

size_t gs_ring_count(const gs_ring_t *ring)
{
    uint64_t tail = atomic_load_explicit(&((gs_ring_t *)ring)->tail, memory_order_acquire);
    uint64_t head = atomic_load_explicit(&((gs_ring_t *)ring)->head, memory_order_acquire);
    return (size_t)(head - tail);
}

uint64_t gs_ring_dropped(const gs_ring_t *ring)
{
    return atomic_load_explicit(&((gs_ring_t *)ring)->dropped, memory_order_relaxed);
}

uint64_t gs_ring_pushed(const gs_ring_t *ring)
{
    return atomic_load_explicit(&((gs_ring_t *)ring)->head, memory_order_acquire);
}

void gs_ring_reset(gs_ring_t *ring)
{
    atomic_store(&ring->head, 0);
    atomic_store(&ring->tail, 0);
    atomic_store(&ring->dropped, 0);
}
