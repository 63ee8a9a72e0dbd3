"""The ``gaitsync`` command line: one entry point, one subcommand per module.

Each module named in COMMANDS defines ``register(subparsers)``, which adds its
parser and sets ``func`` (called with the parsed args, returns the exit code).
Modules keep heavy imports (numpy, cantools, the C core) inside their functions,
so that ``gaitsync --help`` stays fast.
"""
from __future__ import annotations

import argparse
import importlib
import os
import sys

# subcommand -> module defining register(subparsers)
COMMANDS = {
    "estimate": "gaitsync.estimate",
    "bus": "gaitsync.bus.hub",
    "emulate": "gaitsync.devices.cli",
    "run": "gaitsync.run",
    "config": "gaitsync.config",
    "ctl": "gaitsync.ctl",
    "demo": "gaitsync.demo",
    "log": "gaitsync.tools.log",
    "tune": "gaitsync.tools.tune",
    "bench": "gaitsync.bench",
    "faultcheck": "gaitsync.reliability.faultcheck",
    "soak": "gaitsync.reliability.soak",
    "durability": "gaitsync.reliability.durability",
}


class CliError(Exception):
    """A user error: printed as one line 'gaitsync: error: ...', exit code 2."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="gaitsync",
        description="Real-time controller daemon for powered lower-limb orthoses.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, module in COMMANDS.items():
        try:
            mod = importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name is not None and module.startswith(exc.name):
                continue  # that subcommand is not part of this build
            raise
        mod.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except CliError as exc:
        print(f"gaitsync: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        # the reader went away (``gaitsync log info F | head``): not an error of ours;
        # point stdout at /dev/null so the interpreter's final flush stays quiet
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    # Run the package's own module, not this __main__ copy: subcommands raise
    # gaitsync.cli.CliError, which is a different class from __main__.CliError.
    from gaitsync.cli import main as _main
    sys.exit(_main())
