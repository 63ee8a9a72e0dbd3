"""Proportional valve + pneumatic muscle + moment arm: command [mV] -> joint torque [Nm].

Valve (Festo MPYE-5 style 5/3 proportional, as on Lintzen's PAFO): command 0–10 V,
5 V centre closed, above 5 V opens supply -> muscle, below opens muscle -> exhaust.
Normalised opening y = (V − 5 V) / 5 V in [−1, 1] with a closed band of ±deadband
around 5 V; the spool follows the command with a first-order lag (time constant
``valve_time_constant_s``; the *slow valve* fault multiplies it).

Muscle pressure P (gauge, kPa), finite fill and exhaust rates::

    dP/dt = y+ (P_s − P) / T_fill − y− P / T_exhaust − λ_leak P

(exhaust is slower than fill, as the PAFO's "slow deflation" in Lintzen §4; the
*leaking muscle* fault sets λ_leak [1/s]).

Muscle force, Tondu & Lopez (2000) static model of a McKibben muscle::

    F = π r0² P [a (1 − k ε)² − b],  a = 3 / tan² α0,  b = 1 / sin² α0

with contraction ε = ε0 + torque_sign · r_m · q / L0 (q joint angle [rad]); force is
clamped to ≥ 0 (a muscle only pulls; beyond its maximum contraction it is slack).
Torque on the joint: τ = torque_sign · r_m · F.
"""
from __future__ import annotations

import math

__all__ = ["Actuator", "MODE_VENT", "MODE_HOLD", "MODE_PROPORTIONAL", "CLOSED_MV"]

MODE_VENT, MODE_HOLD, MODE_PROPORTIONAL = 0, 1, 2
CLOSED_MV = 5000.0


class Actuator:
    """One leg's valve + muscle. ``step(dt, q_rad)`` -> torque [Nm]."""

    def __init__(self, cfg: dict):
        self.ps = cfg["supply_kpa"]
        self.t_fill = cfg["fill_time_s"]
        self.t_exh = cfg["exhaust_time_s"]
        self.tau_v = cfg["valve_time_constant_s"]
        self.deadband = cfg["deadband_mv"]
        r0 = cfg["muscle_diameter_mm"] * 0.5e-3
        self.area = math.pi * r0 * r0  # m^2
        a0 = math.radians(cfg["braid_angle_deg"])
        self.a = 3.0 / math.tan(a0) ** 2
        self.b = 1.0 / math.sin(a0) ** 2
        self.k = cfg["contraction_gain"]
        self.eps_max = (1.0 - math.sqrt(self.b / self.a)) / self.k
        self.eps0 = cfg["rest_contraction"]
        self.r_m = cfg["moment_arm_m"]
        self.l0 = cfg["muscle_length_mm"] * 1e-3
        self.sign = cfg["torque_sign"]
        self.slow_factor = 1.0  # fault: slow valve
        self.leak = 0.0  # fault: leaking muscle [1/s]
        self.reset()

    def reset(self) -> None:
        self.command_mv = CLOSED_MV  # what the valve electronics drive the spool to
        self.y = 0.0  # spool opening [-1, 1]
        self.p_kpa = 0.0
        self.force_n = 0.0
        self.torque_nm = 0.0
        self.eps = self.eps0

    def set_command(self, mode: int, setpoint_mv: float) -> None:
        """Apply an RPDO (or the valve's own vent): mode VENT / HOLD / PROPORTIONAL."""
        if mode == MODE_VENT:
            self.command_mv = 0.0
        elif mode == MODE_HOLD:
            self.command_mv = CLOSED_MV
        else:
            self.command_mv = min(max(float(setpoint_mv), 0.0), 10000.0)

    def opening_target(self) -> float:
        d = self.command_mv - CLOSED_MV
        if abs(d) <= self.deadband:
            return 0.0
        return max(-1.0, min(1.0, (d - math.copysign(self.deadband, d))
                             / (CLOSED_MV - self.deadband)))

    def force_at(self, p_kpa: float, eps: float) -> float:
        """Tondu-Lopez muscle force [N] at pressure [kPa] and contraction [-]."""
        if eps >= self.eps_max or p_kpa <= 0.0:
            return 0.0
        e = 1.0 - self.k * max(eps, 0.0)
        return max(0.0, self.area * p_kpa * 1e3 * (self.a * e * e - self.b))

    def step(self, dt: float, q_rad: float) -> float:
        """Advance valve and pressure by dt; return the torque [Nm] at joint angle q."""
        tv = self.tau_v * self.slow_factor
        target = self.opening_target()
        self.y += (target - self.y) * min(1.0, dt / tv)
        y = self.y
        p = self.p_kpa
        dp = -self.leak * p
        if y > 0.0:
            dp += y * (self.ps - p) / self.t_fill
        elif y < 0.0:
            dp += y * p / self.t_exh
        p += dp * dt
        self.p_kpa = min(max(p, 0.0), self.ps)
        self.eps = self.eps0 + self.sign * self.r_m * q_rad / self.l0
        self.force_n = self.force_at(self.p_kpa, self.eps)
        self.torque_nm = self.sign * self.r_m * self.force_n
        return self.torque_nm
