"""One walk to inject faults into: the hub, the emulated orthosis and the daemon as
processes (``gaitsync.demo.Processes``) over the userspace bus, on the example
config's bounds (``config/gaitsync.toml``) or a user's config, assisting both ankles
with the demo's push-off profile (``gaitsync.demo.DEMO_ASSIST`` at ``DEMO_LEVEL``).

Besides what ``Processes`` does: the daemon can be stopped and started again (each
start is a *life* with its own log folder, ``OUT/life-N``), the hub can go away and
come back, the emulator says where in the stride the wearer is (``truth``), and
``operator`` is the script an operator follows (reset a safe stop, ``assist on``
once the supervisor is ready). Clocks: the daemon's ticks are CLOCK_MONOTONIC, the
emulator's truth records CLOCK_REALTIME; ``realtime_offset_ns`` maps one to the
other (measured at start, the same machine)."""
from __future__ import annotations

import math
import pathlib
import signal
import subprocess
import time
import tomllib
from dataclasses import dataclass, field
from typing import Any

from gaitsync.demo import DEMO_ASSIST, DEMO_LEVEL, EXAMPLE, Processes

__all__ = ["Walk", "WalkError", "Life", "walk_config", "TWO_PI"]

TWO_PI = 2 * math.pi
POLL_S = 0.02           # the operator script's status polling period
EMU_POLL_S = 0.010      # the emulator reads its control socket this often (emulator.py)


class WalkError(RuntimeError):
    """The walk could not do what was asked (one line: what and the daemon's state)."""


def walk_config(base: pathlib.Path, sock_dir: pathlib.Path, log_dir: pathlib.Path, *,
                assist_profile: bool = True, sets: dict[str, dict[str, Any]] | None = None,
                ) -> str:
    """The config of one daemon life: ``base`` as it is (its bounds) with the bus, log
    and control paths moved, the demo's push-off assistance (``assist_profile``) and
    the tables of ``sets`` merged on top ({"loop": {"cpu": 1}, ...})."""
    import tomli_w
    doc = tomllib.loads(base.read_text())

    def merge(dst: dict, src: dict) -> None:
        for k, v in src.items():
            if isinstance(v, dict):
                merge(dst.setdefault(k, {}), v)
            else:
                dst[k] = v

    merge(doc, {"bus": {"url": f"unix:{sock_dir / 'bus.sock'}"},
                "logging": {"dir": str(log_dir)},
                "control": {"socket": str(sock_dir / "ctl.sock")}})
    if assist_profile:
        merge(doc, tomllib.loads(DEMO_ASSIST))
        merge(doc, {"assist": {"level": DEMO_LEVEL}})
    doc.setdefault("emulator", {}).setdefault("truth_every", 5)
    merge(doc, sets or {})
    return tomli_w.dumps(doc)


@dataclass
class Life:
    """One start of the daemon."""

    n: int
    name: str                      # process name in Walk.procs
    config: pathlib.Path
    log_dir: pathlib.Path
    started_ns: int                # CLOCK_MONOTONIC
    ended_ns: int | None = None
    end: str = ""                  # how it ended: "sigterm", "sigkill", "stop"
    rc: int | None = None

    @property
    def log(self) -> pathlib.Path:
        return self.log_dir / "run.mcap"


@dataclass
class Operator:
    """What the operator's script did: (CLOCK_MONOTONIC ns, command) in order."""

    commands: list[tuple[int, str]] = field(default_factory=list)


