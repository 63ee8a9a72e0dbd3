"""Torque delivered per assistance mode (issue 11), on the tools tests' shared demo run
(``demo_fixtures``: oscillator_impedance on the left ankle, predictive on the right, level
0.5): ``gaitsync log metrics --json`` per joint against the emulator's truth log, and the
figures recomputed here from the truth arrays."""
from __future__ import annotations

import json

import numpy as np
import pytest

from demo_fixtures import DEMO_MODES, dlog, run_logs, truth  # noqa: F401  (fixtures)


@pytest.fixture(scope="module")
def metrics_json(run_logs):
    import subprocess
    import sys
    if run_logs["kind"] != "demo":
        pytest.skip("needs a real demo run (this build has no `gaitsync demo`)")
    r = subprocess.run([sys.executable, "-m", "gaitsync.cli", "log", "metrics", str(run_logs["log"]),
                        "--truth", str(run_logs["truth"]), "--json"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    return json.loads(r.stdout)


def per_stride(truth, leg):
    """(peak signed torque, % of the stride at the peak, positive work, negative work) of each
    stride between the truth's phase wraps (0 = heel strike), recomputed independently."""
    tau = truth.joints[f"torque_{leg}_nm"]
    qd = truth.joints[f"ankle_{leg}_rad_s"]
    ph = np.nan_to_num(truth.phase[f"phase_{leg}_rad"])
    t = truth.t_s
    wraps = np.flatnonzero(np.diff(ph) < -np.pi) + 1
    rows = []
    for a, b in zip(wraps[:-1], wraps[1:]):
        if b - a < 3:
            continue
        i = a + int(np.argmax(np.abs(tau[a:b])))
        p = tau[a:b + 1] * qd[a:b + 1]
        dt = np.diff(t[a:b + 1])
        pos = np.sum(0.5 * (np.maximum(p[1:], 0) + np.maximum(p[:-1], 0)) * dt)
        neg = np.sum(0.5 * (np.minimum(p[1:], 0) + np.minimum(p[:-1], 0)) * dt)
        rows.append((tau[i], 100.0 * (t[i] - t[a]) / (t[b] - t[a]), pos, neg))
    return np.array(rows)


@pytest.mark.parametrize("j", [0, 1])
def test_metrics_torque_matches_the_truth_per_stride(metrics_json, truth, j):
    name = list(metrics_json["joints"])[j]
    tq = metrics_json["joints"][name]["torque"]
    rows = per_stride(truth, "l" if j == 0 else "r")
    used = rows[np.abs(rows[:, 0]) >= 1.0]
    assert tq["strides"] == len(rows) and tq["strides_assisted"] == len(used)
    for k, key in enumerate(("peak_nm", "peak_phase_pct", "work_pos_j", "work_neg_j")):
        assert tq[key] == pytest.approx(float(np.median(used[:, k])), rel=1e-9, abs=1e-12), key


def test_each_mode_delivers_plantarflexion_at_push_off(metrics_json):
    """At level 0.5 on the emulated ankle: oscillator_impedance >= 10 N m peak plantarflexion
    (negative) torque at 40-60 % of the stride from heel strike (issue 11, as phase_profile
    does); predictive's horizon in time puts its pull at push-off too, >= 5 N m (10 x the
    pretension's 0.5 N m). Positive work: the pull goes with the plantarflexing ankle."""
    for (name, jr), mode in zip(metrics_json["joints"].items(), DEMO_MODES):
        tq = jr["torque"]
        assert tq["strides_assisted"] >= 5, f"{name} ({mode}): too few assisted strides"
        need = 10.0 if mode == "oscillator_impedance" else 5.0
        assert tq["peak_nm"] <= -need, (mode, tq)
        assert 40.0 <= tq["peak_phase_pct"] <= 60.0, (mode, tq)
        assert tq["work_pos_j"] > -tq["work_neg_j"], (mode, tq)


def test_metrics_reports_the_kernel_and_constant_speed_derivatives(metrics_json):
    for jr in metrics_json["joints"].values():
        d = jr["derivatives"]
        for key in ("velocity_rmse_rad_s", "acceleration_rmse_rad_s2",
                    "velocity_rmse_rad_s_constant", "acceleration_rmse_rad_s2_constant"):
            assert set(d[key]) >= {"estimator", "ao", "kernel", "kalman", "truth_rms", "ticks"}
        assert d["velocity_rmse_rad_s_constant"]["ticks"] < d["velocity_rmse_rad_s"]["ticks"]
