"""Estimator parameters as TOML: one schema, paper defaults, validation, C struct conversion.

The TOML has the sections ``[ao] [kernel] [phase] [kalman] [gait]``; every key is listed in
``SCHEMA`` with its type, range and meaning, and ``config/estimator.example.toml`` is rendered
from it (``render_example``; a test keeps the file in sync). Defaults come from the C presets
(``gs_gait_params_default``: Yan 2017 hip oscillators, Lintzen kernel filter, Yan phase), so
the papers' values live in one place. A ``preset`` key in [ao] or [kernel] loads another
paper's set first; explicit keys then override it.

Errors (``ParamError``) name the key: ``ao.nu_phi: expected a number, got 'fast'``.
The daemon config embeds the same tables under a prefix (``from_dict(d, where="estimator")``)
and ``gaitsync tune`` writes them back with ``to_toml``.
"""
from __future__ import annotations

import dataclasses
import math
import pathlib
from gaitsync.tomlfile import read_toml
from typing import Any

from gaitsync._ffi import ffi, lib


class ParamError(ValueError):
    """A bad estimator parameter; the message names the key."""


@dataclasses.dataclass(frozen=True)
class Key:
    kind: str                 # "float", "int", "bool", "choice"
    doc: str
    lo: float | None = None   # inclusive lower bound
    hi: float | None = None   # inclusive upper bound
    lo_open: bool = False     # lower bound exclusive
    choices: tuple[str, ...] = ()
    cname: str | None = None  # C field when it differs from the key


EVENT_MODES = {"none": 0, "peak": 1, "heel-strike": 2}
DERIV_SOURCES = {"ao": 0, "kernel": 1, "kalman": 2}    # GS_DERIV_*
AO_PRESETS = ("yan_hip", "yan_vgrf", "ronsse", "lintzen")
KERNEL_PRESETS = ("lintzen", "ronsse")

