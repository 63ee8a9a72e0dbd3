"""Reading a TOML file with the project's two error lines: cannot read / not valid TOML.

Every module that loads a TOML file (daemon config, estimator params, emulator config,
scenarios) calls ``read_toml`` with its own exception class, so a user sees the same
wording whichever file is wrong.
"""
from __future__ import annotations

import os
import pathlib
import tomllib
from typing import Any


def read_toml(path: str | os.PathLike, what: str, error: type[Exception]) -> dict[str, Any]:
    """The parsed document; ``error("PATH: cannot read WHAT (...)")`` or
    ``error("PATH: not valid TOML (...)")`` when it cannot be had."""
    p = pathlib.Path(path)
    try:
        text = p.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else exc
        raise error(f"{p}: cannot read {what} ({reason})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{p}: not valid TOML ({exc})") from None
