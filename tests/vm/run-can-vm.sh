#!/usr/bin/env bash
# Boot the cached CAN test VM (tests/vm/prepare-can-vm.sh) with one static test
# binary and report its exit status as ours.
#
#   tests/vm/run-can-vm.sh [--timeout SECONDS] BINARY [ARGS...]
#
# The guest (BusyBox initramfs, no disk, no network) loads can, can-raw, can-dev and
# vcan in depmod order, creates and raises vcan0, runs `BINARY ARGS...` as root with
# its output on the serial console (our stdout), and powers off through
# isa-debug-exit carrying the binary's status. QEMU runs with -accel tcg (no KVM).
# Exit status: the binary's (0..127); 124 timeout; 125 the guest failed before the
# binary ran (module, vcan0); 126 QEMU itself failed.
# BINARY must be static (the guest has no libc): gcc -static.
set -euo pipefail

ROOT="$(cd "$(dirname "$0")/../.." && pwd)"
CACHE="${GS_CAN_VM_CACHE:-$ROOT/.cache/can-vm}"
HERE="$ROOT/tests/vm"
TIMEOUT=120
if [[ "${1:-}" == "--timeout" ]]; then TIMEOUT="$2"; shift 2; fi
BIN="${1:?usage: run-can-vm.sh [--timeout S] BINARY [ARGS...]}"; shift
[[ -f "$CACHE/READY" ]] || { echo "run-can-vm: no VM in $CACHE; run tests/vm/prepare-can-vm.sh" >&2; exit 126; }
[[ -x "$BIN" ]] || { echo "run-can-vm: $BIN is not an executable" >&2; exit 126; }

WORK="$(mktemp -d "${TMPDIR:-/tmp}/can-vm-run.XXXXXX")"
trap 'rm -rf "$WORK"' EXIT
R="$WORK/root"
mkdir -p "$R"/{bin,dev,proc,sys,tmp,lib/modules}
cp "$CACHE/busybox" "$R/bin/busybox"
cp "$CACHE"/modules/*.ko "$CACHE/modules.order" "$R/lib/modules/"
cp "$BIN" "$R/bin/test"
gcc -static -O2 -std=gnu11 -Wall -Wextra -Werror -o "$R/bin/vm_exit" "$HERE/vm_exit.c"
# Arguments, one per line, so spaces survive.
: > "$R/args"
for a in "$@"; do printf '%s\n' "$a" >> "$R/args"; done
cat > "$R/init" <<'INIT'
#!/bin/busybox sh
/bin/busybox --install -s /bin
export PATH=/bin
mount -t proc proc /proc
mount -t sysfs sys /sys
mount -t devtmpfs dev /dev 2>/dev/null
die() { echo "vm-init: $*"; /bin/vm_exit 125; }
for m in $(cat /lib/modules/modules.order); do
    insmod "/lib/modules/$m" || die "insmod $m failed"
done
ip link add dev vcan0 type vcan || die "ip link add vcan0 failed"
ip link set vcan0 up || die "ip link set vcan0 up failed"
echo "vm-init: kernel $(uname -r), vcan0 up, running test"
set --
while IFS= read -r a; do set -- "$@" "$a"; done < /args
/bin/test "$@"
rc=$?
echo "vm-init: test exit status $rc"
/bin/vm_exit "$rc"
INIT
chmod +x "$R/init"
( cd "$R" && find . -print0 | cpio --null -o -H newc --quiet ) | gzip -1 > "$WORK/initrd.gz"

set +e
timeout --foreground -k 5 "$TIMEOUT" qemu-system-x86_64 \
    -accel tcg -m 256 -smp 1 -nodefaults -no-user-config -display none -no-reboot \
    -serial stdio -device isa-debug-exit,iobase=0xf4,iosize=0x04 \
    -kernel "$CACHE/vmlinuz" -initrd "$WORK/initrd.gz" \
    -append "console=ttyS0 quiet loglevel=3 panic=-1 rdinit=/init" </dev/null
qrc=$?
set -e
if [[ $qrc -eq 124 || $qrc -eq 137 ]]; then echo "run-can-vm: timeout after ${TIMEOUT}s" >&2; exit 124; fi
if (( qrc % 2 == 1 )); then exit $(( (qrc - 1) / 2 )); fi
echo "run-can-vm: qemu exited with $qrc without a guest status (kernel panic or qemu error)" >&2
exit 126
