"""Synthetic test signals with exact, known truth (for tests, benches and tuning).

``hip_treadmill`` follows the treadmill protocol of Yan et al. 2017 (section 2.2.2): stand
still, walk at 2.4 km/h, +1 km/h ramps of 10 s every segment up to 4.4 km/h, back down to
2.4 km/h, stop. Each stride k has its own duration T_k = T(v) * (1 + cv * N(0, 1)) and the
true phase advances linearly from 0 to 2 pi inside it, so the true gait events (phase 0,
maximum hip flexion) and the true phase are known exactly. The angle is then sampled at
``rate_hz``, noise is added and it is quantised like a 14-bit absolute encoder.

``periodic`` is a constant-frequency sum of harmonics with analytic velocity and
acceleration, the same noise and quantisation.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

LSB_14BIT = 2.0 * math.pi / 2**14

# Yan 2017 protocol speeds (km/h) and a plausible speed -> stride duration / hip amplitude map
SPEEDS_KMH = (2.4, 3.4, 4.4, 3.4, 2.4)


def stride_time_s(v_kmh: float) -> float:
    """Stride duration at treadmill speed v (km/h): 1.36 s at 2.4 km/h, 1.06 s at 4.4 km/h."""
    return 1.72 - 0.15 * v_kmh


def hip_amplitude_rad(v_kmh: float) -> float:
    """Hip flexion-extension half range at speed v (km/h): 0.26 rad at 2.4, 0.36 at 4.4."""
    return 0.14 + 0.05 * v_kmh


def hip_shape(psi: np.ndarray) -> np.ndarray:
    """Normalised hip angle over the stride phase psi; its global maximum is at psi = 0
    (maximum flexion, the gait event) and it is asymmetric like a real hip curve."""
    return (np.cos(psi) + 0.18 * np.cos(2 * psi) - 0.04 * np.cos(3 * psi)
            + 0.12 * (np.sin(2 * psi) - 2.0 * np.sin(psi)))


@dataclasses.dataclass
class HipSignal:
    t: np.ndarray            # s, sample times (uniform)
    theta: np.ndarray        # rad, measured angle (noise + 14-bit quantisation)
    theta_true: np.ndarray   # rad, noise-free angle
    phase_true: np.ndarray   # rad in [0, 2pi), generator phase, 0 at events
    omega_true: np.ndarray   # rad/s, instantaneous generator phase rate (0 standing)
    speed_kmh: np.ndarray    # km/h, treadmill speed
    walking: np.ndarray      # bool, inside a walking segment
    transition: np.ndarray   # bool, inside a 10 s speed ramp
    events_t: np.ndarray     # s, true event times (phase wraps to 0)
    dt: float                # s


def hip_treadmill(segment_s: float = 120.0, ramp_s: float = 10.0, stand_s: float = 10.0,
                  rate_hz: float = 1000.0, cv: float = 0.01, noise_rad: float = 2e-4,
                  offset_rad: float = 0.05, quantise: bool = True, seed: int = 1,
                  speeds_kmh: tuple[float, ...] = SPEEDS_KMH) -> HipSignal:
    """The protocol above; ``segment_s`` shortens the constant-speed segments for tests."""
    rng = np.random.default_rng(seed)
    dt = 1.0 / rate_hz
    # speed profile v(t) as breakpoints: stand, seg, ramp, seg, ..., seg, stand
    knots_t = [0.0, stand_s]
    knots_v = [speeds_kmh[0], speeds_kmh[0]]
    t_cur = stand_s
    for i, v in enumerate(speeds_kmh):
        t_cur += segment_s
        knots_t.append(t_cur)
        knots_v.append(v)
        if i + 1 < len(speeds_kmh):
            t_cur += ramp_s
            knots_t.append(t_cur)
            knots_v.append(speeds_kmh[i + 1])
    walk_end = t_cur
    total = walk_end + stand_s
    n = int(round(total * rate_hz))
    t = np.arange(n) * dt
    speed = np.interp(t, knots_t, knots_v)
    walking = (t >= stand_s) & (t < walk_end)
    transition = np.zeros(n, bool)
    for a, b, va, vb in zip(knots_t[1:-1], knots_t[2:], knots_v[1:-1], knots_v[2:]):
        if va != vb:
            transition |= (t >= a) & (t < b)
    # strides: event times with per-stride variability; nominal duration from the speed
    events = [stand_s]
    while events[-1] < walk_end:
        v = float(np.interp(events[-1], knots_t, knots_v))
        events.append(events[-1] + stride_time_s(v) * (1.0 + cv * rng.standard_normal()))
    events_arr = np.array(events)
    if events_arr[-1] > walk_end:          # end the last stride at walk_end exactly
        events_arr[-1] = walk_end
    idx = np.searchsorted(events_arr, t, side="right") - 1
    inside = walking & (idx >= 0) & (idx < len(events_arr) - 1)
    phase = np.zeros(n)
    omega = np.zeros(n)
    k = idx[inside]
    t0, t1 = events_arr[k], events_arr[k + 1]
    phase[inside] = 2 * math.pi * (t[inside] - t0) / (t1 - t0)
    omega[inside] = 2 * math.pi / (t1 - t0)
    amp = hip_amplitude_rad(speed)
    # fade the amplitude in/out over the first/last stride so standing is continuous
    fade = np.clip(np.minimum(t - stand_s, walk_end - t) / 1.2, 0.0, 1.0)
    theta_true = offset_rad + np.where(walking, amp * fade * hip_shape(phase), 0.0)
    theta = measure(theta_true, noise_rad, quantise, rng)
    ev_t = events_arr[:-1] if events_arr[-1] >= walk_end else events_arr
    return HipSignal(t=t, theta=theta, theta_true=theta_true, phase_true=np.mod(phase, 2 * math.pi),
                     omega_true=omega, speed_kmh=speed, walking=walking, transition=transition,
                     events_t=ev_t, dt=dt)


def measure(x: np.ndarray, noise: float, quantise: bool, rng: np.random.Generator) -> np.ndarray:
    """Add Gaussian noise (std ``noise``) and round to the 14-bit encoder LSB."""
    y = x + noise * rng.standard_normal(x.shape) if noise > 0 else x.copy()
    if quantise:
        y = np.round(y / LSB_14BIT) * LSB_14BIT
    return y


@dataclasses.dataclass
class PeriodicSignal:
    t: np.ndarray
    theta: np.ndarray        # measured
    theta_true: np.ndarray
    dtheta_true: np.ndarray
    ddtheta_true: np.ndarray
    omega: float
    dt: float


def periodic(duration_s: float = 40.0, rate_hz: float = 1000.0, period_s: float = 1.1,
             harmonics: tuple[tuple[float, float], ...] = ((0.35, 0.0), (0.08, 0.6),
                                                           (0.03, -1.1)),
             offset: float = 0.05, noise_rad: float = 2e-4, quantise: bool = True,
             seed: int = 2) -> PeriodicSignal:
    """sum_i a_i sin(i w t + p_i) + offset with exact derivatives; (a_i, p_i) per harmonic."""
    rng = np.random.default_rng(seed)
    dt = 1.0 / rate_hz
    t = np.arange(int(round(duration_s * rate_hz))) * dt
    w = 2 * math.pi / period_s
    th = np.full_like(t, offset)
    dth = np.zeros_like(t)
    ddth = np.zeros_like(t)
    for i, (a, p) in enumerate(harmonics, start=1):
        arg = i * w * t + p
        th += a * np.sin(arg)
        dth += a * i * w * np.cos(arg)
        ddth -= a * (i * w) ** 2 * np.sin(arg)
    return PeriodicSignal(t=t, theta=measure(th, noise_rad, quantise, rng), theta_true=th,
                          dtheta_true=dth, ddtheta_true=ddth, omega=w, dt=dt)
