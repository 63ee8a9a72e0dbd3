"""The C estimator over whole arrays, for replay, metrics and tuning.

``run_joint`` feeds (theta, ev, dt) arrays through ``gs_gait_run`` (the batch entry
point of csrc/gs_gait.h) from a fresh ``gs_gait_init``, in chunks so an hour of 1 kHz
data never needs more than a few MB of output structs, and returns the requested
``gs_gait_out_t`` fields as NumPy arrays. cffi releases the GIL around the C call, so
``run_joints`` runs the joints of a log in threads, one per joint (parallel on two
cores).

Estimator parameters: ``params_from_table`` takes an ``[estimator]`` table (the daemon
config's section: ``gaitsync.params`` tables, checked by ``gaitsync.config``);
``load_params`` reads a params TOML file in either form (``gaitsync.params`` sections, or
the daemon config's ``[estimator]`` table); ``params_toml`` writes the former.
"""
from __future__ import annotations

import pathlib
from gaitsync.tomlfile import read_toml
from concurrent.futures import ThreadPoolExecutor
from typing import Any, Iterable, Iterator

import numpy as np

__all__ = ["OUT_FIELDS", "out_dtype", "run_joint", "run_joints", "params_from_table",
           "load_params", "params_table", "params_values", "params_toml", "CHUNK"]

CHUNK = 65536   # ticks per gs_gait_run call (out buffer: CHUNK * sizeof(gs_gait_out_t))


def out_dtype() -> np.dtype:
    """NumPy dtype of ``gs_gait_out_t`` (the estimator module's, from cffi's layout)."""
    from gaitsync.estimator import GAIT_OUT_DTYPE
    return GAIT_OUT_DTYPE


OUT_FIELDS = ("theta_hat", "dtheta", "ddtheta", "omega", "phase", "alpha1", "converged")


def params_from_table(table: dict[str, Any], joint: str | None = None) -> Any:
    """``gs_gait_params_t *`` from an ``[estimator]`` table (raises ConfigError), with the
    ``[estimator.JOINT]`` overlay of ``joint`` when given."""
    from gaitsync.config import gait_params
    return gait_params(table, joint)


def joint_param(params: Any, j: int) -> Any:
    """Joint j's parameters from one set for all joints or a list with one per joint."""
    return params[j] if isinstance(params, (list, tuple)) else params


def load_params(path: str | pathlib.Path) -> tuple[Any, dict[str, Any]]:
    """(``gs_gait_params_t *``, its ``[estimator]`` table, every key) from a params TOML
    file: the estimator params format of ``gaitsync.params`` (sections ``[ao] [kernel]
    [phase] [kalman] [gait]``, what ``gaitsync tune`` writes and ``gaitsync estimate
    --params`` reads), or a file with the daemon config's ``[estimator]`` table (the same
    tables under a prefix). CliError naming the file and key when bad."""
    from gaitsync.cli import CliError
    from gaitsync.config import ConfigError
    from gaitsync.params import SCHEMA, EstimatorParams, ParamError
    p = pathlib.Path(path)
    doc = read_toml(p, "params", CliError)
    try:
        if "estimator" in doc:
            if not isinstance(doc["estimator"], dict):
                raise CliError(f"{p}: [estimator] must be a table")
            cdata = params_from_table(doc["estimator"])
        elif set(doc) <= set(SCHEMA):
            cdata = EstimatorParams(doc).to_cdata()
        else:
            cdata = params_from_table(doc)
    except (ConfigError, ParamError) as exc:
        raise CliError(f"{p}: {exc}") from None
    return cdata, params_table(cdata)


def params_values(cdata: Any) -> dict[str, dict[str, Any]]:
    """``gs_gait_params_t`` as ``gaitsync.params`` tables, every key explicit (no presets)."""
    from gaitsync import params as gp
    return {sec: {key: gp._read(cdata, sec, key) for key in keys if key != "preset"}
            for sec, keys in gp.SCHEMA.items()}


def params_table(cdata: Any) -> dict[str, Any]:
    """The ``[estimator]`` table of ``cdata`` (the daemon config's form: gaitsync.params)."""
    return params_values(cdata)


