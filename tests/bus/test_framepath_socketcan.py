"""The same frame-path test class on the host's SocketCAN vcan0, where the kernel has
it (python-can's socketcan interface and the C SocketCAN transport). On a kernel
without CAN the tests skip with the reason; the QEMU VM runs the C frame-path checks
on the real kernel's vcan (tests/bus/test_socketcan_vm.py)."""
from __future__ import annotations

import pytest

import envskip
from framepath import FramePathTests


class TestFramePathSocketCAN(FramePathTests):
    impls = ("py", "c")

    @pytest.fixture
    def url(self):
        envskip.vcan0_or_skip()
        return "socketcan:vcan0"
