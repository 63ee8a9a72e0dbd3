"""`gaitsync bench bus --json` runs and reports its keys (figures are not asserted:
benchmarks are not timed tests)."""
from __future__ import annotations

import json
import subprocess

from conftest import GAITSYNC


def test_bench_bus_json_has_the_documented_keys():
    proc = subprocess.run(check=False, args=[*GAITSYNC, "bench", "bus", "--json", "--frames", "3000",
                           "--latency-frames", "200", "--period-us", "500", "--repeat", "1"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    for key in ("hub.frames_per_s", "hub.latency_p50_us", "hub.latency_p99_us",
                "socketpair.frames_per_s", "socketpair.latency_p99_us", "ratio.frames_per_s"):
        assert out[key] > 0, key
    assert out["hub.received"] == 3000 and out["hub.dropped"] == 0
    assert out["workload"]["frames"] == 3000
