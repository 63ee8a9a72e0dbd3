"""Sensor offsets: the calibration file, load-cell tare and encoder zero.

The file (``calibration.path``, in the unit's StateDirectory, /var/lib/gaitsync) holds
one table per joint::

    [left]
    load_offset_n = 12.004         # subtracted from the load cell, N
    angle_offset_deg = 4.012       # subtracted from the encoder, deg
    load_tared = "2026-03-02T10:14:05Z"
    angle_zeroed = "2026-03-02T10:14:09Z"

``gaitsync run`` reads it at start (a missing file: no offsets), refuses it with one
line naming the file and key when a value is malformed or beyond its limit
(``calibration.load_offset_max_n``, ``calibration.angle_offset_max_deg``: a broken
sensor is not calibrated away), hands the offsets to the RT loop (subtracted from
every decoded sample, ``gs_loop_set_offsets``) and writes them to the log's
``calibration`` metadata record.

``Procedure`` is one tare or zero, fed the tick records as the daemon drains them:

- tare (``ctl tare [JOINT|all]``): the joints' valves vent (``gs_loop_set_vent``) for
  ``tare_settle_s`` so the muscles go slack, then each load cell is averaged over
  ``window_s``; offset = mean raw force (an unloaded muscle pulls 0 N).
- zero (``ctl zero JOINT [--angle DEG]``): the encoder is averaged over ``window_s``
  while the wearer holds a known posture; offset = mean raw angle - DEG.

Both take consecutive windows of ``window_s`` and use the first one whose mean agrees
with the window before it (within 3 standard errors of the difference): a muscle still
emptying or a posture still creeping is waited for, up to ``MAX_WINDOWS``, then refused.

Either is refused, with the reason, unless the supervisor is in a non-assisting state
(learning, transparent, safe stop) for the whole window and the signal is still
(standard deviation over the window at most ``tare_still_n`` / ``zero_still_deg``),
at least ``MIN_SAMPLES`` ticks of the window carry a valid sample (the mean is over
those),
and the new offset is within its limit. A
refused procedure changes nothing. An accepted one is applied from the next tick,
written to the file (atomically: a temporary file renamed over it) and logged on
``/daemon/params`` with the old and new value.
"""
from __future__ import annotations

import datetime
import math
import os
import pathlib
import tomllib
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["CalibrationError", "Offsets", "load", "save", "check_offset", "Procedure",
           "NON_ASSISTING", "metadata"]

# fewest valid samples a window's mean is taken over (the standard error of the mean of
# a signal with sd <= the stillness bound is then <= a tenth of that bound)
MIN_SAMPLES = 100
# a tare / zero averages the last of at least two consecutive windows whose means agree
# (settled); it gives up after this many
MAX_WINDOWS = 4
# supervisor states in which a tare or zero may run (logschema.STATE_NAMES)
NON_ASSISTING = ("learning", "transparent", "safe_stop")
KEYS = {"load_offset_n": float, "angle_offset_deg": float, "load_tared": str,
        "angle_zeroed": str}


class CalibrationError(ValueError):
    """A bad calibration file or a refused tare / zero: one line saying why."""


@dataclass
class Offsets:
    load_offset_n: float = 0.0
    angle_offset_deg: float = 0.0
    load_tared: str = ""
    angle_zeroed: str = ""


def check_offset(joint: str, key: str, value: float, limits: dict[str, Any]) -> None:
    """Refuse an offset beyond its configured limit (CalibrationError)."""
    lim_key = "load_offset_max_n" if key == "load_offset_n" else "angle_offset_max_deg"
    lim = limits[lim_key]
    if not math.isfinite(value) or abs(value) > lim:
        unit = "N" if key == "load_offset_n" else "deg"
        raise CalibrationError(
            f"{joint}.{key} = {value:.4g} {unit}: beyond calibration.{lim_key} = {lim:g} {unit} "
            f"(a sensor this far off is broken or slipped: check it, do not calibrate it away)")


