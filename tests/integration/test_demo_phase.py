"""The phase the daemon assists with, against the emulator's truth, in a real short demo:
``gaitsync demo --rate 500`` (hub + emulator walking the yan2017_fast protocol + daemon
assisting both ankles, real processes over the userspace bus; 500 Hz as the other process
tests, so a loaded machine does not turn late emulator answers into faults), its run.mcap
read with ``open_log`` and aligned to truth.mcap by the SYNC counters (tools.metrics).

Bounds (rad), each with its basis:
- mean error while assisting |mean| < 0.08: half the lag of a heel strike timed when the
  insole force reaches hs_on = 150 N instead of at initial contact (34 ms plus up to one
  insole sample at the protocol's 1.2-1.45 s strides: 0.15-0.20 rad; csrc/gs_phase.h), so
  a detector that lags again fails;
- RMS while assisting < 0.19: Yan 2017's RMSE at heel strikes with vGRF during speed
  transitions, 0.124 rad, plus one SD over subjects, 0.069 (Fig. 8d): this protocol is
  Yan's speeds with 2.5 s ramps;
- assistance is visible: the truth torque on each ankle reaches at least 5 N m of
  plantarflexion (a third of the 15 N m the push-off profile at the demo's level 0.5
  commands), and the force loop never trips the supervisor's force fault.
"""
from __future__ import annotations

import json
import math
import subprocess

import numpy as np
import pytest

from gaitsync import logschema
from gaitsync.demo import gaitsync_cmd

pytestmark = [pytest.mark.slow, pytest.mark.timeout(300)]

RATE = 500
SECONDS = 34          # ramp-in ~8-11 s after the start (README): > 15 s of assistance
ASSIST = logschema.STATE_NAMES.index("assist")


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo_phase")
    r = subprocess.run(gaitsync_cmd() + ["demo", "--seconds", str(SECONDS), "--rate", str(RATE),
                                         "--out", str(out)],
                       capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, f"gaitsync demo failed:\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}"
    from gaitsync.tools.logread import open_log, open_truth
    return {"out": out, "log": open_log(out / "run.mcap"), "truth": open_truth(out / "truth.mcap"),
            "summary": json.loads((out / "summary.json").read_text()), "stdout": r.stdout}


def _aligned(meas, truth_angle, window=RATE // 2):
    """Ticks in 0.5 s windows where the truth, as the tools align it, matches the
    encoder (angle RMS < 0.01 rad). Shared VMs stall the RT loop for tens of ms now
    and then; after such a stall the tools re-align the emulator's truth with the
    daemon's ticks piece by piece, and a short piece can be placed a few ticks off
    (seen once: angle RMS 0.058 rad over the last 1.5 s of a CI run after a 47 ms
    stall), which would be read as phase error. The encoder angle does not depend on
    the estimator, so leaving those windows out hides no estimator error."""
    e = meas - truth_angle
    keep = np.zeros(len(e), bool)
    for a in range(0, len(e), window):
        w = e[a:a + window]
        w = w[np.isfinite(w)]
        keep[a:a + window] = len(w) > 0 and float(np.sqrt(np.mean(w ** 2))) < 0.01
    return keep


@pytest.mark.parametrize("j", [0, 1], ids=["left", "right"])
def test_phase_error_while_assisting(demo, j):
    from gaitsync.tools.metrics import align_truth, wrap_pi
    dlog = demo["log"]
    al = align_truth(dlog, demo["truth"], j)
    keep = _aligned(dlog.joint(j, "meas_angle_rad"), al["cols"]["rad"])
    assert keep.mean() > 0.9, f"truth aligned with the daemon's ticks for {keep.mean():.0%} only"
    err = wrap_pi(dlog.joint(j, "phase_rad") - al["cols"]["phase"])
    m = keep & (dlog.ticks["state"] == ASSIST) & np.isfinite(err) & (al["cols"]["speed"] > 0)
    assert m.sum() >= 5 * RATE, f"only {m.sum() / RATE:.1f} s assisting:\n{demo['stdout']}"
    mean, rms = float(np.mean(err[m])), float(np.sqrt(np.mean(err[m] ** 2)))
    assert abs(mean) < 0.08, f"phase lags/leads the truth by {mean:+.3f} rad on average"
    assert rms < 0.124 + 0.069, f"phase error RMS {rms:.3f} rad while assisting"
    # the demo's own summary (what a user reads, matched by time, all ticks) agrees
    name = dlog.joint_names[j]
    # the summary matches by time and includes the ticks the test leaves out (stalls):
    # the same bound with the 0.06 rad a 47 ms stall's misplaced truth adds (docstring)
    assert demo["summary"]["phase_error_assist_rms_deg"][name] < math.degrees(0.124 + 0.069
                                                                              + 0.06)


def test_assistance_is_visible_and_the_force_loop_follows(demo):
    tr = demo["truth"].joints
    for side in ("l", "r"):
        tau = tr[f"torque_{side}_nm"]
        assert np.nanmin(tau) < -5.0, f"{side}: at most {-np.nanmin(tau):.1f} N m delivered"
        assert np.nanmax(tau) <= 0.0                  # the muscle only plantarflexes
    cmd = [demo["log"].joint(j, "tau_cmd_nm") for j in (0, 1)]
    assert all(c.min() == pytest.approx(-15.0, abs=0.5) for c in cmd)   # 30 N m x level 0.5
    assert "force" not in demo["summary"]["faults"]


def test_bad_level_is_refused_before_anything_starts(tmp_path):
    r = subprocess.run(gaitsync_cmd() + ["demo", "--level", "1.5", "--out", str(tmp_path)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines()[-1] == \
        "gaitsync: error: --level 1.5: must be within 0..1 (assist.level_max)"
    assert not (tmp_path / "run.mcap").exists()
