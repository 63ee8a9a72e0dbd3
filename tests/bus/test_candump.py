"""python-can's own tools on our bus: can.logger records a candump log that
`cantools decode` decodes against our DBC, can.player replays it."""
from __future__ import annotations

import pathlib
import signal
import subprocess
import sys
import time

import can
from conftest import _readline
from gaitsync.bus.protocol import DBC_PATH, Protocol

BIN = pathlib.Path(sys.executable).parent


def protocol_traffic(proto: Protocol) -> list[can.Message]:
    return [proto.sync(7), proto.enc_tpdo("l", 12.5), proto.enc_tpdo("r", None),
            proto.load_tpdo("l", 150.3), proto.insole_tpdo(700, 20, 95, None, True, False),
            proto.valve_rpdo("r", 6500, "PROPORTIONAL", 3), proto.heartbeat("valve_l", 5),
            proto.emcy("load_r", 0x5000, 1, 42), proto.nmt("START", 0)]


def test_logger_records_candump_that_cantools_decodes_and_player_replays(hub, tmp_path):
    log = tmp_path / "trace.log"
    logger = subprocess.Popen([sys.executable, "-m", "can.logger", "-i", "gaitsync",
                               "-c", hub.path, "-f", str(log)],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 20
        line = ""
        while "Connected to" not in line and time.monotonic() < deadline:
            line = _readline(logger.stdout, 1.0)
        assert "Connected to GaitsyncBus" in line, logger.stderr.read() if logger.poll() else line
        proto = Protocol()
        sent = protocol_traffic(proto)
        with can.Bus(interface="gaitsync", channel=hub.path) as bus:
            for msg in sent:
                bus.send(msg)
            time.sleep(0.5)
    finally:
        logger.send_signal(signal.SIGINT)
        logger.communicate(timeout=20)
    lines = log.read_text().splitlines()
    assert len(lines) == len(sent)
    assert lines[0].split()[2] == "080#07"                      # candump -L format
    dec = subprocess.run([str(BIN / "cantools"), "decode", "--single-line", str(DBC_PATH)],
                         input=log.read_text(), capture_output=True, text=True, check=True)
    out = dec.stdout
    for want in ("SYNC(sync_counter: 7)", "ENC_L_TPDO(enc_l_angle: 12.5 deg)",
                 "ENC_R_TPDO(enc_r_angle: INVALID)", "LOAD_L_TPDO(load_l_force: 150.3 N)",
                 "insole_cop_r: NO_CONTACT", "valve_r_mode: PROPORTIONAL",
                 "HB_VALVE_L(hb_valve_l_state: OPERATIONAL)", "emcy_load_r_detail: 42",
                 "NMT(nmt_command: START"):
        assert want in out, out

    # and can.player sends the recording back onto the bus
    with can.Bus(interface="gaitsync", channel=hub.path) as rx:
        subprocess.run([sys.executable, "-m", "can.player", "-i", "gaitsync", "-c", hub.path,
                        "--ignore-timestamps", str(log)], check=True, capture_output=True,
                       timeout=60)
        got = [rx.recv(2.0) for _ in sent]
    assert [(m.arbitration_id, bytes(m.data)) for m in got] == \
        [(m.arbitration_id, bytes(m.data)) for m in sent]