SCHEMA: dict[str, dict[str, Key]] = {
    "ao": {
        "preset": Key("choice", "paper parameter set applied before the keys below: yan_hip "
                      "(K=3 nu=1 eta=0.4, normalised), yan_vgrf (K=5 nu=4 eta=1.6), ronsse "
                      "(K=6 nu=6 eta=0.25), lintzen (K=10 nu=17 eta=0.25)", choices=AO_PRESETS),
        "harmonics": Key("int", "number of harmonics K", 1, int(lib.GS_MAX_HARMONICS)),
        "nu_phi": Key("float", "phase learning gain nu_phi (Yan eq 1)", 0.0, 1e4),
        "nu_omega": Key("float", "frequency learning gain nu_omega (Yan eq 2)", 0.0, 1e4),
        "eta": Key("float", "amplitude/offset learning gain eta, 1/s (Yan eqs 3-4)", 0.0, 1e3),
        "normalize": Key("bool", "divide the error by sum |alpha_i| in the phase and frequency "
                         "equations (Yan 2017); false = Ronsse 2013"),
        "amp_floor": Key("float", "lower bound of that divisor, signal unit", 0.0, 1e6,
                         lo_open=True),
        "omega0": Key("float", "initial frequency, rad/s", 0.0, 100.0, lo_open=True),
        "omega_min": Key("float", "frequency lower clamp, rad/s", 0.0, 100.0, lo_open=True),
        "omega_max": Key("float", "frequency upper clamp, rad/s", 0.0, 100.0, lo_open=True),
        "dt_max": Key("float", "longer sample gaps free-run the oscillators without learning, s",
                      0.0, 10.0, lo_open=True),
    },
    "kernel": {
        "enabled": Key("bool", "run the kernel filter (kf_* outputs and the reference q_ref)",
                       cname="use_kernel"),
        "preset": Key("choice", "paper parameter set applied first: lintzen (N=90 h=144) or "
                      "ronsse (N=90 h=36), both lambda=0.9995", choices=KERNEL_PRESETS),
        "n_kernels": Key("int", "number of kernels N", 1, int(lib.GS_MAX_KERNELS)),
        "width_h": Key("float", "kernel width h (Ronsse eq 7)", 0.0, 1e4, lo_open=True),
        "lambda": Key("float", "RLS forgetting factor (Ronsse eq 8)", 0.0, 1.0, lo_open=True),
        "p0": Key("float", "initial RLS inverse covariance", 0.0, 1e6, lo_open=True),
        "p_max": Key("float", "upper clamp of the RLS inverse covariance (keeps kernels that "
                     "are not visited, e.g. while standing, finite)", 0.0, 1e6, lo_open=True),
        "skip_eps": Key("float", "kernels with Psi below this are not evaluated (0: all); the "
                        "error bound is in csrc/gs_kernel.h", 0.0, 1e-6),
        "shift_rad": Key("float", "phase shift of the reference look-up q_ref (Lintzen eq 12), "
                         "rad", -2 * math.pi, 2 * math.pi),
        "settled": Key("bool", "evaluate value, derivatives and q_ref with each kernel's weight "
                       "from its last complete pass (false: the learning weights, as the "
                       "papers; their in-pass update biases the derivatives, csrc/gs_kernel.h)"),
        "lock": Key("bool", "lock the kernels' phase to the learnt waveform (an extended Kalman "
                    "filter on phase and frequency, csrc/gs_kernel.h; false: the oscillators' "
                    "phase, as the papers)"),
        "lock_q_omega": Key("float", "phase lock: random-walk density of its frequency, "
                            "rad^2/s^3", 0.0, 1e6),
        "lock_phase_var": Key("float", "phase lock: variance of the oscillators' phase as a "
                              "measurement of the kernels' phase, with every sample, rad^2",
                              0.0, 1e6, lo_open=True),
        "lock_omega_var": Key("float", "phase lock: variance of the oscillators' frequency as "
                              "a measurement, with every sample, rad^2/s^2", 0.0, 1e6,
                              lo_open=True),
        "lock_r_min": Key("float", "phase lock: floor of the sample's variance, signal unit^2",
                          0.0, 1e6, lo_open=True),
        "err_tau_s": Key("float", "time constant of the kernel filter's fit error RMS, s",
                         0.0, 1e3, lo_open=True),
        "lock_max_rad": Key("float", "phase lock: a distance to the oscillators' phase above "
                            "this re-locks to it, rad", 0.0, math.pi, lo_open=True),
        "lock_q_gain": Key("float", "phase lock: random-walk density of the stride's gain "
                           "against the learnt waveform, 1/s", 0.0, 1e3),
        "lock_q_offset": Key("float", "phase lock: random-walk density of the stride's offset, "
                             "signal unit^2/s", 0.0, 1e6),
        "lock_tau_s": Key("float", "phase lock: gain and offset revert to the learnt waveform's "
                          "with this time constant, s", 0.0, 1e3, lo_open=True),
        "lock_corr_s": Key("float", "phase lock: correlation time of the residual (its "
                           "variance counts x lock_corr_s / dt, the samples being that many "
                           "fewer independent ones), s", 0.0, 10.0),
    },
    "derivatives": {
        "source": Key("choice", "the estimate theta_hat/dtheta/ddtheta that the loop logs and "
                      "assists with: kernel (the kernel filter once it has learnt the waveform, "
                      "the oscillators' harmonics before, continuous hand-over), ao (the "
                      "harmonics, Ronsse eq 6) or kalman (the model-free Kalman filter)",
                      choices=tuple(DERIV_SOURCES)),
        "handover_s": Key("float", "duration of the raised-cosine hand-over between the "
                          "harmonics and the kernel filter, s", 0.0, 100.0, lo_open=True),
        "learnt_strides": Key("float", "the kernel filter counts as learnt once its phase "
                              "covered this many strides ...", 0.0, 1e4),
        "learnt_ratio": Key("float", "... and its fit error RMS is at most this times the "
                            "oscillators'", 0.0, 100.0, lo_open=True),
        "lock_gait_phase": Key("bool", "the kernel filter works in the gait phase: its phase "
                               "lock is referenced to it (the oscillators' phase corrected at "
                               "the events, Yan eq 11) instead of the oscillators' phase phi_1, "
                               "and it learns each stride once the stride ended, at its "
                               "time-normalised phase between the two events (csrc/gs_gait.h)"),
    },
    "phase": {
        "event": Key("choice", "gait event: peak (maximum of the signal, hip flexion), "
                     "heel-strike (event signal rising through hs_on) or none",
                     choices=tuple(EVENT_MODES), cname="event_mode"),
        "rho": Key("float", "events closer than rho * T are discarded (Yan eq 6)", 0.0, 1.0,
                   lo_open=True),
        "beta": Key("float", "peaks count only above alpha0 + beta |alpha1| (Yan 2.2.1)", 0.0,
                    1.0),
        "peak_min_amp": Key("float", "peaks count only while |alpha1| is at least this (no "
                            "events from noise while standing), signal unit", 0.0, 1e9),
        "peak_hyst": Key("float", "a peak is taken once the signal fell this far below its "
                         "running maximum, signal unit (0: first decrease, as in the paper)",
                         0.0, 1e6),
        "fit_periods": Key("float", "half-width of the cubic fitted around each peak, stride "
                           "periods (its maximum times the event; 0: the paper's running "
                           "maximum with peak_hyst)", 0.0, 0.25),
        "window_hyst": Key("float", "the peak window closes below alpha0 + (beta - this) "
                           "|alpha1| (one detection per hump, csrc/gs_phase.h)", 0.0, 1.0),
        "kp": Key("float", "phase error learning gain k_p (Yan eq 10)", 0.0, 2.0, lo_open=True),
        "max_rate": Key("float", "the learnt phase error follows eq 10 at most this fast, rad/s "
                        "(a large correction is spread, not a jump; 0: eq 10 as printed)", 0.0,
                        1e3),
        "kp_first": Key("float", "k_p for the first event after the lock was lost (a start, "
                        "a stop, a re-seed)", 0.0, 2.0, lo_open=True),
        "hs_on": Key("float", "heel strike: contact when the event signal reaches this, "
                     "signal unit (N for insoles)", -1e9, 1e9),
        "hs_off": Key("float", "heel strike: contact ends below this (<= hs_on)", -1e9, 1e9),
        "hs_relative": Key("bool", "hs_on and hs_off are above the tracked swing baseline "
                           "(an insole offset drift moves them); false: absolute (the paper)"),
        "hs_debounce": Key("int", "a contact needs this many samples in a row above hs_on "
                           "(1: the paper)", 1, 8),
        "hs_fit_samples": Key("int", "heel strike: samples at or above hs_on in the line "
                              "followed back to initial contact (1: the two around the "
                              "crossing)", 1, 7),
        "hs_stance_s": Key("float", "heel strike: the contact must stay loaded (at or above "
                           "hs_off) this long from its crossing to count (a stance, not a "
                           "vibration or a tap; csrc/gs_phase.h), s (0: at the crossing, the "
                           "paper)", 0.0, 10.0),
        "gate_events": Key("bool", "the rho gate's period is the shortest of 2 pi/omega and "
                           "the events' stride times (csrc/gs_phase.h); false: 2 pi/omega "
                           "(the paper)"),
        "stride_min_s": Key("float", "detections closer than this are no stride (a physical "
                            "limit; the gate's period is at least this), s", 0.0, 10.0),
        "miss_periods": Key("float", "no event for this many periods: not locked", 1.0, 100.0),
        "lock_tol_rad": Key("float", "|phase at an event| below this counts as locked, rad",
                            0.0, math.pi, lo_open=True),
    },
    "kalman": {
        "q": Key("float", "Kalman baseline jerk noise density, unit^2/s^5", 0.0, 1e15,
                 lo_open=True),
        "r": Key("float", "Kalman baseline measurement variance, unit^2", 0.0, 1e9, lo_open=True),
        "p0": Key("float", "Kalman baseline initial state variance", 0.0, 1e12, lo_open=True),
    },
    "gait": {
        "input_max": Key("float", "|theta| above this is treated as a dropout, signal unit",
                         0.0, 1e12, lo_open=True),
        "amp_min": Key("float", "|alpha1| below this is an amplitude collapse (not converged), "
                       "signal unit", 0.0, 1e9),
        "conv_err_ratio": Key("float", "converged needs RMS(theta - theta_hat) <= this * "
                              "sum |alpha_i|", 0.0, 10.0, lo_open=True),
        "conv_tau_s": Key("float", "time constant of that RMS, s", 0.0, 1e3, lo_open=True),
        "invalid_max": Key("int", "converged needs fewer invalid samples in a row", 0, 10**9),
        "clamp_reset_s": Key("float", "omega sitting at omega_min/omega_max this long re-seeds "
                             "the oscillators (recovery from a drift at a clamp), s; 0 = never",
                             0.0, 1e4),
        "still_ratio": Key("float", "standing: input RMS below this x sum |alpha_i| (the "
                           "oscillators then keep what they learnt, csrc/gs_gait.h); 0 = never",
                           0.0, 0.99),
        "reseed_ratio": Key("float", "re-seed the oscillators on the events' stride period "
                            "when 2 pi/omega differs from it by this factor (a lock on a "
                            "harmonic or sub-harmonic); 0 = never", 0.0, 100.0),
        "conv_freq_tol": Key("float", "converged needs 2 pi/omega within this (relative) of "
                             "the events' stride period (event modes)", 0.0, 10.0,
                             lo_open=True),
    },
}

