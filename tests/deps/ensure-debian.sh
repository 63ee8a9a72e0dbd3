#!/usr/bin/env bash
# Make sure the commands the daemon's tests and benchmarks need are installed, from
# Debian packages: each argument is COMMAND:PACKAGE, e.g.
#   tests/deps/ensure-debian.sh systemd-analyze:systemd cyclictest:rt-tests
# A command already on PATH is left alone (no apt at all). Exit status: 0 all there;
# 3 something cannot be installed here (not root, no apt, package unavailable: the
# message says which; tests skip on this); anything else is a real failure.
set -euo pipefail

cannot() { echo "ensure-debian: cannot install: $*" >&2; exit 3; }

missing=()
for spec in "$@"; do
    cmd="${spec%%:*}"; pkg="${spec#*:}"
    command -v "$cmd" >/dev/null 2>&1 || missing+=("$pkg")
done
[[ ${#missing[@]} -eq 0 ]] && exit 0

command -v apt-get >/dev/null || cannot "${missing[*]} (no apt-get on this system)"
[[ $(id -u) -eq 0 ]] || cannot "${missing[*]} (apt-get needs root)"
echo "ensure-debian: apt-get install ${missing[*]}" >&2
export DEBIAN_FRONTEND=noninteractive
apt-get update -q >&2 || cannot "${missing[*]} (apt-get update failed)"
apt-get install -y -q --no-install-recommends -o DPkg::Lock::Timeout=600 "${missing[@]}" >&2 \
    || cannot "${missing[*]} (apt-get install failed)"
for spec in "$@"; do
    command -v "${spec%%:*}" >/dev/null 2>&1 || cannot "${spec#*:} (installed but ${spec%%:*} not on PATH)"
done