def load(path: str | pathlib.Path, joints: list[str], limits: dict[str, Any]) -> dict[str, Offsets]:
    """The offsets of ``joints`` from the file (zeros where it has none; no file: all
    zeros). CalibrationError naming the file and key when it is bad."""
    p = pathlib.Path(path)
    out = {j: Offsets() for j in joints}
    try:
        text = p.read_text()
    except FileNotFoundError:
        return out
    except (OSError, UnicodeDecodeError) as exc:
        raise CalibrationError(f"{p}: cannot read: {exc}") from None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CalibrationError(f"{p}: not valid TOML: {exc}") from None
    for joint, table in doc.items():
        if joint not in ("left", "right") or not isinstance(table, dict):
            raise CalibrationError(f"{p}: {joint}: unknown table (expected [left] / [right])")
        for key, value in table.items():
            kind = KEYS.get(key)
            if kind is None:
                raise CalibrationError(f"{p}: {joint}.{key}: unknown key (known: "
                                       f"{', '.join(KEYS)})")
            if kind is float:
                if isinstance(value, bool) or not isinstance(value, (int, float)):
                    raise CalibrationError(f"{p}: {joint}.{key}: expected a number, got {value!r}")
                value = float(value)
                try:
                    check_offset(joint, key, value, limits)
                except CalibrationError as exc:
                    raise CalibrationError(f"{p}: {exc}") from None
            elif not isinstance(value, str):
                raise CalibrationError(f"{p}: {joint}.{key}: expected a string, got {value!r}")
            if joint in out:
                setattr(out[joint], key, value)
    return out


def save(path: str | pathlib.Path, offsets: dict[str, Offsets]) -> None:
    """Write the file atomically (temporary file in the same folder, fsync, rename)."""
    p = pathlib.Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    lines = ["# gaitsync sensor offsets, written by `gaitsync ctl tare` / `gaitsync ctl zero`;",
             "# subtracted from the decoded samples (gaitsync.calibration)"]
    for joint, o in offsets.items():
        lines += ["", f"[{joint}]", f"load_offset_n = {o.load_offset_n!r}",
                  f"angle_offset_deg = {o.angle_offset_deg!r}"]
        lines += [f'{k} = "{getattr(o, k)}"' for k in ("load_tared", "angle_zeroed")
                  if getattr(o, k)]
    tmp = p.with_name(p.name + ".tmp")
    with open(tmp, "w") as f:
        f.write("\n".join(lines) + "\n")
        f.flush()
        os.fsync(f.fileno())
    tmp.replace(p)


def metadata(path: str | pathlib.Path, offsets: dict[str, Offsets]) -> dict[str, str]:
    """The log's ``calibration`` metadata record."""
    d = {"file": str(path)}
    for joint, o in offsets.items():
        d[f"{joint}.load_offset_n"] = repr(o.load_offset_n)
        d[f"{joint}.angle_offset_deg"] = repr(o.angle_offset_deg)
    return d


def now_utc() -> str:
    return datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


