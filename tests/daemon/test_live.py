"""The live view's own mechanics (gaitsync.live) on a real foxglove-sdk server: the
tick decimation, and the bounded drop-oldest queue that keeps a stalled publisher
from ever blocking the daemon's drain loop."""
from __future__ import annotations

import threading

import numpy as np
import pytest

from gaitsync import logschema as ls


class _Sink:
    """Stands in for a foxglove Channel (its log() is what the publisher calls)."""

    def __init__(self, log):
        self.log = log

    def close(self):
        pass


@pytest.fixture
def live():
    from gaitsync.config import DEFAULTS
    from gaitsync.live import LiveView
    cfg = dict(DEFAULTS["live"], port=0, tick_hz=100.0, queue=16)
    view = LiveView(cfg, rate_hz=500)
    yield view
    view.close()


def test_ticks_are_decimated_on_the_tick_index(live):
    live.maxlen = 1000                               # no drops in this one
    sent = []
    gate = threading.Event()
    live.channels[ls.TOPIC_TICK] = _Sink(lambda data, log_time: (sent.append(log_time), gate.set()))
    idx = np.arange(3, 103, dtype=np.uint64)
    rows = np.zeros((len(idx), 8), np.uint8)
    for a in range(0, len(idx), 7):                  # batches of any size: same choice
        live.ticks(idx[a:a + 7], idx[a:a + 7] * 1000, rows[a:a + 7])
    for _ in range(100):
        if len(sent) == 20:
            break
        gate.wait(0.05)
    assert sorted(sent) == [int(k) * 1000 for k in idx if k % 5 == 0]


def test_a_stalled_publisher_never_blocks_the_producer_and_drops_the_oldest(live):
    release = threading.Event()
    got = []

    def stuck(data, log_time):                       # the SDK call never returns
        release.wait()
        got.append(data)
    live.channels = {t: _Sink(stuck) for t in live.channels}
    live.put(ls.TOPIC_LOG, 0, b"first")              # taken by the publisher, which stalls
    for _ in range(100):
        if not live.stats()["queued"]:
            break
        threading.Event().wait(0.01)
    done = threading.Event()

    def produce():
        for i in range(5000):
            live.put(ls.TOPIC_LOG, i, str(i).encode())
        done.set()
    threading.Thread(target=produce, daemon=True).start()
    assert done.wait(10), "put() blocked behind a stalled publisher"
    st = live.stats()
    assert st["queued"] == 16 and st["dropped"] == 5000 - 16
    release.set()
    for _ in range(200):
        if len(got) == 17:
            break
        threading.Event().wait(0.01)
    # what is left is the newest: drop-oldest
    assert got == [b"first"] + [str(i).encode() for i in range(5000 - 16, 5000)]


def test_the_shipped_layout_is_generated_and_its_tick_paths_exist():
    import pathlib
    from gaitsync.live import foxglove_layout
    from integration.foxglove_ws import layout_paths
    shipped = (pathlib.Path(__file__).resolve().parents[2] / "config" / "foxglove-layout.json")
    assert shipped.read_text() == foxglove_layout(), "regenerate: python -m gaitsync.live"
    names = set(ls.tick_dtype(ls.tick_layout()).names)
    tick_paths = [f for t, f in layout_paths(shipped.read_text()) if t == ls.TOPIC_TICK]
    assert len(tick_paths) >= 8
    for f in tick_paths:
        assert f.replace("[", ".").replace("]", "") in names, f
