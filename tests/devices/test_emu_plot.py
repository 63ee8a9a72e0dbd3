"""The plot script draws a PNG of one stride of every signal next to the recordings."""
from __future__ import annotations

import subprocess
import sys


def test_plot_script_writes_png(tmp_path, real_data):
    out = tmp_path / "emu.png"
    r = subprocess.run([sys.executable, "-m", "gaitsync.devices.plot", "-o", str(out),
                        "--real", str(real_data)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 50_000


def test_plot_script_bad_folder(tmp_path):
    r = subprocess.run([sys.executable, "-m", "gaitsync.devices.plot", "-o",
                        str(tmp_path / "x.png"), "--real", str(tmp_path / "nope")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "no such folder" in r.stderr
