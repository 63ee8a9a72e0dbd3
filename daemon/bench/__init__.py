"""``gaitsync bench NAME``: benchmark scripts that print figures (and JSON).

Each module in BENCHES defines ``add_arguments(parser)`` and ``run(args) -> int``.
Benchmarks state their workload in what they print.
"""
from __future__ import annotations

import importlib

BENCHES = {
    "estimator": ("gaitsync.bench.estimator", "ns per step of the estimators, C vs NumPy"),
    "accuracy": ("gaitsync.bench.accuracy", "phase and derivative accuracy vs baselines"),
    "derivatives": ("gaitsync.bench.derivatives", "velocity / acceleration on walking signals "
                    "(also printed by accuracy)"),
    "bus": ("gaitsync.bench.bus", "userspace CAN hub throughput and latency"),
    "loop": ("gaitsync.bench.loop", "RT loop wake-up latency vs cyclictest"),
    "emulator": ("gaitsync.bench.emulator", "emulator CPU per tick and answer latency"),
    "replay": ("gaitsync.bench.replay", "log replay ticks per second and metrics time"),
}


def register(subparsers) -> None:
    p = subparsers.add_parser("bench", help="run a benchmark and print its figures")
    sub = p.add_subparsers(dest="bench", metavar="NAME", required=True)
    for name, (module, help_text) in BENCHES.items():
        try:
            mod = importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name is not None and module.startswith(exc.name):
                continue
            raise
        bp = sub.add_parser(name, help=help_text)
        bp.add_argument("--json", action="store_true", help="print one JSON object")
        mod.add_arguments(bp)
        bp.set_defaults(func=mod.run)
