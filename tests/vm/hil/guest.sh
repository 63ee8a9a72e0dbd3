#!/usr/bin/env bash
# The HIL guest's harness, started by gaitsync-hil.service once the system is up
# (tests/vm/hil/root-hook.sh): install gaitsync as the README says, then pytest;
# power off with pytest's exit status. /hil/src is the clone (read-only), /hil/run the
# run's folder (wheels in, results out).
set -uo pipefail
SRC=/hil/src
RUN=/hil/run
OUT=$RUN/out
say() { echo "hil-guest: $*"; }
finish() {
    journalctl -b --no-pager -o short-monotonic > "$OUT/journal.txt" 2>&1
    cp -r /var/log/gaitsync "$OUT/var-log-gaitsync" 2>/dev/null
    say "exit status $1 after $(cut -d' ' -f1 /proc/uptime) s of uptime"
    sync
    /usr/local/sbin/vm_exit "$1"
}
say "up $(cut -d" " -f1 /proc/uptime) s: kernel $(uname -r), $(systemctl --version | head -n1)"
ip -br link show vcan0

# Operators: alice will be in the daemon's group (the README's usermod line), bob not.
useradd --create-home alice && useradd --create-home bob || finish 125
t0=$SECONDS
if ! PIP_NO_INDEX=1 PIP_FIND_LINKS="$RUN/wheels" PIP_DISABLE_PIP_VERSION_CHECK=1 \
        bash "$SRC/tests/vm/hil/install-controller.sh" "$SRC" > "$OUT/install.log" 2>&1; then
    tail -n 30 "$OUT/install.log"
    say "the README's install failed"
    finish 125
fi
say "installed as the README says in $((SECONDS - t0)) s"
mapfile -t args < "$RUN/pytest-args"
# default: the systemd tests, then the integration classes on vcan0 (rig.OverVcan)
[[ ${#args[@]} -gt 0 ]] || args=(tests/vm/hil tests/integration/test_signals.py::TestSignalsOverVcan)
cd "$SRC" || finish 125
if [[ "${args[0]}" == "--sh" ]]; then     # run-hil-vm.sh --sh 'COMMAND': a measurement
    say "sh -c ${args[1]}"
    bash -c "${args[1]}" 2>&1 | tee "$OUT/sh.txt"
    finish "${PIPESTATUS[0]}"
fi
say "pytest ${args[*]}"
GS_IN_HIL_VM=1 GS_HIL_OUT="$OUT" PYTHONDONTWRITEBYTECODE=1 HOME=/root \
    /opt/gaitsync/bin/python -m pytest -p no:cacheprovider -q --basetemp=/tmp/pytest \
    "${args[@]}" 2>&1 | tee "$OUT/pytest.txt"
finish "${PIPESTATUS[0]}"
