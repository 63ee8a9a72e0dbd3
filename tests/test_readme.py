"""What README.md and the Makefile tell a user to type or to open exists: every
``gaitsync ...`` command line they show parses with the real command line parser (every
subcommand and option spelled as it is), and every repository path they name is there."""
from __future__ import annotations

import glob
import pathlib
import re
import shlex

import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent
README = (ROOT / "README.md").read_text()
MAKEFILE = (ROOT / "Makefile").read_text()
TOP = ("csrc", "daemon", "devices", "tools", "config", "tests")


def _command_lines() -> list[str]:
    """``gaitsync ...`` in the README's code blocks and inline code and in Makefile recipes;
    ``a | b | c`` alternatives of one subcommand each become a line."""
    lines = re.findall(r"(?m)^    (gaitsync .*)$", README)
    lines += re.findall(r"`(gaitsync [^`]*)`", README)
    lines += [f"gaitsync {m}" for m in re.findall(r"(?m)^\t\$\(VENV\)/bin/gaitsync (.*)$",
                                                  MAKEFILE)]
    out = []
    for line in lines:
        line = re.sub(r"\s+#.*$", "", line).rstrip(" &")
        first, *alts = [part.strip() for part in line.split(" | ")]
        out.append(first)
        words = first.split()
        out += [" ".join(words[:2] + alt.split()) for alt in alts]   # gaitsync ctl <alt>
    return sorted(set(out))


COMMAND_LINES = _command_lines()


def test_the_readme_shows_commands():
    assert len(COMMAND_LINES) > 25
    assert "gaitsync ctl stop" in COMMAND_LINES and "gaitsync bench accuracy" in COMMAND_LINES


@pytest.mark.parametrize("line", COMMAND_LINES)
def test_every_command_line_shown_parses(line, capsys):
    from gaitsync.cli import build_parser
    argv = shlex.split(line)[1:]
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:
        if exc.code == 0 and "--help" in argv:          # a help line: it printed its help
            assert "usage: gaitsync" in capsys.readouterr().out
            return
        err = capsys.readouterr().err.strip().splitlines()
        pytest.fail(f"{line!r}: {err[-1] if err else f'exit {exc.code}'}")
    assert getattr(args, "func", None), f"{line!r} names no command that runs"


def _named_paths() -> list[str]:
    """Repository paths in the README's inline code and the Makefile's comments, e.g.
    `csrc/gs_loop.c`, `config/scenarios/*.toml`, `csrc/gs_orthosis.{h,c}`; and the C
    modules the README's layout table names (`gs_ao`, `gs_can*`)."""
    spans = re.findall(r"`([^`\s]+)`", README)
    spans += re.findall(r"(?m)^#.*?((?:%s)/[\w./{},*-]+)" % "|".join(TOP), MAKEFILE)
    paths = [s.rstrip(".,:;") for s in spans if s.split("/", 1)[0] in TOP and "/" in s]
    csrc_row = re.search(r"(?m)^\| `csrc/`.*$", README).group(0)
    paths += [f"csrc/{m}.c" for m in re.findall(r"`(gs_\w+\*?)`", csrc_row)]
    out = []
    for p in paths:
        m = re.fullmatch(r"(.*)\{(.*)\}(.*)", p)
        out += [m.group(1) + alt + m.group(3) for alt in m.group(2).split(",")] if m else [p]
    return sorted(set(out))


NAMED_PATHS = _named_paths()


def test_the_readme_names_paths():
    assert len(NAMED_PATHS) > 20 and "csrc/gs_loop.c" in NAMED_PATHS


@pytest.mark.parametrize("path", NAMED_PATHS)
def test_every_path_named_exists(path):
    assert glob.glob(str(ROOT / path)), f"{path} does not exist"