_SUB = {"ao": "ao", "kernel": "kernel", "phase": "phase", "kalman": "kalman", "gait": None,
        "derivatives": "deriv"}
_CHOICES = {"phase": EVENT_MODES, "derivatives": DERIV_SOURCES}   # choice keys -> C enum
_TOP_LEVEL = {"use_kernel"}  # C fields of gs_gait_params_t itself listed in other sections


def _cfield(section: str, key: str) -> tuple[str | None, str]:
    spec = SCHEMA[section][key]
    name = spec.cname or key
    if name in _TOP_LEVEL:
        return None, name
    return _SUB[section], name


def _read(p, section: str, key: str) -> Any:
    sub, name = _cfield(section, key)
    spec = SCHEMA[section][key]
    v = getattr(getattr(p, sub) if sub else p, name)
    if spec.kind == "bool":
        return bool(v)
    if spec.kind == "int":
        return int(v)
    if spec.kind == "choice" and section in _CHOICES:
        return {c: n for n, c in _CHOICES[section].items()}[int(v)]
    return float(v)


def _write(p, section: str, key: str, value: Any) -> None:
    sub, name = _cfield(section, key)
    spec = SCHEMA[section][key]
    if spec.kind == "choice":
        value = _CHOICES[section][value]
    elif spec.kind == "bool":
        value = int(value)
    setattr(getattr(p, sub) if sub else p, name, value)


