"""The live view: the daemon's channels over Foxglove's WebSocket protocol.

``gaitsync run`` serves it when ``[live] enabled = true`` (``live.host``:``live.port``,
localhost by default; port 0 takes any free port), with the maintained ``foxglove-sdk``
(its Rust WebSocket server, subprotocol ``foxglove.sdk.v1`` / ``foxglove.websocket.v1``).
Open it in Foxglove with "Open connection" -> Foxglove WebSocket -> ws://HOST:PORT, and
load ``config/foxglove-layout.json``.

Channels, with the same schemas and encodings as the log (``gaitsync.logschema``):
``/tick`` (``gaitsync/msg/Tick`` in CDR, every ``rate_hz / live.tick_hz``-th tick),
``/supervisor/events``, ``/daemon/log``, ``/marks``, ``/daemon/params`` and
``/daemon/status`` (JSON; the status at ``live.status_hz``). Message log times are the
log's: CLOCK_MONOTONIC ns.

Never in the RT path, never slowing the logger: the RT thread does not know this
exists; the daemon's drain loop only appends (bytes already encoded for the log) to
a bounded queue (``live.queue`` messages) under a lock held for an append, and a
publisher thread hands them to the SDK. When the queue is full the oldest message is
dropped and counted (``dropped``). Each viewer then has the SDK's own bounded outbox
(``live.client_backlog`` messages, oldest dropped when full); the SDK reports a full
outbox in a log record, which is counted (``client_overflows``) and passed to the
daemon log. A slow, stalled or vanished viewer costs the daemon nothing but those
drops.
"""
from __future__ import annotations

import collections
import logging
import threading
from typing import Any

__all__ = ["LiveView", "LiveError"]


class LiveError(RuntimeError):
    """The live view could not start (one line: address and why)."""


class _SdkLog(logging.Handler):
    """The SDK's log records (Rust, forwarded to Python logging): full outboxes are
    counted, every record becomes a daemon log line (drained by the daemon)."""

    def __init__(self, view: "LiveView"):
        super().__init__(logging.INFO)
        self.view = view

    def emit(self, record: logging.LogRecord) -> None:
        msg = record.getMessage()
        with self.view._lock:
            if "full" in msg and "outbox" in msg:
                self.view.client_overflows += 1
            self.view._lines.append(("warning" if record.levelno >= logging.WARNING
                                     or "full" in msg else "info", f"live view: {msg}"))


class _Listener:
    """Subscriptions per client (foxglove.websocket.ServerListener)."""

    def __init__(self, view: "LiveView"):
        self.view = view
        self.subs: dict[int, set[int]] = {}

    def on_subscribe(self, client: Any, channel: Any) -> None:
        with self.view._lock:
            self.subs.setdefault(client.id, set()).add(channel.id)

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        with self.view._lock:
            s = self.subs.get(client.id, set())
            s.discard(channel.id)
            if not s:
                self.subs.pop(client.id, None)


