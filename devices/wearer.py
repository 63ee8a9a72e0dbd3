"""A person walking in a bilateral orthosis: sagittal hip/knee/ankle angles and GRF per foot.

Joint angles (flexion / dorsiflexion positive, degrees in the tables, radians out)
are Fourier series in the gait cycle u in [0, 1) with u = 0 at heel strike. The
coefficients below were fitted by least squares (7 harmonics, max deviation from the
key points 0.4° hip, 1.4° knee, 0.7° ankle) to key points read from the normative
sagittal curves of healthy adults at natural cadence in D. A. Winter, *Biomechanics
and Motor Control of Human Movement*, 4th ed. (2009), chapter 4 (hip, knee, ankle
angle vs % stride; about 1.3–1.4 m/s, toe off at 60 %). The key points are a reading
of the figures, not Winter's tabulated data, and are listed in ``WINTER_KEYPOINTS``.

Speed dependence (v in m/s):
- stride frequency f(v) = 0.90 Hz · (v / 1.2)^0.45 (power law between stride length,
  frequency and speed, cf. Grieve & Gear 1966; gives 1.45 s at 0.67 m/s, 1.11 s at
  1.2 m/s, like tum_walk_* and Yan's 2.4–4.4 km/h);
- stance fraction s(v) = 0.655 − 0.045 v (62.5 % slow, 60 % at 1.2 m/s), applied by a
  smooth phase warp w = u + c sin(2πu)/2π that maps u = s(v) to Winter's toe off
  (w = 0.6), so contact timing and the joint curves stay consistent;
- range of motion grows with speed: deviations from the mean scale by
  k_j(v) = 1 + g_j (v − 1.2) with g = 0.35 (hip), 0.30 (knee), 0.15 (ankle) per m/s
  (the direction of Lelas et al. 2003, magnitudes chosen, not fitted).
Stride-to-stride variability: per stride a period factor ~ 1 + N(0, stride_cv) and an
amplitude factor ~ 1 + N(0, amplitude_cv), blended smoothly (smoothstep) across the
stride so angles stay C1. Left and right are half a stride apart (right = left + 0.5).

Standing and stopping: an activation a in [0, 1] follows "walking" (speed > 0) over
0.8 s (smoothstep); angles blend to a standing pose and each foot's force to half the
body weight; the gait phase stops advancing when a = 0, and resumes from there.

Vertical GRF per foot in stance (x = u / s in [0, 1]): BW (A sin πx + B sin 3πx), a
double hump (A = 1.1, B = 0.21 + 0.49 (v − 0.67), clamped to [0.1, 0.45]: peaks
≈ 1.0 BW and valley 0.9 BW slow, peaks 1.1 BW and valley 0.75 BW at 1.2 m/s). CoP from
the heel: L (0.05 + 0.80 x^0.7). In swing the force is 0 and the CoP is NaN (no contact).

Interaction: on the actuated joint of each leg the angle is nominal + e, with
J ë + B ė + K e = τ (the orthosis torque, Nm): zero torque walks the nominal pattern;
a high-gain controller feeding back on this joint can destabilise it.

Truth derivatives are analytic along the phase (chain rule through the warp) plus the
first derivative of the slow amplitude modulation; its second derivative and the
derivative of the frequency are taken by finite differences over one tick.
"""
from __future__ import annotations

import math
import random

import numpy as np

from .config import SCHEMA
from .profiles import SpeedProfile

__all__ = ["Wearer", "WINTER_FOURIER", "WINTER_KEYPOINTS", "JOINTS", "LEGS",
           "stride_frequency", "stance_fraction"]

JOINTS = ("hip", "knee", "ankle")
LEGS = ("l", "r")
TWO_PI = 2.0 * math.pi
DEG = math.pi / 180.0
G = 9.81

