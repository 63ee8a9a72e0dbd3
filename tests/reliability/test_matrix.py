"""The fault matrix of gaitsync faultcheck: complete (every scenario's faults, every
fault type, the host's faults of the issue) and in agreement with the supervisor it
judges (its reactions and bounds are gs_supervisor.h's, as the C core computes them)."""
from __future__ import annotations

import pytest

from gaitsync import config as cf
from gaitsync._ffi import lib
from gaitsync.devices.faults import FAULT_TYPES, SCENARIO_DIR, list_scenarios, load_scenario
from gaitsync.logschema import FAULT_NAMES
from gaitsync.reliability import matrix as mx

EXAMPLE = SCENARIO_DIR.parent / "gaitsync.toml"


def test_every_scenario_fault_and_every_fault_type_has_a_row():
    rs = mx.rows()
    sources = {r.source for r in rs}
    for name in list_scenarios():
        if load_scenario(name).faults:
            assert f"scenario {name}" in sources, name
    types = {c.split()[2] for r in rs for c in r.commands}
    assert types >= set(FAULT_TYPES), set(FAULT_TYPES) - types
    assert len({r.name for r in rs}) == len(rs), "row names are unique (--only)"


def test_every_fault_type_on_every_kind_of_node_has_an_expectation():
    """A new fault type or target is judged as physical until someone says what the
    supervisor must make of it: this test says it is missing."""
    missing = [(t, mx._kind(n)) for t, (targets, _d) in FAULT_TYPES.items() for n in targets
               if (t, mx._kind(n)) not in mx._EXPECT]
    assert not missing, missing


def test_the_host_faults_of_the_issue_are_rows():
    names = {r.name for r in mx.rows()}
    assert {"operator_stop", "sigterm", "sigkill", "hub", "flood", "spoof", "cpu_hog"} <= names


def test_every_expected_fault_is_a_supervisor_fault():
    for r in mx.rows():
        assert set(r.expect) <= set(FAULT_NAMES), (r.name, r.expect)


@pytest.mark.parametrize("fault", FAULT_NAMES)
def test_reactions_and_bounds_are_the_supervisors(fault):
    """matrix.REACTIONS / bound_ticks transcribe gs_supervisor.h; the C core's
    gs_sup_reaction / gs_sup_bound_ticks say the same for the example config."""
    bit = 1 << FAULT_NAMES.index(fault)
    react = {0: "none", 1: "fade", 2: "safe_stop"}
    for valve in (0, 1):
        assert mx.reaction_of(fault, bool(valve)) == react[lib.gs_sup_reaction(bit, valve)]
    sup = cf.sup_params(cf.load(EXAMPLE))
    assert mx.bound_ticks(sup[0], fault) == lib.gs_sup_bound_ticks(sup, bit)


def test_stride_points():
    assert mx.point_fraction("early_stance", 0.6) < 0.12          # loading response
    assert 0.45 <= mx.point_fraction("push_off", 0.6) < 0.6         # before toe off
    assert mx.point_fraction("mid_swing", 0.6) == pytest.approx(0.8)


def test_only_selects_by_pattern():
    from gaitsync.reliability.faultcheck import select_rows
    assert [r.name for r in select_rows("sigkill")] == ["sigkill"]
    assert all(r.name.startswith("enc_") for r in select_rows("enc_*")) and select_rows("enc_*")
    assert select_rows("nothing-like-this") == []
