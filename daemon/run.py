"""``gaitsync run --config FILE``: the controller daemon.

Order: validate the config (nothing moves on an error: exit 2 with one line naming
the key) -> open the MCAP log -> open the bus and start the C RT loop -> READY to
systemd once the loop's tick counter advances -> serve: drain the loop's rings into
the log every ``DRAIN_S`` (chunks closed every ``logging.chunk_ms`` <= 100 ms, so a
SIGKILL loses at most about chunk_ms + DRAIN_S), answer the control socket, ping the
systemd watchdog only while the tick counter advances, STATUS once a second.

Signals: the first SIGTERM / SIGINT asks the supervisor for a fade-out (smooth, at
most ``supervisor.fade_s``), then the loop stops, the log is flushed and the exit
status is 0; a second one forces an immediate safe stop (valves vented) and exits 0
at once. The RT thread blocks every signal; only this thread sees them.

The daemon never assists on its own after a start: assistance needs an operator
``gaitsync ctl assist on`` once the estimators have converged.

The trial workflow (``ctl mark``, ``tare``, ``zero``, ``set``, ``get``) and the live view
are served here too: sensor offsets from ``calibration.path`` are applied before the
loop starts (gaitsync.calibration), runtime parameter changes go through
gaitsync.settings, and with ``[live] enabled`` every log channel but the CAN frames is
also published to Foxglove (gaitsync.live), off the RT path.
"""
from __future__ import annotations

import os
import pathlib
import select
import signal
import socket
import sys
import json
import math
import time
from typing import Any

__all__ = ["Daemon", "register", "run", "sd_notify", "DRAIN_S"]

DRAIN_S = 0.010
LOG_REPORT_S = 5.0      # a status line this often while logging is degraded
LOG_CLOSE_S = 5.0       # at exit, wait this long for a stalled disk to take the log's end
# The RT thread's set-up before its first tick: SCHED_FIFO, then mlockall, which faults
# in every page the process maps (~200 MB: the interpreter, numpy, the rings). Natively
# well under a second; under QEMU TCG (tests/vm's HIL guest) it took more than the
# 2 s that used to bound set-up and first tick together. systemd's TimeoutStartSec
# bounds the whole start as well.
SETUP_S = 20.0
FIRST_TICK_S = 2.0
# Start-up is a few phases that are quick on a PC (~1.5 s in all) but can each be slow
# and still progressing: imports and the config's bus budget (cantools) from a cold
# SD card, the log and the bus, the RT set-up. Each one done asks systemd for a fresh
# window of this length for the next (EXTEND_TIMEOUT_USEC, sd_notify(3)): a phase that
# hangs still fails the start. Under QEMU TCG (tests/vm's HIL guest, on a loaded
# 2-core host) the whole start took more than the unit's TimeoutStartSec=30s.
PHASE_S = 30.0


def _progress() -> None:
    """A start-up phase is done: the next one gets PHASE_S (no-op outside systemd)."""
    sd_notify(f"EXTEND_TIMEOUT_USEC={int(PHASE_S * 1e6)}")


class _Notifier:
    """sd_notify by hand: datagrams to $NOTIFY_SOCKET (no-op without it)."""

    def __init__(self) -> None:
        path = os.environ.get("NOTIFY_SOCKET", "")
        self.addr = ("\0" + path[1:]) if path.startswith("@") else path
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) if path else None
        if self.sock is not None:
            self.sock.setblocking(False)   # never block the daemon on a slow listener
        usec = os.environ.get("WATCHDOG_USEC", "")
        self.watchdog_s = int(usec) / 2e6 if usec.isdigit() and int(usec) > 0 else 0.0

    def __call__(self, msg: str) -> None:
        if self.sock is not None:
            try:
                self.sock.sendto(msg.encode(), self.addr)
            except OSError:
                pass


def sd_notify(msg: str) -> None:
    """One-shot notification (READY=1, STATUS=..., WATCHDOG=1)."""
    _Notifier()(msg)


