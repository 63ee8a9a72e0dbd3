#!/usr/bin/env bash
# Boot the cached CAN test VM (tests/vm/prepare-can-vm.sh) with one test command and
# report its exit status as ours.
#
#   tests/vm/run-can-vm.sh [--timeout SECONDS] BINARY [ARGS...]
#   tests/vm/run-can-vm.sh [--timeout SECONDS] --host-root COMMAND [ARGS...]
#
# The guest (BusyBox initramfs, no disk, no network) loads can, can-raw, can-dev and
# vcan in depmod order, creates and raises vcan0, runs the command as root with its
# output on the serial console (our stdout), and powers off through isa-debug-exit
# carrying the command's status. QEMU runs with -accel tcg (no KVM).
#   default      BINARY is copied into the initramfs; it must be static (gcc -static).
#   --host-root  this host's / is shared read-only over virtio-9p and the command runs
#                chrooted into it (tmpfs on /tmp, cwd = the repository), so the
#                project's Python and its venv run on the guest's kernel. Slow under
#                TCG (Python imports take seconds): for explicit runs such as
#                `make test-socketcan-vm`, not the normal suite.
# Exit status: the command's (0..127); 124 timeout; 125 the guest failed before the
# command ran (module, vcan0, 9p mount); 126 QEMU itself failed.
set -euo pipefail

ROOT="$(cd "$(dirname "$0")/../.." && pwd)"
CACHE="${GS_CAN_VM_CACHE:-$ROOT/.cache/can-vm}"
HERE="$ROOT/tests/vm"
TIMEOUT=120
HOST_ROOT=0
while [[ $# -gt 0 ]]; do
    case "$1" in
        --timeout) TIMEOUT="$2"; shift 2 ;;
        --host-root) HOST_ROOT=1; shift ;;
        *) break ;;
    esac
done
BIN="${1:?usage: run-can-vm.sh [--timeout S] [--host-root] COMMAND [ARGS...]}"; shift
[[ -f "$CACHE/READY" ]] || { echo "run-can-vm: no VM in $CACHE; run tests/vm/prepare-can-vm.sh" >&2; exit 126; }
if [[ $HOST_ROOT -eq 0 && ! -x "$BIN" ]]; then echo "run-can-vm: $BIN is not an executable" >&2; exit 126; fi

WORK="$(mktemp -d "${TMPDIR:-/tmp}/can-vm-run.XXXXXX")"
trap 'rm -rf "$WORK"' EXIT
R="$WORK/root"
mkdir -p "$R"/{bin,dev,proc,sys,tmp,host,lib/modules}
cp "$CACHE/busybox" "$R/bin/busybox"
cp "$CACHE"/modules/*.ko "$CACHE/modules.order" "$CACHE/modules-9p.order" "$R/lib/modules/"
gcc -static -O2 -std=gnu11 -Wall -Wextra -Werror -o "$R/bin/vm_exit" "$HERE/vm_exit.c"
# The command and its arguments, one per line, so spaces survive.
if [[ $HOST_ROOT -eq 1 ]]; then
    printf '%s\n' "$ROOT" > "$R/host-root"
    printf '%s\n' "$BIN" > "$R/args"
else
    cp "$BIN" "$R/bin/test"
    printf '%s\n' /bin/test > "$R/args"
fi
for a in "$@"; do printf '%s\n' "$a" >> "$R/args"; done
cat > "$R/init" <<'INIT'
#!/bin/busybox sh
/bin/busybox --install -s /bin
export PATH=/bin
mount -t proc proc /proc
mount -t sysfs sys /sys
mount -t devtmpfs dev /dev 2>/dev/null
die() { echo "vm-init: $*"; /bin/vm_exit 125; }
load() { for m in $(cat "/lib/modules/$1"); do insmod "/lib/modules/$m" || die "insmod $m failed"; done; }
load modules.order
ip link add dev vcan0 type vcan || die "ip link add vcan0 failed"
ip link set vcan0 up || die "ip link set vcan0 up failed"
set --
while IFS= read -r a; do set -- "$@" "$a"; done < /args
if [ -f /host-root ]; then
    # Python runs ~20x slower under TCG: give sockets the queue (4 MiB, ~5000 CAN
    # frames) that a reader at native speed would not need.
    echo 4194304 > /proc/sys/net/core/rmem_default
    echo 4194304 > /proc/sys/net/core/rmem_max
    load modules-9p.order
    mount -t 9p -o trans=virtio,version=9p2000.L,ro,msize=524288,cache=loose hostroot /host \
        || die "mounting the host's / over 9p failed"
    mount -t proc proc /host/proc && mount -t sysfs sys /host/sys &&
        mount -t devtmpfs dev /host/dev && mount -t tmpfs tmp /host/tmp || die "mounts in /host failed"
    echo "vm-init: kernel $(uname -r), vcan0 up, running $1 on the host's file system"
    chroot /host /usr/bin/env -i PATH=/usr/local/bin:/usr/bin:/bin:/usr/sbin:/sbin HOME=/tmp \
        TMPDIR=/tmp PYTHONDONTWRITEBYTECODE=1 GS_IN_CAN_VM=1 /bin/sh -c 'cd "$0" && exec "$@"' "$(cat /host-root)" "$@"
else
    echo "vm-init: kernel $(uname -r), vcan0 up, running test"
    "$@"
fi
rc=$?
echo "vm-init: test exit status $rc"
/bin/vm_exit "$rc"
INIT
chmod +x "$R/init"
( cd "$R" && find . -print0 | cpio --null -o -H newc --quiet ) | gzip -1 > "$WORK/initrd.gz"

set +e
SHARE=()
MEM=256
if [[ $HOST_ROOT -eq 1 ]]; then
    SHARE=(-virtfs "local,path=/,mount_tag=hostroot,security_model=none,readonly=on,multidevs=remap")
    MEM=1024
fi
timeout --foreground -k 5 "$TIMEOUT" qemu-system-x86_64 \
    -accel tcg -m "$MEM" -smp 1 -nodefaults -no-user-config -display none -no-reboot \
    -serial stdio -device isa-debug-exit,iobase=0xf4,iosize=0x04 "${SHARE[@]}" \
    -kernel "$CACHE/vmlinuz" -initrd "$WORK/initrd.gz" \
    -append "console=ttyS0 quiet loglevel=3 panic=-1 rdinit=/init" </dev/null
qrc=$?
set -e
if [[ $qrc -eq 124 || $qrc -eq 137 ]]; then echo "run-can-vm: timeout after ${TIMEOUT}s" >&2; exit 124; fi
if (( qrc % 2 == 1 )); then exit $(( (qrc - 1) / 2 )); fi
echo "run-can-vm: qemu exited with $qrc without a guest status (kernel panic or qemu error)" >&2
exit 126
