"""The Python protocol module: node ids from config, helpers, decode checks."""
from __future__ import annotations

import can
import pytest
from gaitsync.bus.protocol import NodeIds, Protocol, ProtocolError
from gaitsync.bus.url import BusUrlError, open_bus, parse_url


def test_default_ids_are_the_dbc_ids():
    proto = Protocol()
    for msg in proto.db.messages:
        assert proto.frame_id(msg.name) == msg.frame_id


def test_configured_node_ids_move_every_message_of_that_node():
    proto = Protocol(NodeIds.from_mapping({"enc_l": 0x15, "controller": 0x02}))
    assert proto.frame_id("ENC_L_TPDO") == 0x195
    assert proto.frame_id("EMCY_ENC_L") == 0x95
    assert proto.frame_id("HB_ENC_L") == 0x715
    assert proto.frame_id("HB_CONTROLLER") == 0x702
    assert proto.frame_id("SYNC") == 0x80 and proto.frame_id("NMT") == 0
    name, values = proto.decode(proto.enc_tpdo("l", 12.5))
    assert name == "ENC_L_TPDO" and values["enc_l_angle"] == pytest.approx(12.5)
    # the default id of ENC_L is now foreign
    assert proto.decode(can.Message(arbitration_id=0x191, is_extended_id=False,
                                    data=b"\0\0")) is None


@pytest.mark.parametrize("mapping, word", [
    ({"enc_l": 0}, "1..127"), ({"enc_l": 128}, "1..127"), ({"enc_l": "17"}, "integer"),
    ({"enc_l": 0x12}, "same as"), ({"hip": 3}, "unknown node role"),
])
def test_bad_node_ids_are_refused_with_the_key(mapping, word):
    with pytest.raises(ProtocolError, match=word):
        NodeIds.from_mapping(mapping)


def test_sentinels_travel_as_choices():
    proto = Protocol()
    assert proto.enc_tpdo("r", None).data == b"\x00\x80"
    assert proto.load_tpdo("l", None).data == b"\x00\x80"
    _, v = proto.decode(proto.insole_tpdo(800, None, None, 120, False, True))
    assert v["insole_force_l"] == 800 and v["insole_force_r"] == "INVALID"
    assert v["insole_cop_l"] == "NO_CONTACT" and v["insole_cop_r"] == 120
    assert (v["insole_contact_l"], v["insole_contact_r"]) == (0, 1)


def test_wrong_length_on_a_protocol_id_is_an_error():
    proto = Protocol()
    with pytest.raises(ProtocolError, match="expected 2"):
        proto.decode(can.Message(arbitration_id=0x191, is_extended_id=False, data=b"\0"))


def test_out_of_range_encode_is_refused():
    with pytest.raises(ProtocolError, match="valve_l_setpoint"):
        Protocol().valve_rpdo("l", 10001, "PROPORTIONAL", 1)


def test_url_grammar():
    assert parse_url("unix:/run/gaitsync/can0.sock") == ("unix", "/run/gaitsync/can0.sock")
    assert parse_url("socketcan:vcan0") == ("socketcan", "vcan0")
    for bad in ("can0", "tcp:1.2.3.4", "unix:", "socketcan:waytoolonginterfacename"):
        with pytest.raises(BusUrlError):
            parse_url(bad)


def test_virtual_url_carries_protocol_frames():
    proto = Protocol()
    with open_bus("virtual:proto-test") as a, open_bus("virtual:proto-test") as b:
        a.send(proto.sync(7))
        got = b.recv(1.0)
        assert proto.decode(got) == ("SYNC", {"sync_counter": 7})
