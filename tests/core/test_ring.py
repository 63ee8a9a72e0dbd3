"""The SPSC tick ring through cffi: order, batch pop across the wrap, drop counting
when full (never waiting), and a concurrent producer/consumer run."""
from __future__ import annotations

import threading

import pytest

from gaitsync._ffi import ffi, lib


def make_ring(capacity: int, rec_type: str = "uint64_t"):
    mem = ffi.new("char[]", lib.gs_ring_sizeof())
    ring = ffi.cast("gs_ring_t *", mem)
    buf = ffi.new(f"{rec_type}[]", capacity)
    assert lib.gs_ring_init(ring, buf, ffi.sizeof(rec_type), capacity) == lib.GS_OK
    return ring, (mem, buf)


def push(ring, value: int) -> int:
    rec = ffi.new("uint64_t *", value)
    return lib.gs_ring_push(ring, rec)


def test_init_rejects_bad_parameters():
    mem = ffi.new("char[]", lib.gs_ring_sizeof())
    ring = ffi.cast("gs_ring_t *", mem)
    buf = ffi.new("uint64_t[]", 16)
    assert lib.gs_ring_init(ring, buf, 8, 12) == lib.GS_E_PARAM   # not a power of two
    assert lib.gs_ring_init(ring, buf, 0, 16) == lib.GS_E_PARAM
    assert lib.gs_ring_init(ring, buf, 8, 1) == lib.GS_E_PARAM


def test_fifo_order_and_batch_pop_across_wrap():
    ring, keep = make_ring(8)
    out = ffi.new("uint64_t[]", 8)
    expected = 0
    for value in range(0, 100):
        assert push(ring, value) == lib.GS_OK
        if value % 5 == 4:                       # pop in batches of 5: wraps often
            n = lib.gs_ring_pop(ring, out, 8)
            assert n == 5
            assert list(out[0:n]) == list(range(expected, expected + 5))
            expected += 5
    assert lib.gs_ring_count(ring) == 0
    assert lib.gs_ring_pushed(ring) == 100
    assert lib.gs_ring_dropped(ring) == 0


def test_full_ring_drops_and_counts_without_waiting():
    ring, keep = make_ring(4)
    assert [push(ring, v) for v in range(6)] == [0, 0, 0, 0, lib.GS_E_AGAIN, lib.GS_E_AGAIN]
    assert lib.gs_ring_dropped(ring) == 2
    out = ffi.new("uint64_t[]", 10)
    assert lib.gs_ring_pop(ring, out, 10) == 4
    assert list(out[0:4]) == [0, 1, 2, 3]          # the oldest kept, newest dropped
    assert lib.gs_ring_pop(ring, out, 10) == 0
    lib.gs_ring_reset(ring)
    assert lib.gs_ring_dropped(ring) == 0 and lib.gs_ring_pushed(ring) == 0


@pytest.mark.timeout(60)
def test_concurrent_producer_consumer_loses_nothing_silently():
    # cffi releases the GIL around each C call, so push and pop really overlap.
    ring, keep = make_ring(64)
    total = 50_000
    got: list[int] = []

    def producer():
        rec = ffi.new("uint64_t *")
        for v in range(total):
            rec[0] = v
            lib.gs_ring_push(ring, rec)

    t = threading.Thread(target=producer)
    t.start()
    out = ffi.new("uint64_t[]", 64)
    while t.is_alive() or lib.gs_ring_count(ring):
        n = lib.gs_ring_pop(ring, out, 64)
        got.extend(out[0:n])
    t.join()
    dropped = lib.gs_ring_dropped(ring)
    assert len(got) + dropped == total             # every record popped or counted
    assert all(a < b for a, b in zip(got, got[1:]))  # in order, none twice
    assert lib.gs_ring_pushed(ring) == len(got)
