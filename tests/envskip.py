"""Every environment-dependent skip in one place, each with its reason."""
from __future__ import annotations

import os
import pathlib
import shutil
import socket
import subprocess

import pytest


def _has_af_can() -> bool:
    try:
        s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except (OSError, AttributeError):
        return False
    s.close()
    return True


HAS_AF_CAN = _has_af_can()

needs_af_can = pytest.mark.skipif(
    not HAS_AF_CAN, reason="this kernel has no SocketCAN (AF_CAN socket creation failed)"
)


# --- SocketCAN in a QEMU VM, and natively -------------------------------------------
_ROOT = pathlib.Path(__file__).resolve().parent.parent
CAN_VM_PREPARE = _ROOT / "tests" / "vm" / "prepare-can-vm.sh"
CAN_VM_CANNOT_INSTALL = 3   # prepare-can-vm.sh's exit status for "cannot install here"


def can_vm_or_skip() -> pathlib.Path:
    """Prepare (or find cached) the CAN test VM and return its cache folder.

    Skips only where qemu, BusyBox or the kernel package cannot be installed (the
    script's exit status 3, with its reason); any other failure fails the test.
    The first preparation downloads the kernel package (~70 MB, ~15 s here).
    """
    if os.environ.get("GS_IN_CAN_VM"):
        pytest.skip("already inside the CAN VM (run-can-vm.sh --host-root): no nested VM")
    cache = pathlib.Path(os.environ.get("GS_CAN_VM_CACHE", _ROOT / ".cache" / "can-vm"))
    proc = subprocess.run(["bash", str(CAN_VM_PREPARE)], capture_output=True, text=True,
                          timeout=900, check=False)
    if proc.returncode == CAN_VM_CANNOT_INSTALL:
        lines = proc.stderr.strip().splitlines()
        pytest.skip(f"CAN VM unavailable: {lines[-1] if lines else 'cannot install'}")
    if proc.returncode != 0:
        pytest.fail(f"{CAN_VM_PREPARE.name} failed ({proc.returncode}):\n{proc.stderr[-3000:]}")
    return cache


def _vcan0_ready() -> str | None:
    """None when vcan0 is usable here (created if missing and we are root), else why not."""
    if not HAS_AF_CAN:
        return "this kernel has no SocketCAN (AF_CAN socket creation failed)"
    if pathlib.Path("/sys/class/net/vcan0").exists():
        return None
    ip = shutil.which("ip")
    if ip is None or os.geteuid() != 0:
        return "no vcan0 and cannot create it (needs root and iproute2)"
    for cmd in (["modprobe", "vcan"], [ip, "link", "add", "dev", "vcan0", "type", "vcan"],
                [ip, "link", "set", "vcan0", "up"]):
        subprocess.run(cmd, capture_output=True, timeout=30, check=False)
    if not pathlib.Path("/sys/class/net/vcan0").exists():
        return "no vcan0: the kernel has AF_CAN but `ip link add vcan0 type vcan` failed"
    return None


def vcan0_or_skip() -> None:
    """Skip unless a vcan0 interface is (or can be made) available on this host."""
    why = _vcan0_ready()
    if why is not None:
        pytest.skip(why)


# --- libFuzzer ------------------------------------------------------------------------
FUZZ_TOOLCHAIN = _ROOT / "csrc" / "fuzz" / "install-toolchain.sh"


def fuzz_toolchain_or_skip() -> str:
    """Install (once) clang + libclang-rt-dev and return the clang to use; skip only
    where the toolchain cannot be installed (install-toolchain.sh exit status 3)."""
    proc = subprocess.run(["bash", str(FUZZ_TOOLCHAIN)], capture_output=True, text=True,
                          timeout=900, check=False)
    if proc.returncode == 3:
        lines = proc.stderr.strip().splitlines()
        pytest.skip(lines[-1] if lines else "the libFuzzer toolchain cannot be installed")
    if proc.returncode != 0:
        pytest.fail(f"{FUZZ_TOOLCHAIN.name} failed ({proc.returncode}):\n{proc.stderr[-3000:]}")
    return proc.stdout.strip()


def ensure_debian(*specs: str) -> None:
    """Install COMMAND:PACKAGE pairs through tests/deps/ensure-debian.sh when missing;
    skip the test (with the script's reason) only when they cannot be had here."""
    if all(shutil.which(s.split(":", 1)[0]) for s in specs):
        return
    script = pathlib.Path(__file__).resolve().parent / "deps" / "ensure-debian.sh"
    r = subprocess.run([str(script), *specs], capture_output=True, text=True)
    if r.returncode == 3:
        pytest.skip(r.stderr.strip().splitlines()[-1])
    assert r.returncode == 0, r.stderr


# --- CPU pinning -----------------------------------------------------------------------
needs_two_cpus = pytest.mark.skipif(
    len(os.sched_getaffinity(0)) < 2,
    reason="this process may use only one CPU: nothing to keep off the RT CPU")

PM_QOS_WRITABLE = os.access("/dev/cpu_dma_latency", os.W_OK)
needs_pm_qos = pytest.mark.skipif(
    not PM_QOS_WRITABLE, reason="/dev/cpu_dma_latency missing or not writable (needs root)")


# --- Foxglove's own JavaScript readers (tests/foxglove) --------------------------------
FOXGLOVE_DIR = _ROOT / "tests" / "foxglove"


def foxglove_node_or_skip() -> str:
    """The node binary, with tests/foxglove/node_modules installed (``make test`` runs
    ``npm ci`` there); skips where Node.js is absent or the install could not run."""
    node = shutil.which("node")
    if node is None:
        pytest.skip("Node.js is not installed: Foxglove's MCAP/CDR readers cannot run")
    if not (FOXGLOVE_DIR / "node_modules" / "@mcap" / "core").is_dir():
        pytest.skip("tests/foxglove/node_modules is missing: `npm ci --prefix tests/foxglove` "
                    "did not run or could not reach the npm registry")
    return node


# --- SCHED_FIFO on a second CPU (the fault tests' stall of the RT loop) --------------
def _fifo_two_cpus() -> str | None:
    """None when a process may go SCHED_FIFO and two CPUs are usable, else why not."""
    import os
    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) < 2:
        return f"only {len(cpus)} usable CPU: the RT loop and the test cannot be kept apart"
    try:
        subprocess.run(["chrt", "-f", "1", "true"], check=True, capture_output=True, timeout=10)
    except FileNotFoundError:
        pass   # no chrt: try it in-process below
    except subprocess.CalledProcessError as exc:
        return f"SCHED_FIFO not permitted here (chrt: {exc.stderr.decode().strip()})"
    pid = os.fork()
    if pid == 0:   # child: try and report by exit status
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
            os._exit(0)
        except OSError:
            os._exit(1)
    _, status = os.waitpid(pid, 0)
    return None if os.waitstatus_to_exitcode(status) == 0 else "SCHED_FIFO not permitted here (EPERM)"


def fifo_or_skip() -> list[int]:
    """The usable CPUs (>= 2) when SCHED_FIFO is permitted; skip with the reason if not."""
    import os
    why = _fifo_two_cpus()
    if why:
        pytest.skip(why)
    return sorted(os.sched_getaffinity(0))


# --- root -----------------------------------------------------------------------------
def root_or_skip(why: str) -> None:
    """Skip unless root (tests that run a peer as a second uid, mount a filesystem...)."""
    if os.geteuid() != 0:
        pytest.skip(f"not root: {why}")
