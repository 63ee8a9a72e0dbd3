"""Python side of the C gait estimator (csrc/gs_gait.h and its parts).

Each class owns its cffi memory (state and parameter structs) and turns C error codes into
exceptions through ``gaitsync._ffi.check``. Batch methods loop in C (``gs_*_run``) and return
NumPy structured arrays whose fields are exactly the C output struct's fields.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from gaitsync._ffi import check, ffi, lib

_NP = {"double": np.float64, "int": np.int32, "unsigned int": np.uint32,
       "int32_t": np.int32, "uint32_t": np.uint32, "int64_t": np.int64, "uint64_t": np.uint64}


def struct_dtype(ctype: str) -> np.dtype:
    """NumPy dtype with the names, offsets and size of a C struct of scalars."""
    t = ffi.typeof(ctype)
    names, formats, offsets = [], [], []
    for name, field in t.fields:
        names.append(name)
        formats.append(_NP[field.type.cname])
        offsets.append(field.offset)
    return np.dtype({"names": names, "formats": formats, "offsets": offsets,
                     "itemsize": ffi.sizeof(ctype)})


GAIT_OUT_DTYPE = struct_dtype("gs_gait_out_t")
AO_OUT_DTYPE = struct_dtype("gs_ao_out_t")
KERNEL_OUT_DTYPE = struct_dtype("gs_kernel_out_t")
KALMAN_OUT_DTYPE = struct_dtype("gs_kalman_out_t")
GAIT_OUT_FIELDS = GAIT_OUT_DTYPE.names


def _dbl(a: np.ndarray | None):
    if a is None:
        return ffi.NULL, None
    arr = np.ascontiguousarray(a, dtype=np.float64)
    return ffi.from_buffer("double[]", arr), arr


def _dt_args(dt: float | np.ndarray, n: int):
    if np.ndim(dt) == 0:
        return ffi.NULL, None, float(dt)
    arr = np.ascontiguousarray(dt, dtype=np.float64)
    if arr.shape != (n,):
        raise ValueError(f"dt array has shape {arr.shape}, expected ({n},)")
    return ffi.from_buffer("double[]", arr), arr, 0.0


def _out_array(dtype: np.dtype, ctype: str, n: int):
    out = np.zeros(n, dtype=dtype)
    return out, ffi.cast(ctype + " *", ffi.from_buffer(out))


class GaitEstimator:
    """One joint's full pipeline (gs_gait): AO + kernel filter + phase + baselines + Kalman."""

    def __init__(self, params: Any = None):
        from gaitsync.params import EstimatorParams
        self.params = params if params is not None else EstimatorParams()
        self._p = self.params.to_cdata()
        self._s = ffi.new("gs_gait_t *")
        self._o = ffi.new("gs_gait_out_t *")
        check(lib.gs_gait_init(self._s, self._p), "gs_gait_init")

    def reset(self) -> None:
        lib.gs_gait_reset(self._s)

    def step(self, theta: float, ev: float = math.nan, dt: float = 1e-3) -> dict[str, float]:
        """One tick; returns the output struct as a dict (slow path, for tools and tests)."""
        lib.gs_gait_step(self._s, theta, ev, dt, self._o)
        return {name: getattr(self._o, name) for name in GAIT_OUT_FIELDS}

    def run(self, theta: np.ndarray, ev: np.ndarray | None = None,
            dt: float | np.ndarray = 1e-3) -> np.ndarray:
        """Run whole arrays through gs_gait_run (in C); returns a GAIT_OUT_DTYPE array."""
        n = len(theta)
        th_p, th_keep = _dbl(theta)
        ev_p, ev_keep = _dbl(ev)
        if ev is not None and len(ev) != n:
            raise ValueError("ev and theta differ in length")
        dt_p, dt_keep, dt_c = _dt_args(dt, n)
        out, out_p = _out_array(GAIT_OUT_DTYPE, "gs_gait_out_t", n)
        lib.gs_gait_run(self._s, th_p, ev_p, dt_p, dt_c, n, out_p)
        del th_keep, ev_keep, dt_keep
        return out

    def run_final(self, theta: np.ndarray, ev: np.ndarray | None = None,
                  dt: float | np.ndarray = 1e-3) -> dict[str, float]:
        """Run without storing per-tick outputs (benchmarks); returns the last outputs."""
        n = len(theta)
        th_p, th_keep = _dbl(theta)
        ev_p, ev_keep = _dbl(ev)
        dt_p, dt_keep, dt_c = _dt_args(dt, n)
        lib.gs_gait_run(self._s, th_p, ev_p, dt_p, dt_c, n, ffi.NULL)
        del th_keep, ev_keep, dt_keep
        return {name: getattr(self._s.last, name) for name in GAIT_OUT_FIELDS}