def _check_value(where: str, spec: Key, v: Any) -> Any:
    if spec.kind == "bool":
        if not isinstance(v, bool):
            raise ParamError(f"{where}: expected true or false, got {v!r}")
        return v
    if spec.kind == "choice":
        if not isinstance(v, str) or v not in spec.choices:
            raise ParamError(f"{where}: expected one of {', '.join(spec.choices)}, got {v!r}")
        return v
    if spec.kind == "int":
        if isinstance(v, bool) or not isinstance(v, int):
            raise ParamError(f"{where}: expected an integer, got {v!r}")
    else:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ParamError(f"{where}: expected a number, got {v!r}")
        v = float(v)
        if not math.isfinite(v):
            raise ParamError(f"{where}: must be finite, got {v!r}")
    if spec.lo is not None and (v < spec.lo or (spec.lo_open and v == spec.lo)):
        op = ">" if spec.lo_open else ">="
        raise ParamError(f"{where}: must be {op} {spec.lo:g}, got {v!r}")
    if spec.hi is not None and v > spec.hi:
        raise ParamError(f"{where}: must be <= {spec.hi:g}, got {v!r}")
    return v


class EstimatorParams:
    """A complete, validated parameter set. ``values[section][key]`` holds every key."""

    def __init__(self, overrides: dict[str, Any] | None = None, where: str = ""):
        p = ffi.new("gs_gait_params_t *")
        lib.gs_gait_params_default(p)
        overrides = overrides or {}
        prefix = f"{where}." if where else ""
        if not isinstance(overrides, dict):
            raise ParamError(f"{where or 'parameters'}: expected a table")
        name = overrides.get("preset")
        if name is not None:
            if not isinstance(name, str) or name not in PRESETS:
                raise ParamError(f"{prefix}preset: expected one of {', '.join(PRESETS)}, "
                                 f"got {name!r}")
            overrides = merge_tables(PRESETS[name],
                                     {k: v for k, v in overrides.items() if k != "preset"})
        self.preset = name
        checked: dict[str, dict[str, Any]] = {}
        for section, table in overrides.items():
            if section not in SCHEMA:
                raise ParamError(f"{prefix}{section}: unknown section (known: "
                                 f"preset, {', '.join(SCHEMA)})")
            if not isinstance(table, dict):
                raise ParamError(f"{prefix}{section}: expected a table, got {table!r}")
            checked[section] = {}
            for key, v in table.items():
                if key not in SCHEMA[section]:
                    raise ParamError(f"{prefix}{section}.{key}: unknown key (known: "
                                     f"{', '.join(SCHEMA[section])})")
                checked[section][key] = _check_value(f"{prefix}{section}.{key}",
                                                     SCHEMA[section][key], v)
        ao = checked.get("ao", {})
        if "preset" in ao:
            getattr(lib, f"gs_ao_params_{ao['preset']}")(ffi.addressof(p[0], "ao"))
        kn = checked.get("kernel", {})
        if "preset" in kn:
            getattr(lib, f"gs_kernel_params_{kn['preset']}")(ffi.addressof(p[0], "kernel"))
        for section, table in checked.items():
            for key, v in table.items():
                if key != "preset":
                    _write(p, section, key, v)
        self.presets = {"ao": ao.get("preset", "yan_hip"), "kernel": kn.get("preset", "lintzen")}
        self._p = p
        self._cross_check(prefix)

    def _cross_check(self, prefix: str) -> None:
        a = self._p.ao
        if not a.omega_min < a.omega_max:
            raise ParamError(f"{prefix}ao.omega_min must be < ao.omega_max "
                             f"({a.omega_min:g} >= {a.omega_max:g})")
        if not a.omega_min <= a.omega0 <= a.omega_max:
            raise ParamError(f"{prefix}ao.omega0 must lie in [omega_min, omega_max], got "
                             f"{a.omega0:g}")
        if self._p.phase.hs_off > self._p.phase.hs_on:
            raise ParamError(f"{prefix}phase.hs_off must be <= phase.hs_on")
        r = self._p.reseed_ratio
        if r != 0.0 and not r > 1.0:
            raise ParamError(f"{prefix}gait.reseed_ratio must be 0 (never) or > 1, got {r:g}")
        s = ffi.new("gs_gait_t *")
        rc = lib.gs_gait_init(s, self._p)
        if rc != 0:
            raise ParamError(f"{prefix}estimator parameters rejected by gs_gait_init ({rc})")

    # construction -------------------------------------------------------------------------
    @classmethod
    def from_dict(cls, d: dict[str, Any], where: str = "") -> "EstimatorParams":
        return cls(d, where)

    @classmethod
    def from_toml(cls, path: str | pathlib.Path) -> "EstimatorParams":
        path = pathlib.Path(path)
        d = read_toml(path, "params", ParamError)
        try:
            return cls(d)
        except ParamError as exc:
            raise ParamError(f"{path}: {exc}") from None

    # views ----------------------------------------------------------------------------------
    @property
    def values(self) -> dict[str, dict[str, Any]]:
        out: dict[str, dict[str, Any]] = {}
        for section, keys in SCHEMA.items():
            out[section] = {}
            for key in keys:
                if key == "preset":
                    out[section][key] = self.presets[section]
                else:
                    out[section][key] = _read(self._p, section, key)
        return out

    def __getitem__(self, dotted: str) -> Any:
        section, key = dotted.split(".", 1)
        return self.values[section][key]

    def replace(self, **dotted: Any) -> "EstimatorParams":
        """A copy with keys changed, e.g. ``replace(**{"ao.nu_phi": 4.0})``."""
        d = self.values
        for sec in d:
            d[sec].pop("preset", None)
        for k, v in dotted.items():
            section, key = k.split(".", 1)
            d.setdefault(section, {})[key] = v
        return EstimatorParams(d)

    def to_cdata(self):
        """A fresh ``gs_gait_params_t *`` owned by the caller (kept alive by the reference)."""
        p = ffi.new("gs_gait_params_t *")
        ffi.memmove(p, self._p, ffi.sizeof("gs_gait_params_t"))
        return p

    def to_toml(self) -> str:
        return render_example(self.values, comments=False)


