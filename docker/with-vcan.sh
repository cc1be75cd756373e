#!/usr/bin/env bash
# docker/with-vcan.sh COMMAND [ARG...]
#
# One entry point, two ways to get a virtual CAN interface:
#   * host: the running kernel has SocketCAN -> make sure vcan0 exists and is
#     up (modprobe vcan; ip link add dev vcan0 type vcan; ip link set up vcan0)
#     and run COMMAND right here;
#   * vm:   it has not (no vcan module, no permission) -> run COMMAND through
#     docker/vcan-vm.sh, inside a throw-away qemu VM that has vcan0.
# Exits with COMMAND's exit status (125 if no vcan could be had at all).
#
# Environment:
#   PMSM_VCAN_MODE     auto (default) | host | vm
#   PMSM_VCAN_CHANNEL  interface name (default vcan0)
#   everything docker/vcan-vm.sh reads (PMSM_VM_*), in vm mode
#
# A vcan0 created here is left in place (other runs may share it); remove it
# with `ip link del dev vcan0`.

set -euo pipefail

HERE=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
MODE=${PMSM_VCAN_MODE:-auto}
CHANNEL=${PMSM_VCAN_CHANNEL:-vcan0}

log() { printf 'with-vcan: %s\n' "$*" >&2; }

if [[ $# -lt 1 || $1 == -h || $1 == --help ]]; then
    sed -n '2,/^$/{s/^# \{0,1\}//;p}' "$0" >&2
    exit 2
fi
[[ $CHANNEL =~ ^[A-Za-z0-9_.-]{1,15}$ ]] || { log "bad PMSM_VCAN_CHANNEL '$CHANNEL'"; exit 2; }

# True when $CHANNEL is a CAN interface (ARPHRD_CAN = 280) that is up.
is_can_up() {
    [[ -r /sys/class/net/$CHANNEL/type && $(cat "/sys/class/net/$CHANNEL/type") == 280 ]] || return 1
    [[ $(cat "/sys/class/net/$CHANNEL/flags") =~ ^0x ]] || return 1
    # IFF_UP is bit 0 of the interface flags.
    (( $(cat "/sys/class/net/$CHANNEL/flags") & 1 ))
}

# Try to give the host kernel a vcan interface; false if it cannot.
host_vcan() {
    is_can_up && return 0
    command -v ip >/dev/null || return 1
    if [[ ! -e /sys/class/net/$CHANNEL ]]; then
        # vcan may be a module (load it) or built in (modprobe then fails harmlessly).
        if command -v modprobe >/dev/null; then modprobe vcan 2>/dev/null || true; fi
        ip link add dev "$CHANNEL" type vcan 2>/dev/null || return 1
        log "created $CHANNEL on the host"
    fi
    ip link set dev "$CHANNEL" up 2>/dev/null || return 1
    is_can_up
}

case $MODE in
    host|auto)
        if host_vcan; then
            log "using the host's $CHANNEL"
            exec "$@"
        fi
        if [[ $MODE == host ]]; then
            log "the host kernel gives no $CHANNEL (no vcan module, or not root) and PMSM_VCAN_MODE=host"
            exit 125
        fi
        log "the host kernel gives no $CHANNEL: running in the vcan VM (docker/vcan-vm.sh)"
        ;;
    vm) ;;
    *) log "PMSM_VCAN_MODE must be auto, host or vm (got '$MODE')"; exit 2 ;;
esac
PMSM_VM_VCANS=${PMSM_VM_VCANS:-$CHANNEL} exec "$HERE/vcan-vm.sh" "$@"
