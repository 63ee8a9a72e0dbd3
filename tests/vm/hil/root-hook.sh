#!/usr/bin/env bash
# mmdebstrap's customize hook for the HIL guest (tests/vm/prepare-hil-vm.sh): what a
# controller PC's administrator would set up before installing gaitsync, plus the
# harness. Runs on the host with $1 = the new root. Nothing of the project goes in here
# (each run installs the current tree), so the image is rebuilt only when this changes.
set -euo pipefail
R="$1"

echo controller > "$R/etc/hostname"
cat > "$R/etc/fstab" <<'FSTAB'
/dev/vda   /         ext4  defaults                                             0 1
# run-hil-vm.sh's shares: the clone read-only, the run's folder (wheels, results)
src        /hil/src  9p    trans=virtio,version=9p2000.L,ro,msize=524288,cache=loose,nofail 0 0
hil        /hil/run  9p    trans=virtio,version=9p2000.L,msize=524288,nofail     0 0
FSTAB
mkdir -p "$R/hil/src" "$R/hil/run"

# The serial console carries the harness's output: no login prompt on it.
ln -sf /dev/null "$R/etc/systemd/system/serial-getty@ttyS0.service"
ln -sf /dev/null "$R/etc/systemd/system/getty@tty1.service"

# vcan0 at boot, by systemd-networkd (for a real can0: [CAN] BitRate=1000000,
# RestartSec=100ms in a .network file, or the README's `ip link` line).
mkdir -p "$R/etc/systemd/network"
cat > "$R/etc/systemd/network/80-vcan0.netdev" <<'NETDEV'
[NetDev]
Name=vcan0
Kind=vcan
NETDEV
cat > "$R/etc/systemd/network/80-vcan0.network" <<'NETWORK'
[Match]
Name=vcan0

[Network]
LinkLocalAddressing=no
IPv6AcceptRA=no
NETWORK
mkdir -p "$R/etc/systemd/system/multi-user.target.wants" "$R/etc/systemd/system/sockets.target.wants"
ln -sf /lib/systemd/system/systemd-networkd.service "$R/etc/systemd/system/multi-user.target.wants/"
ln -sf /lib/systemd/system/systemd-networkd.socket "$R/etc/systemd/system/sockets.target.wants/"

# Python under TCG runs ~20x slower than natively: give sockets the receive queue
# (4 MiB, ~5000 CAN frames) that a reader at native speed would not need (as
# run-can-vm.sh does); with the default 208 KiB vcan drops behind a slow reader.
cat > "$R/etc/sysctl.d/60-hil-can-queues.conf" <<'SYSCTL'
net.core.rmem_default = 4194304
net.core.rmem_max = 4194304
SYSCTL

# The harness: once the system is up, tests/vm/hil/guest.sh from the clone's share
# installs gaitsync as the README says and runs the tests; it powers the VM off with
# pytest's status (isa-debug-exit). If it dies some other way, the VM still powers off.
cat > "$R/etc/systemd/system/gaitsync-hil.service" <<'UNIT'
[Unit]
Description=gaitsync HIL harness (tests/vm/hil/guest.sh)
After=multi-user.target systemd-networkd.service
RequiresMountsFor=/hil/src /hil/run

[Service]
Type=oneshot
TimeoutStartSec=infinity
ExecStart=/bin/bash /hil/src/tests/vm/hil/guest.sh
ExecStopPost=/bin/sh -c 'echo "gaitsync-hil: harness ended: $SERVICE_RESULT"; /usr/local/sbin/vm_exit 125'
StandardOutput=tty
StandardError=inherit
TTYPath=/dev/ttyS0
TTYReset=no
TTYVHangup=no

[Install]
WantedBy=multi-user.target
UNIT
ln -sf /etc/systemd/system/gaitsync-hil.service "$R/etc/systemd/system/multi-user.target.wants/"
