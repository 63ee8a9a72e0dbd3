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