def _preset_params(module: str, preset: str, overrides: dict[str, Any]):
    """``gs_<module>_params_t *`` filled by ``gs_<module>_params_<preset>`` plus overrides."""
    p = ffi.new(f"gs_{module}_params_t *")
    getattr(lib, f"gs_{module}_params_{preset}")(p)
    for k, v in overrides.items():
        setattr(p, k, v)
    return p


class AdaptiveOscillators:
    """The AO pool alone (gs_ao); ``params`` is a dict of gs_ao_params_t fields."""

    def __init__(self, preset: str = "yan_hip", **overrides: Any):
        self._p = _preset_params("ao", preset, overrides)
        self._s = ffi.new("gs_ao_t *")
        check(lib.gs_ao_init(self._s, self._p), "gs_ao_init")

    def run(self, theta: np.ndarray, dt: float | np.ndarray = 1e-3) -> np.ndarray:
        n = len(theta)
        th_p, keep = _dbl(theta)
        dt_p, dt_keep, dt_c = _dt_args(dt, n)
        out, out_p = _out_array(AO_OUT_DTYPE, "gs_ao_out_t", n)
        check(lib.gs_ao_run(self._s, th_p, dt_p, dt_c, n, out_p), "gs_ao_run")
        del keep, dt_keep
        return out

    def run_bilateral(self, left: np.ndarray, right: np.ndarray,
                      dt: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
        n = len(left)
        ol, ol_p = _out_array(AO_OUT_DTYPE, "gs_ao_out_t", n)
        orr, or_p = _out_array(AO_OUT_DTYPE, "gs_ao_out_t", n)
        for k in range(n):
            lib.gs_ao_step_bilateral(self._s, float(left[k]), float(right[k]), dt, ol_p + k,
                                     or_p + k)
        return ol, orr

    @property
    def state(self):
        return self._s


class KernelFilter:
    """The kernel filter alone (gs_kernel), fed with given phases and frequencies."""

    def __init__(self, preset: str = "lintzen", **overrides: Any):
        self._p = _preset_params("kernel", preset, overrides)
        self._s = ffi.new("gs_kernel_t *")
        check(lib.gs_kernel_init(self._s, self._p), "gs_kernel_init")

    def run(self, theta: np.ndarray, phi: np.ndarray, omega: np.ndarray) -> np.ndarray:
        n = len(theta)
        a, ka = _dbl(theta)
        b, kb = _dbl(phi)
        c, kc = _dbl(omega)
        out, out_p = _out_array(KERNEL_OUT_DTYPE, "gs_kernel_out_t", n)
        check(lib.gs_kernel_run(self._s, a, b, c, n, out_p), "gs_kernel_run")
        del ka, kb, kc
        return out

    def eval(self, phi: float, omega: float) -> tuple[float, float, float]:
        v = ffi.new("double[3]")
        lib.gs_kernel_eval(self._s, phi, omega, v, v + 1, v + 2)
        return v[0], v[1], v[2]

    @property
    def state(self):
        return self._s


class KalmanFilter:
    """Model-free Kalman chain of integrators (gs_kalman)."""

    def __init__(self, q: float, r: float | None = None, p0: float | None = None):
        self._p = ffi.new("gs_kalman_params_t *")
        lib.gs_kalman_params_default(self._p)
        self._p.q = q
        if r is not None:
            self._p.r = r
        if p0 is not None:
            self._p.p0 = p0
        self._s = ffi.new("gs_kalman_t *")
        check(lib.gs_kalman_init(self._s, self._p), "gs_kalman_init")

    def run(self, z: np.ndarray, dt: float | np.ndarray = 1e-3) -> np.ndarray:
        n = len(z)
        zp, keep = _dbl(z)
        dt_p, dt_keep, dt_c = _dt_args(dt, n)
        out, out_p = _out_array(KALMAN_OUT_DTYPE, "gs_kalman_out_t", n)
        check(lib.gs_kalman_run(self._s, zp, dt_p, dt_c, n, out_p), "gs_kalman_run")
        del keep, dt_keep
        return out
