"""Config validation: the example is good; every kind of bad config is refused with
one line naming the key, before anything moves (CLI exit 2)."""
from __future__ import annotations

import pathlib
import subprocess
import sys

import pytest

from gaitsync import config as cf

ROOT = pathlib.Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "config" / "gaitsync.toml"
GAITSYNC = str(pathlib.Path(sys.executable).with_name("gaitsync"))


def test_example_is_valid_and_fills_defaults():
    conf = cf.load(EXAMPLE)
    assert conf["loop"]["rate_hz"] == 1000
    assert conf["supervisor"]["est_ms"] == 200
    assert conf.joint_assist("left")["mode"] == "oscillator_impedance"
    assert cf.bus_load(conf.data) == pytest.approx(0.5517, abs=1e-4)   # BUS_BUDGET.md: 55.2 %
    assert len(conf.sha256) == 64


def test_emulator_section_is_accepted_and_checked_by_the_emulator():
    """[emulator] belongs to gaitsync emulate: accepted in the daemon's file, kept in its
    text for the emulator, and validated by the emulator's schema (a typo is an error)."""
    text = "[emulator]\ntruth_every = 5\n"
    conf = cf.loads(text)
    assert conf.text == text and "emulator" not in conf.data
    with pytest.raises(cf.ConfigError, match="truth_evry"):
        cf.loads("[emulator]\ntruth_evry = 5\n")


@pytest.mark.parametrize("newline", ["\n", "\r\n"])
def test_sha256_is_the_config_files_own(tmp_path, newline):
    """README: the config and its sha256 are log metadata. The sha256 is the file's, as
    `sha256sum FILE` prints it (CRLF line ends and UTF-8 comments included), and the text
    is the file's exactly, so the two recompute from each other."""
    import hashlib
    path = tmp_path / "gaitsync.toml"
    data = EXAMPLE.read_text().replace("\n", newline).encode() + "# gepr\u00fcft\n".encode()
    path.write_bytes(data)
    conf = cf.load(path)
    assert conf.sha256 == hashlib.sha256(data).hexdigest()
    assert conf.text.encode() == data


def test_empty_file_is_all_defaults():
    """README: every key optional; the loop runs at 1 kHz by default. The example says
    "what is left out takes the default shown here": so it is, but for the keys it marks
    as the example's own (the ankle's pull_sign and push-off profile, the estimator's
    presets)."""
    conf, example = cf.loads(""), cf.load(EXAMPLE)
    assert conf["assist"]["joints"] == ["left", "right"]
    assert conf["loop"]["rate_hz"] == 1000
    for table in ("bus", "loop", "hardware", "supervisor", "logging", "control"):
        assert conf[table] == example[table], table
    own = {"pull_sign", "profile_nm", "left", "right"}      # left/right: resolved per joint
    assert {k: v for k, v in conf["assist"].items() if k not in own} == \
        {k: v for k, v in example["assist"].items() if k not in own}
    text = EXAMPLE.read_text()
    assert "pull_sign = -1.0" in text and "default +1" in text


def test_joint_override():
    conf = cf.loads("[assist.right]\ntau_max_nm = 20.0\nmode = 'phase_profile'\n")
    assert conf.joint_assist("right")["tau_max_nm"] == 20.0
    assert conf.joint_assist("left")["tau_max_nm"] == 40.0
    assert cf.assist_params(conf, "right").mode == 1


