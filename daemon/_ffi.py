"""The only module that touches the cffi ``ffi`` and ``lib`` objects directly.

Everything else imports ``ffi``, ``lib`` and ``check`` from here, so that error
codes become exceptions in one place.
"""
from __future__ import annotations

from gaitsync._core import ffi, lib  # type: ignore[import-not-found]

__all__ = ["ffi", "lib", "check", "GsError", "ERROR_NAMES"]

ERROR_NAMES = {
    0: "GS_OK",
    -1: "GS_E_PARAM",
    -2: "GS_E_RANGE",
    -3: "GS_E_AGAIN",
    -4: "GS_E_IO",
    -5: "GS_E_URL",
    -6: "GS_E_CLOSED",
    -7: "GS_E_FRAME",
    -8: "GS_E_STATE",
}


class GsError(RuntimeError):
    """A C call returned a negative gs_err_t."""

    def __init__(self, code: int, what: str):
        self.code = code
        super().__init__(f"{what}: {ERROR_NAMES.get(code, code)}")


def check(rc: int, what: str) -> int:
    """Raise GsError for a negative return code; pass other values through."""
    if rc < 0:
        raise GsError(rc, what)
    return rc
