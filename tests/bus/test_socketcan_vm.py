"""The C core's CAN frame path on the real kernel's vcan, and the same checks on the hub.

One static C program (tests/vm/can_frame_path_test.c, linked with csrc/gs_can*.c and
csrc/gs_hub.c) runs every frame-path check through the gs_can.h contract against a
bus URL and prints `TEST <name> PASS|FAIL|SKIP <detail>`. The test class below
reruns those checks on each place a bus can be (python-can's back2back pattern):

- TestFramePathVM: `socketcan:vcan0` inside a QEMU (TCG) VM booting Debian bookworm's
  amd64 kernel with can, can-raw, can-dev and vcan (tests/vm/prepare-can-vm.sh caches
  it in .cache/can-vm; the boot and all checks take ~6-8 s here). Skips only where
  qemu, BusyBox or the kernel package cannot be installed.
- TestFramePathNative: `socketcan:vcan0` on this host, where the kernel has AF_CAN.
- TestFramePathUnixHub: `unix:PATH` against `gaitsync bus --socket PATH` on this host.

The Python-level frame-path class (tests/bus/framepath.py: python-can and cffi members
in separate processes) runs natively on vcan0 too (TestFramePathSocketCAN). In the
normal suite the VM has no Python (BusyBox only; Python under TCG is ~20x slower),
which is why the C program carries the checks there; `make test-socketcan-vm` runs
TestFramePathNative and TestFramePathSocketCAN inside the VM on the host's files.
"""
from __future__ import annotations

import os
import pathlib
import re
import subprocess
import sys
import time
from typing import ClassVar

import envskip
import pytest
from framepath import FramePathTests

ROOT = pathlib.Path(__file__).resolve().parents[2]
VM = ROOT / "tests" / "vm"
CHECKS = ["api_errors", "roundtrip", "filters", "controller_filters", "own_echo", "join_leave",
          "wait", "error_frames", "drops", "link_events"]
LINE = re.compile(r"^TEST (\S+) (PASS|FAIL|SKIP) ?(.*)$", re.MULTILINE)


