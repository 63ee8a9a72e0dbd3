#!/usr/bin/env bash
# mmdebstrap customize hook (tests/vm/prepare-hil-vm.sh): the venv the README's install
# makes (/opt/gaitsync), with gaitsync's dependencies and test extras already in it,
# installed here at native speed from the cached wheels. The guest then runs the
# README's commands verbatim; its `pip install dist/gaitsync-*.whl` finds the
# dependencies satisfied and installs the project (under TCG a full install of numpy,
# matplotlib, ... took 220 s, this ~12 s).
#   venv-hook.sh ROOT WHEELS REQUIREMENTS
set -euo pipefail
R="$1"
mkdir "$R/tmp/wheels"
cp "$2"/* "$3" "$R/tmp/wheels/"
chroot "$R" python3 -m venv /opt/gaitsync
chroot "$R" /opt/gaitsync/bin/pip install -q --no-index --find-links /tmp/wheels \
    --disable-pip-version-check -r "/tmp/wheels/$(basename "$3")"
rm -rf "$R/tmp/wheels"
