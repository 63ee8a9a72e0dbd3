"""gaitsync faultcheck as users run it (a process: hub, emulator and daemon over the
userspace bus, judged from the logs), on two rows; and its retry of rows the machine
spoiled."""
from __future__ import annotations

import json
import subprocess

import pytest

from gaitsync.demo import gaitsync_cmd
from gaitsync.reliability import faultcheck as fc
from gaitsync.reliability.matrix import rows


@pytest.mark.timeout(400)
def test_operator_stop_and_spoof_rows_pass(tmp_path):
    """The operator's stop and frames on the controller's ids at push-off: both safe
    stops, detected within their bounds, in the log, assistance back only after the
    operator's reset and assist on; the table's columns filled in."""
    out = tmp_path / "fc"
    p = subprocess.run(gaitsync_cmd() + ["faultcheck", "--only", "operator_stop,spoof",
                                         "--points", "push_off", "--out", str(out), "--json"],
                       capture_output=True, text=True, timeout=380)
    assert p.returncode in (0, 1), p.stderr[-2000:]
    res = json.loads(p.stdout)
    assert [(r["fault"], r["point"]) for r in res] == [("operator_stop", "push_off"),
                                                       ("spoof", "push_off")]
    for r in res:
        assert r["result"] == "PASS", (r["fault"], r["why"], r.get("retried"))
        assert r["reaction"] == "safe_stop" and r["logged"] and r["back"] == "operator"
        assert r["latency_ms"] <= r["bound_ms"] and r["phase"] == "ok"
    assert p.returncode == 0
    assert json.loads((out / "faultcheck.json").read_text()) == res


def test_a_row_the_machine_spoiled_is_injected_again(monkeypatch, tmp_path):
    """A row whose judge says late_answers is injected again in a new walk (attempt
    folder); its earlier finding is kept; a row that failed on its own is not retried,
    and --retries 0 never retries."""
    calls = []
    by_name = {r.name: r for r in rows()}
    sel = [by_name["hub"], by_name["spoof"]]

    def fake_pass(out, items, seeds, jobs, base, progress, first_seed=1):
        calls.append((out.name, [(r.name, p) for r, p in items], first_seed))
        res = []
        for r, p in items:
            late = r.name == "hub" and len(calls) == 1
            res.append({"fault": r.name, "point": p, "seed": first_seed,
                        "result": "FAIL" if late or r.name == "spoof" else "PASS",
                        "why": "late_answers: stale enc_l" if late else
                        ("detected late" if r.name == "spoof" else ""),
                        "late_answers": late})
        return res
    monkeypatch.setattr(fc, "_matrix_pass", fake_pass)
    res = fc.run_matrix(tmp_path, sel, points=["push_off"], retries=1)
    assert calls[1] == ("attempt2", [("hub", "push_off")], 1)
    hub = next(r for r in res if r["fault"] == "hub")
    assert hub["result"] == "PASS" and hub["attempts"] == 2
    assert hub["retried"] == ["late_answers: stale enc_l"]
    spoof = next(r for r in res if r["fault"] == "spoof")
    assert spoof["result"] == "FAIL" and "attempts" not in spoof
    calls.clear()
    res = fc.run_matrix(tmp_path, sel, points=["push_off"], retries=0)
    assert len(calls) == 1
    assert next(r for r in res if r["fault"] == "hub")["result"] == "FAIL"
