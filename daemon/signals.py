"""Synthetic test signals with exact, known truth (for tests, benches and tuning).

``hip_treadmill`` follows the treadmill protocol of Yan et al. 2017 (section 2.2.2): stand
still, walk at 2.4 km/h, +1 km/h ramps of 10 s every segment up to 4.4 km/h, back down to
2.4 km/h, stop. Each stride k has its own duration T_k = T(v) * (1 + cv * N(0, 1)) and the
true phase advances linearly from 0 to 2 pi inside it, so the true gait events (phase 0,
maximum hip flexion) and the true phase are known exactly. The angle is then sampled at
``rate_hz``, noise is added and it is quantised like a 14-bit absolute encoder.

``periodic`` is a constant-frequency sum of harmonics with analytic velocity and
acceleration, the same noise and quantisation.

``gait_input`` builds the inputs of the robustness matrix (``gaitsync bench accuracy
--matrix``): one seeded walk per (kind, rate, noise, cadence, history) with exact truth;
see its docstring.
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


# -- the robustness matrix's inputs ---------------------------------------------------------
KINDS = ("hip", "vgrf", "ankle")
CADENCES = ("constant", "ramps", "steps")
HISTORIES = ("cold", "stand1m", "stand25m", "dropouts", "drift")
RATES_HZ = (100.0, 200.0, 1000.0)
NOISES_DEG = (0.0, 0.1, 0.3, 0.5)
BODY_WEIGHT_N = 75.0 * 9.81
FORCE_N_PER_DEG = 20.0      # force noise per degree of angle noise (same fraction of range)
FORCE_LSB_N = 2000.0 / 2**14  # 14-bit insole ADC over 0..2000 N
INSOLE_MAX_HZ = 100.0       # the insole gateway's rate (config/gaitsync.toml: every 10th SYNC)
SHAPE_CV = (0.04, 0.02, 0.03)   # per stride SD: swing asymmetry, extension depth, timing warp
WARMUP_STRIDES = 5          # strides of a walk given to learning (issue 10: converged within 5)
STEP_STRIDES = 10           # strides after an abrupt cadence step scored as "step"
STEP_RATIO = 0.35           # abrupt steps: stride time -35 % and +35 % of the base
HIP_COS = (1.0, 0.18, -0.04)    # hip_shape as harmonics 1..3: cos coefficients
HIP_SIN = (-0.24, 0.12, 0.0)    # and sin coefficients


@dataclasses.dataclass
class GaitInput:
    """One input of the matrix: what the estimator is fed, and the exact truth."""
    kind: str                # hip (angle, peak events), vgrf (force, heel strikes), ankle
                             # (angle to the oscillators, insole force for heel strikes)
    rate_hz: float
    noise_deg: float
    cadence: str
    history: str
    seed: int
    dt: float                # s, constant sample interval
    theta: np.ndarray        # oscillator input (rad; N for vgrf), NaN in dropouts
    ev: np.ndarray | None    # heel-strike signal (N) or None (peak events)
    n_prefix: int            # samples before the scored walk (pre-walk, standing)
    phase_true: np.ndarray   # rad in [0, 2pi), 0 at the true events (0 while standing)
    omega_true: np.ndarray   # rad/s, generator phase rate (0 standing)
    events_t: np.ndarray     # s, true events of the scored walk (its first at walk start)
    event_class: list[str]   # per event: warmup, constant, transition or step
    walk_end_t: float        # s, the scored walk ends (its last event)
    dropouts: list[tuple[float, float]]  # (start, end) s of the NaN dropouts

    @property
    def name(self) -> str:
        return (f"{self.kind}/{self.rate_hz:g}Hz/{self.noise_deg:g}deg/{self.cadence}/"
                f"{self.history}/seed{self.seed}")


def _stride_plan(cadence: str, rng: np.random.Generator, cv: float
                 ) -> tuple[np.ndarray, list[str]]:
    """Stride durations (s) of the scored walk and each stride's class."""
    if cadence == "constant":
        base = float(rng.uniform(0.95, 1.5))           # any cadence inside the band
        n = 50
        T = np.full(n, base)
        cls = ["constant"] * n
    elif cadence == "ramps":
        # Yan 2017's protocol (2.4-3.4-4.4-3.4-2.4 km/h, 1 km/h in 10 s), holds of 20 s
        knots_t, knots_v, t = [0.0], [SPEEDS_KMH[0]], 0.0
        for i, v in enumerate(SPEEDS_KMH):
            t += 20.0
            knots_t.append(t)
            knots_v.append(v)
            if i + 1 < len(SPEEDS_KMH):
                t += 10.0
                knots_t.append(t)
                knots_v.append(SPEEDS_KMH[i + 1])
        T_list, cls, t = [], [], 0.0
        while t < knots_t[-1]:
            v = float(np.interp(t, knots_t, knots_v))
            d = stride_time_s(v)
            v_end = float(np.interp(t + d, knots_t, knots_v))
            T_list.append(d)
            cls.append("transition" if abs(v_end - v) > 1e-9 or
                       abs(float(np.interp(t + d / 2, knots_t, knots_v)) - v) > 1e-9
                       else "constant")
            t += d
        T = np.array(T_list)
    elif cadence == "steps":
        base = float(rng.uniform(1.15, 1.4))
        levels = [base, base * (1 - STEP_RATIO), base, base * (1 + STEP_RATIO), base]
        T_list, cls = [], []
        hold = 16
        for i, lv in enumerate(levels):
            if i == 0:
                T_list += [lv] * hold
                cls += ["constant"] * hold
                continue
            prev = levels[i - 1]
            q = math.sqrt(lv / prev)                       # within two strides
            T_list += [prev * q, lv] + [lv] * (hold - 2)
            cls += ["step"] * STEP_STRIDES + ["constant"] * (hold - STEP_STRIDES)
        T = np.array(T_list)
    else:
        raise ValueError(f"unknown cadence {cadence!r} (known: {', '.join(CADENCES)})")
    T = T * (1.0 + cv * rng.standard_normal(len(T)))
    for k in range(min(WARMUP_STRIDES, len(cls))):
        cls[k] = "warmup"
    return T, cls


