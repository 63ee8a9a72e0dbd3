"""The loop bench's two checks that are not timing: cyclictest histogram parsing and
the skipped-tick accounting (no timed assertions here)."""
from __future__ import annotations

from gaitsync.bench.loop import check_ticks, parse_cyclictest

CYCLICTEST = """# /dev/cpu_dma_latency set to 0us
000000 000000
000001 000050
000002 000930
000003 000019
000010 000001
# Total: 000001000
# Min Latencies: 00001
# Avg Latencies: 00002
# Max Latencies: 00010
# Histogram Overflows: 00000
"""


def test_parse_cyclictest_histogram():
    r = parse_cyclictest(CYCLICTEST)
    assert r == {"p50": 2.0, "p99": 3.0, "max": 10.0, "samples": 1000}


def _t(tick, skipped_now, dt):
    return {"tick": tick, "skipped_now": skipped_now, "dt_s": dt}


def test_every_skipped_tick_is_accounted_for():
    ok = [_t(0, 0, 0.001), _t(1, 0, 0.001), _t(4, 2, 0.003), _t(5, 0, 0.001)]
    r = check_ticks(ok, 0.001)
    assert r["accounted"] and r["bad_index_steps"] == 0 and r["bad_dt"] == 0 and r["skipped"] == 2
    lost = [_t(0, 0, 0.001), _t(3, 0, 0.001)]           # a silent gap
    assert check_ticks(lost, 0.001)["bad_index_steps"] == 1
    twice = [_t(0, 0, 0.001), _t(0, 0, 0.001)]          # a tick run twice
    assert not check_ticks(twice, 0.001)["accounted"] or check_ticks(twice, 0.001)["bad_index_steps"]
    wrong_dt = [_t(0, 0, 0.001), _t(3, 2, 0.001)]       # skipped but dt not stretched
    assert check_ticks(wrong_dt, 0.001)["bad_dt"] == 1
