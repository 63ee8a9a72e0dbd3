"""Estimator parameter files and the `gaitsync estimate` command."""
from __future__ import annotations

import csv
import math
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from gaitsync.cli import main
from gaitsync.params import SCHEMA, EstimatorParams, ParamError, render_example

ROOT = pathlib.Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "config" / "estimator.example.toml"


def test_example_file_documents_every_key_and_is_in_sync():
    assert EXAMPLE.read_text() == render_example(), \
        "regenerate config/estimator.example.toml with gaitsync.params.render_example()"
    text = EXAMPLE.read_text()
    for section, keys in SCHEMA.items():
        assert f"[{section}]" in text
        for key in keys:
            assert f"\n{key} = " in text, f"{section}.{key} missing from the example"
    assert EstimatorParams.from_toml(EXAMPLE).values == EstimatorParams().values


def test_presets_are_the_papers():
    y = EstimatorParams({"preset": "yan2017-hip"}).values
    assert (y["ao"]["harmonics"], y["ao"]["nu_phi"], y["ao"]["nu_omega"], y["ao"]["eta"]) == \
        (3, 1.0, 1.0, 0.4)                                   # Yan 2017 2.2.1, hip
    assert y["ao"]["normalize"] is True
    assert (y["phase"]["rho"], y["phase"]["kp"], y["phase"]["kp_first"]) == (0.7, 0.5, 0.5)
    assert (y["phase"]["fit_periods"], y["phase"]["peak_hyst"]) == (0.0, 0.003)  # running max
    assert (y["phase"]["gate_events"], y["gait"]["reseed_ratio"], y["gait"]["still_ratio"]) \
        == (False, 0.0, 0.0)                                 # none of the project's additions
    v = EstimatorParams({"preset": "yan2017-vgrf"}).values
    assert (v["ao"]["harmonics"], v["ao"]["nu_phi"], v["ao"]["eta"]) == (5, 4.0, 1.6)
    assert v["phase"]["event"] == "heel-strike" and v["phase"]["hs_relative"] is False
    r = EstimatorParams({"preset": "ronsse2013"}).values
    assert (r["ao"]["harmonics"], r["ao"]["nu_phi"], r["ao"]["eta"], r["kernel"]["width_h"]) == \
        (6, 6.0, 0.25, 36.0)
    assert r["ao"]["normalize"] is False
    lz = EstimatorParams({"preset": "lintzen"}).values
    assert (lz["ao"]["harmonics"], lz["ao"]["nu_phi"], lz["kernel"]["width_h"]) == (10, 17.0, 144.0)
    assert (lz["kernel"]["n_kernels"], lz["kernel"]["lambda"]) == (90, 0.9995)


def test_the_default_is_the_hip_preset_and_keys_override_a_preset():
    assert EstimatorParams().values == EstimatorParams({"preset": "gaitsync-hip"}).values
    p = EstimatorParams({"preset": "yan2017-hip", "ao": {"eta": 2.0}})
    assert (p["ao.eta"], p["ao.harmonics"]) == (2.0, 3)
    with pytest.raises(ParamError, match="preset: expected one of"):
        EstimatorParams({"preset": "yan2018"})


@pytest.mark.parametrize("doc,msg", [
    ({"ao": {"nu_phii": 1.0}}, "ao.nu_phii: unknown key"),
    ({"aoo": {}}, "aoo: unknown section"),
    ({"ao": {"harmonics": 2.5}}, "ao.harmonics: expected an integer"),
    ({"ao": {"harmonics": 99}}, "ao.harmonics: must be <= 16"),
    ({"ao": {"eta": "fast"}}, "ao.eta: expected a number"),
    ({"ao": {"normalize": 1}}, "ao.normalize: expected true or false"),
    ({"kernel": {"lambda": 0.0}}, "kernel.lambda: must be > 0"),
    ({"phase": {"event": "toe-off"}}, "phase.event: expected one of"),
    ({"ao": {"omega_min": 9.0, "omega_max": 8.0}}, "ao.omega_min must be < ao.omega_max"),
    ({"ao": "fast"}, "ao: expected a table"),
])
def test_bad_values_name_the_key(doc, msg):
    with pytest.raises(ParamError, match=msg.replace("(", r"\(")):
        EstimatorParams(doc)


def test_where_prefix_and_toml_errors(tmp_path):
    with pytest.raises(ParamError, match=r"^estimator\.ao\.eta: must be >= 0"):
        EstimatorParams.from_dict({"ao": {"eta": -1.0}}, where="estimator")
    bad = tmp_path / "p.toml"
    bad.write_text("[ao\nnu_phi = 1\n")
    with pytest.raises(ParamError, match="not valid TOML"):
        EstimatorParams.from_toml(bad)
    bad.write_text("[kernel]\nwidth_h = -1.0\n")
    with pytest.raises(ParamError, match=r"p\.toml: kernel\.width_h: must be > 0"):
        EstimatorParams.from_toml(bad)


def test_round_trip_and_c_struct(tmp_path):
    p = EstimatorParams({"ao": {"preset": "lintzen", "eta": 0.5}, "phase": {"event": "none"}})
    f = tmp_path / "rt.toml"
    f.write_text(p.to_toml())
    q = EstimatorParams.from_toml(f)
    assert q.values == p.values
    c = q.to_cdata()
    assert (c.ao.harmonics, c.ao.eta, c.phase.event_mode) == (10, 0.5, 0)


def write_csv(path, header, rows):
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(rows)


