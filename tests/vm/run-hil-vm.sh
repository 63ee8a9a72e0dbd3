#!/usr/bin/env bash
# Boot the HIL guest (tests/vm/prepare-hil-vm.sh) and run the tests in it.
#
#   tests/vm/run-hil-vm.sh [--timeout SECONDS] [--out DIR] [PYTEST ARGS...]
#   tests/vm/run-hil-vm.sh [--timeout SECONDS] [--out DIR] --sh COMMAND    (a measurement)
#
# QEMU (-accel tcg, two vCPUs, multi-threaded TCG: the host's two cores while it runs;
# with one, the emulator through python-can and the daemon starved each other) boots bookworm's
# kernel and initramfs on the cached root (snapshot=on: every run starts from the same
# image, nothing is written back), systemd as PID 1 brings vcan0 up (systemd-networkd)
# and starts gaitsync-hil.service, which runs tests/vm/hil/guest.sh from this clone
# (shared read-only over 9p): it installs gaitsync as the README tells a controller
# PC's user to (the wheel `make wheel` put in dist/, dependencies from the cached
# wheels), then runs pytest with PYTEST ARGS (default: tests/vm/hil and the
# integration classes on vcan0) and powers off with pytest's status. The guest's
# journal, the daemon's logs and pytest's output land in DIR (default
# .cache/hil-vm/last-run/).
# Exit status: pytest's (0..123); 124 timeout; 125 the guest failed before pytest ran;
# 126 QEMU itself failed.
set -euo pipefail

ROOT="$(cd "$(dirname "$0")/../.." && pwd)"
CACHE="${GS_HIL_VM_CACHE:-$ROOT/.cache/hil-vm}"
TIMEOUT=1200
OUT="$CACHE/last-run"
while [[ $# -gt 0 ]]; do
    case "$1" in
        --timeout) TIMEOUT="$2"; shift 2 ;;
        --out) OUT="$2"; shift 2 ;;
        *) break ;;
    esac
done
[[ -f "$CACHE/IMAGE" && -f "$CACHE/root.ext4" && -d "$CACHE/wheels" ]] ||
    { echo "run-hil-vm: no guest in $CACHE; run tests/vm/prepare-hil-vm.sh" >&2; exit 126; }
wheels=("$ROOT"/dist/gaitsync-*.whl)
[[ ${#wheels[@]} -eq 1 && -f "${wheels[0]}" ]] ||
    { echo "run-hil-vm: expected one dist/gaitsync-*.whl (make wheel), found ${#wheels[@]}" >&2; exit 126; }

WORK="$(mktemp -d "${TMPDIR:-/tmp}/hil-vm-run.XXXXXX")"
trap 'rm -rf "$WORK"' EXIT
RUN="$WORK/run"
mkdir -p "$RUN/wheels" "$RUN/out"
cp -l "$CACHE"/wheels/* "$RUN/wheels/" 2>/dev/null || cp "$CACHE"/wheels/* "$RUN/wheels/"
: > "$RUN/pytest-args"
[[ $# -eq 0 ]] || printf '%s\n' "$@" > "$RUN/pytest-args"

set +e
t0=$SECONDS
timeout --foreground -k 10 "$TIMEOUT" qemu-system-x86_64 \
    -accel tcg,thread=multi -cpu max -m 2048 -smp 2 -nodefaults -no-user-config -display none -no-reboot \
    -serial stdio -device isa-debug-exit,iobase=0xf4,iosize=0x04 \
    -drive "file=$CACHE/root.ext4,format=raw,if=virtio,snapshot=on" \
    -virtfs "local,path=$ROOT,mount_tag=src,security_model=none,readonly=on,multidevs=remap" \
    -virtfs "local,path=$RUN,mount_tag=hil,security_model=none,multidevs=remap" \
    -kernel "$CACHE/vmlinuz" -initrd "$CACHE/initrd.img" \
    -append "console=ttyS0 root=/dev/vda rw quiet loglevel=3 panic=-1 systemd.show_status=error" \
    </dev/null
qrc=$?
set -e
rm -rf "$OUT" && mkdir -p "$OUT" && cp -r "$RUN/out/." "$OUT/" 2>/dev/null || true
echo "run-hil-vm: guest ran $((SECONDS - t0)) s; journal, logs and pytest's output in $OUT"
[[ -f "$OUT/exposure.txt" ]] && grep "Overall exposure" "$OUT/exposure.txt"
if [[ $qrc -eq 124 || $qrc -eq 137 ]]; then echo "run-hil-vm: timeout after ${TIMEOUT}s" >&2; exit 124; fi
if (( qrc % 2 == 1 )); then
    # pytest's summary line last
    [[ -f "$OUT/pytest.txt" ]] && tail -n 1 "$OUT/pytest.txt"
    exit $(( (qrc - 1) / 2 ))
fi
echo "run-hil-vm: qemu exited with $qrc without a guest status (kernel panic or qemu error)" >&2
exit 126