@pytest.mark.parametrize("text, key, words", [
    ("[loop]\nrate_hz = 'fast'\n", "loop.rate_hz", "expected an integer"),
    ("[supervisor]\ncolour = 1\n", "supervisor.colour", "unknown key"),
    ("[bogus]\n", "bogus", "unknown key"),
    ("[supervisor]\nfade_s = 0\n", "supervisor.fade_s", "must be > 0"),
    ("[supervisor]\nramp_s = 0.0\n", "supervisor.ramp_s", "must be > 0"),
    ("[supervisor]\nhb_timeout_ms = 100\n", "supervisor.hb_timeout_ms", "producer period"),
    ("[supervisor]\ntrack_ratio = 0.0\n", "supervisor.track_ratio", "must be > 0"),
    ("[supervisor]\nresume_after_stop = 1\n", "supervisor.resume_after_stop", "expected true or false"),
    ("[supervisor]\ntrack_window_ms = 5\n", "supervisor.track_window_ms", "8 blocks"),
    ("[assist]\ntau_max_nm = 120.0\n", "assist.tau_max_nm", "above hardware.tau_max_nm"),
    ("[assist.left]\nforce_max_n = 5000.0\n", "assist.left.force_max_n", "above hardware"),
    ("[hardware]\nforce_max_n = 9000.0\n", "hardware.force_max_n", "load cell"),
    ("[bus]\ninsole_sync_divider = 1\n", "bus.insole_sync_divider", "exceeds bus.budget_limit"),
    ("[bus]\nurl = 'tcp:1.2.3.4'\n", "bus.url", "unknown transport"),
    ("[bus]\nurl = 'virtual:ch0'\n", "bus.url", "the C core cannot open python-can's virtual bus"),
    ("[nodes]\nenc_l = 0x12\n", "nodes", "same as"),
    ("[nodes]\nknee = 3\n", "nodes", "unknown node role"),
    ("[assist]\nmode = 'magic'\n", "assist.mode", "expected one of"),
    ("[assist]\nlevel = 2.0\n", "assist.level", "must be <="),
    ("[assist]\nstand_fade_s = 0.0\n", "assist.stand_fade_s", "must be > 0"),
    ("[assist]\nk_nm_rad = [1.0, 2.0]\n", "assist.k_nm_rad", "values, profile_nm has"),
    ("[logging]\nchunk_ms = 500\n", "logging.chunk_ms", "100 ms"),
    ("[control]\nmode = '0666'\n", "control.mode", "others must have no access"),
    ("[loop]\nring_ticks = 1000\n", "loop.ring_ticks", "power of two"),
    ("[loop]\nring_ticks = 16384\n", "loop.ring_ticks", "64..8192"),
    ("[loop]\ncpu = -2\n", "loop.cpu", ">= -1"),
    ("[loop]\nphase_us = 1000\n", "loop.phase_us", "below the tick period"),
    ("[loop]\nrate_hz = 500\nphase_us = -3\n", "loop.phase_us", ">= -1"),
    ("[loop]\ncpu_dma_latency_us = -2\n", "loop.cpu_dma_latency_us", ">= -1"),
    ("[loop]\ncpu_dma_latency_us = 'low'\n", "loop.cpu_dma_latency_us", "expected an integer"),
    ("[estimator.bogus]\nx = 1\n", "estimator.bogus", "unknown section"),
    ("[estimator.ao]\nharmonics = 'three'\n", "estimator.ao.harmonics", "expected"),
    ("[estimator.ao]\nharmonics = 99\n", "estimator.ao.harmonics", "99"),
    ("[supervisor]\nomega_max_rad_s = 1.0\n", "supervisor.omega_max_rad_s", "above"),
    ("[loop\n", "<string>", "not valid TOML"),
    ("[emulator]\ntruth_every = 'x'\n", "emulator.truth_every", "expected an integer"),
])
def test_bad_config_names_the_key(text, key, words):
    with pytest.raises(cf.ConfigError) as exc:
        cf.loads(text)
    msg = str(exc.value)
    assert msg.startswith(key), msg
    assert words in msg, msg
    assert "\n" not in msg


def test_cli_check(tmp_path):
    ok = subprocess.run([GAITSYNC, "config", "check", str(EXAMPLE)],
                        capture_output=True, text=True)
    assert ok.returncode == 0 and "OK" in ok.stdout and "55.2 %" in ok.stdout
    bad = tmp_path / "bad.toml"
    bad.write_text("[supervisor]\nfade_s = 0\n")
    r = subprocess.run([GAITSYNC, "config", "check", str(bad)],
                       capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        "gaitsync: error: supervisor.fade_s = 0.0: must be > 0.0 (a fade needs time to be smooth)"]
    missing = subprocess.run([GAITSYNC, "config", "check",
                              str(tmp_path / "nope.toml")], capture_output=True, text=True)
    assert missing.returncode == 2 and "cannot read" in missing.stderr


def test_a_file_that_is_not_utf8_is_one_line_naming_it(tmp_path):
    path = tmp_path / "latin1.toml"
    path.write_bytes("# gepr\u00fcft\n[loop]\nrate_hz = 1000\n".encode("latin-1"))
    with pytest.raises(cf.ConfigError) as e:
        cf.load(path)
    assert str(e.value) == f"{path}: not UTF-8 (TOML files are): byte 6"
