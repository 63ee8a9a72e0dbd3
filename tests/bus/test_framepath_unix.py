"""The frame-path tests over the userspace hub (a `gaitsync bus` process)."""
from __future__ import annotations

import pytest
from framepath import FramePathTests


class TestFramePathUnix(FramePathTests):
    impls = ("py", "c")

    @pytest.fixture
    def url(self, hub):
        return f"unix:{hub.path}"