def _fmt(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, float):
        return repr(v)
    return str(v)


def render_example(values: dict[str, dict[str, Any]] | None = None, comments: bool = True) -> str:
    """The documented example file (every key, defaults), or a plain dump of ``values``."""
    if values is None:
        values = EstimatorParams().values
    lines: list[str] = []
    if comments:
        lines += ["# gaitsync estimator parameters (gaitsync estimate --params FILE, the daemon's",
                  "# [estimator] table, gaitsync tune). Every key is optional; the values shown",
                  "# are the defaults (Yan 2017 hip oscillators, Lintzen kernel filter, Yan",
                  "# phase). Generated from gaitsync.params.SCHEMA.", ""]
    for section, keys in SCHEMA.items():
        lines.append(f"[{section}]")
        for key, spec in keys.items():
            if comments:
                rng = ""
                if spec.kind in ("int", "float") and spec.lo is not None:
                    lo_b = "(" if spec.lo_open else "["
                    rng = f" Range {lo_b}{spec.lo:g}, {spec.hi:g}]."
                lines.append(f"# {spec.doc}.{rng}")
            lines.append(f"{key} = {_fmt(values[section][key])}")
        lines.append("")
    return "\n".join(lines)


# -- whole-pipeline presets ------------------------------------------------------------------
# The papers' configurations, kept reproducible (their detector and learning rules: the
# running maximum, absolute heel-strike thresholds, the gate on 2 pi/omega, kp at every
# event, no standing detector, no re-seed), and the project's defaults per input kind
# (validated with `gaitsync bench accuracy --matrix` and `--real`, see README). A preset's
# tables are applied first; the user's keys then override them.
PAPER_PHASE = {"rho": 0.7, "beta": 0.5, "kp": 0.5, "kp_first": 0.5, "peak_hyst": 0.003,
               "fit_periods": 0.0, "window_hyst": 0.0, "max_rate": 0.0, "hs_relative": False,
               "hs_debounce": 1, "hs_fit_samples": 1, "hs_stance_s": 0.0, "gate_events": False,
               "stride_min_s": 0.0, "lock_tol_rad": 0.2}
