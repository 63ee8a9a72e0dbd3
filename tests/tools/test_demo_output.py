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
    assert saved["bouts"] and "\n  walk 1 " in text


def test_walking_bouts_time_each_ramp_in_from_its_bouts_start():
    """Each walking bout of the truth (its `walking` flag) gets the first ramp-in inside it,
    timed from the bout's start, and the heel strikes (stride counter increments) of each
    foot before it; a bout without one is 'not assisted'."""
    from gaitsync.demo import walking_bouts
    ms = 1_000_000
    marks = []
    for k in range(0, 12000):                   # 12 s at 1 kHz: stand 1, walk 1-6, stand, walk 8-12
        walking = 1000 <= k < 6000 or k >= 8000
        marks.append((k * ms, {"walking": walking, "stride_l": k // 1100,
                               "stride_r": (k + 500) // 1100}))
    a, b = walking_bouts(marks, [int(3.5e9), int(9.5e9)], t0_ns=0)
    assert a["start_s"] == pytest.approx(1.0) and a["walk_s"] == pytest.approx(5.0, abs=0.01)
    assert a["ramp_in_after_s"] == pytest.approx(2.5)
    # left increments at 1.1, 2.2, 3.3 s; right at 1.7, 2.8 s (before 3.5 s)
    assert a["heel_strikes_before"] == {"l": 3, "r": 2}
    assert b["start_s"] == pytest.approx(8.0) and b["ramp_in_after_s"] == pytest.approx(1.5)
    a, b = walking_bouts(marks, [int(7e9)], t0_ns=0)      # a ramp-in while standing
    assert a["ramp_in_after_s"] is None and a["heel_strikes_before"] is None
    assert b["ramp_in_after_s"] is None
