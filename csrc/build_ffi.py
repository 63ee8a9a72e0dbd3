"""cffi (API mode) build of the gaitsync C core into ``gaitsync._core``.

The cdef is read from the headers beside this file: every ``gs_*.h`` whose first
lines contain the marker ``GS_CDEF`` is included, ordered so that a header comes
after the headers it ``#include``s. Preprocessor lines are dropped, except
``#define NAME <integer>`` which cffi understands. Types that come from system
headers are declared in ``PRELUDE`` with ``...;`` so that cffi checks their
layout against the real headers at compile time.

Every ``*.c`` file in this folder is compiled into the extension; files under
subfolders (fuzz harnesses, tools) are not.
"""
from __future__ import annotations

import pathlib
import re

from cffi import FFI

HERE = pathlib.Path(__file__).resolve().parent

CFLAGS = ["-std=c11", "-Wall", "-Wextra", "-Werror", "-O2", "-D_GNU_SOURCE"]

PRELUDE = """
typedef uint32_t canid_t;
struct can_frame { canid_t can_id; uint8_t len; uint8_t data[8]; ...; };
typedef struct { ...; } pthread_mutex_t;
typedef int... pthread_t;
"""

_INCLUDE = re.compile(r'^\s*#\s*include\s+"([^"]+)"', re.M)
_INT_DEFINE = re.compile(r"^\s*#\s*define\s+[A-Za-z_]\w*\s+-?(0x[0-9a-fA-F]+|\d+)\s*$")


def cdef_headers() -> list[pathlib.Path]:
    """The marked headers, each after the headers it includes."""
    marked = {p.name: p for p in sorted(HERE.glob("gs_*.h"))
              if "GS_CDEF" in "".join(p.read_text().splitlines(True)[:5])}
    order: list[str] = []
    visiting: set[str] = set()

    def visit(name: str) -> None:
        if name in order or name not in marked:
            return
        if name in visiting:
            raise RuntimeError(f"include cycle through {name}")
        visiting.add(name)
        for dep in _INCLUDE.findall(marked[name].read_text()):
            visit(dep)
        visiting.discard(name)
        order.append(name)

    for name in marked:
        visit(name)
    return [marked[n] for n in order]


def header_cdef(text: str) -> str:
    text = re.sub(r"/\*.*?\*/", "", text, flags=re.S)
    text = re.sub(r"//[^\n]*", "", text)
    lines = []
    for line in text.splitlines():
        if line.lstrip().startswith("#"):
            if _INT_DEFINE.match(line):
                lines.append(line.strip())
            continue
        lines.append(line)
    return "\n".join(lines)


def build_cdef() -> str:
    return PRELUDE + "\n".join(header_cdef(p.read_text()) for p in cdef_headers())


ffibuilder = FFI()
ffibuilder.cdef(build_cdef())
ffibuilder.set_source(
    "gaitsync._core",
    "#include <linux/can.h>\n" + "\n".join(f'#include "{p.name}"' for p in cdef_headers()),
    sources=[str(p.relative_to(HERE.parent)) for p in sorted(HERE.glob("*.c"))],
    # a header's change rebuilds (a constant changed in a header alone was not compiled in)
    depends=[str(p.relative_to(HERE.parent)) for p in sorted(HERE.glob("*.h"))],
    include_dirs=[str(HERE.relative_to(HERE.parent))],
    extra_compile_args=CFLAGS,
    libraries=["m", "pthread"],
)

if __name__ == "__main__":
    ffibuilder.compile(verbose=True)