# (% stride, degrees) read from Winter 2009's normative sagittal angle curves.
WINTER_KEYPOINTS = {
    "hip": [(0, 30), (5, 29), (10, 26), (15, 22), (20, 18), (25, 14), (30, 10), (35, 6),
            (40, 2), (45, -2), (50, -6), (55, -8), (60, -5), (65, 2), (70, 10), (75, 18),
            (80, 24), (85, 28), (90, 30), (95, 30.5)],
    "knee": [(0, 3), (5, 10), (10, 16), (15, 18), (20, 17), (25, 13), (30, 9), (35, 6),
             (40, 5), (45, 7), (50, 12), (55, 22), (60, 36), (65, 50), (70, 60), (72, 62),
             (75, 61), (80, 55), (85, 42), (90, 25), (95, 9)],
    "ankle": [(0, 0), (5, -5), (8, -6), (10, -4), (15, 0), (20, 3), (25, 5), (30, 7),
              (35, 8), (40, 9), (45, 10), (50, 8), (55, 2), (60, -10), (62, -14), (65, -16),
              (68, -13), (70, -10), (75, -4), (80, -1), (85, 0), (90, 1), (95, 0.5)],
}
# joint -> (a0, [a1..a7] cos, [b1..b7] sin), degrees: q(u) = a0 + Σ a_k cos 2πku + b_k sin 2πku
WINTER_FOURIER = {
    "hip": (13.925, [17.983, -1.902, 0.081, 0.057, -0.081, -0.007, -0.062],
            [-0.81, -2.7, 1.244, -0.176, 0.203, -0.037, 0.042]),
    "knee": (23.84, [-1.524, -14.08, -1.921, -1.058, -0.543, -0.243, -0.048],
             [-21.452, 5.54, 2.847, 0.304, 0.436, 0.276, 0.119]),
    "ankle": (0.08, [-1.891, 1.433, -2.759, 1.925, -0.06, 0.135, 0.505],
              [5.738, -6.092, 0.105, -0.089, -1.134, 0.267, -0.046]),
}
ROM_GAIN = {"hip": 0.35, "knee": 0.30, "ankle": 0.15}  # per m/s around 1.2 m/s
STAND_POSE_DEG = {"hip": 3.0, "knee": 4.0, "ankle": 1.0}
WINTER_TOE_OFF = 0.60
ACTIVATION_TIME_S = 0.8
V_GAIT_MIN = 0.3  # m/s: slowest speed whose pattern is walked (while stopping/starting)
TABLE_N = 4096
_JOINT_KEYS = tuple(f"{joint}_{leg}_{suf}" for leg in LEGS for joint in JOINTS
                    for suf in ("rad", "rad_s", "rad_s2"))


def stride_frequency(v: float) -> float:
    """Stride frequency [Hz] at speed v [m/s]."""
    return 0.90 * (max(v, V_GAIT_MIN) / 1.2) ** 0.45


def stance_fraction(v: float) -> float:
    return 0.655 - 0.045 * max(v, V_GAIT_MIN)


def fourier_eval(joint: str, u: np.ndarray, deriv: int = 0) -> np.ndarray:
    """Winter curve of ``joint`` [deg] (or its deriv-th derivative per cycle^deriv)."""
    a0, a, b = WINTER_FOURIER[joint]
    out = np.full_like(u, a0 if deriv == 0 else 0.0, dtype=float)
    for k, (ak, bk) in enumerate(zip(a, b), start=1):
        w = TWO_PI * k
        c, s = np.cos(w * u), np.sin(w * u)
        if deriv == 0:
            out += ak * c + bk * s
        elif deriv == 1:
            out += w * (-ak * s + bk * c)
        else:
            out += -w * w * (ak * c + bk * s)
    return out


def _tables() -> dict[str, tuple[list[float], list[float], list[float]]]:
    u = np.arange(TABLE_N + 1) / TABLE_N
    out = {}
    for j in JOINTS:
        a0 = WINTER_FOURIER[j][0]
        out[j] = ((fourier_eval(j, u) - a0).tolist(), fourier_eval(j, u, 1).tolist(),
                  fourier_eval(j, u, 2).tolist())
    return out


_TABLES = _tables()


def _smoothstep(x: float) -> tuple[float, float]:
    """(S(x), S'(x)) of the cubic smoothstep on [0, 1]."""
    if x <= 0.0:
        return 0.0, 0.0
    if x >= 1.0:
        return 1.0, 0.0
    return x * x * (3.0 - 2.0 * x), 6.0 * x * (1.0 - x)