def test_estimate_on_recorded_walk(real_data, tmp_path):
    out = tmp_path / "out.csv"
    rc = main(["estimate", str(real_data / "tum_walk_4.csv"), "--time-col", "time_s",
               "--signal-col", "thigh_angle_L_deg", "--units", "deg", "--params",
               str(ROOT / "config" / "estimator.hip-tuned.toml"), "-o", str(out)])
    assert rc == 0
    data = np.genfromtxt(out, delimiter=",", names=True)
    for col in ("t", "theta", "theta_hat", "dtheta", "ddtheta", "omega", "phase",
                "phase_lenzi", "phase_ferris", "event"):
        assert col in data.dtype.names
    dt = np.diff(data["t"])
    assert np.allclose(dt, 1e-3, atol=1e-9)                 # held at the 1 kHz tick grid
    assert 50 <= data["event"].sum() <= 62
    assert np.all((data["phase"] >= 0) & (data["phase"] < 2 * math.pi))
    # input held sample-and-hold: every tick value is one of the recorded samples (in rad)
    rec = np.deg2rad(np.genfromtxt(real_data / "tum_walk_4.csv", delimiter=",",
                                   names=True)["thigh_angle_L_deg"])
    assert np.isin(data["theta"][::500], rec).all()


def test_estimate_insole_heel_strike_with_rate(real_data, tmp_path):
    out = tmp_path / "out.csv"
    vgrf = tmp_path / "vgrf.toml"
    vgrf.write_text('[ao]\npreset = "yan_vgrf"\n[gait]\namp_min = 20.0\n')
    rc = main(["estimate", str(real_data / "GaCo01_01.csv"), "--time-col", "time_s",
               "--signal-col", "Ftot_L_N", "--units", "raw", "--event", "heel-strike",
               "--params", str(vgrf), "--rate", "500", "-o", str(out)])
    assert rc == 0
    data = np.genfromtxt(out, delimiter=",", names=True)
    assert np.allclose(np.diff(data["t"]), 2e-3, atol=1e-9)
    assert 85 <= data["event"].sum() <= 105                  # 93 left heel strikes in the file


def test_estimate_preset_and_the_default_per_event(real_data, tmp_path):
    """--preset picks a named configuration; without one, heel strikes on the oscillators'
    own signal (a force) get gaitsync-vgrf, whose amplitude floor is in N."""
    outs = {}
    for name, extra in (("paper", ["--preset", "yan2017-vgrf"]), ("default", [])):
        outs[name] = tmp_path / f"{name}.csv"
        rc = main(["estimate", str(real_data / "GaCo01_01.csv"), "--time-col", "time_s",
                   "--signal-col", "Ftot_L_N", "--units", "raw", "--event", "heel-strike",
                   *extra, "--all-columns", "-o", str(outs[name])])
        assert rc == 0
    a = np.genfromtxt(outs["paper"], delimiter=",", names=True)
    b = np.genfromtxt(outs["default"], delimiter=",", names=True)
    assert 85 <= a["event"].sum() <= 105 and 85 <= b["event"].sum() <= 105  # 93 in the file
    assert not np.allclose(a["omega"], b["omega"])          # two configurations, really


def run_cli(*args):
    exe = pathlib.Path(sys.executable).parent / "gaitsync"     # the console entry point
    r = subprocess.run([str(exe), "estimate", *args],
                       capture_output=True, text=True, timeout=60)
    return r.returncode, r.stdout, r.stderr


@pytest.mark.parametrize("case", ["missing_col", "non_numeric", "non_monotonic", "unknown_key",
                                  "no_file", "empty", "unknown_preset"])
def test_estimate_bad_input_is_one_clear_line(tmp_path, case):
    f = tmp_path / "in.csv"
    write_csv(f, ["t", "angle"], [[0.0, 0.1], [0.01, 0.2], [0.02, 0.15]])
    extra = []
    expect = ""
    if case == "missing_col":
        args = [str(f), "--time-col", "t", "--signal-col", "knee"]
        expect = "no column 'knee'"
    elif case == "non_numeric":
        write_csv(f, ["t", "angle"], [[0.0, 0.1], [0.01, "abc"]])
        args = [str(f), "--time-col", "t", "--signal-col", "angle"]
        expect = "line 3, column 'angle': not a number: 'abc'"
    elif case == "non_monotonic":
        write_csv(f, ["t", "angle"], [[0.0, 0.1], [0.02, 0.2], [0.01, 0.3]])
        args = [str(f), "--time-col", "t", "--signal-col", "angle"]
        expect = "time column 't' is not increasing at data row 3"
    elif case == "unknown_key":
        p = tmp_path / "p.toml"
        p.write_text("[ao]\nspeed = 3\n")
        args = [str(f), "--time-col", "t", "--signal-col", "angle", "--params", str(p)]
        expect = "ao.speed: unknown key"
    elif case == "unknown_preset":
        args = [str(f), "--time-col", "t", "--signal-col", "angle", "--preset", "yan2018"]
        expect = "--preset yan2018: unknown (known: yan2017-hip"
    elif case == "no_file":
        args = [str(tmp_path / "nope.csv"), "--time-col", "t", "--signal-col", "angle"]
        expect = "cannot open"
    else:
        f.write_text("")
        args = [str(f), "--time-col", "t", "--signal-col", "angle"]
        expect = "empty file"
    out = tmp_path / "out.csv"
    rc, so, se = run_cli(*args, *extra, "-o", str(out))
    assert rc == 2
    lines = se.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("gaitsync: error: "), se
    assert expect in lines[0]
    assert not out.exists()
