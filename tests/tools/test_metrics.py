"""Metrics against an independent computation: the estimator stepped tick by tick through
gs_gait_step (not the batch path the tools use), Yan 2017's adjusted phase phi_g built by
its case analysis (not the wrapped difference the tools use)."""
from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest
from demo_fixtures import dlog, run_logs, truth  # noqa: F401  (fixtures)

TWO_PI = 2 * math.pi


def _step_all(dlog, j):
    from gaitsync._ffi import ffi, lib
    from gaitsync.config import gait_params
    est = tomllib.loads(dlog.metadata["config"]["toml"]).get("estimator", {})
    p = gait_params(est)
    s = ffi.new("gs_gait_t *")
    assert lib.gs_gait_init(s, p) == 0
    out = ffi.new("gs_gait_out_t *")
    th, ev, dt = (dlog.joint(j, n) for n in ("fed_angle_rad", "fed_ev", "fed_dt_s"))
    n = len(th)
    rec = {k: np.empty(n) for k in ("t", "t_event", "event", "lenzi", "kalman_vel")}
    for i in range(n):
        lib.gs_gait_step(s, float(th[i]), float(ev[i]), float(dt[i]), out)
        rec["t"][i], rec["t_event"][i], rec["event"][i] = out.t, out.t_event, out.event
        rec["lenzi"][i], rec["kalman_vel"][i] = out.phase_lenzi, out.kalman_vel
    return rec


def _phi_g(phase, a, b):
    """Yan 2017 2.2.3: phi_g on the stride [a, b) — phi - 2pi before the phase's own zero
    crossing when it is still in [pi, 2pi), phi + 2pi after a zero crossing near the end."""
    ph = phase[a:b].copy()
    wraps = np.flatnonzero(np.diff(ph) < -math.pi) + 1
    n = b - a
    g = ph.copy()
    for w in wraps:
        if w < n / 2:       # crossing early in the stride: samples before it are late phase
            early = np.arange(0, w)
            g[early] = np.where(ph[early] >= math.pi, ph[early] - TWO_PI, ph[early])
        else:               # crossing late: samples after it belong to the next cycle
            late = np.arange(w, n)
            g[late] = np.where(ph[late] < math.pi, ph[late] + TWO_PI, ph[late])
    return g


def _independent(dlog, j, phase, rec, require_converged):
    t = dlog.t_s
    conv = dlog.joint(j, "converged").astype(bool)
    if not require_converged:
        conv[:] = True
    det = np.flatnonzero(rec["event"] > 0)
    ev_idx = [int(np.argmax(rec["t"] >= tk - 1e-9)) for tk in rec["t_event"][det]]
    ev_err, lin_sd, mid = [], [], []
    for a, b in zip(ev_idx[:-1], ev_idx[1:]):
        if b - a < 3 or not conv[a:b + 1].all():
            continue
        g = _phi_g(phase, a, b)
        lin = TWO_PI * (t[a:b] - t[a]) / (t[b] - t[a])
        e = g - lin
        ev_err.append(e[0])
        # rate of the unwrapped phase: phi_g's case analysis is ambiguous where the phase at
        # the event is near pi (unconverged strides; a heel strike timed at initial contact
        # can fall there) and would put a 2pi step inside the stride
        lin_sd.append(np.std(np.diff(np.unwrap(phase[a:b])) / np.diff(t[a:b])))
        pct = np.append((t[a:b] - t[a]) / (t[b] - t[a]) * 100, 100.0)
        e_end = np.append(e, e[-1])
        mid.append(np.interp(50.0, pct, e_end))
    return {"strides": len(ev_err), "rmse": math.sqrt(np.mean(np.square(ev_err))),
            "lin": float(np.mean(lin_sd)), "mid": float(np.mean(mid))}


@pytest.fixture(scope="module")
def metrics(dlog):
    from gaitsync.tools.metrics import log_metrics
    return log_metrics(dlog)


@pytest.mark.parametrize("require_converged", [True, False])
def test_yan_figures_match_independent_computation(dlog, metrics, require_converged):
    from gaitsync.tools.metrics import log_metrics
    if not require_converged:   # every stride: the comparison never depends on the run's luck
        metrics = log_metrics(dlog, require_converged=False)
    checked = 0
    for j in range(dlog.n_joints):
        rec = _step_all(dlog, j)
        jm = metrics["joints"][dlog.joint_names[j]]["phase"]
        for label, phase in (("oscillator", dlog.joint(j, "phase_rad")), ("lenzi", rec["lenzi"])):
            ind = _independent(dlog, j, phase, rec, require_converged)
            if ind["strides"] == 0:
                continue
            g = jm[label]["all"]
            assert g["strides"] == ind["strides"]
            assert g["rmse_events_rad"] == pytest.approx(ind["rmse"], rel=1e-9, abs=1e-12)
            assert g["linearity_sd_rad_s_mean"] == pytest.approx(ind["lin"], rel=1e-9)
            assert g["profile_mean_rad"][50] == pytest.approx(ind["mid"], rel=1e-9, abs=1e-12)
            checked += 1
    if require_converged and checked == 0:
        pytest.skip("this demo run had no complete converged stride (machine load); the "
                    "all-strides variant still compares")
    assert checked >= 2, "no joint had a complete stride"
    assert "no truth log" in metrics["reference"]


