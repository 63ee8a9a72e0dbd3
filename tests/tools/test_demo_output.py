"""What `gaitsync demo` leaves in --out and prints (README: "prints strides, phase error
against the emulator's truth, time per state, faults, loop timing, frames, bus load and
log size; run.mcap, truth.mcap, the config and summary.json stay in --out"), on the
tools' shared demo run."""
from __future__ import annotations

import json

import pytest
from demo_fixtures import run_logs  # noqa: F401  (fixtures)


def test_demo_leaves_its_log_truth_config_and_summary_and_prints_the_summary(run_logs):
    if run_logs["kind"] != "demo":
        pytest.skip("this build has no demo command: the tools run on a synthetic log")
    from gaitsync import config as cf
    from gaitsync.demo import summarize
    out = run_logs["out"]
    for name in ("run.mcap", "truth.mcap", "gaitsync.toml", "summary.json"):
        assert (out / name).is_file(), name
    conf = cf.load(out / "gaitsync.toml")          # the config the daemon ran, valid
    assert conf["logging"]["dir"] == str(out)
    saved = json.loads((out / "summary.json").read_text())
    assert saved == json.loads(json.dumps(summarize(out)))      # the figures of this log
    text = run_logs["stdout"]
    for line in ("strides", "phase error", "states", "faults", "loop", "frames", "log"):
        assert f"\n  {line} " in text, f"no {line!r} line in the summary:\n{text}"
    assert "bus load" in text and "RMS vs truth" in text
    assert f"left {saved['strides']['l']}, right {saved['strides']['r']}" in text
