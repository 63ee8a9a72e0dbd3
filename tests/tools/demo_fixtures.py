"""One short run shared by all tools tests: fixtures imported by each test module
(``from demo_fixtures import ...``; not a conftest.py, whose module name ``conftest``
would shadow other folders' ``from conftest import``), the run cached for the session.

A real demo run (``gaitsync demo --seconds 30 --assist oscillator_impedance,predictive
--out DIR``: daemon + emulator over the userspace bus, leaving the daemon's run.mcap and the
emulator's truth MCAP; one assistance mode per ankle, ``DEMO_MODES``) when this build
has the ``demo`` command; otherwise a synthetic log written through the same log contract
(``gaitsync.tools.synth``: the emulator's walking curves, the C estimator, logschema's
channels), which is also what the replay bench uses.
"""
from __future__ import annotations

import importlib.util
import pathlib
import subprocess
import sys

import pytest

DEMO_SECONDS = 30
DEMO_MODES = ("oscillator_impedance", "predictive")   # left, right (test_torque.py)


def _demo_available() -> bool:
    return importlib.util.find_spec("gaitsync.demo") is not None


_CACHE: dict[str, dict] = {}


@pytest.fixture(scope="session")
def run_logs(tmp_path_factory) -> dict[str, pathlib.Path]:
    if "run" not in _CACHE:
        _CACHE["run"] = _make_run(tmp_path_factory)
    return _CACHE["run"]


def _make_run(tmp_path_factory) -> dict:
    out = tmp_path_factory.mktemp("demo")
    if _demo_available():
        r = subprocess.run([sys.executable, "-m", "gaitsync.cli", "demo", "--seconds",
                            str(DEMO_SECONDS), "--rate", "500", "--assist", ",".join(DEMO_MODES),
                            "--out", str(out)],
                           capture_output=True,
                           text=True, timeout=180)
        assert r.returncode == 0, f"gaitsync demo failed: {r.stderr[-2000:]}"
        logs = sorted(p for p in out.rglob("*.mcap") if "truth" not in p.name)
        truths = sorted(out.rglob("*truth*.mcap"))
        assert logs, f"gaitsync demo left no daemon log in {out}: {list(out.rglob('*'))}"
        return {"log": logs[0], "truth": truths[0] if truths else None, "kind": "demo",
                "out": out, "stdout": r.stdout}
    from gaitsync.tools.synth import write_synthetic
    paths = write_synthetic(out, DEMO_SECONDS, seed=3)
    return {"log": paths["log"], "truth": paths["truth"], "kind": "synthetic"}


@pytest.fixture(scope="session")
def dlog(run_logs):
    from gaitsync.tools.logread import open_log
    if "dlog" not in _CACHE:
        _CACHE["dlog"] = open_log(run_logs["log"], frames=True)
    return _CACHE["dlog"]


@pytest.fixture(scope="session")
def truth(run_logs):
    from gaitsync.tools.logread import open_truth
    if run_logs["truth"] is None:
        pytest.skip("the demo left no truth log")
    if "truth" not in _CACHE:
        _CACHE["truth"] = open_truth(run_logs["truth"])
    return _CACHE["truth"]


@pytest.fixture(scope="session")
def rewrite():
    return rewrite_log


def rewrite_log(src, dst, ticks):
    """Write ``dst``: the log ``src`` with its tick records replaced by ``ticks``, every
    other message, schema, channel and metadata record kept."""
    from gaitsync import logschema as ls
    from gaitsync.mcaplog import McapLog, ReadResult, read_records
    res = ReadResult()
    recs, msgs = read_records(src, set(ls.CDR_TOPICS), None, res)
    with McapLog(dst, metadata=res.metadata, chunk_ms=1e6) as log:
        ch = ls.register_channels(log)
        for topic in ls.CDR_TOPICS:
            r = recs[topic]
            if topic == ls.TOPIC_TICK:
                log.write_records(ch[topic], ticks["t_sched_ns"], ticks)
            else:
                log.write_records(ch[topic], r.log_time, r.data)
        extra = {}
        for topic, t, m in msgs:
            if topic not in ch:
                extra.setdefault(topic, log.channel(topic, "x", {"type": "object"}))
                log.write(extra[topic], t, m)
            else:
                log.write(ch[topic], t, m)
