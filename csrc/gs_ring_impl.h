/* The gs_ring_t layout, for objects that embed a ring (gs_loop). Not for cffi:
 * C11 atomics. Use the functions of gs_ring.h to touch it. */
#ifndef GS_RING_IMPL_H
#define GS_RING_IMPL_H

#include <stdatomic.h>
#include <stddef.h>
#include <stdint.h>

struct gs_ring {
    _Alignas(64) _Atomic uint64_t head;   /* records ever pushed (producer) */
    _Alignas(64) _Atomic uint64_t tail;   /* records ever popped (consumer) */
    _Alignas(64) _Atomic uint64_t dropped; /* pushes refused because full */
    unsigned char *buf;                   /* capacity * rec_size bytes */
    size_t rec_size;                      /* bytes per record */
    size_t capacity;                      /* records, power of two */
    size_t mask;                          /* capacity - 1 */
};

#endif