@pytest.fixture(scope="module")
def synthetic_metrics(tmp_path_factory):
    """Metrics of a generated 25 s walk (tools.synth: the emulator's curves through the C
    estimator, deterministic for its seed): converged strides on both joints, always."""
    from gaitsync.tools.logread import open_log
    from gaitsync.tools.metrics import log_metrics
    from gaitsync.tools.synth import write_synthetic
    path = write_synthetic(tmp_path_factory.mktemp("synth_metrics"), 25.0, truth=False,
                           seed=3)["log"]
    return log_metrics(open_log(path))


# A continuous phase steps by one tick's increment (omega dt: 6 rad/s x 2 ms = 0.012 rad at
# the demo's 500 Hz, 0.006 at 1 kHz): a step 0.02 rad off that median increment is a jump.
JUMP_MAX_RAD = 0.02


@pytest.mark.parametrize("source", ["synthetic", "demo"])
def test_oscillator_phase_is_smoother_than_the_baselines(source, request):
    """Yan 2017 Table 1: the AO phase is continuous at stride transitions, Lenzi's
    resets. On the generated walk every joint has converged strides to judge; a demo run
    on a loaded machine may have none (then it says so: skipped, not passed)."""
    metrics = request.getfixturevalue("synthetic_metrics" if source == "synthetic" else "metrics")
    pairs = {name: (jr["phase"]["oscillator"].get("all"), jr["phase"]["lenzi"].get("all"))
             for name, jr in metrics["joints"].items()}
    judged = {name: p for name, p in pairs.items() if p[0] and p[1]}
    if source == "synthetic":
        assert set(judged) == set(pairs), f"no converged stride on {set(pairs) - set(judged)}"
    elif not judged:
        pytest.skip("this demo run had no complete converged stride (machine load)")
    for name, (osc, lz) in judged.items():
        assert abs(osc["jump_max_rad"]) < JUMP_MAX_RAD, name
        assert abs(osc["jump_max_rad"]) < abs(lz["jump_max_rad"]), name


def test_truth_metrics_and_derivatives(dlog, truth):
    from gaitsync.tools.metrics import align_truth, log_metrics
    m = log_metrics(dlog, truth, require_converged=False)
    assert m["reference"].startswith("truth")
    for j in range(dlog.n_joints):
        jr = m["joints"][dlog.joint_names[j]]
        # the encoder angle matches a truth joint: what is left is the encoder's 14-bit
        # quantisation (0.0004 rad) and the truth's 5-tick sampling (<= 0.015 rad at the
        # ankle's ~3 rad/s); a wrong joint, or a lag of 10 ticks, reads more than 0.03
        assert jr["truth_angle_rms_rad"] < 0.03
        al = align_truth(dlog, truth, j)
        # independent: truth velocity by np.interp at the found lag, RMSE over converged ticks
        xp = al["xp"]             # where each truth record sits in daemon ticks
        assert np.all(np.diff(xp) > 0)
        x = dlog.ticks["tick"].astype(float)
        inside = (x >= xp[0]) & (x <= xp[-1])
        vel = np.interp(x, xp, truth.joints[f"{jr['truth_joint']}_{'lr'[j]}_rad_s"][al["records"]])
        mask = inside.copy()
        est = dlog.joint(j, "dtheta_hat_rad_s")
        mask &= np.isfinite(est)
        rmse = math.sqrt(np.mean((est[mask] - vel[mask]) ** 2))
        assert jr["derivatives"]["velocity_rmse_rad_s"]["estimator"] == pytest.approx(rmse, rel=1e-9)
        assert al["lag"] == jr["truth_lag_ticks"]
        # the mapping is right: the Kalman baseline on the measured angle tracks the truth
        # (a wrong joint or lag: about the truth RMS or more; a right one 0.04-0.1 of it, up
        # to 0.2 when a loaded machine drops encoder samples during fast push-off motion and
        # at the shutdown: measured 0.227 / 1.089 rad/s on a demo that assists)
        d = jr["derivatives"]["velocity_rmse_rad_s"]
        assert d["kalman"] < 0.5 * d["truth_rms"]


def test_speed_split_when_truth_knows_the_speed(dlog, truth):
    from gaitsync.tools.metrics import log_metrics
    m = log_metrics(dlog, truth, require_converged=False)
    splits = set()
    for jr in m["joints"].values():
        splits |= set(jr["phase"]["oscillator"])
    assert "all" in splits and splits & {"constant", "transition"}


def test_metrics_json_is_strict_json(run_logs, capsys):
    import json

    from gaitsync.cli import main
    args = ["log", "metrics", str(run_logs["log"]), "--json"]
    if run_logs["truth"] is not None:
        args += ["--truth", str(run_logs["truth"])]
    assert main(args) == 0

    def no_nan(name):
        raise AssertionError(f"non-standard JSON constant {name}")
    m = json.loads(capsys.readouterr().out, parse_constant=no_nan)
    assert set(m["joints"]) and all("phase" in j for j in m["joints"].values())