def params_toml(cdata: Any) -> str:
    """``gs_gait_params_t`` as the estimator params file of ``gaitsync.params`` (validated by
    ``EstimatorParams`` on the way)."""
    from gaitsync import params as gp
    return gp.EstimatorParams(params_values(cdata)).to_toml()


def run_chunks(params: Any, theta: np.ndarray, ev: np.ndarray | None,
               dt: np.ndarray | float, chunk: int = CHUNK,
               changes: list[tuple[int, Any]] | None = None) -> Iterator[tuple[int, int, np.ndarray]]:
    """Run one gs_gait estimator over the arrays, ``chunk`` ticks per C call; yields
    ``(a, b, out)``: the outputs of ticks a..b-1 as a ``gs_gait_out_t`` structured view
    (valid until the next chunk). Inputs may be strided (each chunk is copied).
    ``changes``: (index, gs_gait_params_t *) in order: the no-re-learning gains the
    daemon changed while running (``ctl set``), applied before that index's step as
    the RT loop applies them (``gs_switch_gait_gains``)."""
    from gaitsync._ffi import check, ffi, lib
    n = len(theta)
    scalar_dt = np.isscalar(dt)
    s = ffi.new("gs_gait_t *")
    check(lib.gs_gait_init(s, params), "gs_gait_init")
    m = min(chunk, max(n, 1))
    out = ffi.new("gs_gait_out_t[]", m)
    view = np.frombuffer(ffi.buffer(out), dtype=out_dtype())

    def buf(x: Any, a: int, b: int) -> Any:
        return ffi.from_buffer("double[]", np.ascontiguousarray(x[a:b], dtype=np.float64))
    todo = sorted(changes or [], key=lambda c: c[0])
    a = 0
    while a < n:
        while todo and todo[0][0] <= a:
            check(lib.gs_switch_gait_gains(s, todo.pop(0)[1]), "gs_switch_gait_gains")
        b = min(a + m, n, todo[0][0] if todo else n)
        e = ffi.NULL if ev is None else buf(ev, a, b)
        d = ffi.NULL if scalar_dt else buf(dt, a, b)
        lib.gs_gait_run(s, buf(theta, a, b), e, d, float(dt) if scalar_dt else 0.0, b - a, out)
        yield a, b, view[:b - a]
        a = b


def run_joint(params: Any, theta: np.ndarray, ev: np.ndarray | None,
              dt: np.ndarray | float, fields: Iterable[str] = OUT_FIELDS,
              chunk: int = CHUNK, changes: list[tuple[int, Any]] | None = None
              ) -> dict[str, np.ndarray]:
    """Run one gs_gait estimator over the arrays; returns {field: array}."""
    from gaitsync import hugemem
    dtype = out_dtype()
    res = {f: hugemem.empty(len(theta), dtype[f]) for f in fields}
    for a, b, out in run_chunks(params, theta, ev, dt, chunk, changes):
        for f in res:
            res[f][a:b] = out[f]
    return res


def run_joints(params: Any, inputs: list[tuple[np.ndarray, np.ndarray | None, Any]],
               fields: Iterable[str] = OUT_FIELDS,
               changes: list[Any] | None = None) -> list[dict[str, np.ndarray]]:
    """``run_joint`` for each (theta, ev, dt) in parallel threads (GIL released in C);
    ``params``: one set for all, or a list with one per input; ``changes`` likewise
    (``run_joint``'s, or a list of them, one per input)."""
    fields = list(fields)
    per_input = bool(changes) and isinstance(changes[0], list)

    def ch(j: int) -> Any:
        return changes[j] if per_input else changes
    if len(inputs) == 1:
        return [run_joint(joint_param(params, 0), *inputs[0], fields, changes=ch(0))]
    with ThreadPoolExecutor(max_workers=len(inputs)) as pool:
        futs = [pool.submit(run_joint, joint_param(params, j), th, ev, dt, fields, CHUNK, ch(j))
                for j, (th, ev, dt) in enumerate(inputs)]
        return [f.result() for f in futs]
