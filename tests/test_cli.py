import re
import subprocess
import sys


def test_help_lists_every_subcommand_with_its_help():
    """`gaitsync --help` lists exactly the commands of gaitsync.cli.COMMANDS, in order,
    each with a help line: none dropped because its module failed to import (build_parser
    skips a module that is not part of the build)."""
    from gaitsync.cli import COMMANDS
    out = subprocess.run([sys.executable, "-m", "gaitsync.cli", "--help"],
                         capture_output=True, text=True, check=True).stdout
    section = out.split("\n  COMMAND\n", 1)[1].split("\n\n", 1)[0]
    listed = re.findall(r"(?m)^    (\S+)  +\S", section)
    assert listed == list(COMMANDS)


def test_unknown_command_is_an_error():
    r = subprocess.run([sys.executable, "-m", "gaitsync.cli", "no-such-command"],
                       capture_output=True, text=True)
    assert r.returncode == 2
    assert "invalid choice" in r.stderr


def test_core_extension_loads():
    from gaitsync._ffi import lib
    assert lib.GS_OK == 0


def test_cli_error_under_python_m_is_one_line(tmp_path):
    # `python -m gaitsync.cli` must turn a subcommand's CliError into one line, exit 2
    r = subprocess.run([sys.executable, "-m", "gaitsync.cli", "estimate", str(tmp_path / "none.csv"),
                        "--time-col", "t", "--signal-col", "s", "-o", str(tmp_path / "o.csv")],
                       capture_output=True, text=True)
    assert r.returncode == 2, r.stderr
    assert r.stderr.startswith("gaitsync: error:") and "Traceback" not in r.stderr
