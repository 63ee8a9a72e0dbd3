#!/usr/bin/env bash
# The README's "Install on a controller PC", line for line, as the HIL guest runs it
# (tests/vm/hil/guest.sh): as root (so `sudo` is the identity), from the clone's root,
# pip offline (the caller sets PIP_NO_INDEX and PIP_FIND_LINKS: the guest has no
# network). tests/install/test_readme_install.py holds the README and this file to
# the same commands; the README lines the guest cannot run are named there.
PS4='+ ${SECONDS}s: '
set -euxo pipefail
sudo() { "$@"; }
cd "${1:?usage: install-controller.sh CLONE}"

# README: begin
[ -x /opt/gaitsync/bin/pip ] || sudo python3 -m venv /opt/gaitsync
sudo /opt/gaitsync/bin/pip install dist/gaitsync-*.whl
sudo ln -sf /opt/gaitsync/bin/gaitsync /usr/local/bin/gaitsync
sudo useradd --system --user-group --home-dir /nonexistent --no-create-home --shell /usr/sbin/nologin gaitsync
sudo usermod -aG gaitsync alice
sudo install -d -m 0750 -g gaitsync /etc/gaitsync
sudo install -m 0640 -g gaitsync config/gaitsync.toml /etc/gaitsync/gaitsync.toml
sudo install -m 0644 config/gaitsync.service /etc/systemd/system/gaitsync.service
sudo install -m 0644 config/60-gaitsync.rules /etc/udev/rules.d/60-gaitsync.rules
sudo udevadm control --reload
sudo udevadm trigger --subsystem-match=misc --sysname-match=cpu_dma_latency
# README: end
