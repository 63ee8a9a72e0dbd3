/* GS_CDEF — lock-free single-producer single-consumer ring of fixed-size records.
 * The RT loop is the producer: gs_ring_push never waits; when the ring is full the
 * record is dropped and counted. Python is the consumer: gs_ring_pop copies many
 * records in one call (one cffi crossing per batch). The ring state uses C11
 * atomics, so the struct is opaque here: allocate gs_ring_sizeof() bytes (caller
 * owned, e.g. ffi.new("char[]", n)) and a record buffer of capacity * rec_size. */
#ifndef GS_RING_H
#define GS_RING_H

#include <stddef.h>
#include <stdint.h>

#include "gs_error.h"

typedef struct gs_ring gs_ring_t;

/* Bytes to allocate for one gs_ring_t. */
size_t gs_ring_sizeof(void);

/* Initialise over buf (capacity * rec_size bytes, caller owned). capacity must be a
 * power of two >= 2, rec_size > 0. GS_OK or GS_E_PARAM. */
int gs_ring_init(gs_ring_t *ring, void *buf, size_t rec_size, size_t capacity);

/* Producer: copy one record in. GS_OK, or GS_E_AGAIN when full (dropped, counted). */
int gs_ring_push(gs_ring_t *ring, const void *rec);

/* Consumer: copy up to max records into out (max * rec_size bytes); returns the
 * number copied (0 when empty). */
size_t gs_ring_pop(gs_ring_t *ring, void *out, size_t max);

/* Records waiting to be popped (a snapshot). */
size_t gs_ring_count(const gs_ring_t *ring);

/* Records dropped because the ring was full, since init or reset. */
uint64_t gs_ring_dropped(const gs_ring_t *ring);

/* Records pushed successfully, since init or reset. */
uint64_t gs_ring_pushed(const gs_ring_t *ring);

/* Empty the ring and clear the counters (only while the producer is stopped). */
void gs_ring_reset(gs_ring_t *ring);

#endif