class Walk(Processes):
    """hub + emulator + daemon, with lives, hub restarts, truth and an operator."""

    def __init__(self, out: pathlib.Path, *, seed: int = 1, scenario: str = "nominal",
                 base: pathlib.Path = EXAMPLE, assist_profile: bool = True,
                 sets: dict[str, dict[str, Any]] | None = None,
                 daemon_env: dict[str, str] | None = None):
        out.mkdir(parents=True, exist_ok=True)
        from gaitsync import config as cf
        base = pathlib.Path(base)
        rate = cf.load(base)["loop"]["rate_hz"]
        super().__init__(out, scenario, seed, rate_hz=rate, daemon_env=daemon_env)
        self.base, self.assist_profile, self.sets = base, assist_profile, dict(sets or {})
        self.lives: list[Life] = []
        self.hubs = 0
        self.operator_log = Operator()
        self._last_reset = 0.0
        # the emulator and the first life read this one (OUT/gaitsync.toml)
        self.config.write_text(self._config_text(self.out / "life-0"))
        self.conf = cf.load(self.config)          # validated, defaults filled in
        from gaitsync.devices.config import load_config
        self.emu_conf = load_config(self.config)  # the emulator's view of the same file
        self.tick_s = 1.0 / self.conf["loop"]["rate_hz"]
        self.realtime_offset_ns = time.time_ns() - time.monotonic_ns()

    def _config_text(self, log_dir: pathlib.Path) -> str:
        return walk_config(self.base, self.sock_dir, log_dir,
                           assist_profile=self.assist_profile, sets=self.sets)

    # -- processes --------------------------------------------------------------------
    def start_daemon(self, config: pathlib.Path | None = None, name: str = "daemon") -> None:
        """A new life of the daemon (its own log folder); waits for its control socket."""
        n = len(self.lives)
        log_dir = self.out / f"life-{n}"
        log_dir.mkdir(parents=True, exist_ok=True)
        if n == 0:
            path = self.config
        else:
            path = self.out / f"life-{n}.toml"
            path.write_text(self._config_text(log_dir))
        name = "daemon" if n == 0 else f"daemon.{n}"
        try:
            self.ctl.unlink()                 # a killed daemon leaves its socket behind
        except FileNotFoundError:
            pass
        self.lives.append(Life(n, name, path, log_dir, time.monotonic_ns()))
        self._start(name, ["run", "--config", str(path)], env=self.daemon_env)
        self._wait_for(self.ctl, name)

    @property
    def life(self) -> Life:
        return self.lives[-1]

    def daemon_proc(self) -> subprocess.Popen:
        return self.procs[self.life.name]

    def end_life(self, how: str, timeout: float = 15.0) -> int | None:
        """End the current life: "sigterm" (fade out, exit 0), "sigkill"."""
        p = self.daemon_proc()
        self.life.ended_ns = time.monotonic_ns()
        self.life.end = how
        p.send_signal(signal.SIGKILL if how == "sigkill" else signal.SIGTERM)
        try:
            self.life.rc = p.wait(timeout)
        except subprocess.TimeoutExpired:
            p.kill()
            self.life.rc = p.wait()
        return self.life.rc

    def hub_proc(self) -> subprocess.Popen:
        return self.procs["hub" if self.hubs == 0 else f"hub.{self.hubs}"]

    def kill_hub(self) -> int:
        """The hub goes away (SIGKILL: the kernel closes every member's connection);
        CLOCK_MONOTONIC ns once it is gone."""
        p = self.hub_proc()
        p.send_signal(signal.SIGKILL)
        p.wait(10)
        return time.monotonic_ns()           # dead: its sockets are closed by now

    def start_hub(self) -> int:
        """A new hub on the same socket path; its members join it again."""
        self.hubs += 1
        name = f"hub.{self.hubs}"
        try:
            self.bus.unlink()
        except FileNotFoundError:
            pass
        self._start(name, ["bus", "--socket", str(self.bus)])
        self._wait_for(self.bus, name)
        return time.monotonic_ns()

    def stop(self) -> None:
        for name, p in self.procs.items():
            if name.startswith("hub.") and p.poll() is None:
                p.send_signal(signal.SIGTERM)
                try:
                    p.wait(10)
                except subprocess.TimeoutExpired:
                    p.kill()
        super().stop()
        for life in self.lives:
            if life.rc is None and life.name in self.procs:
                life.rc = self.procs[life.name].returncode

    # -- the daemon and the emulator ----------------------------------------------------
    def status(self) -> dict[str, Any]:
        """``gaitsync ctl status`` ({} while the socket does not answer)."""
        try:
            return self.ctl_request({"cmd": "status"})
        except (OSError, ValueError):
            return {}

    def command(self, cmd: str, arg: Any = None) -> dict[str, Any]:
        req = {"cmd": cmd} if arg is None else {"cmd": cmd, "arg": arg}
        self.operator_log.commands.append((time.monotonic_ns(), cmd if arg is None
                                           else f"{cmd} {arg}"))
        try:
            return self.ctl_request(req)
        except (OSError, ValueError) as exc:
            return {"ok": False, "error": str(exc)}

    def truth(self) -> dict[str, float]:
        """The emulator's true gait state now: t_s, tick, phase_l, phase_r (rad),
        freq_hz, stance (fraction), walking (0/1)."""
        reply = self.emulator_command("truth")
        if not reply.startswith("ok "):
            raise WalkError(f"emulator: {reply}")
        return {k: float(v) for k, v in (w.split("=") for w in reply[3:].split())}

    def wait_stride_point(self, leg: str, fraction: float, early_s: float = 0.0,
                          timeout: float = 10.0) -> dict[str, float]:
        """Sleep until the true phase of ``leg`` ("l" / "r") is at ``fraction`` of the
        stride (0 = heel strike), ``early_s`` before it; the last truth read."""
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            t0 = time.monotonic()
            q = self.truth()
            rtt = time.monotonic() - t0
            if not q["walking"] or q["freq_hz"] <= 0:
                time.sleep(0.1)
                continue
            now = q[f"phase_{leg}"] / TWO_PI
            ahead = (fraction - now) % 1.0
            # the reply left the emulator about half a round trip ago
            wait = ahead / q["freq_hz"] - rtt / 2 - early_s
            if wait < 0:
                wait += 1.0 / q["freq_hz"]
            if wait > 0.08:                    # far: come back closer and re-read
                time.sleep(wait - 0.06)
                continue
            time.sleep(wait)
            return q
        raise WalkError(f"the wearer did not reach {fraction:.2f} of the {leg} stride "
                        f"within {timeout} s (not walking?)")

    def operator(self, seconds: float, until: Any = None) -> dict[str, Any]:
        """The operator's script for ``seconds`` (or until ``until(status)``): reset a
        safe stop, ``assist on`` once ready and not assisting. The last status."""
        t_end = time.monotonic() + seconds
        st: dict[str, Any] = {}
        while time.monotonic() < t_end:
            st = self.status()
            if until is not None and st and until(st):
                return st
            self.operator_step(st)
            time.sleep(POLL_S)
        return st

    def operator_step(self, st: dict[str, Any]) -> None:
        """One step of the operator's script on the status ``st``: reset a safe stop
        (at most every 0.5 s), ``assist on`` when ready and not asked yet."""
        now = time.monotonic()
        if st.get("state") == "safe_stop" and now - self._last_reset > 0.5:
            self.command("reset")
            self._last_reset = now
        elif st.get("ready") and not st.get("assist_requested") and \
                st.get("state") in ("learning", "transparent"):
            self.command("assist", "on")

    def assist_steadily(self, timeout: float, hold_s: float) -> float:
        """The operator's script until the daemon has assisted at full scale for
        ``hold_s`` without a break; seconds it took. WalkError after ``timeout``."""
        t0 = time.monotonic()
        since: list[float | None] = [None]

        def steady(st: dict[str, Any]) -> bool:
            if st.get("state") == "assist" and st.get("scale", 0) >= 0.999:
                since[0] = since[0] or time.monotonic()
                return time.monotonic() - since[0] >= hold_s
            since[0] = None
            return False
        st = self.operator(timeout, until=steady)
        if not steady(st):
            raise WalkError(f"not assisting steadily within {timeout:g} s: state "
                            f"{st.get('state', '?')}, faults {st.get('faults', '?')}, "
                            f"latched {st.get('faults_latched', '?')}")
        return time.monotonic() - t0

    def member(self) -> Any:
        """A foreign member of the bus (python-can), e.g. to spoof the controller."""
        from gaitsync.bus.plugin import GaitsyncBus
        return GaitsyncBus(channel=str(self.bus))

    def rss_kb(self) -> dict[str, int]:
        """Resident memory of every running process of the walk, kB (/proc)."""
        out = {}
        for name, p in self.procs.items():
            if p.poll() is None:
                try:
                    for line in pathlib.Path(f"/proc/{p.pid}/status").read_text().splitlines():
                        if line.startswith("VmRSS:"):
                            out[name] = int(line.split()[1])
                except OSError:
                    pass
        return out

    def mono_to_real_ns(self, t_mono: int) -> int:
        return t_mono + self.realtime_offset_ns

    def real_to_mono_ns(self, t_real: int) -> int:
        return t_real - self.realtime_offset_ns

