#!/usr/bin/env bash
# Prepare (once) and cache a bootable CAN test VM, from Debian packages only:
#   - qemu-system-x86, busybox-static, kmod (depmod), cpio: apt-get install (as root)
#   - bookworm's plain amd64 kernel, linux-image-<version>-amd64-unsigned, fetched
#     with `apt-get download` (the cloud flavour lacks CAN) and extracted;
#   - its can, can-raw, can-dev, vcan modules, in the order depmod gives; and the
#     virtio + 9p modules with which run-can-vm.sh --host-root mounts this host's
#     file system read-only in the guest.
# Cache: ${GS_CAN_VM_CACHE:-<repo>/.cache/can-vm}/ (gitignored), holding
#   vmlinuz, modules/*.ko, modules.order and modules-9p.order (insmod orders),
#   busybox, READY (the version).
# A second run with READY present does nothing. tests/vm/run-can-vm.sh boots it.
#
# Exit status: 0 ready; 3 the tools or the kernel package cannot be installed here
# (the message says which; tests skip on this); anything else is a real failure.
set -euo pipefail

ROOT="$(cd "$(dirname "$0")/../.." && pwd)"
CACHE="${GS_CAN_VM_CACHE:-$ROOT/.cache/can-vm}"
MODULES=(can can-raw can-dev vcan)
MODULES_9P=(virtio-pci 9pnet-virtio 9p)

cannot() { echo "prepare-can-vm: cannot install: $*" >&2; exit 3; }
log() { echo "prepare-can-vm: $*" >&2; }

if [[ -f "$CACHE/READY" && -f "$CACHE/vmlinuz" && -f "$CACHE/modules.order" &&
      -f "$CACHE/modules-9p.order" && -x "$CACHE/busybox" ]]; then
    log "cached: $(cat "$CACHE/READY") in $CACHE"
    exit 0
fi

APT_OPTS=(-y -q -o DPkg::Lock::Timeout=600)
apt_update_once() {
    if [[ -z "${_APT_UPDATED:-}" ]]; then
        log "apt-get update"
        apt-get update -q >&2 || cannot "apt-get update failed"
        _APT_UPDATED=1
    fi
}

need_pkgs=()
command -v qemu-system-x86_64 >/dev/null || need_pkgs+=(qemu-system-x86)
# The guest's only userland: a static BusyBox (a dynamic one from `busybox` is replaced).
static_busybox() { [[ -x /bin/busybox ]] && ! ldd /bin/busybox >/dev/null 2>&1 &&
                   /bin/busybox --list 2>/dev/null | grep -qx insmod; }
