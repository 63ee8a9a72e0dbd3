"""Independent NumPy reference of the estimator equations (tests and the estimator bench).

Written from the papers and the documented semantics in the C headers, NOT from the C code:
it uses libm sin/cos/exp of the phases directly (no rotation recurrences, no polynomial exp),
the paper's form of the RLS update, every kernel (no skipping), and plain matrix Kalman
algebra. Same ordering conventions as documented in csrc/gs_*.h:
- AO: F from the current state, explicit Euler of all equations with the old state,
  omega clamped, outputs from the updated state; non-finite input or dt > dt_max free-runs.
- kernel: weights seeded with the first valid sample, RLS then evaluation with new weights.
- phase: eq 10 integrated exactly over each step, then event detection.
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


class RefKernel:
    """Ronsse eqs 7-13 / Lintzen eqs 8-11, all kernels, exact quotient rule."""

    def __init__(self, N, h, lam, p0, p_max, shift, settled=False, lock=None):
        self.N, self.h, self.lam, self.p0, self.p_max, self.shift = N, h, lam, p0, p_max, shift
        self.settled = settled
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
                   bool(p.settled), lock)

    def reset(self):
        self.w = np.zeros(self.N)
        self.we = np.zeros(self.N)      # settled weights: copied when the phase is opposite
        self.P = np.full(self.N, self.p0)
        self.init = False
        self.settle_last = -1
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
        return float(np.mean(self.we if self.settled else self.w))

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
        w = self.we if self.settled else self.w
        s0, s1 = psi.sum(), (psi * w).sum()
        if not s0 > 0:
            return 0.0, 0.0, 0.0
        ds0, ds1 = dpsi.sum(), (dpsi * w).sum()
        dds0, dds1 = ddpsi.sum(), (ddpsi * w).sum()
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
            self.we[:] = theta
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
        if self.settled:
            # the kernel opposite the phase (and any skipped since the last tick, up to 8)
            j = int(phi * (self.N / TWO_PI) + 0.5) % self.N
            j = (j + self.N // 2) % self.N
            d = 1 if self.settle_last < 0 else (j - self.settle_last) % self.N
            if d > 8:
                d = 1
            for k in range(d):
                self.we[(j - k) % self.N] = self.w[(j - k) % self.N]
            self.settle_last = j
        return {"value": v, "dvalue": dv, "ddvalue": ddv, "q_ref": q, "dq_ref": dq}


class RefPhase:
    """Yan eqs 6-11 with the documented detector (running max, hysteresis, beta window)."""

    def __init__(self, mode, rho, beta, hyst, kp, hs_on, hs_off, miss, tol, min_amp=0.0):
        self.mode, self.rho, self.beta, self.hyst, self.kp = mode, rho, beta, hyst, kp
        self.min_amp = min_amp
        self.hs_on, self.hs_off, self.miss, self.tol = hs_on, hs_off, miss, tol
        self.t, self.t_k, self.pe_t, self.phi_e, self.eps, self.decay = 0.0, -1.0, 0.0, 0.0, 0.0, 0.0
        self.res, self.prev_res = math.pi, math.pi
        self.in_win, self.run = False, (0.0, 0.0, 0.0, 0.0)
        self.contact, self.have_contact, self.events = False, False, 0
        self.ev_last, self.ev_last_t, self.ev_prev, self.ev_prev_t = math.nan, 0.0, math.nan, 0.0
        self.ev_base, self.t_off = math.nan, -1.0

    @classmethod
    def from_c(cls, p):
        return cls(p.event_mode, p.rho, p.beta, p.peak_hyst, p.kp, p.hs_on, p.hs_off,
                   p.miss_periods, p.lock_tol_rad, p.peak_min_amp)

    def _candidate(self, te, phin, phie, omega):
        T = TWO_PI / omega
        if self.t_k >= 0 and te - self.t_k < self.rho * T:                             # eq 6
            return 0
        pe = -phin if phin < math.pi else TWO_PI - phin                                # eq 8
        pt = pe
        if self.events > 0:                                                            # eq 9
            if pe > math.pi / 2 and self.pe_t < -math.pi / 2:
                pt = pe - TWO_PI
            elif pe < -math.pi / 2 and self.pe_t > math.pi / 2:
                pt = pe + TWO_PI
        self.pe_t = pt
        self.prev_res, self.res = self.res, wrap_pi(phin + phie)
        d = pt - phie
        if abs(d) > math.pi:
            d = wrap_pi(d)
        self.eps = self.kp * d                                                         # eq 10
        self.t_k = te
        self.decay = math.exp(-omega * (self.t - te))
        self.events += 1
        return 1

    def _onset(self, omega):
        """Initial contact: the line through the last two samples back to the swing baseline,
        bounded to [t_off, t] and to 0.1 period before the crossing."""
        t, f2, f1, base = self.t, self.ev_last, self.ev_prev, self.ev_base
        te = t
        if math.isfinite(f1) and math.isfinite(base) and f1 > base and f2 > f1 \
                and t > self.ev_prev_t:
            te = t - (f2 - base) * (t - self.ev_prev_t) / (f2 - f1)
        lo = max(t - 0.1 * TWO_PI / omega, self.t_off)
        return min(lo, t) if te < lo else te

    def step(self, phi1, omega, alpha0, alpha1, theta, ev, dt):
        event = 0
        if not (omega > 0 and math.isfinite(omega)):
            omega = TWO_PI
        phin = wrap2pi(phi1 if math.isfinite(phi1) else 0.0)                           # eq 7
        if dt > 0 and math.isfinite(dt):
            self.t += dt
            if self.events > 0:
                nd = self.decay * math.exp(-omega * dt)      # eq 10: phi_e' = eps w e^{-w(t-tk)}
                self.phi_e += self.eps * (self.decay - nd)
                self.decay = nd
            if self.mode == 1 and math.isfinite(theta) and not abs(alpha1) < self.min_amp:
                thr = alpha0 + self.beta * abs(alpha1)
                fire = False
                if theta >= thr:
                    if not self.in_win or theta > self.run[0]:
                        self.run = (theta, self.t, phin, self.phi_e)
                        self.in_win = True
                    elif theta < self.run[0] - self.hyst:
                        fire = True
                elif self.in_win:
                    fire = True
                if fire:
                    self.in_win = False
                    event = self._candidate(self.run[1], self.run[2], self.run[3], omega)
            elif self.mode == 2 and math.isfinite(ev):
                if ev != self.ev_last:                                  # a new sample
                    self.ev_prev, self.ev_prev_t = self.ev_last, self.ev_last_t
                    self.ev_last, self.ev_last_t = ev, self.t
                if not self.have_contact:
                    self.contact, self.have_contact = ev >= self.hs_on, True
                    if not self.contact:
                        self.ev_base = ev
                elif not self.contact and ev >= self.hs_on:
                    self.contact = True
                    te = self._onset(omega)                             # initial contact
                    event = self._candidate(te, wrap2pi(phin - omega * (self.t - te)),
                                            self.phi_e, omega)
                elif self.contact and ev < self.hs_off:
                    self.contact = False
                    self.t_off, self.ev_base = self.t, ev
                if not self.contact and not ev >= self.ev_base:
                    self.ev_base = ev
        T = TWO_PI / omega
        locked = (self.events >= 2 and abs(self.res) < self.tol and abs(self.prev_res) < self.tol
                  and (self.t - self.t_k) < self.miss * T)
        return {"phase": wrap2pi(phin + self.phi_e), "phi_e": self.phi_e, "pe_tilde": self.pe_t,
                "residual": self.res, "t_event": self.t_k, "event": event,
                "locked": int(locked), "events": self.events, "t": self.t}


class RefBaseline:
    """Lenzi and Ferris phases (Yan 2017 section 2.2.3)."""

    def __init__(self):
        self.strides: list[float] = []
        self.t_k = -1.0

    def step(self, t, event, t_k, omega):
        if not (omega > 0 and math.isfinite(omega)):
            omega = TWO_PI
        if event:
            if self.t_k >= 0 and t_k > self.t_k:
                self.strides = (self.strides + [t_k - self.t_k])[-10:]
            self.t_k = t_k
        mean = float(np.mean(self.strides)) if self.strides else TWO_PI / omega
        el = t - self.t_k if self.t_k >= 0 else t
        return {"phase_lenzi": wrap2pi(omega * el), "phase_ferris": wrap2pi(TWO_PI * el / mean)}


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


class RefGait:
    """The gs_gait pipeline (csrc/gs_gait.h) on top of the reference parts."""

    def __init__(self, p):
        """p: a gs_gait_params_t cdata (read only)."""
        self.p = p
        self.ao = RefAO.from_c(p.ao)
        self.kernel = RefKernel.from_c(p.kernel) if p.use_kernel else None
        self.phase = RefPhase.from_c(p.phase)
        self.base = RefBaseline()
        self.kalman = RefKalman(p.kalman.q, p.kalman.r, p.kalman.p0)
        self.err2 = 0.0
        self.invalid_run = 0
        self.clamp_s = 0.0
        self.kf_turns, self.handover, self.kf_relocks = 0.0, 0.0, 0

    def step(self, theta, ev, dt):
        p = self.p
        valid = math.isfinite(theta) and abs(theta) <= p.input_max
        th = theta if valid else math.nan
        self.invalid_run = 0 if valid else self.invalid_run + 1
        a = self.ao.step(th, dt)
        learnt = valid and dt <= p.ao.dt_max
        if learnt:
            k = min(dt / p.conv_tau_s, 1.0)
            self.err2 += k * (a["err"] ** 2 - self.err2)
        o = {"ao_theta_hat": a["theta_hat"], "ao_dtheta": a["dtheta_hat"],
             "ao_ddtheta": a["ddtheta_hat"], "omega": a["omega"], "phi1": a["phi1"],
             "alpha0": a["alpha0"], "alpha1": a["alpha1"], "amp_sum": a["amp_sum"],
             "err": a["err"], "err_rms": math.sqrt(self.err2)}
        if self.kernel is not None:
            kf = self.kernel.step_locked(th if learnt else math.nan, a["phi1"], a["omega"], dt)
            o.update(kf_value=kf["value"], kf_dvalue=kf["dvalue"], kf_ddvalue=kf["ddvalue"],
                     q_ref=kf["q_ref"], dq_ref=kf["dq_ref"], kf_phase=kf["psi"],
                     kf_omega=kf["omega_k"], kf_err_rms=math.sqrt(self.kernel.err2))
        else:
            o.update(kf_value=0.0, kf_dvalue=0.0, kf_ddvalue=0.0, q_ref=a["theta_hat"],
                     dq_ref=a["dtheta_hat"], kf_phase=a["phi1"], kf_omega=a["omega"],
                     kf_err_rms=0.0)
        ph = self.phase.step(a["phi1"], a["omega"], a["alpha0"], a["alpha1"], th, ev, dt)
        o.update({k: ph[k] for k in ("phase", "phi_e", "pe_tilde", "residual", "t_event",
                                     "event", "locked", "events", "t")})
        o.update(self.base.step(ph["t"], ph["event"], ph["t_event"], a["omega"]))
        o.update(self.kalman.step(th, dt))
        at_clamp = not (p.ao.omega_min < a["omega"] < p.ao.omega_max)
        self.clamp_s = self.clamp_s + dt if at_clamp else (self.clamp_s - dt if self.clamp_s > dt
                                                              else 0.0)
        reseeded = False
        if p.clamp_reset_s > 0 and self.clamp_s >= p.clamp_reset_s:   # re-seed, keep offset
            off = self.ao.alpha0
            self.ao.reset()
            self.ao.alpha0 = off
            self.clamp_s = 0.0
            reseeded = True
        # the estimate: deriv.source, AO -> kernel hand-over (csrc/gs_gait.h)
        d = p.deriv
        if self.kernel is not None:
            if reseeded or self.kernel.relocks != self.kf_relocks:
                self.kf_turns = 0.0
            self.kf_relocks = self.kernel.relocks
            if learnt:
                self.kf_turns += abs(o["kf_omega"]) * dt / TWO_PI
            ok = (self.kf_turns >= d.learnt_strides and self.kernel.init
                  and o["kf_err_rms"] <= d.learnt_ratio * o["err_rms"])
            step = dt / d.handover_s
            self.handover = min(1.0, self.handover + step) if ok else max(0.0, self.handover - step)
        w = 0.5 - 0.5 * math.cos(math.pi * self.handover)
        o["kernel_weight"] = w
        if d.source == 2:                               # GS_DERIV_KALMAN
            o.update(theta_hat=o["kalman_pos"], dtheta=o["kalman_vel"], ddtheta=o["kalman_acc"])
        elif d.source == 1 and w >= 1:                  # GS_DERIV_KERNEL, handed over
            o.update(theta_hat=o["kf_value"], dtheta=o["kf_dvalue"], ddtheta=o["kf_ddvalue"])
        elif d.source == 1 and w > 0:                   # GS_DERIV_KERNEL, handing over
            o.update({f: o[ao] + w * (o[kf] - o[ao]) for f, ao, kf in (
                ("theta_hat", "ao_theta_hat", "kf_value"), ("dtheta", "ao_dtheta", "kf_dvalue"),
                ("ddtheta", "ao_ddtheta", "kf_ddvalue"))})
        else:
            o.update(theta_hat=o["ao_theta_hat"], dtheta=o["ao_dtheta"], ddtheta=o["ao_ddtheta"])
        amp_low = not (abs(a["alpha1"]) >= p.amp_min)
        o["converged"] = int(self.invalid_run < p.invalid_max and not at_clamp and not amp_low
                             and o["err_rms"] <= p.conv_err_ratio * a["amp_sum"]
                             and (p.phase.event_mode == 0 or ph["locked"]))
        o["input_valid"] = int(valid)
        return o

    def run(self, theta, ev=None, dt=1e-3):
        rows = [self.step(float(theta[k]), math.nan if ev is None else float(ev[k]),
                          float(dt if np.ndim(dt) == 0 else dt[k])) for k in range(len(theta))]
        return {k: np.array([r[k] for r in rows]) for k in rows[0]}
