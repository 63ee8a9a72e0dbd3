"""Equation-level NumPy reference of the estimator, written from the papers (tests, bench).

It implements the papers' equations and the papers' own definitions of the gait events, and
nothing of the C design: no detector state machine, no fitted peaks, no back-extrapolated
heel strikes, no settled kernel weights, no convergence logic, no re-seeding. The C design
choices are tested against generated signals with known truth instead
(tests/estimator/test_est_design.py); here the C's paper configurations are compared with
the equations.

- ``RefAO``: Ronsse 2013 eqs 1-6, Yan 2017 eqs 1-5 (error normalised by sum |alpha_i|) and
  eqs 12-16 (bilateral). Explicit Euler with libm sin/cos of the phases: F from the current
  state, every equation with the old state, omega clamped to the band, outputs from the new
  state; a non-finite sample (or dt > dt_max) learns nothing and the phases advance at i w.
- ``RefKernel``: Ronsse eqs 7-13 / Lintzen eqs 8-11: every kernel, the RLS update as
  printed (per-kernel inverse covariance, forgetting lambda, clamped at p_max), the weights
  seeded with the first sample, derivatives by the exact quotient rule; the learning weights.
  ``RefKernel.step_locked``: the phase lock of csrc/gs_kernel.h (gaitsync's, not a paper's:
  a Kalman filter on the kernel's phase, frequency, the stride's gain and offset), written
  from that header's description, plain matrix algebra.
- ``yan_peaks``: Yan 2.2.1: "the maximum HJA was detected when the difference between the
  current angle and the previous angle changed from positive to negative", inside the window
  theta >= alpha0 + beta alpha1; ``threshold_strikes``: Yan 2.1.2, "detected when the vGRF
  overcomes a certain threshold" (the first sample at or above it).
- ``RefPhase``: Yan eqs 6-11 given the detections: the gate t* - t_k >= rho 2 pi/omega(t*)
  (eq 6), phi_n (eq 7), P_e (eq 8), its re-wrap (eq 9), eq 10 integrated exactly (the
  exponential of the integral of omega from t_k) from the sample the event is known at,
  phase = phi_n + phi_e (eq 11 with the sign that makes it 0 at events, DESIGN.md
  section 3).
- ``RefBaselines``: Yan 2.2.3: Lenzi omega (t - t_k); Ferris 2 pi (t - t_k) / mean of the
  last ten strides (2 pi / omega before one is known).
- ``RefKalman``: a chain of three integrators driven by white jerk noise, matrix algebra.
"""
from __future__ import annotations

import math

import numpy as np

TWO_PI = 2.0 * math.pi


def wrap2pi(a: float) -> float:
    a = math.fmod(a, TWO_PI)
    if a < 0:
        a += TWO_PI
    return a if a < TWO_PI else 0.0


def wrap_pi(a: float) -> float:
    a = wrap2pi(a)
    return a - TWO_PI if a > math.pi else a


