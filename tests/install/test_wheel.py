"""The project as a controller PC installs it: a wheel (``pip install .``), not the
editable install of a clone. Its shipped files (config/: the DBC, the example config,
the scenarios, the unit) travel inside it as ``gaitsync/share`` and are found there
(``gaitsync.paths``); nothing may reach for the source tree's ``config/``.

tests/vm's HIL guest installs such a wheel on a Debian root under systemd; this is the
quick check of the same thing here (~10 s: one wheel build, no dependency install).
"""
from __future__ import annotations

import pathlib
import subprocess
import sys
import zipfile

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def unpacked_wheel(tmp_path_factory) -> pathlib.Path:
    out = tmp_path_factory.mktemp("wheel")
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps",
                        "--no-build-isolation", "-w", str(out), str(ROOT)],
                       capture_output=True, text=True, timeout=300, check=False)
    assert r.returncode == 0, r.stderr[-2000:]
    (wheel,) = out.glob("gaitsync-*.whl")
    site = out / "site"
    with zipfile.ZipFile(wheel) as z:
        z.extractall(site)
    return site


def _gaitsync(site: pathlib.Path, *args: str) -> subprocess.CompletedProcess:
    """The CLI imported from the unpacked wheel (first on sys.path), run from a folder
    that is not the clone, so nothing can find config/ by accident."""
    code = ("import sys; sys.path.insert(0, sys.argv.pop(1)); import gaitsync.paths as p; "
            "print('share', p.SHARE_DIR, file=sys.stderr); from gaitsync.cli import main; "
            "sys.exit(main())")
    return subprocess.run([sys.executable, "-c", code, str(site), *args], capture_output=True,
                          text=True, timeout=60, cwd=site, check=False)


def test_the_wheel_carries_every_shipped_file(unpacked_wheel):
    share = unpacked_wheel / "gaitsync" / "share"
    want = {p.relative_to(ROOT / "config") for p in (ROOT / "config").rglob("*")
            if p.is_file() and p.suffix in (".dbc", ".toml", ".service", ".rules", ".json", ".md")}
    got = {p.relative_to(share) for p in share.rglob("*") if p.is_file()}
    assert want and want <= got, f"missing from the wheel: {sorted(map(str, want - got))}"


def test_the_installed_daemon_checks_a_config_and_lists_scenarios(unpacked_wheel):
    r = _gaitsync(unpacked_wheel, "config", "check", str(ROOT / "config" / "gaitsync.toml"))
    assert r.returncode == 0, r.stderr[-2000:]
    assert f"share {unpacked_wheel / 'gaitsync' / 'share'}" in r.stderr   # not the clone's
    r = _gaitsync(unpacked_wheel, "emulate", "--list-scenarios")
    assert r.returncode == 0 and "nominal" in r.stdout.split(), r.stdout + r.stderr