class Wearer:
    """Bilateral walking model advanced one tick at a time (``step``)."""

    def __init__(self, cfg: dict, profile: SpeedProfile, *, seed: int = 0,
                 actuated_joint: str = "ankle", joint_cfg: dict | None = None):
        self.cfg = cfg
        self.profile = profile
        self.rng = random.Random(seed)
        self.bw = cfg["body_mass_kg"] * G
        self.foot_mm = cfg["foot_length_mm"]
        self.stride_cv = cfg["stride_cv"]
        self.amp_cv = cfg["amplitude_cv"]
        self.event = cfg["phase_event"]
        self.actuated = actuated_joint
        jc = joint_cfg or {k: v[1] for k, v in SCHEMA["emulator.joint"].items()}
        self.J, self.K, self.B = (jc["inertia_kgm2"], jc["stiffness_nm_per_rad"],
                                  jc["damping_nms_per_rad"])
        self.t = 0.0
        self.p = 0.0  # left-leg gait cycles since start (u = frac(p), 0 = left heel strike)
        self.pd = 0.0  # dp/dt [cycles/s]
        self.pdd = 0.0
        self.speed = profile.speed(0.0)
        self.v_gait = max(self.speed, 1.0)
        self.act_lin = 1.0 if self.speed > 0 else 0.0
        self.stopped_override = False
        # per-stride random factors, indexed by stride number (floor of leg phase)
        self._period: dict[int, float] = {}
        self._amp: dict[int, float] = {}
        self.e = [0.0, 0.0]  # interaction deviation of the actuated joint [rad], per leg
        self.ed = [0.0, 0.0]
        self.edd = [0.0, 0.0]
        # outputs (filled by _sample); index [leg][joint]
        self.q = [[0.0] * 3 for _ in LEGS]
        self.qd = [[0.0] * 3 for _ in LEGS]
        self.qdd = [[0.0] * 3 for _ in LEGS]
        self.phase = [0.0, 0.0]
        self.grf = [0.0, 0.0]
        self.cop = [math.nan, math.nan]
        self.contact = [False, False]
        self._m_prev = [[None] * 3 for _ in LEGS]
        self._md_prev = [[0.0] * 3 for _ in LEGS]
        self._pd_prev = None
        self.step(0.0, 0.0, 0.0)

    # -- per-stride variability -------------------------------------------
    def _factor(self, table: dict[int, float], k: int, cv: float) -> float:
        f = table.get(k)
        if f is None:
            f = 1.0 + cv * self.rng.gauss(0.0, 1.0) if cv > 0 else 1.0
            f = min(max(f, 1.0 - 3 * cv), 1.0 + 3 * cv)
            table[k] = f
            table.pop(k - 4, None)  # keep the dicts small
        return f

    def _blend(self, table: dict[int, float], p: float, cv: float) -> tuple[float, float]:
        k = math.floor(p)
        f0, f1 = self._factor(table, k, cv), self._factor(table, k + 1, cv)
        s, sd = _smoothstep(p - k)
        return f0 + (f1 - f0) * s, (f1 - f0) * sd  # value, d/dp

    def set_stopped(self, stopped: bool) -> None:
        """Fault 'wearer stops': override the profile's speed with 0 while True."""
        self.stopped_override = stopped

    # -- one tick ------------------------------------------------------------
    def step(self, dt: float, torque_l: float, torque_r: float) -> None:
        """Advance by dt [s] with the orthosis torques [Nm] and sample at the new time."""
        self.t += dt
        v = 0.0 if self.stopped_override else self.profile.speed(self.t)
        self.speed = v
        walking = v > 0.0
        if walking:
            self.v_gait = max(v, V_GAIT_MIN)
        if dt > 0:
            rate = dt / ACTIVATION_TIME_S
            self.act_lin = min(1.0, self.act_lin + rate) if walking else max(
                0.0, self.act_lin - rate)
        act, _ = _smoothstep(self.act_lin)
        # phase rate: frequency at the gait speed over this stride's period factor
        per, _ = self._blend(self._period, self.p, self.stride_cv)
        pd = stride_frequency(self.v_gait) / per if self.act_lin > 0.0 else 0.0
        self.p += pd * dt
        if dt > 0 and self._pd_prev is not None:
            self.pdd = (pd - self._pd_prev) / dt
        self._pd_prev = pd
        self.pd = pd
        # interaction dynamics of the actuated joints (semi-implicit Euler)
        for i, tau in enumerate((torque_l, torque_r)):
            if dt > 0:
                edd = (tau - self.K * self.e[i] - self.B * self.ed[i]) / self.J
                self.ed[i] += edd * dt
                self.e[i] += self.ed[i] * dt
                self.edd[i] = edd
        self._sample(dt, v, act)

    def _sample(self, dt: float, v: float, act: float) -> None:
        vg = self.v_gait
        s = stance_fraction(vg)
        c = (WINTER_TOE_OFF - s) * TWO_PI / math.sin(TWO_PI * s)
        bump = min(max(0.21 + 0.49 * (vg - 0.67), 0.1), 0.45)
        pd, pdd = self.pd, self.pdd
        ai = JOINTS.index(self.actuated)
        for leg in (0, 1):
            pl = self.p + 0.5 * leg
            u = pl - math.floor(pl)
            amp, _ = self._blend(self._amp, pl, self.amp_cv)
            # warp u -> w (Winter's cycle), and its derivatives
            su, cu = math.sin(TWO_PI * u), math.cos(TWO_PI * u)
            w = u + c * su / TWO_PI
            wu = 1.0 + c * cu
            wuu = -TWO_PI * c * su
            x = w * TABLE_N
            i = int(x)
            if i >= TABLE_N:
                i = TABLE_N - 1
            fr = x - i
            wd = wu * pd  # dw/dt
            wdd = wuu * pd * pd + wu * pdd
            for j, joint in enumerate(JOINTS):
                tab0, tab1, tab2 = _TABLES[joint]
                D = tab0[i] + (tab0[i + 1] - tab0[i]) * fr
                D1 = tab1[i] + (tab1[i + 1] - tab1[i]) * fr
                D2 = tab2[i] + (tab2[i + 1] - tab2[i]) * fr
                kv = 1.0 + ROM_GAIN[joint] * (vg - 1.2)
                a0 = WINTER_FOURIER[joint][0]
                stand = STAND_POSE_DEG[joint]
                m = act * kv * amp  # modulation of the deviation
                # slow modulation derivative: amplitude via phase, activation/speed by FD
                m_prev = self._m_prev[leg][j]
                md = (m - m_prev) / dt if (dt > 0 and m_prev is not None) else 0.0
                mdd = (md - self._md_prev[leg][j]) / dt if (dt > 0 and m_prev is not None) else 0.0
                self._m_prev[leg][j] = m
                self._md_prev[leg][j] = md
                qdeg = stand + act * (a0 - stand) + m * D
                dD = D1 * wd
                ddD = D2 * wd * wd + D1 * wdd
                qd_deg = md * D + m * dD
                qdd_deg = mdd * D + 2.0 * md * dD + m * ddD
                q, qd, qdd = qdeg * DEG, qd_deg * DEG, qdd_deg * DEG
                if j == ai:
                    q += self.e[leg]
                    qd += self.ed[leg]
                    qdd += self.edd[leg]
                self.q[leg][j] = q
                self.qd[leg][j] = qd
                self.qdd[leg][j] = qdd
            # ground contact
            if u < s:
                xs = u / s
                fw = self.bw * (1.1 * math.sin(math.pi * xs) + bump * math.sin(3 * math.pi * xs))
                copw = self.foot_mm * (0.05 + 0.80 * xs ** 0.7)
            else:
                fw, copw = 0.0, math.nan
            half = 0.5 * self.bw
            f = act * fw + (1.0 - act) * half
            if fw > 0.0:
                cop = act * copw + (1.0 - act) * 0.45 * self.foot_mm
            elif act < 1.0:
                cop = 0.45 * self.foot_mm
            else:
                cop = math.nan
            self.grf[leg] = f
            self.cop[leg] = cop
            self.contact[leg] = f > 0.0
            # true phase: 0 at the chosen event
            ev = 0.0 if self.event == "heel_strike" else s
            ph = u - ev
            self.phase[leg] = TWO_PI * (ph - math.floor(ph))
        self.stance = s

    # -- truth records -------------------------------------------------------
    def truth_joints(self) -> dict:
        q, qd, qdd = self.q, self.qd, self.qdd
        return dict(zip(_JOINT_KEYS, [v for leg in (0, 1) for j in (0, 1, 2)
                                      for v in (q[leg][j], qd[leg][j], qdd[leg][j])]))

    def truth_phase(self) -> dict:
        return {
            "phase_l_rad": self.phase[0], "phase_r_rad": self.phase[1],
            "stride_l": math.floor(self.p), "stride_r": math.floor(self.p + 0.5),
            "freq_hz": self.pd, "speed_mps": self.speed, "walking": self.act_lin > 0.0,
            "stance_fraction": self.stance,
            "grf_l_n": self.grf[0], "grf_r_n": self.grf[1],
            "cop_l_mm": None if self.cop[0] != self.cop[0] else self.cop[0],
            "cop_r_mm": None if self.cop[1] != self.cop[1] else self.cop[1],
            "contact_l": self.contact[0], "contact_r": self.contact[1],
        }