def _hip_coefs(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, float]:
    """A hip curve like hip_shape with its harmonics perturbed (another person), shifted so
    that its global maximum (the event) is at phase 0: cos and sin coefficients, and the
    shift applied."""
    a = np.array(HIP_COS, float)
    b = np.array(HIP_SIN, float)
    a[1:] *= rng.uniform(0.7, 1.3, 2)
    b[1:] = b[1:] * rng.uniform(0.7, 1.3, 2) + rng.uniform(-0.03, 0.03, 2)
    i = np.arange(1, 4)
    psi = np.linspace(-math.pi, math.pi, 20001)
    h = np.cos(np.outer(psi, i)) @ a + np.sin(np.outer(psi, i)) @ b
    x = float(psi[np.argmax(h)])
    for _ in range(30):                                  # Newton on h'(x) = 0
        d1 = float(np.sum(-i * a * np.sin(i * x) + i * b * np.cos(i * x)))
        d2 = float(np.sum(-i * i * a * np.cos(i * x) - i * i * b * np.sin(i * x)))
        x -= d1 / d2
    # shape(psi) = h(psi + x): rotate the coefficients
    ca = a * np.cos(i * x) + b * np.sin(i * x)
    sb = b * np.cos(i * x) - a * np.sin(i * x)
    return ca, sb, x


def _eval_coefs(psi: np.ndarray, ca: np.ndarray, sb: np.ndarray) -> np.ndarray:
    out = np.zeros_like(psi)
    for k in range(len(ca)):
        out += ca[k] * np.cos((k + 1) * psi) + sb[k] * np.sin((k + 1) * psi)
    return out


def _speed_of_stride(T: np.ndarray) -> np.ndarray:
    """Walking speed (m/s) whose stride time (devices/wearer.py's cadence law,
    f = 0.9 Hz (v / 1.2)^0.45) is T."""
    return 1.2 * (1.0 / (0.9 * np.asarray(T))) ** (1 / 0.45)


