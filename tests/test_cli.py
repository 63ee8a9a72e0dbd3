import subprocess
import sys


def test_help_lists_subcommands():
    out = subprocess.run([sys.executable, "-m", "gaitsync.cli", "--help"],
                         capture_output=True, text=True, check=True).stdout
    assert "COMMAND" in out


def test_unknown_command_is_an_error():
    r = subprocess.run([sys.executable, "-m", "gaitsync.cli", "no-such-command"],
                       capture_output=True, text=True)
    assert r.returncode == 2
    assert "invalid choice" in r.stderr


def test_core_extension_loads():
    from gaitsync._ffi import lib
    assert lib.GS_OK == 0
