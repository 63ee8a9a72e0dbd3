"""The config loader and ``gaitsync config check``, fuzzed (hypothesis): any document
-- valid TOML with the schema's sections and keys holding values of any type, unknown
keys, or text that is not TOML at all -- is either a config or a ConfigError of one
line naming what is wrong; never another exception, never a crash; config check exits
0 or 2 with one line on stderr."""
from __future__ import annotations

import math
import subprocess
import sys

import pytest
import tomli_w
from budget import fuzz_settings
from hypothesis import example, given
from hypothesis import strategies as st

from gaitsync import config as cf

SECTIONS = {k: v for k, v in cf.DEFAULTS.items() if isinstance(v, dict)}

scalars = st.one_of(
    st.booleans(), st.integers(min_value=-2**63, max_value=2**63 - 1),
    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=20),
    st.sampled_from([0, 1, -1, 0.0, 1e308, -1e-308, "", "0660", "0666", "unix:/x", "left"]))
values = st.recursive(scalars, lambda inner: st.one_of(
    st.lists(inner, max_size=20), st.dictionaries(st.text(max_size=8), inner, max_size=4)),
    max_leaves=24)


@st.composite
def documents(draw):
    doc: dict = {}
    for section in draw(st.lists(st.sampled_from(sorted(SECTIONS) + ["colour", "emulator"]),
                                 max_size=5, unique=True)):
        keys = sorted(k for k, v in SECTIONS.get(section, {}).items())
        table = {}
        for key in draw(st.lists(st.sampled_from(keys + ["bogus", "x.y"]) if keys
                                 else st.text(min_size=1, max_size=6), max_size=6,
                                 unique=True)):
            table[key] = draw(values)
        doc[section] = table
    return doc


def _check_error(exc: cf.ConfigError) -> None:
    msg = str(exc)
    assert msg and "\n" not in msg, repr(msg)


@fuzz_settings(150)
@given(documents())
@example({"loop": {"rate_hz": math.nan}})
@example({"supervisor": {"fade_s": -0.0}})
@example({"control": {"group": "no-such-group-here"}})
@example({"logging": {"backlog_mb": 1e308}})
@example({"assist": {}, "emulator": {"\n": False}})   # found: a key with a newline in it
                                                       # made a two-line error
def test_any_document_is_a_config_or_one_line_error(doc):
    try:
        text = tomli_w.dumps(doc)
    except (TypeError, ValueError):
        return                        # not representable in TOML (e.g. NaN inside keys)
    try:
        cf.loads(text)
    except cf.ConfigError as exc:
        _check_error(exc)


@fuzz_settings(150)
@given(st.one_of(st.binary(max_size=200).map(lambda b: b.decode("latin-1")),
                 st.text(max_size=200),
                 st.sampled_from(["[loop\nrate_hz = 1", "a = [1, 'x']", "[[assist]]\n",
                                  "loop = 3\n[loop]\n", "\x00", "[loop]\nrate_hz = 1e999"])))
def test_any_text_is_a_config_or_one_line_error(text):
    try:
        cf.loads(text)
    except cf.ConfigError as exc:
        _check_error(exc)


@pytest.mark.timeout(120)
def test_config_check_cli_on_fuzzed_files(tmp_path):
    """The command itself on a handful of generated files: exit 0 or 2, one line."""
    gen = [tomli_w.dumps({"loop": {"rate_hz": 0}}), "[loop\n", "[supervisor]\nfade_s = 'x'\n"]
    for i, text in enumerate(gen):
        p = tmp_path / f"c{i}.toml"
        p.write_text(text)
        r = subprocess.run([sys.executable, "-m", "gaitsync.cli", "config", "check", str(p)],
                           capture_output=True, text=True, timeout=60)
        assert r.returncode in (0, 2), r.stderr
        if r.returncode == 2:
            lines = r.stderr.strip().splitlines()
            assert len(lines) == 1 and lines[0].startswith("gaitsync: error: "), r.stderr