class RefAO:
    """Ronsse 2013 eqs 1-6 / Yan 2017 eqs 1-5 (and 12-16 in step_bilateral)."""

    def __init__(self, K, nu_phi, nu_omega, eta, normalize, amp_floor, omega0, omega_min,
                 omega_max, dt_max):
        self.K, self.nu_phi, self.nu_omega, self.eta = K, nu_phi, nu_omega, eta
        self.normalize, self.amp_floor = normalize, amp_floor
        self.omega0, self.omega_min, self.omega_max, self.dt_max = (omega0, omega_min,
                                                                    omega_max, dt_max)
        self.i = np.arange(1, K + 1, dtype=float)
        self.reset()

    @classmethod
    def from_c(cls, p):
        return cls(p.harmonics, p.nu_phi, p.nu_omega, p.eta, bool(p.normalize), p.amp_floor,
                   p.omega0, p.omega_min, p.omega_max, p.dt_max)

    def reset(self):
        self.phi = np.zeros(self.K)
        self.alpha = np.zeros(self.K)
        self.alpha0 = 0.0
        self.omega = self.omega0
        self.err = 0.0

    def theta_hat(self):
        return self.alpha0 + float(np.sum(self.alpha * np.sin(self.phi)))       # eq 5

    def _clamp(self):
        self.omega = min(max(self.omega, self.omega_min), self.omega_max)

    def step(self, theta, dt):
        if not (dt > 0 and math.isfinite(dt)):
            return self.outputs()
        learn = math.isfinite(theta) and dt <= self.dt_max
        F = theta - self.theta_hat() if learn else 0.0
        nrm = max(float(np.sum(np.abs(self.alpha))), self.amp_floor)
        Fn = F / nrm if self.normalize else F
        w = self.omega
        s, c = np.sin(self.phi), np.cos(self.phi)
        self.omega = w + dt * self.nu_omega * Fn * c[0]                               # eq 2
        self.alpha0 += dt * self.eta * F                                              # eq 4
        self.alpha = self.alpha + dt * self.eta * F * s                               # eq 3
        self.phi = np.array([wrap2pi(x) for x in
                             self.phi + dt * (self.i * w + self.nu_phi * Fn * c)])    # eq 1
        self.err = F
        self._clamp()
        return self.outputs()

    def step_bilateral(self, theta_l, theta_r, dt):
        """Yan eqs 12-16: right = left shifted by i*pi per harmonic."""
        sh = math.pi * self.i
        if dt > 0 and math.isfinite(dt):
            s, c = np.sin(self.phi), np.cos(self.phi)
            sr = np.sin(self.phi + sh)
            vl = math.isfinite(theta_l) and dt <= self.dt_max
            vr = math.isfinite(theta_r) and dt <= self.dt_max
            fl = theta_l - (self.alpha0 + np.sum(self.alpha * s)) if vl else 0.0       # eq 12
            fr = theta_r - (self.alpha0 + np.sum(self.alpha * sr)) if vr else 0.0      # eq 13
            nrm = max(float(np.sum(np.abs(self.alpha))), self.amp_floor) if self.normalize else 1.0
            w = self.omega
            self.omega = w + dt * self.nu_omega / nrm * (fl * c[0] + fr * math.cos(
                self.phi[0] + math.pi))                                               # eq 14
            self.alpha0 += dt * self.eta * (fl + fr)                                  # eq 16
            self.alpha = self.alpha + dt * self.eta * (fl * s + fr * sr)              # eq 15
            self.phi = np.array([wrap2pi(x) for x in
                                 self.phi + dt * (self.i * w + self.nu_phi * fl / nrm * c)])
            self.err = fl
            self._clamp()
        left = self.outputs()
        iw = self.i * self.omega
        sr = np.sin(self.phi + sh)
        right = dict(left)
        right["theta_hat"] = self.alpha0 + float(np.sum(self.alpha * sr))
        right["dtheta_hat"] = float(np.sum(self.alpha * iw * np.cos(self.phi + sh)))
        right["ddtheta_hat"] = float(-np.sum(self.alpha * iw ** 2 * sr))
        return left, right

    def outputs(self):
        iw = self.i * self.omega
        s, c = np.sin(self.phi), np.cos(self.phi)
        return {"theta_hat": self.theta_hat(),
                "dtheta_hat": float(np.sum(self.alpha * iw * c)),                     # eq 6
                "ddtheta_hat": float(-np.sum(self.alpha * iw ** 2 * s)),
                "phi1": float(self.phi[0]), "omega": self.omega, "alpha0": self.alpha0,
                "alpha1": float(self.alpha[0]), "amp_sum": float(np.sum(np.abs(self.alpha))),
                "err": self.err}

    def run(self, theta, dt):
        rows = [self.step(float(x), float(dt if np.ndim(dt) == 0 else dt[k]))
                for k, x in enumerate(theta)]
        return {k: np.array([r[k] for r in rows]) for k in rows[0]}


