"""[nodes] / [emulator] validation and scenario files: bad keys are clear errors."""
from __future__ import annotations

import pytest
from gaitsync.devices.config import DEFAULT_NODES, ConfigError, load_config, validate_config
from gaitsync.devices.faults import (
    FAULT_TYPES,
    FaultError,
    list_scenarios,
    load_scenario,
    parse_command,
    scenario_from_doc,
)


def test_defaults():
    cfg = validate_config({})
    assert cfg["nodes"] == DEFAULT_NODES
    assert cfg["insole_sync_divider"] == 10
    assert cfg["emulator.valve"]["watchdog_s"] == 0.05


@pytest.mark.parametrize("doc, words", [
    ({"nodes": {"enc_x": 3}}, "nodes.enc_x: unknown node"),
    ({"nodes": {"enc_l": 200}}, "nodes: node id enc_l = 200: must be an integer 1..127"),
    ({"nodes": {"enc_l": 0x12}}, "nodes: node id enc_r = 0x12 is the same as enc_l"),
    ({"emulator": {"tick": 1}}, "emulator.tick: unknown key"),
    ({"emulator": {"wearer": {"speed": 1}}}, "emulator.wearer.speed: unknown key"),
    ({"emulator": {"wearer": {"profile": "jog"}}}, "emulator.wearer.profile: 'jog' is not"),
    ({"emulator": {"valve": {"watchdog_s": "x"}}}, "emulator.valve.watchdog_s: expected a"),
    ({"emulator": {"valve": {"watchdog_s": 0.0}}}, "emulator.valve.watchdog_s: 0.0 is below"),
    ({"emulator": {"encoder": {"resolution_bits": 14.5}}}, "resolution_bits: expected an int"),
    ({"emulator": {"autostart": 1}}, "emulator.autostart: expected true or false"),
    ({"emulator": {"pneumatics": {"torque_sign": 0}}}, "torque_sign: must be +1 or -1"),
    ({"emulator": {"wearer": {"hold_s": 0.5}}}, "emulator.wearer.hold_s: 0.5 is below the minimum"),
    ({"emulator": {"wearer": {"ramp_s": -1}}}, "emulator.wearer.ramp_s: -1.0 is below"),
    ({"emulator": {"wearer": {"stand_s": "long"}}}, "emulator.wearer.stand_s: expected a number"),
    ({"bus": {"insole_sync_divider": 0}}, "bus.insole_sync_divider"),
])
def test_bad_config_names_the_key(doc, words):
    with pytest.raises(ConfigError) as e:
        validate_config(doc)
    assert words in str(e.value)


