"""Where the files the project ships beside its code are: the CAN protocol
(``orthosis.dbc``), the example config, the emulator's fault scenarios, the systemd
unit -- everything in the repository's ``config/``.

In a clone (``make setup``'s editable install) they are read from ``config/`` itself;
an installed wheel (``pip install .``, as on a controller PC) carries a copy as the
data package ``gaitsync/share/`` (pyproject.toml, ``gaitsync.share`` = ``config``).
Code never builds a path from ``__file__`` to ``config/``: that breaks the installed
daemon (``gaitsync config check`` could not find the DBC), which only a
non-editable install shows (tests/vm's HIL guest installs one).
"""
from __future__ import annotations

import pathlib

__all__ = ["SHARE_DIR", "shipped"]


def _share_dir() -> pathlib.Path:
    here = pathlib.Path(__file__).resolve().parent     # daemon/ or site-packages/gaitsync/
    for candidate in (here.parent / "config", here / "share"):
        if (candidate / "orthosis.dbc").is_file():
            return candidate
    raise FileNotFoundError(f"gaitsync's shipped files (orthosis.dbc) are neither in "
                            f"{here.parent / 'config'} nor in {here / 'share'}: broken install")


SHARE_DIR = _share_dir()


def shipped(*parts: str) -> pathlib.Path:
    """The shipped file ``config/PARTS...`` (e.g. ``shipped("scenarios", "nominal.toml")``)."""
    return SHARE_DIR.joinpath(*parts)