# the convergence report is the project's, not the papers': its earlier criterion
PAPER_GAIT = {"still_ratio": 0.0, "reseed_ratio": 0.0, "conv_err_ratio": 0.3,
              "conv_tau_s": 1.0}
# and their kernel filter learns at its lock's phase, referenced to phi_1 (csrc/gs_gait.h)
PAPER_DERIV = {"lock_gait_phase": False}

PRESETS: dict[str, dict[str, Any]] = {
    # Yan et al. 2017 (2.2.1): hip joint angle, K=3 nu_phi=nu_omega=1 eta=0.4, peaks in
    # theta >= alpha0 + beta alpha1 (first decrease), rho=0.7, kp=0.5
    "yan2017-hip": {"ao": {"preset": "yan_hip"}, "kernel": {"preset": "lintzen"},
                    "phase": {"event": "peak", **PAPER_PHASE},
                    "gait": PAPER_GAIT, "derivatives": PAPER_DERIV},
    # Yan et al. 2017 (2.2.1): vGRF, K=5 nu=4 eta=1.6, heel strike when the vGRF exceeds a
    # threshold (40/20 N hysteresis, the recordings' convention), rho=0.7, kp=0.5
    "yan2017-vgrf": {"ao": {"preset": "yan_vgrf"}, "kernel": {"preset": "lintzen"},
                     "phase": {"event": "heel-strike", "hs_on": 40.0, "hs_off": 20.0,
                               **PAPER_PHASE},
                     "gait": {**PAPER_GAIT, "amp_min": 20.0}, "derivatives": PAPER_DERIV},
    # Ronsse et al. 2013: K=6 nu=6 eta=0.25 (not normalised), kernels N=90 h=36; phase events
    # by Yan's rules
    "ronsse2013": {"ao": {"preset": "ronsse"}, "kernel": {"preset": "ronsse"},
                   "phase": dict(PAPER_PHASE), "gait": PAPER_GAIT, "derivatives": PAPER_DERIV},
    # Lintzen et al.: K=10 nu=17 eta=0.25 (not normalised), kernels N=90 h=144; phase events
    # by Yan's rules
    "lintzen": {"ao": {"preset": "lintzen"}, "kernel": {"preset": "lintzen"},
                "phase": dict(PAPER_PHASE), "gait": PAPER_GAIT, "derivatives": PAPER_DERIV},
}