def test_other_tables_ignored_and_file_errors(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text("[daemon]\nanything = 1\n[nodes]\nenc_l = 0x15\n")
    assert load_config(p)["nodes"]["enc_l"] == 0x15
    p.write_text("[nodes\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(p)
    with pytest.raises(ConfigError, match="cannot read config"):
        load_config(tmp_path / "missing.toml")


def test_every_scenario_loads_and_every_fault_type_has_one():
    names = list_scenarios()
    assert "nominal" in names
    types = {f.type for n in names for f in load_scenario(n).faults}
    assert types == set(FAULT_TYPES)


@pytest.mark.parametrize("doc, words", [
    ({"faults": []}, "faults: unknown key"),
    ({"fault": [{"node": "enc_l"}]}, "fault[0]: missing key 'type'"),
    ({"fault": [{"node": "enc_l", "type": "melt"}]}, "fault[0].type: unknown fault type"),
    ({"fault": [{"node": "enc_l", "type": "leak"}]}, "fault[0].node: fault 'leak' applies"),
    ({"fault": [{"node": "enc_l", "type": "drop", "pct": 3}]}, "fault[0].pct: unknown key"),
    ({"fault": [{"node": "enc_l", "type": "drop", "percent": 300}]}, "outside 0.0..100.0"),
    ({"fault": [{"node": "enc_l", "type": "stuck", "start_s": -1}]}, "start_s: expected a"),
    ({"fault": [{"node": "enc_l", "type": "stuck", "end_s": 1, "duration_s": 1}]},
     "not both"),
    ({"fault": [{"node": "load_l", "type": "offset_drift", "rate_deg_per_s": 1}]},
     "fault 'offset_drift' on 'load_l' takes rate_n_per_s, not rate_deg_per_s"),
    ({"fault": [{"node": "enc_r", "type": "offset_drift", "rate_n_per_s": 1}]},
     "fault 'offset_drift' on 'enc_r' takes rate_deg_per_s, not rate_n_per_s"),
    ({"fault": [{"node": "insole", "type": "offset"}]}, "fault 'offset' applies to enc_l"),
    ({"wearer": {"mass": 3}}, "wearer.mass: unknown key"),
    ({"wearer": {"ramp_s": 1e4}}, "x.toml: emulator.wearer.ramp_s: 10000.0 is above the maximum"),
])
def test_bad_scenario_names_the_key(doc, words):
    with pytest.raises(FaultError) as e:
        scenario_from_doc(doc, "x.toml")
    assert words in str(e.value)


def test_unknown_scenario_lists_known():
    with pytest.raises(FaultError, match="unknown scenario 'nope'.*nominal"):
        load_scenario("nope")


def test_live_commands():
    kind, f = parse_command("fault enc_l spike duration_s=2 amplitude=30", now=5.0)
    assert kind == "fault" and f.start_s == 5.0 and f.end_s == 7.0
    assert f.params["amplitude"] == 30.0
    assert parse_command("clear all", 0.0) == ("clear", "all")
    for bad, words in (("fault enc_l", "unknown command"), ("fly", "unknown command"),
                       ("fault enc_l drop percent", "expected key=value"),
                       ("fault enc_l drop start_s=3", "live faults start now"),
                       ("clear enc_q", "unknown node")):
        with pytest.raises(FaultError, match=words):
            parse_command(bad, 0.0)


def test_example_file_lists_every_key_with_its_default():
    import pathlib
    import tomllib

    from gaitsync.devices.config import SCHEMA
    p = pathlib.Path(__file__).resolve().parents[2] / "config" / "emulator.toml"
    doc = tomllib.loads(p.read_text())
    assert load_config(p) == validate_config({})
    for section, keys in SCHEMA.items():
        table = doc
        for part in section.split("."):
            table = table[part]
        assert set(keys) <= set(table), section


def test_rates_follow_the_controllers_tables():
    cfg = validate_config({"bus": {"heartbeat_ms": 50, "insole_sync_divider": 5},
                           "loop": {"rate_hz": 500}})
    assert (cfg["heartbeat_s"], cfg["insole_sync_divider"], cfg["tick_s"]) == (0.05, 5, 0.002)
    with pytest.raises(ConfigError, match="loop.rate_hz: expected an integer 10..10000"):
        validate_config({"loop": {"rate_hz": 0}})


def test_yan_protocol_durations_reach_the_emulators_profile():
    """emulator.wearer.hold_s / ramp_s / stand_s shape the yan2017 profile (the paper's
    120 / 10 / 10 s by default); a scenario can override them (the demo's yan2017_fast)."""
    from gaitsync.devices.emulator import Emulator
    from gaitsync.devices.profiles import KMH
    emu = Emulator(validate_config({}), None)
    assert emu.profile.duration == pytest.approx(10 + 5 * 120 + 4 * 10 + 10)
    cfg = validate_config({"emulator": {"wearer": {"hold_s": 3.0, "ramp_s": 1.0,
                                                   "stand_s": 0.5, "time_scale": 0.5}}})
    prof = Emulator(cfg, None).profile
    assert prof.duration == pytest.approx(0.5 * (0.5 + 5 * 3 + 4 * 1 + 0.5))
    assert prof.speed(0.2) == 0.0 and prof.speed(0.3) == pytest.approx(2.4 * KMH)
    assert prof.speed(0.25 + 1.5 + 0.25) == pytest.approx(2.9 * KMH)   # mid-ramp
    fast = Emulator(validate_config({}), None, scenario="yan2017_fast").profile
    assert fast.t[1:5] == [2.0, 2.0, 8.0, 10.5]
    assert fast.speed(40.0) == pytest.approx(2.4 * KMH) and fast.speed(42.5) == 0.0
