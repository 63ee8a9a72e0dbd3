"""tune improves the held-out score on emulated walking with speed changes; plots are
non-trivial PNGs; info summarises the run."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from gaitsync.cli import main
from demo_fixtures import dlog, run_logs  # noqa: F401  (fixtures)

PROFILES = [[(0, 0.8), (10, 0.8), (14, 1.2), (22, 1.2), (26, 0.7), (40, 0.7)],
            [(0, 1.1), (8, 1.1), (12, 0.7), (20, 0.7), (24, 1.3), (40, 1.3)],
            [(0, 0.9), (12, 0.9), (15, 1.25), (25, 1.25), (28, 0.8), (40, 0.8)]]


@pytest.fixture(scope="module")
def walks(tmp_path_factory):
    """Three 30 s walks with speed changes (the emulator's wearer curves, different seeds)."""
    from gaitsync.tools.synth import write_synthetic
    root = tmp_path_factory.mktemp("walks")
    return [write_synthetic(root / f"w{i}", 30, seed=10 + i, profile=p, frames=False,
                            truth=False)["log"] for i, p in enumerate(PROFILES)]


def test_tune_improves_held_out_score(walks, tmp_path, capsys):
    from gaitsync.params import EstimatorParams
    out = tmp_path / "tuned.toml"
    rc = main(["tune", *map(str, walks), "--event", "peak", "--budget", "16", "--jobs", "2",
               "--folds", "3", "--warmup", "5", "--json", "-o", str(out)])
    cap = capsys.readouterr()
    assert rc == 0
    res = json.loads(cap.out)
    assert "fold 1/3 [" in cap.err and "16/16" in cap.err          # progress bar on stderr
    assert len(res["folds"]) == 3
    assert all(len(f["held_out"]) == 1 for f in res["folds"])
    cv = res["cv"]
    # held-out files were never seen by the search that produced their parameters: a search
    # that starts at the default keeps or improves the training score, and the held-out
    # score says whether that generalises (here it does; the default, validated on
    # generated walks, leaves less to gain than the papers' gains did)
    assert cv["held_score_tuned"] < cv["held_score_default"]
    assert cv["held_rmse_tuned"] < cv["held_rmse_default"]
    # the file is the estimator params format, every key explicit
    p = EstimatorParams.from_toml(out)
    assert p["phase.event"] == "peak"
    assert p["ao.nu_phi"] == pytest.approx(res["final"]["table"]["ao"]["nu_phi"])
    # and replay --params takes it
    assert main(["log", "replay", str(walks[0]), "--params", str(out), "-o",
                 str(tmp_path / "r.mcap")]) == 0


def test_tune_on_csv_recordings_with_events_files(real_data, tmp_path, capsys):
    from gaitsync import config
    from gaitsync.params import EstimatorParams
    out, cfg = tmp_path / "hip.toml", tmp_path / "daemon.toml"
    files = sorted(str(p) for p in real_data.glob("tum_walk_*.csv"))
    if not files:
        pytest.skip("no tum_walk recordings")
    assert main(["tune", *files, "--budget", "4", "--jobs", "2", "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "cross-validated" in text and out.exists()
    assert main(["tune", *files, "--budget", "4", "--jobs", "2", "--no-cv", "--format",
                 "config", "-o", str(cfg)]) == 0
    # the daemon takes the config form; both give the same C parameters
    conf = config.load(cfg)
    a = config.gait_params(conf["estimator"])
    b = EstimatorParams.from_toml(out).to_cdata()
    assert a.ao.nu_phi == b.ao.nu_phi and a.phase.kp == b.phase.kp


def test_tune_bad_input(tmp_path, capsys):
    bad = tmp_path / "x.csv"
    bad.write_text("a,b\n1,2\n")
    assert main(["tune", str(bad), "-o", str(tmp_path / "o.toml")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "time_s" in err[0]
    assert main(["tune", str(bad), "-o", str(bad)]) == 2
    assert "input file" in capsys.readouterr().err
    assert bad.read_text() == "a,b\n1,2\n"


def test_plot_is_a_non_trivial_png(run_logs, tmp_path):
    from PIL import Image
    out = tmp_path / "run.png"
    args = ["log", "plot", str(run_logs["log"]), "-o", str(out)]
    if run_logs["truth"] is not None:
        args[3:3] = ["--truth", str(run_logs["truth"])]
    assert main(args) == 0
    # bounds against the same figure with its 6 panels empty (axes, titles, labels only):
    # 53 kB, 254 colours, 0.6-1.8 % non-white pixels per panel (measured)
    assert out.stat().st_size > 100_000
    img = np.asarray(Image.open(out).convert("RGB"))
    h, w, _ = img.shape
    assert w >= 1200 and h >= 1000                   # 15 x 13 in at 90 dpi: 1350 x 1170
    colours = {tuple(c) for c in img.reshape(-1, 3)[::7]}
    assert len(colours) > 500
    # every panel has ink: split in 3 x 2 and require non-white pixels in each
    for r in range(3):
        for c in range(2):
            tile = img[r * h // 3:(r + 1) * h // 3, c * w // 2:(c + 1) * w // 2]
            assert (tile.min(axis=2) < 200).mean() > 0.02


def test_info_summarises_the_run(run_logs, dlog, capsys):
    assert main(["log", "info", str(run_logs["log"])]) == 0
    out = capsys.readouterr().out
    # README: duration, channels, strides, states, faults, timing
    for word in ("duration", "/tick", "/can/rx", "strides", "supervisor states", "loop timing",
                 "faults and commands", "dropped records", "sha256"):
        assert word in out
    assert f"{len(dlog.ticks)} ticks" in out
