"""How hard the Python fuzz harnesses of tests/fuzz try: a few hundred examples each
in the suite; ``make fuzz`` (GS_FUZZ_EXAMPLES) many more. Hypothesis keeps what it
found in .hypothesis/ (replayed first next time); every finding is kept as a
regression example in the harness itself (@example)."""
from __future__ import annotations

import os

from hypothesis import HealthCheck, settings


def fuzz_settings(suite_examples: int) -> settings:
    n = int(os.environ.get("GS_FUZZ_EXAMPLES", "0")) or suite_examples
    return settings(max_examples=n, deadline=None, derandomize=False,
                    suppress_health_check=list(HealthCheck))
