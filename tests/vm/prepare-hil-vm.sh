#!/usr/bin/env bash
# Prepare (once) and cache the HIL guest of tests/vm/run-hil-vm.sh: a Debian bookworm
# controller PC that boots systemd as PID 1 on bookworm's own kernel and initramfs.
#
#   tests/vm/prepare-hil-vm.sh [PYTHON]      (PYTHON: a python with pip, default .venv's)
#
# Built from Debian's packages only, with mmdebstrap (installed with apt-get if missing):
# minbase + systemd, udev, dbus, iproute2, kmod, procps, python3, python3-venv and
# linux-image-amd64 (the plain flavour: it has can, can-raw, vcan), then customised by
# tests/vm/hil/root-hook.sh (vcan0 by systemd-networkd, the 9p shares, the harness
# unit). Nothing of the project is in the image: each run installs the current tree.
# Cache: ${GS_HIL_VM_CACHE:-<repo>/.cache/hil-vm}/ (gitignored):
#   root.ext4   the root file system (QEMU opens it with snapshot=on: never written)
#   vmlinuz, initrd.img   the image's /boot (Debian's kernel and initramfs)
#   wheels/     the project's dependencies (+ test extras) from PyPI, for an offline
#               pip install in the guest (which has no network)
#   IMAGE, WHEELS   what each was built from (a hash of its inputs): rebuilt on change
# Measured here (2 shared cores): the image ~80 s (mmdebstrap ~280 MB of packages,
# 730 MB unpacked), the wheels ~15 s; nothing when cached.
#
# Exit status: 0 ready; 3 QEMU or the Debian packages cannot be installed here (the
# message says which; the tests skip on this); anything else is a real failure.
set -euo pipefail

ROOT="$(cd "$(dirname "$0")/../.." && pwd)"
HERE="$ROOT/tests/vm"
CACHE="${GS_HIL_VM_CACHE:-$ROOT/.cache/hil-vm}"
PY="${1:-$ROOT/.venv/bin/python}"
SUITE=bookworm
PKGS=systemd,systemd-sysv,udev,dbus,iproute2,kmod,procps,python3,python3-venv,linux-image-amd64

cannot() { echo "prepare-hil-vm: cannot install: $*" >&2; exit 3; }
log() { echo "prepare-hil-vm: $*" >&2; }

wheels_key="$(cat "$ROOT/pyproject.toml" | sha256sum | cut -c1-16)"
image_key="$(cat "$0" "$HERE"/hil/*-hook.sh "$HERE/vm_exit.c" "$ROOT/pyproject.toml" |
             sha256sum | cut -c1-16)"
mkdir -p "$CACHE"

need_pkgs=()
command -v qemu-system-x86_64 >/dev/null || need_pkgs+=(qemu-system-x86)
command -v mmdebstrap >/dev/null || need_pkgs+=(mmdebstrap)
command -v mke2fs >/dev/null || need_pkgs+=(e2fsprogs)
if ((${#need_pkgs[@]})); then
    [[ $(id -u) -eq 0 ]] || cannot "${need_pkgs[*]} missing and not root (apt-get install needs root)"
    command -v apt-get >/dev/null || cannot "${need_pkgs[*]} missing and no apt-get"
    log "apt-get install ${need_pkgs[*]}"
    apt-get update -q >&2 || cannot "apt-get update failed"
    DEBIAN_FRONTEND=noninteractive apt-get install -y -q -o DPkg::Lock::Timeout=600 \
        "${need_pkgs[@]}" >&2 || cannot "apt-get install ${need_pkgs[*]} failed"
fi

# The dependencies and test extras pyproject.toml names (what the guest's pip asks for).
[[ -x "$PY" ]] || { echo "prepare-hil-vm: no python at $PY (make setup)" >&2; exit 1; }
"$PY" - "$ROOT/pyproject.toml" > "$CACHE/requirements.txt" <<'PY'
import sys, tomllib
p = tomllib.load(open(sys.argv[1], "rb"))["project"]
print("\n".join(p["dependencies"] + p["optional-dependencies"]["test"]))
PY
if [[ "$(cat "$CACHE/WHEELS" 2>/dev/null)" != "$wheels_key" || ! -d "$CACHE/wheels" ]]; then
    log "pip download $(wc -l < "$CACHE/requirements.txt") requirements (and theirs) for the guest"
    rm -rf "$CACHE/wheels.new"
    "$PY" -m pip download -q --only-binary=:all: -d "$CACHE/wheels.new" \
        -r "$CACHE/requirements.txt" >&2
    rm -rf "$CACHE/wheels" && mv "$CACHE/wheels.new" "$CACHE/wheels"
    echo "$wheels_key" > "$CACHE/WHEELS"
    log "wheels ready: $(ls "$CACHE/wheels" | wc -l) files, $(du -sh "$CACHE/wheels" | cut -f1)"
else
    log "wheels cached: $CACHE/wheels"
fi

if [[ "$(cat "$CACHE/IMAGE" 2>/dev/null)" != "$image_key" || ! -f "$CACHE/root.ext4" ]]; then
    [[ $(id -u) -eq 0 ]] || cannot "building the Debian root needs root (mmdebstrap, chroot)"
    WORK="$(mktemp -d "${TMPDIR:-/tmp}/hil-vm-prep.XXXXXX")"
    trap 'rm -rf "$WORK"' EXIT
    gcc -static -O2 -std=gnu11 -Wall -Wextra -Werror -o "$WORK/vm_exit" "$HERE/vm_exit.c"
    log "mmdebstrap $SUITE (+ $PKGS)"
    t0=$SECONDS
    if ! mmdebstrap --variant=minbase --include="$PKGS" \
            --customize-hook="install -m 0755 $WORK/vm_exit \"\$1/usr/local/sbin/vm_exit\"" \
            --customize-hook="bash $HERE/hil/root-hook.sh \"\$1\"" \
            --customize-hook="bash $HERE/hil/venv-hook.sh \"\$1\" $CACHE/wheels $CACHE/requirements.txt" \
            "$SUITE" "$WORK/root" > "$WORK/mmdebstrap.log" 2>&1; then
        tail -n 5 "$WORK/mmdebstrap.log" >&2
        cannot "mmdebstrap $SUITE failed (the Debian packages cannot be installed here)"
    fi
    kver="$(ls "$WORK/root/lib/modules")"
    [[ -f "$WORK/root/boot/vmlinuz-$kver" && -f "$WORK/root/boot/initrd.img-$kver" ]] ||
        { echo "prepare-hil-vm: no kernel/initramfs $kver in the root" >&2; exit 1; }
    rm -rf "$CACHE/image.new" && mkdir "$CACHE/image.new"
    cp "$WORK/root/boot/vmlinuz-$kver" "$CACHE/image.new/vmlinuz"
    cp "$WORK/root/boot/initrd.img-$kver" "$CACHE/image.new/initrd.img"
    # 3 GiB, sparse: the root (~0.75 GB) and room for the install and the logs
    mke2fs -q -t ext4 -L hilroot -d "$WORK/root" "$CACHE/image.new/root.ext4" 3G >/dev/null
    mv "$CACHE/image.new"/* "$CACHE/" && rmdir "$CACHE/image.new"
    echo "$image_key" > "$CACHE/IMAGE"
    log "image ready in $((SECONDS - t0)) s: $SUITE, kernel $kver, $(du -h --apparent-size "$CACHE/root.ext4" | cut -f1) ($(du -h "$CACHE/root.ext4" | cut -f1) used)"
else
    log "image cached: $CACHE/root.ext4"
fi