static_busybox || need_pkgs+=(busybox-static)
[[ -x /sbin/depmod || -x /usr/sbin/depmod ]] || need_pkgs+=(kmod)
command -v cpio >/dev/null || need_pkgs+=(cpio)
if ((${#need_pkgs[@]})); then
    [[ $(id -u) -eq 0 ]] || cannot "${need_pkgs[*]} missing and not root (apt-get install needs root)"
    command -v apt-get >/dev/null || cannot "${need_pkgs[*]} missing and no apt-get"
    apt_update_once
    log "apt-get install ${need_pkgs[*]}"
    DEBIAN_FRONTEND=noninteractive apt-get install "${APT_OPTS[@]}" "${need_pkgs[@]}" >&2 \
        || cannot "apt-get install ${need_pkgs[*]} failed"
fi
static_busybox || cannot "/bin/busybox is not a static BusyBox with insmod (busybox-static)"

# The kernel version bookworm's linux-image-amd64 points at, e.g. 6.1.0-58-amd64.
command -v apt-cache >/dev/null || cannot "no apt-cache to find the kernel package"
find_kver() { apt-cache depends linux-image-amd64 2>/dev/null | sed -n 's/^ *Depends: linux-image-\([0-9].*-amd64\)$/\1/p' | head -n1; }
KVER="$(find_kver)"
if [[ -z "$KVER" ]]; then apt_update_once; KVER="$(find_kver)"; fi
[[ -n "$KVER" ]] || cannot "apt-cache does not know linux-image-amd64 (not a Debian amd64 system?)"
PKG="linux-image-$KVER-unsigned"

WORK="$(mktemp -d "${TMPDIR:-/tmp}/can-vm-prep.XXXXXX")"
chmod 755 "$WORK"   # apt-get download hands the file to user _apt
trap 'rm -rf "$WORK"' EXIT
log "apt-get download $PKG"
if ! ( cd "$WORK" && apt-get download -q "$PKG" >&2 ); then
    # Stale package lists name a version the mirror no longer has: refresh, ask again.
    apt_update_once
    KVER="$(find_kver)"
    [[ -n "$KVER" ]] || cannot "apt-cache does not know linux-image-amd64"
    PKG="linux-image-$KVER-unsigned"
    log "apt-get download $PKG"
    ( cd "$WORK" && apt-get download -q "$PKG" >&2 ) || cannot "apt-get download $PKG failed"
fi
DEB="$(ls "$WORK"/*.deb)"
log "extracting $(basename "$DEB")"
mkdir "$WORK/x"
dpkg-deb -x "$DEB" "$WORK/x"
VMLINUZ="$WORK/x/boot/vmlinuz-$KVER"
MODDIR="$WORK/x/lib/modules/$KVER"
[[ -f "$VMLINUZ" && -d "$MODDIR" ]] || { echo "prepare-can-vm: $PKG has no vmlinuz/modules for $KVER" >&2; exit 1; }

DEPMOD=/sbin/depmod; [[ -x $DEPMOD ]] || DEPMOD=/usr/sbin/depmod
"$DEPMOD" -b "$WORK/x" "$KVER"

# Insmod order: each wanted module after its dependencies (modules.dep lists
# "path: dep1 dep2 ..."). Prints one path per line; `--skip FILE` leaves out those
# already listed in FILE.
insmod_order() {
    python3 - "$MODDIR" "$@" <<'PY'
import pathlib, sys
moddir, args = pathlib.Path(sys.argv[1]), sys.argv[2:]
skip = set()
if args[:1] == ["--skip"]:
    skip = set(pathlib.Path(args[1]).read_text().split())
    args = args[2:]
deps = {}
for line in (moddir / "modules.dep").read_text().splitlines():
    path, _, rest = line.partition(":")
    deps[path] = rest.split()
byname = {pathlib.Path(p).name.split(".ko")[0].replace("_", "-"): p for p in deps}
order = []
def visit(p):
    if p in order:
        return
    for d in deps[p]:
        visit(d)
    order.append(p)
for name in args:
    if name not in byname:
        sys.exit(f"module {name} not in modules.dep (kernel built without it?)")
    visit(byname[name])
print("\n".join(p for p in order if p not in skip))
PY
}
insmod_order "${MODULES[@]}" > "$WORK/order"
insmod_order --skip "$WORK/order" "${MODULES_9P[@]}" > "$WORK/order-9p"

rm -rf "$CACHE.new"
mkdir -p "$CACHE.new/modules"
# Copy (decompressing) the modules listed in $1 and write their file names to $2.
take_modules() {
    : > "$2"
    while read -r rel; do
        src="$MODDIR/$rel"
        base="$(basename "$rel")"
        case "$base" in
            *.ko) cp "$src" "$CACHE.new/modules/$base" ;;
            *.ko.xz) xz -dc "$src" > "$CACHE.new/modules/${base%.xz}"; base="${base%.xz}" ;;
            *.ko.zst) zstd -qdc "$src" > "$CACHE.new/modules/${base%.zst}"; base="${base%.zst}" ;;
            *) echo "prepare-can-vm: unknown module format $base" >&2; exit 1 ;;
        esac
        echo "$base" >> "$2"
    done < "$1"
}
take_modules "$WORK/order" "$CACHE.new/modules.order"
take_modules "$WORK/order-9p" "$CACHE.new/modules-9p.order"
cp "$VMLINUZ" "$CACHE.new/vmlinuz"
cp /bin/busybox "$CACHE.new/busybox"
echo "$PKG $(dpkg-deb -f "$DEB" Version)" > "$CACHE.new/READY"
rm -rf "$CACHE"
mv "$CACHE.new" "$CACHE"
log "ready: $(cat "$CACHE/READY"); modules: $(tr '\n' ' ' < "$CACHE/modules.order")+ $(tr '\n' ' ' < "$CACHE/modules-9p.order")"