@dataclass
class Procedure:
    """One tare (``kind`` "tare": load cells) or zero ("zero": encoders) of ``joints``
    (indices into the loop's joints, names in ``names``). ``feed`` it every drained tick
    batch; ``result`` is then None (running), or ("ok", {joint: (old, new, sd, n)}) or
    ("refused", reason)."""

    kind: str
    joints: list[int]
    names: list[str]
    limits: dict[str, Any]
    old: dict[str, float]                 # current offset per joint name (N or deg)
    tick_hz: float
    angle_deg: float = 0.0                # zero: the known posture
    settle_s: float = 0.0
    window_s: float = 1.0
    samples: dict[int, list[np.ndarray]] = field(default_factory=dict)
    times: list[np.ndarray] = field(default_factory=list)
    windows_done: int = 0
    start_tick: int | None = None
    result: tuple[str, Any] | None = None

    @property
    def key(self) -> str:
        return "load_offset_n" if self.kind == "tare" else "angle_offset_deg"

    def _refuse(self, why: str) -> None:
        if self.result is None:
            self.result = ("refused", f"{self.kind} refused: {why}")

    def feed(self, ticks: Any, state_names: list[str]) -> None:
        """One batch of tick records (a structured array of logschema.tick_dtype)."""
        if self.result is not None or not len(ticks):
            return
        if self.start_tick is None:
            self.start_tick = int(ticks["tick"][0])
        states = ticks["state"]
        for s in np.unique(states):
            name = state_names[int(s)] if 0 <= int(s) < len(state_names) else str(s)
            if name not in NON_ASSISTING:
                why = ("the supervisor is " + name + " (assisting: `gaitsync ctl assist off` "
                       "and wait for transparent)") if name in ("ramp_in", "assist", "fade_out") \
                    else f"the supervisor is {name} (the sensors must be up: wait for learning)"
                self._refuse(why)
                return
        t = (ticks["tick"].astype(np.int64) - self.start_tick) / self.tick_hz
        sel = t >= self.settle_s
        field_name = "force_n" if self.kind == "tare" else "meas_angle_rad"
        for j in self.joints:
            v = ticks[f"joints.{j}.{field_name}"][sel].astype(np.float64)
            self.samples.setdefault(j, []).append(v)
        self.times.append(t[sel])
        k = int((t[-1] - self.settle_s) // self.window_s)   # whole windows so far
        if k > self.windows_done:
            self.windows_done = k
            if k >= 2:
                self._judge(k)

    def _window(self, j: int, k: int) -> np.ndarray:
        """The samples of joint j in window k (0-based), in the sensor's unit."""
        t = np.concatenate(self.times)
        v = np.concatenate(self.samples[j])
        sel = (t >= self.settle_s + k * self.window_s) & (t < self.settle_s + (k + 1) * self.window_s)
        v = v[sel]
        return np.degrees(v) if self.kind == "zero" else v

    def _judge(self, k: int) -> None:
        """After window k-1 closed: accept it if every joint is still, has enough samples
        and its mean agrees with window k-2's (settled); refuse on a failure; else wait
        for another window, up to MAX_WINDOWS."""
        still = self.limits["tare_still_n" if self.kind == "tare" else "zero_still_deg"]
        unit = "N" if self.kind == "tare" else "deg"
        sensor = "load cell" if self.kind == "tare" else "encoder"
        limit_key = "tare_still_n" if self.kind == "tare" else "zero_still_deg"
        new: dict[str, tuple[float, float, float, int]] = {}
        settling = []
        for j, name in zip(self.joints, self.names):
            raw = self._window(j, k - 1)
            v = raw[np.isfinite(raw)]      # NaN: no fresh (or no valid) sample that tick
            # MIN_SAMPLES: the mean's standard error is then at most still / 10; a busy
            # emulator answers ~1 SYNC in 3 at 500 Hz (measured), a real node all of them
            if len(v) < MIN_SAMPLES:
                return self._refuse(f"{name} {sensor}: only {len(v)} valid samples in "
                                    f"{len(raw)} ticks of the {self.window_s:g} s window")
            sd = float(np.std(v))
            if sd > still:
                return self._refuse(f"{name} {sensor} not still: sd {sd:.3g} {unit} over "
                                    f"{self.window_s:g} s > calibration.{limit_key} = {still:g}")
            prev = self._window(j, k - 2)
            prev = prev[np.isfinite(prev)]
            # settled: the two windows' means agree within 3 standard errors of their
            # difference (a muscle still emptying, a posture still creeping do not),
            # or within still / 20 where the signal is quantised to a constant
            diff = float(np.mean(v) - np.mean(prev)) if len(prev) else math.inf
            tol = max(3.0 * sd * math.sqrt(1.0 / len(v) + 1.0 / max(len(prev), 1)), still / 20)
            if abs(diff) > tol:
                settling.append((name, diff, tol))
                continue
            old = self.old[name]
            # the samples are corrected by the old offset: raw = sample + old
            value = float(np.mean(v)) + old - (self.angle_deg if self.kind == "zero" else 0.0)
            try:
                check_offset(name, self.key, value, self.limits)
            except CalibrationError as exc:
                return self._refuse(str(exc))
            new[name] = (old, value, sd, len(v))
        if settling:
            if k >= MAX_WINDOWS:
                name, diff, tol = settling[0]
                return self._refuse(f"{name} {sensor} still settling: its mean moved "
                                    f"{diff:+.3g} {unit} between the last two {self.window_s:g} s "
                                    f"windows (more than {tol:.2g}) after {k} windows"
                                    + (" (a muscle that does not empty? a leaking valve?)"
                                       if self.kind == "tare" else " (hold the posture still)"))
            return
        self.result = ("ok", new)