class RefKernel:
    """Ronsse eqs 7-13 / Lintzen eqs 8-11, all kernels, exact quotient rule, the learning
    weights (the papers')."""

    def __init__(self, N, h, lam, p0, p_max, shift, lock=None):
        self.N, self.h, self.lam, self.p0, self.p_max, self.shift = N, h, lam, p0, p_max, shift
        self.lock = lock        # dict of the lock parameters (gs_kernel.h), None: no lock
        self.c = TWO_PI * np.arange(N) / N
        self.reset()

    @classmethod
    def from_c(cls, p):
        lock = {k: getattr(p, k) for k in ("lock_q_omega", "lock_phase_var", "lock_omega_var",
                                            "lock_r_min", "err_tau_s", "lock_max_rad",
                                            "lock_q_gain", "lock_q_offset", "lock_tau_s",
                                            "lock_corr_s")}
        lock["on"] = bool(p.lock)
        return cls(p.n_kernels, p.width_h, getattr(p, "lambda"), p.p0, p.p_max, p.shift_rad,
                   lock)

    def reset(self):
        self.w = np.zeros(self.N)
        self.P = np.full(self.N, self.p0)
        self.init = False
        self.psi, self.wk, self.locked, self.relocks = 0.0, 0.0, False, 0
        self.gain, self.offset = 1.0, 0.0
        self.LP = np.zeros((4, 4))
        self.err2 = 0.0

    def _kf_update(self, y, H, r):
        """Kalman measurement update of x = (psi, omega_k, gain, offset): y = H x + noise."""
        S = H @ self.LP @ H + r
        if not (S > 0 and math.isfinite(S) and math.isfinite(y)):
            return
        K = self.LP @ H / S
        self.psi += K[0] * y
        self.wk += K[1] * y
        self.gain += K[2] * y
        self.offset += K[3] * y
        self.LP = self.LP - np.outer(K, H @ self.LP)

    def _mean(self):
        return float(np.mean(self.w))

    def step_locked(self, theta, phi1, omega, dt):
        """The phase lock of csrc/gs_kernel.h around ``step``."""
        L = self.lock
        ok_dt = dt > 0 and math.isfinite(dt)
        if not L["on"] or not math.isfinite(phi1) or not math.isfinite(omega) or not ok_dt:
            self.psi, self.wk, self.locked = phi1, omega, False
            self.gain, self.offset = 1.0, 0.0
            seeded = self.init
            out = self.step(theta, phi1, omega)
            if math.isfinite(theta) and seeded and ok_dt:
                self.err2 += min(dt / L["err_tau_s"], 1.0) * ((theta - out["value"]) ** 2 - self.err2)
            return dict(out, psi=phi1, omega_k=omega)
        if not self.locked or abs(wrap_pi(self.psi - phi1)) > L["lock_max_rad"]:
            self.relocks += int(self.locked)
            self.psi, self.wk, self.locked = phi1, omega, True
            self.gain, self.offset = 1.0, 0.0
            self.LP = np.diag([L["lock_phase_var"], L["lock_omega_var"],
                               L["lock_q_gain"] * L["lock_tau_s"] / 2,
                               L["lock_q_offset"] * L["lock_tau_s"] / 2])
        else:               # psi' = omega_k; omega_k random walk; gain, offset revert to 1, 0
            rho = math.exp(-dt / L["lock_tau_s"])
            F = np.array([[1.0, dt, 0, 0], [0, 1.0, 0, 0], [0, 0, rho, 0], [0, 0, 0, rho]])
            self.psi = wrap2pi(self.psi + self.wk * dt)
            self.gain = 1.0 + rho * (self.gain - 1.0)
            self.offset *= rho
            self.LP = F @ self.LP @ F.T + np.diag([0.0, L["lock_q_omega"] * dt,
                                                   L["lock_q_gain"] * dt, L["lock_q_offset"] * dt])
        wk = self.wk
        m0 = self._mean()                               # m of this tick (before learning)
        if math.isfinite(theta) and self.init:          # the waveform at the predicted psi
            f, df, _ = self._sums(self.psi, wk)
            m = m0
            res = theta - (self.offset + m + self.gain * (f - m))
            self.err2 += min(dt / L["err_tau_s"], 1.0) * (res * res - self.err2)
            if abs(wk) > 1e-3:
                corr = L["lock_corr_s"] / dt if L["lock_corr_s"] > dt else 1.0
                self._kf_update(res, np.array([self.gain * df / wk, 0.0, f - m, 1.0]),
                                L["lock_r_min"] + self.err2 * corr)
        self._kf_update(wrap_pi(phi1 - self.psi), np.array([1.0, 0, 0, 0]), L["lock_phase_var"])
        self._kf_update(omega - self.wk, np.array([0, 1.0, 0, 0]), L["lock_omega_var"])
        self.psi = wrap2pi(self.psi)
        self.wk = max(self.wk, 1e-3)
        out = self.step(theta, self.psi, self.wk)       # learn and evaluate at the new psi
        m, g, b = m0, self.gain, self.offset
        out = {"value": b + m + g * (out["value"] - m), "dvalue": g * out["dvalue"],
               "ddvalue": g * out["ddvalue"], "q_ref": b + m + g * (out["q_ref"] - m),
               "dq_ref": g * out["dq_ref"]}
        return dict(out, psi=self.psi, omega_k=self.wk)

    def _sums(self, phi, omega):
        d = phi - self.c
        psi = np.exp(self.h * (np.cos(d) - 1.0))                                      # eq 7
        dpsi = -psi * self.h * np.sin(d) * omega                                      # eq 10
        ddpsi = -dpsi * self.h * np.sin(d) * omega - psi * self.h * np.cos(d) * omega ** 2  # 13
        s0, s1 = psi.sum(), (psi * self.w).sum()
        if not s0 > 0:
            return 0.0, 0.0, 0.0
        ds0, ds1 = dpsi.sum(), (dpsi * self.w).sum()
        dds0, dds1 = ddpsi.sum(), (ddpsi * self.w).sum()
        v = s1 / s0
        dv = (ds1 * s0 - s1 * ds0) / s0 ** 2                                          # eq 9
        ddv = (dds1 - 2 * dv * ds0 - v * dds0) / s0
        return v, dv, ddv

    def step(self, theta, phi, omega):
        valid = math.isfinite(theta) and math.isfinite(phi)
        if not math.isfinite(phi):
            phi = 0.0
        if valid and not self.init:
            self.w[:] = theta
            self.init = True
        if valid:
            psi = np.exp(self.h * (np.cos(phi - self.c) - 1.0))
            with np.errstate(divide="ignore"):
                P = (self.P - self.P ** 2 / (self.lam / psi + self.P)) / self.lam         # eq 8
            P = np.minimum(P, self.p_max)
            self.w = self.w + psi * P * (theta - self.w)
            self.P = P
        v, dv, ddv = self._sums(phi, omega)
        q, dq, _ = self._sums(phi + self.shift, omega) if self.shift != 0 else (v, dv, ddv)
        return {"value": v, "dvalue": dv, "ddvalue": ddv, "q_ref": q, "dq_ref": dq}


