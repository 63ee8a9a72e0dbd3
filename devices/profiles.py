"""Walking-speed profiles: speed [m/s] as a piecewise-linear function of time [s].

- ``constant(v)``: one speed for ever.
- ``yan2017()``: the treadmill protocol of Yan et al. 2017 (§2.2.2, verbatim in
  papers/yan2017-ao-gait-phase.txt): stand 10 s; 2.4 km/h; "the speed was smoothly
  increased every two minutes by 1.0 km/h within 10 seconds until reaching 4.4 km/h",
  then decreased the same way to 2.4 km/h; "after 2 minutes at 2.4 km/h, the subject
  suddenly stopped walking and stood ... for another 10 seconds". So: stand 10,
  2.4 for 120, ramp 10, 3.4 for 120, ramp 10, 4.4 for 120, ramp 10, 3.4 for 120,
  ramp 10, 2.4 for 120, stop, stand 10: 660 s.
- ``free(seed)``: free walking, random speeds 0.6–1.5 m/s held 8–30 s, ramps 1–4 s.
- ``stop_and_go(seed)``: stand, walk, stand, walk ... (stands 3–8 s, walks 10–25 s).
- ``free`` and ``stop_and_go`` go on for ``OPEN_ENDED_S`` (a day, after ``time_scale``).
  ``hold_s``, ``ramp_s`` and ``stand_s`` (config ``emulator.wearer``) change the three
  durations; a shorter protocol with the paper's order of speeds, e.g. the demo's (see
  config/scenarios/yan2017_fast.toml).
- Every profile takes ``time_scale`` (< 1 compresses all durations, for tests).

A speed of exactly 0 means standing; the wearer model makes stops and starts smooth.
"""
from __future__ import annotations

import bisect
import random

__all__ = ["SpeedProfile", "constant", "yan2017", "free", "stop_and_go", "make_profile",
           "KMH"]

KMH = 1.0 / 3.6  # m/s per km/h


class SpeedProfile:
    """Piecewise-linear speed through ``points`` [(t_s, v_mps)], held after the last."""

    def __init__(self, points: list[tuple[float, float]], name: str = "custom"):
        if not points:
            raise ValueError("a speed profile needs at least one point")
        ts = [float(t) for t, _ in points]
        if any(b < a for a, b in zip(ts, ts[1:])):
            raise ValueError("speed profile times must not decrease")
        if any(v < 0 for _, v in points):
            raise ValueError("speeds must be >= 0")
        self.t = ts
        self.v = [float(v) for _, v in points]
        self.name = name
        self._i = 0

    @property
    def duration(self) -> float:
        return self.t[-1]

    def _seg(self, t: float) -> int:
        i = self._i  # time usually moves forward: try the cached segment first
        if not (self.t[i] <= t < self.t[min(i + 1, len(self.t) - 1)]):
            i = max(0, bisect.bisect_right(self.t, t) - 1)
            self._i = i
        return i

    def speed(self, t: float) -> float:
        """Speed [m/s] at time t [s]."""
        if t <= self.t[0]:
            return self.v[0]
        if t >= self.t[-1]:
            return self.v[-1]
        i = self._seg(t)
        t0, t1 = self.t[i], self.t[i + 1]
        if t1 <= t0:
            return self.v[i + 1]
        return self.v[i] + (self.v[i + 1] - self.v[i]) * (t - t0) / (t1 - t0)

    def __repr__(self) -> str:
        return f"SpeedProfile({self.name!r}, {len(self.t)} points, {self.duration:.1f} s)"


def _scaled(segments: list[tuple[float, float]], scale: float, name: str) -> SpeedProfile:
    """segments: (duration_s, speed at the segment's end); linear in between."""
    t, pts = 0.0, []
    v_prev = None
    for dur, v in segments:
        if dur == 0 and v_prev is not None:
            pts.append((t, v))  # a step
        else:
            if not pts:
                pts.append((0.0, v))
            t += dur * scale
            pts.append((t, v))
        v_prev = v
    return SpeedProfile(pts, name)


def constant(speed_mps: float, duration_s: float = 1e9) -> SpeedProfile:
    return SpeedProfile([(0.0, speed_mps), (duration_s, speed_mps)], "constant")


def yan2017(time_scale: float = 1.0, hold_s: float = 120.0, ramp_s: float = 10.0,
            stand_s: float = 10.0) -> SpeedProfile:
    segs = [(stand_s, 0.0), (0, 2.4 * KMH), (hold_s, 2.4 * KMH)]
    for kmh in (3.4, 4.4, 3.4, 2.4):
        segs += [(ramp_s, kmh * KMH), (hold_s, kmh * KMH)]
    segs += [(0, 0.0), (stand_s, 0.0)]
    return _scaled(segs, time_scale, "yan2017")


# How long the open-ended profiles (free, stop_and_go) go on, after time_scale: longer
# than any walk the project runs. (They ended after 600 / 300 s before the scale and the
# wearer then stood still: a 60-minute soak on the 4x compressed stop_and_go walked for
# its first 80 s only.)
OPEN_ENDED_S = 24 * 3600.0


def free(seed: int = 0, time_scale: float = 1.0,
         duration_s: float = OPEN_ENDED_S) -> SpeedProfile:
    rng = random.Random(seed)
    v = rng.uniform(0.8, 1.3)
    segs = [(0, v)]
    total = 0.0
    while total * time_scale < duration_s:
        hold = rng.uniform(8.0, 30.0)
        ramp = rng.uniform(1.0, 4.0)
        segs += [(hold, v)]
        v = rng.uniform(0.6, 1.5)
        segs += [(ramp, v)]
        total += hold + ramp
    return _scaled(segs, time_scale, "free")


def stop_and_go(seed: int = 0, time_scale: float = 1.0, duration_s: float = OPEN_ENDED_S,
                speed_mps: float = 1.0) -> SpeedProfile:
    rng = random.Random(seed)
    segs = [(0, 0.0)]
    total = 0.0
    while total * time_scale < duration_s:
        stand = rng.uniform(3.0, 8.0)
        walk = rng.uniform(10.0, 25.0)
        v = speed_mps * rng.uniform(0.85, 1.15)
        segs += [(stand, 0.0), (0, v), (walk, v), (0, 0.0)]
        total += stand + walk
    segs += [(5.0, 0.0)]
    return _scaled(segs, time_scale, "stop_and_go")


def make_profile(name: str, *, speed_kmh: float = 3.4, time_scale: float = 1.0,
                 seed: int = 0, hold_s: float = 120.0, ramp_s: float = 10.0,
                 stand_s: float = 10.0) -> SpeedProfile:
    """Profile by its config name (``emulator.wearer.profile``); ``hold_s``, ``ramp_s``
    and ``stand_s`` are the yan2017 durations (before ``time_scale``)."""
    if name == "constant":
        return constant(speed_kmh * KMH)
    if name == "yan2017":
        return yan2017(time_scale, hold_s=hold_s, ramp_s=ramp_s, stand_s=stand_s)
    if name == "free":
        return free(seed, time_scale)
    if name == "stop_and_go":
        return stop_and_go(seed, time_scale)
    raise ValueError(f"unknown speed profile {name!r}")