class LiveView:
    """A Foxglove WebSocket server publishing the daemon's channels."""

    def __init__(self, live: dict[str, Any], rate_hz: float, name: str = "gaitsync"):
        try:
            import foxglove
            from foxglove import Channel, Schema
        except ImportError as exc:                   # pragma: no cover - a broken install
            raise LiveError(f"live.enabled = true needs the foxglove-sdk package: {exc}") from None
        from gaitsync import logschema as ls
        self.every = max(1, round(rate_hz / live["tick_hz"]))   # tick decimation
        self._lock = threading.Lock()
        self._cond = threading.Condition(self._lock)
        self._queue: collections.deque = collections.deque()
        self._lines: collections.deque = collections.deque(maxlen=256)
        self.maxlen = int(live["queue"])
        self.dropped = 0
        self.sent = 0
        self.client_overflows = 0
        self._next_tick: int | None = None
        sdk_log = logging.getLogger("foxglove")
        sdk_log.propagate = False
        self._handler = _SdkLog(self)
        sdk_log.addHandler(self._handler)
        sdk_log.setLevel(logging.INFO)
        if not logging.getLogger().handlers:      # set_log_level would basicConfig the root
            logging.getLogger().addHandler(logging.NullHandler())
        foxglove.set_log_level("INFO")
        self.listener = _Listener(self)
        try:
            self.server = foxglove.start_server(
                name=name, host=live["host"], port=live["port"], server_listener=self.listener,
                message_backlog_size=int(live["client_backlog"]))
        except Exception as exc:                 # the SDK raises its own error type
            sdk_log.removeHandler(self._handler)
            raise LiveError(f"live.host:port = {live['host']}:{live['port']}: cannot serve "
                            f"the live view: {exc}") from None
        self.host = live["host"]
        self.port = self.server.port
        self.channels: dict[str, Any] = {
            ls.TOPIC_TICK: Channel(ls.TOPIC_TICK, message_encoding="cdr", schema=Schema(
                name="gaitsync/msg/Tick", encoding="ros2msg",
                data=ls.msgdef(ls.TOPIC_TICK).encode()))}
        import json
        for topic, (schema_name, schema) in ls.json_channels().items():
            self.channels[topic] = Channel(topic, message_encoding="json", schema=Schema(
                name=schema_name, encoding="jsonschema", data=json.dumps(schema).encode()))
        self._stop = False
        self._thread = threading.Thread(target=self._publish, name="gaitsync-live", daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    @property
    def clients(self) -> int:
        with self._lock:
            return len(self.listener.subs)

    # -- producer side (the daemon's drain loop) ----------------------------------------
    def put(self, topic: str, log_time_ns: int, data: bytes) -> None:
        """Queue one encoded message; drops (and counts) the oldest when full."""
        with self._lock:
            if len(self._queue) >= self.maxlen:
                self._queue.popleft()
                self.dropped += 1
            self._queue.append((topic, int(log_time_ns), data))
            self._cond.notify()

    def ticks(self, tick_index: Any, log_times_ns: Any, rows: Any) -> None:
        """A batch of tick records (CDR rows without header): every ``every``-th tick,
        on the tick index (so the decimation does not depend on the batching)."""
        from gaitsync.mcaplog import CDR_LE
        idx = tick_index.tolist()
        for i, k in enumerate(idx):
            if k % self.every == 0:
                self.put("/tick", int(log_times_ns[i]), CDR_LE + rows[i].tobytes())

    def lines(self) -> list[tuple[str, str]]:
        """The SDK's log lines since the last call (for the daemon log)."""
        with self._lock:
            out = list(self._lines)
            self._lines.clear()
        return out

    def stats(self) -> dict[str, Any]:
        with self._lock:
            return {"url": self.url, "clients": len(self.listener.subs), "sent": self.sent,
                    "queued": len(self._queue), "dropped": self.dropped,
                    "client_overflows": self.client_overflows}

    # -- publisher thread -----------------------------------------------------------------
    def _publish(self) -> None:
        while True:
            with self._cond:
                while not self._queue and not self._stop:
                    self._cond.wait(0.5)
                if self._stop:
                    return
                batch = list(self._queue)
                self._queue.clear()
            for topic, t_ns, data in batch:
                self.channels[topic].log(data, log_time=t_ns)
            with self._lock:
                self.sent += len(batch)

    def close(self) -> None:
        with self._cond:
            self._stop = True
            self._cond.notify()
        self._thread.join(2.0)
        try:
            self.server.stop()
        except Exception:                       # already stopped
            pass
        for ch in self.channels.values():
            ch.close()
        logging.getLogger("foxglove").removeHandler(self._handler)


# -- the Foxglove layout shipped as config/foxglove-layout.json ---------------------------
def foxglove_layout() -> str:
    """The layout for the live view and the logs (both have the same topics): phase of
    both joints over the strides, commanded vs delivered torque, supervisor state and
    faults, loop latency, marks and parameter changes. ``python -m gaitsync.live``
    prints it; tests/daemon/test_live.py keeps config/foxglove-layout.json equal to it."""
    import json

    import foxglove.layouts as fl

    def plot(title: str, series: list[tuple[str, str]], ylabel: str) -> Any:
        return fl.PlotPanel(title=title, config=fl.PlotConfig(
            paths=[fl.PlotSeries(value=v, label=lab, timestamp_method="receiveTime")
                   for v, lab in series],
            show_legend=True, legend_display="top", y_axis_label=ylabel,
            time_window_mode="sliding", following_view_width=10.0, is_synced=True))

    def split(direction: str, *items: tuple[float, Any]) -> Any:
        return fl.SplitContainer(direction=direction, items=[
            fl.SplitItem(proportion=p, content=c) for p, c in items])

    joints = (("left", 0), ("right", 1))
    phase = plot("gait phase over the strides (0 at heel strike)",
                 [(f"/tick.joints[{j}].phase_rad", f"{n} phase [rad]") for n, j in joints],
                 "rad")
    torque = plot("torque: commanded vs delivered",
                  [s for n, j in joints for s in (
                      (f"/tick.joints[{j}].tau_cmd_nm", f"{n} commanded [N m]"),
                      (f"/tick.joints[{j}].tau_meas_nm", f"{n} delivered [N m]"))], "N m")
    latency = plot("RT loop: wake-up latency and compute time",
                   [("/tick.latency_ns", "wake-up latency [ns]"),
                    ("/tick.compute_ns", "compute [ns]")], "ns")
    states = fl.StateTransitionsPanel(title="supervisor", config=fl.StateTransitionsConfig(
        paths=[fl.StateTransitionsSeries(value="/daemon/status.state", label="state"),
               fl.StateTransitionsSeries(value="/daemon/status.faults", label="faults"),
               fl.StateTransitionsSeries(value="/daemon/status.modes", label="assist mode")],
        time_window_mode="sliding", is_synced=True))
    marks = fl.RawMessagesPanel(title="marks", config=fl.RawMessagesConfig(topic_path="/marks"))
    params = fl.RawMessagesPanel(title="parameter changes",
                                 config=fl.RawMessagesConfig(topic_path="/daemon/params"))
    status = fl.RawMessagesPanel(title="status", config=fl.RawMessagesConfig(
        topic_path="/daemon/status", expansion="all"))
    layout = fl.Layout(content=split(
        "row",
        (3, split("column", (1, phase), (1, torque), (0.6, states), (0.6, latency))),
        (1, split("column", (1, status), (0.5, marks), (0.5, params)))))
    return json.dumps(json.loads(layout.to_json()), indent=2) + "\n"


if __name__ == "__main__":
    print(foxglove_layout(), end="")
