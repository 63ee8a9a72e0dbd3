"""``gaitsync bench replay``: log replay speed and metrics time on a synthetic long log.

Workload: a synthetic daemon log (``gaitsync.tools.synth``: the emulator's walking curves
with speed changes, 2 joints, the default config's estimator, ``/tick`` plus 3 CAN frames a tick) of
``--seconds`` at 1 kHz (default one hour = 3.6 M ticks), written once to a temporary
folder. Then, ``--repeats`` times: read it (``open_log``), replay the estimator inputs
through the C estimator bit-exact check (``gaitsync log replay --check``'s code), and
compute ``gaitsync log metrics`` (no truth). Prints the medians: replay ticks per second
(estimator only, and including the read), and the metrics time.
"""
from __future__ import annotations

import json
import statistics
import tempfile
import time


def add_arguments(parser) -> None:
    parser.add_argument("--seconds", type=float, default=3600.0,
                        help="length of the synthetic log at 1 kHz (default 3600)")
    parser.add_argument("--repeats", type=int, default=3)


def run(args) -> int:
    from gaitsync.tools.logread import open_log
    from gaitsync.tools.metrics import log_metrics
    from gaitsync.tools.replay import check
    from gaitsync.tools.synth import write_synthetic
    res: dict[str, list[float]] = {"read_s": [], "replay_s": [], "metrics_s": []}
    with tempfile.TemporaryDirectory(prefix="gs-bench-replay-") as tmp:
        t0 = time.perf_counter()
        paths = write_synthetic(tmp, args.seconds, truth=False, chunk_ticks=50)
        gen_s = time.perf_counter() - t0
        n = 0
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            dlog = open_log(paths["log"])
            t1 = time.perf_counter()
            mm, n = check(dlog)
            t2 = time.perf_counter()
            if mm is not None:
                print(f"replay check failed on the synthetic log: {mm}")
                return 1
            log_metrics(dlog)
            t3 = time.perf_counter()
            res["read_s"].append(t1 - t0)
            res["replay_s"].append(t2 - t1)
            res["metrics_s"].append(t3 - t2)
            del dlog
        size = paths["log"].stat().st_size
    med = {k: statistics.median(v) for k, v in res.items()}
    out = {
        "workload": f"synthetic daemon log, {args.seconds:g} s at 1 kHz = {n} ticks x 2 joints, "
                    f"with /tick and 3 CAN frames a tick (SYNC, 2 encoders), chunks closed every "
                    f"50 ticks like the daemon's 50 ms, {size / 1e6:.0f} MB; "
                    f"medians of {args.repeats} runs",
        "ticks": n, "generate_s": gen_s, **med,
        "replay_ticks_per_s": n / med["replay_s"],
        "replay_with_read_ticks_per_s": n / (med["replay_s"] + med["read_s"]),
        "runs": res,
    }
    if args.json:
        print(json.dumps(out))
        return 0
    print(out["workload"])
    print(f"  read (MCAP scan + zstd + views): {med['read_s']:.2f} s")
    print(f"  replay --check (C estimator, 2 joints in 2 threads, bit compare): "
          f"{med['replay_s']:.2f} s = {out['replay_ticks_per_s'] / 1e6:.2f} M ticks/s "
          f"({out['replay_with_read_ticks_per_s'] / 1e6:.2f} M ticks/s with the read)")
    print(f"  log metrics (baselines replayed + Yan 2017 figures): {med['metrics_s']:.2f} s")
    return 0