def yan_peaks(theta, alpha0, alpha1, beta):
    """Sample indices of Yan's hip peaks (2.2.1): sample j-1 where the difference to the
    previous sample turns from positive to negative, inside theta >= alpha0 + beta |alpha1|
    (the oscillators' offset and amplitude at that sample). Reported at j, the sample that
    shows the decrease."""
    out = []
    for j in range(2, len(theta)):
        a, b, c = theta[j - 2], theta[j - 1], theta[j]
        if not (math.isfinite(a) and math.isfinite(b) and math.isfinite(c)):
            continue
        if b - a > 0 and c - b < 0 and b >= alpha0[j - 1] + beta * abs(alpha1[j - 1]):
            out.append(j)
    return out


def threshold_strikes(ev, threshold):
    """Sample indices where the event signal reaches the threshold from below (Yan 2.1.2)."""
    out = []
    for j in range(1, len(ev)):
        if math.isfinite(ev[j - 1]) and math.isfinite(ev[j]) and ev[j - 1] < threshold <= ev[j]:
            out.append(j)
    return out


class RefPhase:
    """Yan eqs 6-11 over a run of the oscillators, given the detections as (sample index of
    the decision, event time t*, phi_n at t*)."""

    def __init__(self, rho, kp):
        self.rho, self.kp = rho, kp

    def run(self, t, phi1, omega, detections):
        """t: sample times (s); phi1, omega: the oscillators' per sample; detections sorted
        by decision index. Returns phase, phi_e, the accepted (index, t_k) list."""
        n = len(t)
        phase, phi_e_out = np.zeros(n), np.zeros(n)
        det = {j: (te, phin) for j, te, phin in detections}
        t_k, pe_t, phi_e, eps, events, decay = -1.0, 0.0, 0.0, 0.0, 0, 0.0
        accepted = []
        for j in range(n):
            if j > 0 and events > 0:
                # eq 10, phi_e' = eps w e^{-int_{t_k}^t w}, integrated exactly over the step
                nd = decay * math.exp(-omega[j] * (t[j] - t[j - 1]))
                phi_e += eps * (decay - nd)
                decay = nd
            if j in det:
                te, phin = det[j]
                if t_k < 0 or te - t_k >= self.rho * TWO_PI / omega[j]:      # eq 6
                    pe = -phin if phin < math.pi else TWO_PI - phin          # eq 8
                    pt = pe
                    if events > 0:                                           # eq 9
                        if pe > math.pi / 2 and pe_t < -math.pi / 2:
                            pt = pe - TWO_PI
                        elif pe < -math.pi / 2 and pe_t > math.pi / 2:
                            pt = pe + TWO_PI
                    pe_t = pt
                    d = pt - phi_e
                    if abs(d) > math.pi:                 # the lock slipped a turn
                        d = wrap_pi(d)
                    eps = self.kp * d                    # epsilon_phi(t_k)
                    t_k = te
                    decay = math.exp(-omega[j] * (t[j] - te))  # eq 10 from t_k, known at t[j]
                    events += 1
                    accepted.append((j, te))
            phin = wrap2pi(phi1[j])                                          # eq 7
            phase[j] = wrap2pi(phin + phi_e)                                 # eq 11
            phi_e_out[j] = phi_e
        return phase, phi_e_out, accepted


