"""``ctl set`` / ``ctl get`` without a daemon (gaitsync.settings) and the new control
commands' grammar and permissions (gaitsync.ctl)."""
from __future__ import annotations

import pathlib

import pytest

from gaitsync import config as cf
from gaitsync.ctl import COMMANDS, OBSERVE, OPERATE, CtlError, parse_words, validate
from gaitsync.settings import Settings, SettingsError, parse_value

EXAMPLE = pathlib.Path(__file__).resolve().parents[2] / "config" / "gaitsync.toml"
PER_JOINT = '\n[assist.left]\nmode = "phase_profile"\n[assist.right]\nmode = "phase_profile"\n'


def _settings(extra=PER_JOINT):
    return Settings(cf.loads(EXAMPLE.read_text() + extra, str(EXAMPLE)))


def test_set_validates_like_config_check_and_names_the_key():
    s = _settings()
    for changes, start in (({"assist.mode": "fast"}, "assist.mode = 'fast': expected one of"),
                           ({"assist.level": 1.5}, "assist.level = 1.5: must be <= 1.0"),
                           ({"assist.profile_nm": [1.0, 2.0, 3.0]}, "assist.k_nm_rad: 16 values, profile_nm has 3"),
                           ({"estimator.ao.eta": "x"}, "estimator.ao.eta"),
                           ({"assist.tau_max_nm": 10.0}, "assist.tau_max_nm: cannot be changed "
                                                        "while running"),
                           ({"estimator.ao.harmonics": 4}, "estimator.ao.harmonics: cannot")):
        with pytest.raises(SettingsError) as exc:
            s.prepare(changes)
        assert str(exc.value).startswith(start) and "\n" not in str(exc.value), str(exc.value)
    # the example file itself refuses the same value the same way
    with pytest.raises(cf.ConfigError, match=r"^assist.mode = 'fast': expected one of"):
        cf.loads(EXAMPLE.read_text().replace('mode = "oscillator_impedance"', 'mode = "fast"'))


def test_a_common_key_reaches_every_joint_and_the_loop_change_names_them():
    s = _settings()
    assert s.get("assist.mode") == "phase_profile"
    new, diffs = s.prepare({"assist.mode": "impedance", "estimator.phase.kp": 0.6})
    assert diffs == [("assist.mode", "phase_profile", "impedance"),
                     ("estimator.phase.kp", 0.8, 0.6)]       # gaitsync-heel-strike's kp
    level, mask, assist, gait = s.loop_change(new)
    assert level is None and mask == 0b11 and gait.phase.kp == 0.6
    assert s.get("assist.mode") == "phase_profile"          # nothing changed yet
    s.commit(new)
    assert s.get("assist.mode") == "impedance" and s.get("assist.left.mode") == "impedance"
    new, _ = s.prepare({"assist.right.kp_stance": -2.0})
    assert s.loop_change(new)[1] == 0b10                      # right only
    s.commit(new)
    assert s.get("assist.kp_stance") == {"left": -1.0, "right": -2.0}
    new, _ = s.prepare({"assist.level": 0.4})
    assert s.loop_change(new)[:2] == (0.4, 0)                 # the supervisor's ramp, no fade
    assert "assist.level" in s.values() and "assist.left.mode" in s.values()


def test_the_new_commands_parse_and_declare_their_permission():
    assert parse_words(["mark", "condition", "B"]) == {"cmd": "mark", "arg": "condition B"}
    assert parse_words(["tare"]) == {"cmd": "tare", "arg": "all"}
    assert parse_words(["zero", "left", "--angle", "-3.5"]) == {
        "cmd": "zero", "arg": {"joint": "left", "angle_deg": -3.5}}
    assert parse_words(["set", "assist.mode", "impedance", "assist.profile_nm", "[1, 2]"]) == {
        "cmd": "set", "arg": {"assist.mode": "impedance", "assist.profile_nm": [1, 2]}}
    assert parse_words(["get"]) == {"cmd": "get", "arg": None}
    assert parse_value("0.4") == 0.4 and parse_value('"x y"') == "x y" and parse_value("on") == "on"
    for words, err in ((["tare", "middle"], "tare takes"), (["zero"], "zero needs a joint"),
                       (["zero", "left", "--angel", "3"], "expected '--angle DEG'"),
                       (["set", "assist.mode"], "set needs KEY VALUE"),
                       (["get", "a", "b"], "get takes at most one KEY")):
        with pytest.raises(CtlError, match=err):
            parse_words(words)
    with pytest.raises(CtlError, match="zero needs arg"):
        validate({"cmd": "zero", "arg": {"joint": "knee"}}, 1.0)
    assert {c: COMMANDS[c].permission for c in ("mark", "get", "tare", "zero", "set")} == {
        "mark": OBSERVE, "get": OBSERVE, "tare": OPERATE, "zero": OPERATE, "set": OPERATE}