def _vgrf(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """One foot's vertical GRF (N) at stride phase u in [0, 1) (0 = initial contact):
    the double hump of devices/wearer.py in stance, 0 in swing."""
    s = 0.655 - 0.045 * v
    x = np.clip(u / s, 0.0, 1.0)
    bump = np.clip(0.21 + 0.49 * (v - 0.67), 0.1, 0.45)
    f = BODY_WEIGHT_N * (1.1 * np.sin(np.pi * x) + bump * np.sin(3 * np.pi * x))
    return np.where(u < s, np.maximum(f, 0.0), 0.0)


def gait_input(kind: str = "hip", rate_hz: float = 1000.0, noise_deg: float = 0.0,
               cadence: str = "constant", history: str = "cold", seed: int = 0,
               cv: float = 0.01, stand_s: float | None = None,
               plan: tuple[tuple[float, str], ...] | None = None) -> GaitInput:
    """One seeded walk with exact truth, as the estimator would be fed at ``rate_hz``.

    - kind: ``hip`` (hip angle, a perturbed ``hip_shape`` per seed with its maximum, the
      event, at phase 0; oscillators and peak events on the angle), ``vgrf`` (one foot's
      vertical GRF in N, devices/wearer.py's double hump, event = initial contact; the
      oscillators track the force, heel strikes from it) or ``ankle`` (Winter's ankle
      angle to the oscillators, heel strikes from that foot's insole force sampled at
      most at 100 Hz and held, like the daemon's insole gateway).
    - noise_deg: Gaussian noise on the angle (deg RMS) and 14-bit quantisation; a force
      gets FORCE_N_PER_DEG N per degree (the same fraction of its range) and a 14-bit ADC.
    - cadence: ``constant`` (one cadence drawn in 0.95..1.5 s strides), ``ramps`` (Yan
      2017's 2.4-4.4 km/h protocol, 20 s holds, 10 s ramps) or ``steps`` (abrupt stride
      time changes of -35 % and +35 % of a base, each within two strides, and back).
      Strides vary by ``cv`` (1 %); the true phase is linear inside each stride.
    - history: ``cold`` (2 s standing, then the walk), ``stand1m`` / ``stand25m`` (20 s of
      walking at another cadence, 1 min / 25 min standing, then the walk), ``dropouts``
      (as cold, with twelve NaN dropouts of 20-200 ms in the walk) or ``drift`` (as cold,
      with an offset drift: 10 deg/min on angles, 3 % body weight/min on forces).
    Standing: the pose differs from the walking mean (hip 0.1-0.2 rad lower; both feet
    loaded at half body weight) and walking fades in over the first second. ``stand_s``
    overrides the standing time of the history; ``plan`` ((stride s, class), ...) replaces
    the cadence's strides (cadence then only names it).
    Every stride has its own amplitude (2 % SD), timing of its features inside the stride
    (a warp of the phase, 0.04 SD, that keeps the event at phase 0) and, for the hip, its
    own shape away from the peak (SHAPE_CV), blended across strides: like the recordings,
    no two strides are the same curve."""
    if kind not in KINDS:
        raise ValueError(f"unknown kind {kind!r} (known: {', '.join(KINDS)})")
    if history not in HISTORIES:
        raise ValueError(f"unknown history {history!r} (known: {', '.join(HISTORIES)})")
    key = (KINDS.index(kind), CADENCES.index(cadence) if cadence in CADENCES else 9,
           HISTORIES.index(history), int(round(rate_hz)), int(round(noise_deg * 100)), seed)
    rng = np.random.default_rng(key)
    sig_rng = np.random.default_rng(seed)        # the person and the walk: seed only
    dt = 1.0 / rate_hz
    if plan is not None:
        T = np.array([d for d, _ in plan], float) * (1.0 + cv * sig_rng.standard_normal(len(plan)))
        cls = [c for _, c in plan]
        cls[:WARMUP_STRIDES] = ["warmup"] * min(WARMUP_STRIDES, len(cls))
    else:
        T, cls = _stride_plan(cadence, sig_rng, cv)
    ca, sb, _ = _hip_coefs(sig_rng)
    amp_hip = float(sig_rng.uniform(0.22, 0.34))           # rad, half range scale
    off_hip = float(sig_rng.uniform(0.1, 0.3))             # rad, walking mean
    stand_drop = float(sig_rng.uniform(0.1, 0.2))          # rad, standing pose below it
    amp_cv = 0.02
    # the timeline: [pre-walk] [standing] walk [1 s standing]
    pre: list[float] = []
    if history in ("stand1m", "stand25m"):
        Tp = float(T[WARMUP_STRIDES]) * float(sig_rng.choice([0.8, 1.25]))
        pre = [Tp] * int(20.0 / Tp)
        stand = stand_s if stand_s is not None else (60.0 if history == "stand1m" else 1500.0)
    else:
        stand = stand_s if stand_s is not None else 2.0
    t_pre = 0.5
    pre_events = t_pre + np.concatenate([[0.0], np.cumsum(pre)]) if pre else np.zeros(0)
    t_walk = (pre_events[-1] if pre else t_pre) + stand
    events = t_walk + np.concatenate([[0.0], np.cumsum(T)])
    total = events[-1] + 1.0
    n = int(math.ceil(total / dt))
    t = np.arange(n) * dt
    phase = np.zeros(n)
    omega = np.zeros(n)
    amp = np.zeros(n)
    act = np.zeros(n)
    speed = np.ones(n)
    shape = np.zeros((3, n))            # per-stride shape variability (c, d, warp), blended
    for evs, Ts in ((pre_events, np.array(pre)), (events, T)):
        if len(Ts) == 0:
            continue
        a, b = np.searchsorted(t, evs[0]), np.searchsorted(t, evs[-1])
        tt = t[a:b]
        k = np.searchsorted(evs, tt, side="right") - 1
        ph = 2 * math.pi * (tt - evs[k]) / Ts[k]
        phase[a:b] = ph
        omega[a:b] = 2 * math.pi / Ts[k]
        fac = 1.0 + amp_cv * sig_rng.standard_normal(len(Ts))
        mid = (evs[:-1] + evs[1:]) / 2
        amp[a:b] = np.interp(tt, mid, fac)
        for j, sd in enumerate(SHAPE_CV):
            shape[j, a:b] = np.interp(tt, mid, sd * sig_rng.standard_normal(len(Ts)))
        x = np.clip(np.minimum(tt - evs[0], evs[-1] - tt) / 1.0, 0.0, 1.0)
        act[a:b] = x * x * (3 - 2 * x)                       # smoothstep in and out
        speed[a:b] = _speed_of_stride(Ts[k])
    # within-stride timing varies from stride to stride: the features move along the
    # stride (warp psi + w sin psi keeps 0 and 2 pi, so the event stays at phase 0)
    psi = phase + shape[2] * np.sin(phase)
    u = psi / (2 * math.pi)
    drift = np.zeros(n)
    if history == "drift":
        tw = np.clip(t - t_walk, 0.0, None)
        drift = tw / 60.0 + 0.2 * np.sin(2 * math.pi * tw / 40.0)   # per unit of "10 deg"
    if kind == "hip":
        # the stride's own shape: terms flat to third order at the peak (its timing and
        # curvature unchanged), c: asymmetry of the swing, d: depth of the extension
        one_c = 1.0 - np.cos(psi)
        curve = (_eval_coefs(psi, ca, sb) + shape[0] * one_c * np.sin(psi)
                 + shape[1] * one_c ** 2)
        clean = (off_hip - stand_drop * (1 - act)
                 + act * amp_hip * amp * curve) + drift * math.radians(10)
        theta = measure(clean, math.radians(noise_deg), True, rng)
        ev = None
    else:
        force = act * amp * _vgrf(u, speed) + (1 - act) * 0.5 * BODY_WEIGHT_N + 5.0
        force = force + drift * 0.03 * BODY_WEIGHT_N
        f_meas = force + FORCE_N_PER_DEG * noise_deg * rng.standard_normal(n)
        f_meas = np.clip(np.round(f_meas / FORCE_LSB_N) * FORCE_LSB_N, 0.0, 2000.0)
        if kind == "vgrf":
            theta = ev = f_meas
        else:
            from gaitsync.devices.wearer import WINTER_FOURIER, fourier_eval
            a0 = WINTER_FOURIER["ankle"][0]
            kv = 1.0 + 0.15 * (speed - 1.2)
            dev = fourier_eval("ankle", u) - a0
            ank = np.deg2rad(a0 + 1.0 * (1 - act) + act * kv * amp * dev) \
                + drift * math.radians(10)
            theta = measure(ank, math.radians(noise_deg), True, rng)
            step = max(1, int(round(rate_hz / INSOLE_MAX_HZ)))
            ev = f_meas[(np.arange(n) // step) * step]          # held between insole samples
    drops: list[tuple[float, float]] = []
    if history == "dropouts":
        ts = np.sort(rng.uniform(events[3], events[-2], 12))
        for a in ts:
            d = float(rng.uniform(0.02, 0.2))
            drops.append((float(a), float(a) + d))
            theta[(t >= a) & (t < a + d)] = np.nan      # the vgrf's ev is the same array
    walking_phase = np.mod(phase, 2 * math.pi)
    n_prefix = int(np.searchsorted(t, t_walk - 1.0))
    return GaitInput(kind=kind, rate_hz=rate_hz, noise_deg=noise_deg, cadence=cadence,
                     history=history, seed=seed, dt=dt, theta=theta, ev=ev,
                     n_prefix=n_prefix, phase_true=walking_phase, omega_true=omega,
                     events_t=events[:-1], event_class=cls, walk_end_t=float(events[-1]),
                     dropouts=drops)