# the project's defaults per input kind (gaitsync.bench.matrix kinds)
KIND_PRESETS = {"hip": "gaitsync-hip", "vgrf": "gaitsync-vgrf", "ankle": "gaitsync-heel-strike"}
# gaitsync-hip is the C default (gs_gait_params_default); the others were chosen the same way
# (gaitsync bench accuracy --matrix --search-defaults KIND and the comparisons in README).
PRESETS["gaitsync-hip"] = {"phase": {"event": "peak"}}
PRESETS["gaitsync-vgrf"] = {"ao": {"preset": "yan_vgrf", "nu_phi": 12.0, "nu_omega": 4.0,
                                   "amp_floor": 200.0},
                            "phase": {"event": "heel-strike", "hs_on": 40.0, "hs_off": 20.0,
                                      "kp": 0.8},
                            "gait": {"amp_min": 20.0},
                            # a force is flat through swing: its kernel lock has no phase
                            # to follow there (matrix vGRF rows, the phase output of
                            # csrc/gs_gait.h: after a step 0.139 -> 0.156 rad median)
                            "derivatives": {"lock_gait_phase": False}}
# Heel strikes from an insole time the stride to 0.6-1.5 ms (generated ankle walk, the demo);
# the kernel filter learns and looks up in the gait phase they correct (the default,
# csrc/gs_gait.c): six demo logs replayed, 12 legs at constant speed, velocity 6.4-16.0 % of
# its RMS (8.6-28.2 % referenced to phi_1 and learnt at its own phase).
PRESETS["gaitsync-heel-strike"] = {"ao": {"harmonics": 6, "nu_phi": 8.0, "nu_omega": 2.5,
                                          "eta": 1.0, "amp_floor": 0.08},
                                   "phase": {"event": "heel-strike", "hs_on": 150.0,
                                             "hs_off": 50.0, "kp": 0.8}}


def merge_tables(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """``over``'s sections and keys on top of ``base``'s (copies, neither is changed).
    An [ao] or [kernel] paper preset in ``over`` replaces ``base``'s section entirely."""
    import copy
    out = copy.deepcopy(base)
    for sec, table in over.items():
        if isinstance(table, dict) and isinstance(out.get(sec), dict) and "preset" not in table:
            out[sec].update(copy.deepcopy(table))
        else:
            out[sec] = copy.deepcopy(table)
    return out


def kind_defaults(kind: str) -> dict[str, Any]:
    """The parameter table of an input kind's default: hip (hip angle, peaks), vgrf (vertical
    GRF to the oscillators, heel strikes from it), ankle (a joint angle to the oscillators,
    heel strikes from an insole)."""
    return {"preset": KIND_PRESETS[kind]}
