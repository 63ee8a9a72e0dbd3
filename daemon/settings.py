"""Parameter changes while running: ``gaitsync ctl set KEY VALUE`` / ``ctl get KEY``.

Only the keys that are safe to change between conditions are settable (``SETTABLE``):

- ``assist.level``: the support ratio (the supervisor rate-limits it,
  ``assist.level_rate_per_s``);
- the assistance mode and what its torque is made of (``ASSIST_TORQUE_KEYS``: mode,
  profile, impedance gains and tables), for every joint (``assist.KEY``: the joints'
  own overrides of KEY are dropped, so both joints take the value) or one
  (``assist.left.KEY``); they change bumplessly: the loop cross-fades the old and
  the new mode torque over ``supervisor.fade_s`` (csrc/gs_switch.h);
- the estimator gains that need no re-learning (``ESTIMATOR_GAINS``): the
  oscillators' learning gains and the phase-error gain (Yan 2017 eqs 1-4, 10).

Everything else (limits, the force loop, node ids, harmonics, ...) needs a restart:
``ctl set`` refuses it, naming the key. A change is validated exactly as
``gaitsync config check`` validates the file (``config.loads`` of the config with
the new value: one line naming the key on error) before anything moves, applied by
the RT loop at its next tick, and logged on ``/daemon/params`` (old and new value,
the tick it took effect) and as a daemon log line.
"""
from __future__ import annotations

import copy
import tomllib
from typing import Any

__all__ = ["SettingsError", "Settings", "SETTABLE", "ASSIST_TORQUE_KEYS", "ESTIMATOR_GAINS",
           "parse_value"]

# the gs_assist_params_t fields the mode torque reads (gs_assist_mode_torque)
ASSIST_TORQUE_KEYS = ("mode", "profile_nm", "k_nm_rad", "b_nm_s_rad", "weight_kg",
                      "kc_stance", "kp_stance", "ka_stance", "kc_swing", "kp_swing",
                      "ka_swing", "swing_start_rad", "swing_end_rad")
# (section, key) of [estimator] that gs_switch_gait_gains changes
ESTIMATOR_GAINS = (("ao", "nu_phi"), ("ao", "nu_omega"), ("ao", "eta"), ("phase", "kp"))

SETTABLE: tuple[str, ...] = (
    ("assist.level",)
    + tuple(f"assist.{k}" for k in ASSIST_TORQUE_KEYS)
    + tuple(f"assist.{j}.{k}" for j in ("left", "right") for k in ASSIST_TORQUE_KEYS)
    + tuple(f"estimator.{s}.{k}" for s, k in ESTIMATOR_GAINS)
)


class SettingsError(ValueError):
    """A refused ``ctl set`` / ``ctl get``: one line naming the key."""


def parse_value(text: str) -> Any:
    """A command-line VALUE: a TOML value (``0.4``, ``[1, 2]``, ``"x"``, ``true``), else
    the bare word as a string (``impedance``)."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


class Settings:
    """The config in force and the changes to it."""

    def __init__(self, conf: Any):
        self.conf = conf
        self.doc = tomllib.loads(conf.text)

    # -- reading -------------------------------------------------------------------------
    def get(self, key: str, conf: Any = None) -> Any:
        """The value in force of a settable key (``assist.KEY``: the joints' common value
        when they agree, else {joint: value})."""
        conf = conf or self.conf
        if key not in SETTABLE:
            raise SettingsError(f"{key if key else repr(key)}: not a settable key "
                                f"(`gaitsync ctl get` lists them)")
        parts = key.split(".")
        if parts[0] == "estimator":
            from gaitsync.config import gait_params
            from gaitsync.tools.estim import params_values
            return params_values(gait_params(conf["estimator"]))[parts[1]][parts[2]]
        if key == "assist.level":
            return conf["assist"]["level"]
        if len(parts) == 3:
            return conf.joint_assist(parts[1])[parts[2]]
        values = {j: conf.joint_assist(j)[parts[1]] for j in conf["assist"]["joints"]}
        first = next(iter(values.values()))
        return first if all(v == first for v in values.values()) else values

    def values(self) -> dict[str, Any]:
        """Every settable key that applies to this config (joints in use) and its value."""
        joints = self.conf["assist"]["joints"]
        return {k: self.get(k) for k in SETTABLE
                if not (k.count(".") == 2 and k.startswith("assist.") and k.split(".")[1] not in joints)}

    # -- changing ------------------------------------------------------------------------
    def prepare(self, changes: dict[str, Any]) -> tuple[Any, list[tuple[str, Any, Any]]]:
        """Validate ``changes`` (key -> value) as config check does; returns (the new
        Config, [(key, old, new)]). Nothing changes here."""
        from gaitsync import config as cf
        import tomli_w
        if not changes:
            raise SettingsError("set needs KEY VALUE")
        doc = copy.deepcopy(self.doc)
        for key, value in changes.items():
            if key not in SETTABLE:
                raise SettingsError(f"{key}: cannot be changed while running (settable: "
                                    f"assist.level, assist[.JOINT].{{{','.join(ASSIST_TORQUE_KEYS)}}}, "
                                    f"{', '.join(f'estimator.{s}.{k}' for s, k in ESTIMATOR_GAINS)}; "
                                    f"others need a restart)")
            parts = key.split(".")
            table = doc
            for part in parts[:-1]:
                sub = table.setdefault(part, {})
                if not isinstance(sub, dict):
                    raise SettingsError(f"{key}: {part} is not a table in the config")
                table = sub
            table[parts[-1]] = value
            if parts[0] == "assist" and len(parts) == 2 and parts[1] != "level":
                for j in ("left", "right"):          # assist.KEY: every joint takes it
                    jt = doc["assist"].get(j)
                    if isinstance(jt, dict):
                        jt.pop(parts[1], None)
        try:
            new = cf.loads(tomli_w.dumps(doc), self.conf.path)
        except cf.ConfigError as exc:
            raise SettingsError(str(exc)) from None
        except (TypeError, ValueError) as exc:          # a value TOML cannot hold
            raise SettingsError(f"{next(iter(changes))}: {exc}") from None
        diffs = [(k, self.get(k), self.get(k, new)) for k in changes]
        return new, diffs

    def commit(self, new: Any) -> None:
        import tomllib as _t
        self.doc = _t.loads(new.text)
        self.conf = new

    def loop_change(self, new: Any) -> tuple[float | None, int, list[Any], Any]:
        """What the RT loop must take for ``new``: (level or None, joint mask, assist
        params per joint, gait params or None)."""
        from gaitsync import config as cf
        old = self.conf
        level = new["assist"]["level"] if new["assist"]["level"] != old["assist"]["level"] \
            else None
        mask, assist = 0, []
        for j, name in enumerate(new["assist"]["joints"]):
            a_new = new.joint_assist(name)
            assist.append(cf.assist_params(new, name))
            if any(a_new[k] != old.joint_assist(name)[k] for k in ASSIST_TORQUE_KEYS):
                mask |= 1 << j
        gait = None
        g_old, g_new = (self._gains(c) for c in (old, new))
        if g_old != g_new:
            gait = cf.gait_params(new["estimator"])
        return level, mask, assist, gait

    @staticmethod
    def _gains(conf: Any) -> tuple[float, ...]:
        from gaitsync.config import gait_params
        p = gait_params(conf["estimator"])
        return tuple(getattr(getattr(p, s), k) for s, k in ESTIMATOR_GAINS)