@pytest.fixture(scope="session")
def frame_path_binary(tmp_path_factory) -> pathlib.Path:
    """The check program, static so that it runs in the VM's BusyBox userland."""
    out = tmp_path_factory.mktemp("can_frame_path") / "can_frame_path_test"
    csrc = ROOT / "csrc"
    sources = [VM / "can_frame_path_test.c", *sorted(csrc.glob("gs_can*.c")),
               *(csrc / f for f in ("gs_hub.c", "gs_protocol.c", "gs_orthosis.c"))]
    cmd = ["gcc", "-static", "-std=c11", "-D_GNU_SOURCE", "-O2", "-Wall", "-Wextra", "-Werror",
           f"-I{csrc}", "-o", str(out), *map(str, sources), "-lm", "-lpthread"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 0, f"building the frame-path checks failed:\n{proc.stderr}"
    return out


def parse(output: str) -> dict[str, tuple[str, str]]:
    return {m[1]: (m[2], m[3]) for m in LINE.finditer(output)}


class FramePathChecks:
    """Every check of can_frame_path_test.c on one bus; subclasses provide `run_checks`."""

    #: checks this bus cannot do, with why (must be reported SKIP by the program)
    skipped_here: ClassVar[dict[str, str]] = {}
    #: checks the program may skip here for lack of a right (its reason is shown)
    may_skip: ClassVar[frozenset[str]] = frozenset()

    def run_checks(self, binary: pathlib.Path, tmp: pathlib.Path) -> str:
        raise NotImplementedError

    @pytest.fixture(scope="class")
    @classmethod
    def results(cls, frame_path_binary, tmp_path_factory):
        tmp = tmp_path_factory.mktemp(cls.__name__)
        t0 = time.monotonic()
        output = cls().run_checks(frame_path_binary, tmp)
        elapsed = time.monotonic() - t0
        print(f"{cls.__name__}: checks took {elapsed:.1f} s\n{output}")
        found = parse(output)
        assert "SUMMARY" in output and found, f"the check program did not finish:\n{output}"
        return found, output

    @pytest.mark.parametrize("check", CHECKS)
    def test_check(self, results, check):
        found, output = results
        assert check in found, f"check {check} did not report:\n{output}"
        verdict, detail = found[check]
        if check in self.skipped_here:
            assert verdict == "SKIP", f"{check}: expected SKIP here, got {verdict} {detail}"
            pytest.skip(f"{check}: {self.skipped_here[check]}")
        if verdict == "SKIP" and check in self.may_skip:
            pytest.skip(f"{check}: {detail}")
        assert verdict == "PASS", f"{check}: {verdict} {detail}"


class TestFramePathVM(FramePathChecks):
    """socketcan:vcan0 on bookworm's kernel in QEMU: the real SocketCAN stack."""

    def run_checks(self, binary, tmp):
        envskip.can_vm_or_skip()
        proc = subprocess.run(
            ["bash", str(VM / "run-can-vm.sh"), "--timeout", "100", str(binary), "socketcan:vcan0"],
            capture_output=True, text=True, timeout=130, check=False)
        output = proc.stdout + proc.stderr
        # Exit status = number of failed checks (the per-check tests say which);
        # 124..126 = the VM itself failed.
        assert proc.returncode < 124, f"the VM run failed ({proc.returncode}):\n{output}"
        return output

    def test_guest_kernel_is_the_debian_amd64_one(self, results):
        _, output = results
        m = re.search(r"vm-init: kernel (\S+), vcan0 up", output)
        assert m, output
        assert m[1].endswith("-amd64") and "cloud" not in m[1]


class TestFramePathNative(FramePathChecks):
    """socketcan:vcan0 on this host's kernel (where it has SocketCAN)."""

    # creating interfaces (link_events) needs CAP_NET_ADMIN
    may_skip: ClassVar[frozenset[str]] = frozenset({"link_events"})

    def run_checks(self, binary, tmp):
        envskip.vcan0_or_skip()
        proc = subprocess.run([str(binary), "socketcan:vcan0"], capture_output=True, text=True,
                              timeout=120, check=False)
        return proc.stdout + proc.stderr


class TestFramePathUnixHub(FramePathChecks):
    """unix:PATH through `gaitsync bus`: the same checks as on the kernel's vcan."""

    skipped_here: ClassVar[dict[str, str]] = {
        "link_events": "network interface events are SocketCAN's; the hub going away is "
                       "test_hub.py::test_hub_restart_members_see_a_clean_error_and_reconnect",
    }

    def run_checks(self, binary, tmp):
        sock = tmp / "hub.sock"
        # the checks send bursts of up to 10,000 frames before reading: each member gets
        # the queue the VM gives its vcan sockets (net.core.rmem_default 4 MiB,
        # tests/vm/hil/root-hook.sh), not the hub's default (a CAN_RAW socket's 208 KiB)
        hub = subprocess.Popen([sys.executable, "-m", "gaitsync.cli", "bus", "--socket", str(sock),
                                "--sndbuf", str(2 * 1024 * 1024)],
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                               env={**os.environ, "PYTHONUNBUFFERED": "1"})
        try:
            deadline = time.monotonic() + 20
            while not sock.exists():
                assert hub.poll() is None, f"the hub exited: {hub.stdout.read()}"
                assert time.monotonic() < deadline, "the hub did not create its socket in 20 s"
                time.sleep(0.05)
            proc = subprocess.run([str(binary), f"unix:{sock}"], capture_output=True, text=True,
                                  timeout=120, check=False)
            return proc.stdout + proc.stderr
        finally:
            hub.terminate()
            try:
                hub.wait(timeout=10)
            except subprocess.TimeoutExpired:
                hub.kill()
                hub.wait()


class TestFramePathSocketCAN(FramePathTests):
    """tests/bus/framepath.py's cross-process tests on this host's vcan0 (AF_CAN hosts)."""

    impls = ("py", "c")

    @pytest.fixture
    def url(self):
        envskip.vcan0_or_skip()
        return "socketcan:vcan0"