class RefBaselines:
    """Lenzi and Ferris phases (Yan 2017 section 2.2.3) from accepted event times."""

    @staticmethod
    def run(t, omega, accepted):
        n = len(t)
        lenzi, ferris = np.zeros(n), np.zeros(n)
        acc = dict(accepted)
        strides: list[float] = []
        t_k = -1.0
        for j in range(n):
            if j in acc:
                if t_k >= 0 and acc[j] > t_k:
                    strides = (strides + [acc[j] - t_k])[-10:]
                t_k = acc[j]
            el = t[j] - t_k if t_k >= 0 else t[j]
            mean = float(np.mean(strides)) if strides else TWO_PI / omega[j]
            lenzi[j] = wrap2pi(omega[j] * el)
            ferris[j] = wrap2pi(TWO_PI * el / mean)
        return lenzi, ferris


class RefKalman:
    """Chain of three integrators driven by white jerk noise; plain matrix algebra."""

    def __init__(self, q, r, p0):
        self.q, self.r, self.p0 = q, r, p0
        self.x = np.zeros(3)
        self.P = np.eye(3) * p0
        self.init = False

    def step(self, z, dt):
        valid = math.isfinite(z)
        if valid and not self.init:
            self.x[0] = z
            self.init = True
        if dt > 0 and math.isfinite(dt):
            F = np.array([[1, dt, dt * dt / 2], [0, 1, dt], [0, 0, 1]])
            Q = self.q * np.array([[dt ** 5 / 20, dt ** 4 / 8, dt ** 3 / 6],
                                   [dt ** 4 / 8, dt ** 3 / 3, dt ** 2 / 2],
                                   [dt ** 3 / 6, dt ** 2 / 2, dt]])
            self.x = F @ self.x
            self.P = F @ self.P @ F.T + Q
            if valid:
                H = np.array([1.0, 0.0, 0.0])
                S = H @ self.P @ H + self.r
                K = self.P @ H / S
                self.x = self.x + K * (z - self.x[0])
                self.P = (np.eye(3) - np.outer(K, H)) @ self.P
        return {"kalman_pos": self.x[0], "kalman_vel": self.x[1], "kalman_acc": self.x[2]}


def paper_pipeline(theta, dt, ao_params, beta, rho, kp, ev=None, threshold=None):
    """The papers' chain on one input: RefAO, Yan's events (peaks in theta, or threshold
    strikes in ev), RefPhase, RefBaselines. Returns a dict of per-sample arrays."""
    ao = RefAO.from_c(ao_params)
    n = len(theta)
    a = ao.run(theta, dt)
    t = np.cumsum(np.full(n, dt) if np.ndim(dt) == 0 else np.asarray(dt))
    if ev is None:
        idx = yan_peaks(theta, a["alpha0"], a["alpha1"], beta)
        dets = [(j, t[j - 1], wrap2pi(a["phi1"][j - 1])) for j in idx]
    else:
        idx = threshold_strikes(ev, threshold)
        dets = [(j, t[j], wrap2pi(a["phi1"][j])) for j in idx]
    phase, phi_e, accepted = RefPhase(rho, kp).run(t, a["phi1"], a["omega"], dets)
    lenzi, ferris = RefBaselines.run(t, a["omega"], accepted)
    return {**a, "t": t, "phase": phase, "phi_e": phi_e, "phase_lenzi": lenzi,
            "phase_ferris": ferris, "accepted": accepted, "detections": dets}
