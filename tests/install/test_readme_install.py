"""The README's "Install on a controller PC" commands are the ones the HIL guest runs
(tests/vm/hil/install-controller.sh, under `make test-hil-vm`): a README line changed
without the guest running it, or the other way round, fails here."""
from __future__ import annotations

import pathlib
import re

ROOT = pathlib.Path(__file__).resolve().parents[2]
MARK = "<!-- install-controller: run verbatim by tests/vm/hil/install-controller.sh -->"
# README lines the guest cannot run, and why: the guest has no network; its Debian
# root was built with these packages (tests/vm/prepare-hil-vm.sh).
NOT_IN_GUEST = {"sudo apt-get install python3-venv iproute2"}


def _readme_block() -> list[str]:
    text = (ROOT / "README.md").read_text()
    assert MARK in text, "the README lost its install block marker"
    m = re.search(r"```sh\n(.*?)```", text[text.index(MARK):], re.S)
    assert m, "no ```sh block after the marker"
    return [ln.strip() for ln in m[1].splitlines() if ln.strip()]


def _script_lines() -> list[str]:
    text = (ROOT / "tests" / "vm" / "hil" / "install-controller.sh").read_text()
    block = text.split("# README: begin\n", 1)[1].split("# README: end\n", 1)[0]
    return [ln.strip() for ln in block.splitlines() if ln.strip()]


def test_the_guest_runs_the_readmes_install_commands_verbatim():
    readme = [ln for ln in _readme_block() if ln not in NOT_IN_GUEST]
    assert readme == _script_lines()


def test_the_readme_block_names_what_the_issue_asks_for():
    block = "\n".join(_readme_block())
    for needed in ("useradd --system", "usermod -aG gaitsync", "60-gaitsync.rules",
                   "config/gaitsync.service /etc/systemd/system/gaitsync.service"):
        assert needed in block, needed
    readme = (ROOT / "README.md").read_text()
    assert "ip link set can0 up type can bitrate 1000000 restart-ms 100" in readme
    assert "loop] cpu = " in readme and "isolcpus=" in readme
