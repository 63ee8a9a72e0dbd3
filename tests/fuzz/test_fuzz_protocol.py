"""libFuzzer on the C core's input parsers, for a bounded time (make fuzz: longer).

csrc/fuzz/fuzz_protocol_decode.c feeds raw `struct can_frame` images (any flags, any
len, any node-id configuration) to gs_protocol_decode under ASan and UBSan and
checks its properties (ids owned by exactly one message, ranges, sentinels,
re-encoding, the controller's own ids); csrc/fuzz/run-fuzz.sh builds and runs it.
Seeds are every DBC message at its signals' minima, midpoints and maxima
(csrc/fuzz/make_seeds.py). fuzz_hub_datagram.c: the hub's member input
(gs_hub_classify); fuzz_mcap_scan.c: the log tools' record scanner (gs_mcap_scan,
gs_mcap_check_messages) on daemon logs whole and cut.
"""
from __future__ import annotations

import pathlib
import re
import subprocess
import sys

import cantools
import envskip
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
FUZZ = ROOT / "csrc" / "fuzz"
FUZZ_SECONDS = 20
SHORT_SECONDS = 3       # the suite's share for the hub and MCAP harnesses (make fuzz: more)


def test_frame_decoder_survives_fuzzing(tmp_path):
    envskip.fuzz_toolchain_or_skip()
    seeds = tmp_path / "seeds"
    subprocess.run([sys.executable, str(FUZZ / "make_seeds.py"), str(seeds)], check=True,
                   timeout=60)
    n_messages = len(cantools.database.load_file(str(ROOT / "config" / "orthosis.dbc")).messages)
    assert len(list(seeds.iterdir())) == 3 * n_messages + 1, "a seed per message x (min, mid, max)"
    _fuzz("protocol_decode", FUZZ_SECONDS, seeds, tmp_path)


@pytest.mark.parametrize("target", ["hub_datagram", "mcap_scan"])
def test_hub_input_and_mcap_scanner_survive_fuzzing(tmp_path, target):
    envskip.fuzz_toolchain_or_skip()
    seeds = tmp_path / "seeds"
    subprocess.run([sys.executable, str(FUZZ / "make_seeds.py"), str(seeds), target],
                   check=True, timeout=60)
    assert len(list(seeds.iterdir())) >= 3
    _fuzz(target, SHORT_SECONDS, seeds, tmp_path)


def _fuzz(target: str, seconds: int, seeds: pathlib.Path, tmp_path: pathlib.Path) -> None:
    out = tmp_path / "fuzz"
    proc = subprocess.run(["bash", str(FUZZ / "run-fuzz.sh"), "--target", target,
                           "--seconds", str(seconds), "--out", str(out), str(seeds)],
                          capture_output=True, text=True, timeout=seconds + 240,
                          check=False)
    log = proc.stdout + proc.stderr
    crashes = [*sorted(out.glob("crash-*")), *sorted(out.glob("timeout-*")),
               *sorted(out.glob("oom-*"))]
    findings = "\n".join(f"{c.name}: {c.read_bytes().hex()}" for c in crashes)
    assert proc.returncode == 0 and not crashes, (
        f"fuzzing found a problem (exit {proc.returncode}); inputs:\n{findings}\n"
        f"reproduce: {out}/fuzz_{target} <input>\n{log[-4000:]}")
    runs = int(re.search(r"stat::number_of_executed_units:\s*(\d+)", log)[1])
    print(f"fuzz_{target}: {runs} inputs in {seconds} s, no finding")
    # A few thousand inputs per second even on a loaded 2-core machine; far fewer
    # means the harness did not really run.
    assert runs >= 20 * seconds