class Daemon:
    def __init__(self, conf: Any):
        from gaitsync import __version__ as version
        from gaitsync import calibration as cal
        from gaitsync import logschema as ls
        from gaitsync.ctl import Access, CtlServer, daemon_group, resolve_group
        from gaitsync.mcaplog import McapLog
        from gaitsync.rtloop import RtLoop
        from gaitsync.settings import Settings
        self.conf = conf
        self.ls = ls
        self.joints = list(conf["assist"]["joints"])
        self.cal_path = pathlib.Path(conf["calibration"]["path"])
        self.offsets = cal.load(self.cal_path, self.joints, conf["calibration"])
        self.settings = Settings(conf)
        self.live: Any = None
        self.marks = 0
        self.proc: Any = None               # the tare / zero running
        self.live_reported = 0
        lg = conf["logging"]
        self.log_dir = pathlib.Path(lg["dir"])
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.path = self.log_dir / lg["file"]
        meta = {
            "config": {"toml": conf.text, "sha256": conf.sha256,
                       "path": os.path.abspath(conf.path)},   # the file, from any cwd
            "gaitsync": {"version": version, "tick_hz": str(conf["loop"]["rate_hz"]),
                         "joints": ",".join(conf["assist"]["joints"])},
            "tick_layout": ls.tick_layout(),
            "clock": {"monotonic_ns": str(time.monotonic_ns()), "realtime_ns": str(time.time_ns())},
            "names": {"states": ",".join(ls.STATE_NAMES), "faults": ",".join(ls.FAULT_NAMES)},
            "calibration": cal.metadata(self.cal_path, self.offsets),
        }
        self.log = McapLog(self.path, chunk_ms=lg["chunk_ms"], rotate_bytes=lg["rotate_mb"] * 10**6,
                           rotate_seconds=lg["rotate_minutes"] * 60.0, metadata=meta,
                           compression=lg["compression"], background=True,
                           backlog_bytes=int(lg["backlog_mb"] * 1e6))
        self.log_state = "ok"          # last logging state reported (LOG_REPORT_S)
        self.next_log_report = 0.0
        self.ch = ls.register_channels(self.log)
        self.loop = RtLoop(conf)
        for j, name in enumerate(self.joints):
            o = self.offsets[name]
            self.loop.set_offsets(j, math.radians(o.angle_offset_deg), o.load_offset_n)
        self.live_error = ""
        if conf["live"]["enabled"]:
            from gaitsync.live import LiveError, LiveView
            try:
                self.live = LiveView(conf["live"], conf["loop"]["rate_hz"])
            except LiveError as exc:      # the orthosis runs without its viewer
                self.live_error = str(exc)
        c = conf["control"]
        group_gid, group_name = daemon_group(c["group"])
        access = Access(os.getuid(), frozenset(c["allowed_uids"]), group_gid,
                        resolve_group(c["operator_group"], "control.operator_group"),
                        group_name, c["operator_group"])
        self.ctl = CtlServer(c["socket"], int(c["mode"], 8), access, self._handle,
                             conf["assist"]["level_max"])
        self.level = conf["assist"]["level"]
        self.last_tick: dict[str, Any] = {}
        self.signals = 0
        self._shut = False
        self.notify = _Notifier()
        self.counts = {"ticks": 0, "frames": 0, "events": 0}

    # -- logging ---------------------------------------------------------------------
    def publish(self, topic: str, t_ns: int, obj: Any) -> None:
        """One JSON message to the log and, when it runs, the live view."""
        from gaitsync.mcaplog import sanitize
        data = json.dumps(sanitize(obj), separators=(",", ":"), allow_nan=False).encode()
        self.log.write_raw(self.ch[topic], t_ns, data)
        if self.live is not None:
            self.live.put(topic, t_ns, data)

    def say(self, level: str, message: str) -> None:
        print(f"gaitsync run: {level}: {message}", file=sys.stderr, flush=True)
        self.publish(self.ls.TOPIC_LOG, time.monotonic_ns(), {"level": level, "message": message})

    def drain(self) -> None:
        ls, log, loop = self.ls, self.log, self.loop
        while True:
            buf, n = loop.pop_ticks()
            if not n:
                break
            view, rows = ls.c_view(buf, n, "gs_tick_t"), ls.c_rows(buf, n, "gs_tick_t")
            log.write_records(self.ch[ls.TOPIC_TICK], view["t_sched_ns"], rows)
            if self.live is not None:
                self.live.ticks(view["tick"], view["t_sched_ns"], rows)
            if self.proc is not None:
                self.proc.feed(view, ls.STATE_NAMES)
            self.last_tick = ls.tick_dict(buf[n - 1])
            self.counts["ticks"] += n
        while True:
            buf, n = loop.pop_frames()
            if not n:
                break
            rows, rec = ls.c_rows(buf, n, "gs_frame_rec_t"), ls.c_view(buf, n, "gs_frame_rec_t")
            t_ns, sent = rec["t_ns"], rec["dir"] == 1
            log.write_records(self.ch[ls.TOPIC_CAN_RX], t_ns[~sent], rows[~sent])
            log.write_records(self.ch[ls.TOPIC_CAN_TX], t_ns[sent], rows[sent])
            self.counts["frames"] += n
        while True:
            buf, n = loop.pop_events()
            if not n:
                break
            for i in range(n):
                msg = ls.event_message(buf[i])
                self.publish(ls.TOPIC_EVENTS, buf[i].t_ns, msg)
                if msg["kind"] in ("fault", "state", "refused"):
                    what = (f"{msg['from_state']} -> {msg['to_state']}" if msg["kind"] == "state"
                            else f"{msg['fault']} ({msg['reaction']}, joint {msg['joint']}, "
                                 f"value {msg['value']:.4g})" if msg["kind"] == "fault"
                            else f"{msg['fault']} refused in {msg['from_state']}")
                    print(f"gaitsync run: tick {msg['tick']}: {msg['kind']}: {what}",
                          file=sys.stderr, flush=True)
            self.counts["events"] += n
        if self.live is not None:
            for level, line in self.live.lines():
                self.say(level, line)
        log.tick()

    def log_status(self) -> tuple[str, dict[str, Any]]:
        """One line for logging's state, and the status fields."""
        from gaitsync.mcaplog import RETRY_S
        st = self.log.status()
        dropped = st["dropped"]
        ticks = dropped.get(self.ls.TOPIC_TICK, 0)
        frames = sum(dropped.get(t, 0) for t in (self.ls.TOPIC_CAN_RX, self.ls.TOPIC_CAN_TX))
        other = sum(dropped.values()) - ticks - frames
        state = st["state"]
        if state == "failing":
            line = (f"log writes fail ({st['error']}) for {st['since_s']:.1f} s: dropping "
                    f"ticks and frames, retrying every {RETRY_S:g} s")
        elif state == "stalled":
            line = (f"log writes stalled {st['since_s']:.1f} s (the disk does not answer): "
                    f"{st['backlog_bytes'] / 1e6:.1f} MB held, dropping beyond "
                    f"{self.log._writer.backlog_limit / 1e6:.1f} MB")
        elif state == "dropping":
            line = f"log backlog full for {st['since_s']:.1f} s: dropping ticks and frames"
        else:
            line = "ok"
        if state != "ok":
            line += f"; dropped so far: {ticks} ticks, {frames} frames, {other} other"
        fields = {"log_state": state, "log_status": line, "log_dropped_ticks": ticks,
                  "log_dropped_frames": frames, "log_dropped_other": other,
                  "log_backlog_mb": round(st["backlog_bytes"] / 1e6, 3)}
        return line, fields

    def watch_log(self, now: float) -> None:
        """Status lines when logging degrades, every LOG_REPORT_S while it is, and when
        it recovers (with what was lost)."""
        line, fields = self.log_status()
        state = self.log.status()["state"]
        if state != "ok" and (self.log_state == "ok" or now >= self.next_log_report):
            self.say("warning", line)
            self.next_log_report = now + LOG_REPORT_S
        for ep in self.log.recoveries():
            lost = ", ".join(f"{n} {t}" for t, n in sorted(ep["lost"].items())) or "nothing"
            self.say("warning", f"logging resumed after {ep['seconds']:.1f} s "
                                f"({ep['error']}): lost {lost}")
        self.log_state = state

    # -- control ----------------------------------------------------------------------
    def _handle(self, req: dict[str, Any]) -> Any:
        from gaitsync._ffi import lib
        from gaitsync import trial
        cmd = req["cmd"]
        if cmd == "status":
            return self.status()
        if cmd == "level":
            return trial.set_params(self, {"assist.level": float(req["arg"])}, "ctl level")
        if cmd == "mark":
            return trial.mark(self, req.get("arg") or "")
        if cmd in ("tare", "zero"):
            return trial.calibrate(self, cmd, req.get("arg"))   # tare: none = all
        if cmd == "set":
            return trial.set_params(self, req["arg"], "ctl set")
        if cmd == "get":
            return trial.get(self, req.get("arg"))
        bits = {"stop": lib.GS_CMD_STOP, "reset": lib.GS_CMD_RESET}.get(cmd)
        if cmd == "assist":
            bits = lib.GS_CMD_ASSIST_ON if req["arg"] == "on" else lib.GS_CMD_ASSIST_OFF
        self.loop.command(bits)
        return {"queued": cmd if cmd != "assist" else f"assist_{req['arg']}"}

    def status(self) -> dict[str, Any]:
        s = self.loop.status()
        t = self.last_tick
        ls = self.ls
        return {"state": t.get("state_name", "starting"), "ready": t.get("ready", 0),
                "assist_requested": t.get("assist_requested", 0),
                "faults": ",".join(ls.fault_names(t.get("faults", 0))) or "-",
                "faults_latched": ",".join(ls.fault_names(t.get("faults_latched", 0))) or "-",
                "level": t.get("level", 0.0), "level_target": self.level,
                "scale": t.get("scale", 0.0), "ticks": s.ticks, "overruns": s.overruns,
                "skipped": s.skipped, "max_latency_us": s.max_latency_ns / 1e3,
                "sched_fifo": bool(s.rt_ok), "mlock": bool(s.mlock_ok),
                "log": str(self.log.files[-1]), "ticks_logged": self.counts["ticks"],
                **self.log_status()[1], **self._trial_status(s)}

    def _trial_status(self, s: Any) -> dict[str, Any]:
        from gaitsync import trial
        return trial.status(self, s)

    # -- main -------------------------------------------------------------------------
    def _on_signal(self, signum: int, frame: Any) -> None:
        self.signals += 1

    def serve(self) -> int:
        """The main loop; an unexpected error in it still stops the RT loop (valves
        vented) and closes the log before it is reported, never leaves the loop running
        while the interpreter exits."""
        try:
            return self._serve()
        except BaseException as exc:
            if not self._shut:
                print(f"gaitsync run: error: {type(exc).__name__}: {exc}: stopping (valves "
                      f"vented)", file=sys.stderr, flush=True)
                self._shutdown(1)
            raise

    def _serve(self) -> int:
        from gaitsync._ffi import lib
        signal.signal(signal.SIGTERM, self._on_signal)
        signal.signal(signal.SIGINT, self._on_signal)
        conf = self.conf
        self.loop.start()
        t0 = time.monotonic()
        _progress()
        while not self.loop.status().running:
            if time.monotonic() - t0 > SETUP_S:
                self.say("error", f"the RT thread did not finish its set-up (SCHED_FIFO, "
                                  f"mlockall) within {SETUP_S:g} s")
                return self._shutdown(1)
            time.sleep(0.001)
        t_setup = time.monotonic() - t0
        while self.loop.status().ticks == 0:
            if time.monotonic() - t0 - t_setup > FIRST_TICK_S:
                self.say("error", f"the RT loop did not tick within {FIRST_TICK_S:g} s")
                return self._shutdown(1)
            time.sleep(0.001)
        s = self.loop.status()
        prio = conf["loop"]["priority"]
        if s.rt_ok:
            self.say("info", f"RT loop running at {conf['loop']['rate_hz']} Hz, SCHED_FIFO "
                             f"priority {prio} (set-up {t_setup:.2f} s)")
        else:
            self.say("warning", f"SCHED_FIFO priority {prio} not permitted "
                                f"({os.strerror(s.rt_errno)}): RT loop runs SCHED_OTHER at "
                                f"{conf['loop']['rate_hz']} Hz; expect larger latencies")
        if conf["loop"]["lock_memory"] and not s.mlock_ok:
            self.say("warning", f"mlockall not permitted ({os.strerror(s.mlock_errno)}): "
                                f"memory not locked")
        if s.affinity_errno:
            self.say("warning", f"CPU pinning to {conf['loop']['cpu']} refused "
                                f"({os.strerror(s.affinity_errno)})")
        for warning in self.loop.warnings:
            self.say("warning", warning)
        self.say("info", f"logging to {self.path}; control socket {conf['control']['socket']}")
        self.notify("READY=1\nSTATUS=waiting for nodes")
        last_ping_ticks, next_ping, next_status, next_live_status = 0, 0.0, 0.0, 0.0
        if self.live is not None:
            self.say("info", f"live view on {self.live.url} (Foxglove: Open connection -> "
                             f"Foxglove WebSocket; layout config/foxglove-layout.json)")
        elif self.live_error:
            self.say("warning", f"{self.live_error}; running without the live view")
        term_deadline = None
        fading_states = {lib.GS_SUP_RAMP_IN, lib.GS_SUP_ASSIST, lib.GS_SUP_FADE_OUT}
        while True:
            try:
                select.select([self.ctl], [], [], DRAIN_S)
            except InterruptedError:
                pass
            self.drain()
            self.ctl.poll()
            now = time.monotonic()
            self.watch_log(now)
            st = self.loop.status()
            if self.notify.watchdog_s and now >= next_ping:
                if st.ticks != last_ping_ticks and st.running:   # only while the loop ticks
                    self.notify("WATCHDOG=1")
                    last_ping_ticks = st.ticks
                next_ping = now + self.notify.watchdog_s
            if now >= next_live_status:
                from gaitsync import trial
                trial.periodic(self)
                next_live_status = now + 1.0 / conf["live"]["status_hz"]
            if now >= next_status:
                t = self.last_tick
                log_line = self.log_status()[0]
                self.notify(f"STATUS={t.get('state_name', '?')}, tick {st.ticks}, faults "
                            f"{','.join(self.ls.fault_names(t.get('faults', 0))) or '-'}, "
                            f"overruns {st.overruns}"
                            + ("" if log_line == "ok" else f", LOG: {log_line}"))
                next_status = now + 1.0
            if self.signals >= 2:
                self.loop.command(lib.GS_CMD_STOP)
                self.say("warning", "second signal: immediate safe stop (valves vented)")
                time.sleep(0.005)
                return self._shutdown(0)
            if self.signals == 1 and term_deadline is None:
                self.notify("STOPPING=1")
                self.say("info", "signal: fading assistance out before exit")
                self.loop.command(lib.GS_CMD_TERM)
                term_deadline = now + conf["supervisor"]["fade_s"] + 1.0
            if term_deadline is not None:
                # the TERM takes effect on the next tick: wait for a record after it
                state = self.last_tick.get("state", lib.GS_SUP_WAITING)
                faded = self.last_tick.get("faults", 0) & lib.GS_FAULT_TERM and \
                    state not in fading_states
                if faded or now > term_deadline:
                    return self._shutdown(0)

    def _shutdown(self, code: int) -> int:
        self._shut = True
        try:
            self.loop.set_vent(0)
            self.loop.stop()
            self.drain()
            self.say("info", f"stopped after {self.counts['ticks']} ticks; log {self.path}")
        finally:
            self.ctl.close()
            if self.live is not None:
                self.live.close()
            if not self.log.close(timeout=LOG_CLOSE_S):
                print(f"gaitsync run: warning: the log's disk did not take its last writes "
                      f"within {LOG_CLOSE_S:g} s: {self.log.files[-1]} ends at its last "
                      f"whole chunk", file=sys.stderr, flush=True)
            self.loop.close()
        return code


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "run", help="run the controller daemon",
        description="Run the gaitsync controller: RT loop, supervisor, MCAP log, control socket.",
        epilog="example: gaitsync run --config /etc/gaitsync/gaitsync.toml")
    p.add_argument("--config", required=True, metavar="FILE", help="daemon config (TOML)")
    p.set_defaults(func=run)


def run(args: Any) -> int:
    _progress()                      # the interpreter and the CLI are up
    from gaitsync import config as cf
    from gaitsync._ffi import GsError
    from gaitsync.calibration import CalibrationError
    from gaitsync.cli import CliError
    try:
        conf = cf.load(args.config)
    except cf.ConfigError as exc:
        raise CliError(str(exc)) from None
    _progress()                      # the config is valid
    try:
        daemon = Daemon(conf)
    except CalibrationError as exc:
        raise CliError(f"calibration.path {exc}") from None
    except GsError as exc:
        # Not the config's fault, and maybe not for long (the interface not up yet at
        # boot, a USB adapter re-plugged): exit 1, which systemd restarts. A config
        # error exits 2, which the unit does not restart (RestartPreventExitStatus=2).
        print(f"gaitsync: error: bus.url = {conf['bus']['url']!r}: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:
        raise CliError(f"{exc}") from None
    return daemon.serve()
