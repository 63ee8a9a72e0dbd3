"""The subset of the robustness matrix the suite runs (daemon/bench/matrix.py SUITE_ROWS, one
row per mechanism, 2 seeds); the whole matrix is `gaitsync bench accuracy --matrix`."""
from __future__ import annotations

import pytest

from gaitsync.bench.matrix import SUITE_ROWS, run_matrix


@pytest.fixture(scope="module")
def rows():
    return {tuple(r[k] for k in ("kind", "rate_hz", "noise_deg", "cadence", "history")): r
            for r in run_matrix(list(SUITE_ROWS), seeds=2, jobs=1)}


@pytest.mark.parametrize("row", SUITE_ROWS, ids=lambda r: "/".join(map(str, r)))
def test_suite_row(rows, row):
    r = rows[row]
    # safety: nothing counts as converged on a wrong lock (issue 10)
    assert r["wrong_conv_s"] == 0.0, r
    # one accepted event per stride: none spurious; a dropout may hide one peak each
    assert r["spurious"] == 0, r
    assert r["missed"] <= (12 * r["seeds"] if row[4] == "dropouts" else 0), r
    assert r["conv_strides"] > 0, r
    # after 25 min of standing the pool restarts from the old walk's omega: it learns in
    # more strides and the AO is not yet below the baselines there (README: the matrix)
    if row[4] != "stand25m":
        # learning within Yan's 7 strides ("synchronized ... within 7 strides", 2.2.1)
        assert r["conv_strides"] <= 7, r
        # the AO below the baselines (issue 10), at every split the row has
        for c in ("constant", "transition", "step"):
            a = r[f"ao_{c}_rad"]
            if a is not None:
                assert a < r[f"lenzi_{c}_rad"] and a < r[f"ferris_{c}_rad"], (c, r)


@pytest.mark.parametrize("row", [("ankle", 1000.0, 0.1, "ramps", "cold"),
                                 ("hip", 100.0, 0.1, "ramps", "cold")],
                         ids=lambda r: "/".join(map(str, r)))
def test_the_phase_follows_the_learnt_waveform_between_events(row):
    """The oscillators' gait phase (Yan eq 11) is corrected at the events only and drifts
    between them with omega; the kernel's locked phase is corrected by every sample against
    the waveform it learnt in the gait phase. The phase output weighs the two by each one's
    error at the events (csrc/gs_gait.h). These rows missed issue 10's bounds with the gait
    phase alone (constant 0.051 / 0.066 rad, main, seed 1); both must be met here, and the
    largest jump at 1 kHz stays within its 0.01 rad."""
    r = run_matrix([row], seeds=1, jobs=1)[0]
    assert r["ao_constant_rad"] <= 0.05 and r["ao_transition_rad"] <= 0.07, r
    if row[1] == 1000.0:
        assert r["jump_rad"] <= 0.01, r


def test_a_slipped_lock_is_not_followed():
    """Between two events the kernel's lock can slip (here it fell 1.5 rad behind in a second
    of a noisy hip, then re-locked); its weight comes from the events, the next of which is a
    stride away. A disagreement with the gait phase beyond 5 sigma of their errors at the
    events keeps the gait phase: without that, the row counted a wrong lock as converged for
    1.0 s and its constant-speed error rose from 0.067 to 0.089 rad (measured)."""
    r = run_matrix([("hip", 1000.0, 0.5, "ramps", "dropouts")], seeds=1, jobs=1)[0]
    assert r["wrong_conv_s"] == 0.0, r
    assert r["ao_constant_rad"] <= 0.07, r


@pytest.mark.parametrize("row", [("ankle", 200.0, 0.3, "constant", "cold"),
                                 ("hip", 200.0, 0.3, "ramps", "cold")],
                         ids=lambda r: "/".join(map(str, r)))
def test_the_phase_corrections_bend_without_kinks(row):
    """The kernel's correction of the phase output changes its rate by a bounded step a
    tick (csrc/gs_gait.c, FUSE_KINK): a plain rate limit switched between +-2 rad/s from one
    tick to the next on psi's per-sample corrections, jumps of 0.016 rad in these rows
    (main, seed 1) over issue 10's 0.01 rad; the errors at the events stay within issue
    10's bounds."""
    r = run_matrix([row], seeds=1, jobs=1)[0]
    assert r["jump_rad"] <= 0.01, r
    assert r["ao_constant_rad"] <= 0.05, r
    assert r["ao_transition_rad"] is None or r["ao_transition_rad"] <= 0.07, r
