#!/usr/bin/env bash
# docker/vcan-vm.sh COMMAND [ARG...]
#
# Run COMMAND inside a throw-away qemu VM whose kernel has SocketCAN, with a
# virtual CAN interface vcan0 up, and exit with COMMAND's exit status.  The
# kernel's slcan driver is loaded too (when the kernel has it), so can-utils'
# slcand can attach a serial SLCAN adapter (e.g. a pty) as slcan0, and devpts
# is mounted, so slcanpty / pmsm-drive --interface slcan-pty can make ptys.
#
# Why: the kernel of some CI/dev machines has no SocketCAN (`ip link add dev
# vcan0 type vcan` fails and there is no modprobe).  The VM boots a stock Debian
# kernel (CAN/vcan/9p as modules) with a tiny busybox initramfs; the host's root
# filesystem is shared read-write into the VM over virtio-9p, so COMMAND sees
# the same files (repo, .venv, can-utils) as on the host and runs in the
# caller's current directory with the caller's essential environment.
#
# What it does, in order:
#   1. installs missing host tools with apt-get (qemu-system-x86, can-utils,
#      cpio, busybox-static, xz-utils/zstd as needed);
#   2. fetches the kernel package that `linux-image-amd64` depends on with
#      `apt-get download` (nothing is installed into the running system),
#      keeps vmlinuz + the needed modules in a cache, and builds an initramfs;
#      a second run boots from the cache without downloading anything;
#   3. boots qemu (TCG, no network: `-nic none`), runs COMMAND inside, streams
#      its output (written to a file on the shared filesystem) to stdout, and
#      exits with its status.
#
# Environment:
#   PMSM_VM_CACHE      cache dir (default ${XDG_CACHE_HOME:-~/.cache}/pmsm-drive-emu/vcan-vm)
#   PMSM_VM_TIMEOUT    whole-VM timeout in seconds (default 900); on timeout
#                      qemu is killed and the script exits 124
#   PMSM_VM_MEM        guest RAM in MiB (default 3072)
#   PMSM_VM_SMP        guest CPUs (default 2)
#   PMSM_VM_CPU        qemu -cpu model (default max: numpy wheels need >= x86-64-v2)
#   PMSM_VM_ACCEL      qemu accelerator (default tcg; -enable-kvm hangs here)
#   PMSM_VM_VCANS      vcan interfaces to create (default "vcan0")
#   PMSM_VM_ENV        extra variable names to pass into the VM (space separated)
#   PMSM_VM_9P_CACHE   9p cache mode of the shared root (default none: always
#                      coherent with the host; "loose" is faster, ~7 s less on
#                      the smoke suite, but host-side live output lags)
#   PMSM_VM_WORKDIR    where the per-run job dir is made (default ${TMPDIR:-/tmp})
#   PMSM_VM_KERNEL_PKG kernel package to use (default: what linux-image-amd64 depends on)
#   PMSM_VM_REFRESH=1  ignore the cached kernel and fetch the current one
#   PMSM_VM_KEEP=1     keep the job dir (runner, output, console log) afterwards
#   PMSM_VM_VERBOSE=1  print the VM console log even on success
#
# Exit status: COMMAND's status; 124 on timeout; 125 if the VM itself failed
# (no kernel, could not mount the shared root, could not create vcan0, ...).
#
# Inside the VM: COMMAND runs as root (uid 0 of the guest) chrooted into the
# host's /, with the guest's own /proc, /sys, /dev (devtmpfs, devpts, shm).
# /tmp is NOT a tmpfs: it is the host's /tmp over 9p, so files written there
# survive the VM.  The VM has no network except lo and the vcan interfaces.
# Guest code runs roughly 16x slower than on the host (TCG emulation).

set -euo pipefail

readonly ME="vcan-vm"
# Modules the guest needs, in load order (dependencies are pulled in first,
# read from each module's own `depends=`).  A name that is built into the
# kernel or absent as a file is tolerated; vcan itself must exist.
readonly WANT_MODULES=(virtio virtio_ring virtio_pci_legacy_dev virtio_pci_modern_dev virtio_pci
                       netfs fscache 9pnet 9pnet_virtio 9p
                       can can-raw can-bcm can-dev vcan
                       vxcan can-gw    # optional, for vxcan/cangw setups
                       slcan)          # optional: the serial-line CAN driver (N_SLCAN), for slcand
readonly TAG="hostroot"            # virtio-9p mount tag of the host's /
readonly INIT_VERSION="1"          # bump when the guest init's contract changes

CACHE=${PMSM_VM_CACHE:-${XDG_CACHE_HOME:-${HOME:-/tmp}/.cache}/pmsm-drive-emu/vcan-vm}
TIMEOUT=${PMSM_VM_TIMEOUT:-900}
MEM=${PMSM_VM_MEM:-3072}
SMP=${PMSM_VM_SMP:-2}
CPU=${PMSM_VM_CPU:-max}
ACCEL=${PMSM_VM_ACCEL:-tcg}
VCANS=${PMSM_VM_VCANS:-vcan0}

log()  { printf '%s: %s\n' "$ME" "$*" >&2; }
die()  { local rc=$1; shift; log "error: $*"; exit "$rc"; }

usage() {
    sed -n '2,/^$/{s/^# \{0,1\}//;p}' "$0" >&2
    exit 2
}

[[ $# -ge 1 ]] || usage
case $1 in -h|--help) usage ;; esac
[[ $TIMEOUT =~ ^[0-9]+$ && $TIMEOUT -gt 0 ]] || die 2 "PMSM_VM_TIMEOUT must be a positive integer (got '$TIMEOUT')"
case ${PMSM_VM_9P_CACHE:-none} in
    none|loose|mmap|fscache|readahead) ;;
    *) die 2 "PMSM_VM_9P_CACHE must be none, loose, mmap, fscache or readahead" ;;
esac
for v in $VCANS; do
    [[ $v =~ ^[A-Za-z0-9_.-]{1,15}$ ]] || die 2 "bad interface name in PMSM_VM_VCANS: '$v'"
done

T_START=$(date +%s.%N)
elapsed_since() { awk -v a="$1" -v b="$(date +%s.%N)" 'BEGIN { printf "%.1f", b - a }'; }

# --------------------------------------------------------------------------
# 1. Host tools
# --------------------------------------------------------------------------
APT_UPDATED=0
apt_update_once() {
    if [[ $APT_UPDATED == 0 ]]; then
        log "apt-get update"
        DEBIAN_FRONTEND=noninteractive apt-get update -qq >&2
        APT_UPDATED=1
    fi
}
# True when the apt package lists look empty (fresh image): update first.
apt_lists_empty() { ! compgen -G '/var/lib/apt/lists/*_Packages*' >/dev/null; }

apt_install() {
    [[ $# -gt 0 ]] || return 0
    if [[ $EUID -ne 0 ]]; then
        die 125 "missing host packages: $* (run: sudo apt-get install $*)"
    fi
    apt_lists_empty && apt_update_once
    log "apt-get install $*"
    local aptlog
    aptlog=$(mktemp)
    if ! DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends "$@" >"$aptlog" 2>&1; then
        apt_update_once   # stale lists: refresh once and retry
        if ! DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends "$@" >"$aptlog" 2>&1; then
            tail -n 30 "$aptlog" >&2
            rm -f "$aptlog"
            die 125 "apt-get install $* failed"
        fi
    fi
    rm -f "$aptlog"
}

pkg_installed() { dpkg-query -W -f='${Status}' "$1" 2>/dev/null | grep -q 'install ok installed'; }

ensure_host_tools() {
    local need=()
    command -v qemu-system-x86_64 >/dev/null || need+=(qemu-system-x86)
    command -v candump >/dev/null && command -v cansend >/dev/null || need+=(can-utils)
    command -v cpio >/dev/null || need+=(cpio)
    command -v xz >/dev/null || need+=(xz-utils)
    command -v zstd >/dev/null || need+=(zstd)
    # busybox-static conflicts with the dynamic `busybox` package: if that one
    # is installed, take the static binary from a downloaded .deb instead
    # (see busybox_path) rather than replacing a package the system uses.
    if ! pkg_installed busybox-static && ! pkg_installed busybox; then
        need+=(busybox-static)
    fi
    apt_install "${need[@]}"
}

# Path of a statically linked busybox for the initramfs.
busybox_path() {
    if pkg_installed busybox-static && [[ -x /bin/busybox ]]; then
        echo /bin/busybox
        return
    fi
    local dir="$CACHE/busybox-static"
    if [[ ! -x $dir/bin/busybox ]]; then
        mkdir -p "$CACHE/debs"
        rm -f "$CACHE"/debs/busybox-static_*.deb
        apt_download busybox-static
        rm -rf "$dir"
        dpkg -x "$CACHE"/debs/busybox-static_*.deb "$dir"
    fi
    echo "$dir/bin/busybox"
}

# apt-get download PKG into $CACHE/debs (works without root as well).
apt_download() {
    local opts=()
    [[ $EUID -eq 0 ]] && opts+=(-o APT::Sandbox::User=root)
    apt_lists_empty && apt_update_once
    if ! (cd "$CACHE/debs" && apt-get download -q "${opts[@]}" "$1" >&2); then
        apt_update_once
        (cd "$CACHE/debs" && apt-get download -q "${opts[@]}" "$1" >&2) \
            || die 125 "apt-get download $1 failed"
    fi
}

# --------------------------------------------------------------------------
# 2. Kernel + modules (cached), initramfs (cached, rebuilt when inputs change)
# --------------------------------------------------------------------------
# Cache layout:
#   debs/linux-image-*.deb       the downloaded package (kept: rebuilds need no network)
#   kernel/KVER/vmlinuz, config  the kernel
#   kernel/KVER/modules/*.ko     the needed modules, decompressed, flat
#   kernel/KVER/modules.load     their load order
#   kernel.env                   KVER=... of the kernel in use
#   initramfs-KVER.cpio.gz       the initramfs, with .key = hash of its inputs

kernel_pkg_name() {
    if [[ -n ${PMSM_VM_KERNEL_PKG:-} ]]; then echo "$PMSM_VM_KERNEL_PKG"; return; fi
    apt_lists_empty && apt_update_once
    local pkg
    pkg=$(apt-cache depends linux-image-amd64 2>/dev/null \
          | awk '$1 == "Depends:" && $2 ~ /^linux-image-[0-9]/ { print $2; exit }')
    if [[ -z $pkg ]]; then
        apt_update_once
        pkg=$(apt-cache depends linux-image-amd64 2>/dev/null \
              | awk '$1 == "Depends:" && $2 ~ /^linux-image-[0-9]/ { print $2; exit }')
    fi
    [[ -n $pkg ]] || die 125 "cannot find the kernel package that linux-image-amd64 depends on"
    echo "$pkg"
}

# Decompress (or copy) a module file to $2.
unpack_module() {
    case $1 in
        *.ko)     cp "$1" "$2" ;;
        *.ko.xz)  xz -dc "$1" > "$2" ;;
        *.ko.zst) zstd -qdc "$1" > "$2" ;;
        *.ko.gz)  gzip -dc "$1" > "$2" ;;
        *) die 125 "unknown module format: $1" ;;
    esac
}

# Download the kernel package into $CACHE/debs; print the .deb's path.
download_kernel() {
    local pkg deb
    pkg=$(kernel_pkg_name)
    log "fetching kernel package $pkg (apt-get download, ~70 MB; nothing is installed)"
    mkdir -p "$CACHE/debs"
    rm -f "$CACHE"/debs/linux-image-*.deb
    apt_download "$pkg"
    deb=$(compgen -G "$CACHE/debs/${pkg}_*.deb" | head -n1) || true
    [[ -n $deb ]] || die 125 "download of $pkg produced no .deb"
    echo "$deb"
}

# Unpack kernel + needed modules from the .deb $1 into $CACHE/kernel/KVER.
extract_kernel() {
    local deb=$1 tree moddir kver
    rm -rf "$CACHE"/extract.*          # leftovers of an interrupted run
    tree=$(mktemp -d "$CACHE/extract.XXXXXX")
    dpkg -x "$deb" "$tree"
    moddir=$(compgen -G "$tree/lib/modules/*" || compgen -G "$tree/usr/lib/modules/*" || true)
    moddir=${moddir%%$'\n'*}
    [[ -d $moddir ]] || die 125 "no lib/modules in $deb"
    kver=${moddir##*/}
    local config="$tree/boot/config-$kver" vmlinuz="$tree/boot/vmlinuz-$kver"
    [[ -f $vmlinuz && -f $config ]] || die 125 "no vmlinuz/config for $kver in $deb"

    # The kernel must be able to do what the guest needs.
    local opt
    for opt in CONFIG_CAN CONFIG_CAN_RAW CONFIG_CAN_VCAN CONFIG_NET_9P CONFIG_NET_9P_VIRTIO \
               CONFIG_9P_FS CONFIG_VIRTIO_PCI CONFIG_DEVTMPFS; do
        grep -Eq "^$opt=[ym]$" "$config" || die 125 "kernel $kver lacks $opt (see $config)"
    done

    local out="$CACHE/kernel/$kver"
    rm -rf "$out.new"
    mkdir -p "$out.new/modules"
    cp "$vmlinuz" "$out.new/vmlinuz"
    cp "$config" "$out.new/config"

    # Index every module file by normalised name (dash -> underscore).
    declare -A path=() seen=()
    local f n
    while IFS= read -r -d '' f; do
        n=${f##*/}; n=${n%%.ko*}; n=${n//-/_}
        path[$n]=$f
    done < <(find "$moddir" -name '*.ko*' -print0)
    local builtin="$moddir/modules.builtin"
    local order=()

    # Depth-first: a module's dependencies (its .modinfo `depends=`) load first.
    resolve() {
        local name=${1//-/_} dep deps
        [[ -n ${seen[$name]:-} ]] && return 0
        seen[$name]=1
        if [[ -z ${path[$name]:-} ]]; then
            if [[ -f $builtin ]] && grep -Eq "/${name//_/[-_]}\.ko$" "$builtin"; then
                log "module $name: built into $kver"
            else
                log "module $name: not present in $kver (tolerated)"
            fi
            return 0
        fi
        unpack_module "${path[$name]}" "$out.new/modules/$name.ko"
        deps=$(tr '\0' '\n' < "$out.new/modules/$name.ko" | sed -n 's/^depends=//p' | head -n1)
        for dep in ${deps//,/ }; do resolve "$dep"; done
        order+=("$name")
    }
    local m
    for m in "${WANT_MODULES[@]}"; do resolve "$m"; done
    if [[ -z ${path[vcan]:-} ]] && ! grep -q '^CONFIG_CAN_VCAN=y$' "$config"; then
        die 125 "kernel $kver has no vcan module"
    fi
    printf '%s\n' "${order[@]}" > "$out.new/modules.load"
    echo "${WANT_MODULES[*]}" > "$out.new/wanted"
    rm -rf "$out"
    mv "$out.new" "$out"
    rm -rf "$tree"
    printf 'KVER=%s\nDEB=%s\n' "$kver" "$deb" > "$CACHE/kernel.env"
    log "kernel $kver cached in $out (modules: ${order[*]})"
}

# The guest's /init (busybox sh).  Parameters come from the kernel command
# line: pmsm_job=DIR (job dir on the shared fs), pmsm_vcans=a,b.
GUEST_INIT=$(cat <<'INIT'
#!/bin/busybox sh
# PID 1 of the vcan VM: load modules, mount the host's / over 9p, create the
# vcan interfaces, run $JOB/run.sh chrooted into the host's /, power off.
/bin/busybox mkdir -p /proc /sys /dev /mnt /tmp /usr/bin /usr/sbin /sbin
/bin/busybox --install -s
export PATH=/bin:/sbin:/usr/bin:/usr/sbin
mount -t proc proc /proc
mount -t sysfs sysfs /sys
mount -t devtmpfs devtmpfs /dev 2>/dev/null
# The initramfs has no /dev/console node of its own: use devtmpfs's.
exec < /dev/console > /dev/console 2>&1

say() { echo "vcan-vm[guest]: $*"; }
off() {
    sync
    poweroff -f
    echo o > /proc/sysrq-trigger
    sleep 10
    exit 1   # init exiting panics the kernel; panic=-1 + -no-reboot ends qemu
}

JOB= VCANS=vcan0 TAG=hostroot CACHEMODE=none
for a in $(cat /proc/cmdline); do
    case $a in
        pmsm_job=*)   JOB=${a#pmsm_job=} ;;
        pmsm_vcans=*) VCANS=$(echo "${a#pmsm_vcans=}" | tr , ' ') ;;
        pmsm_tag=*)   TAG=${a#pmsm_tag=} ;;
        pmsm_9pcache=*) CACHEMODE=${a#pmsm_9pcache=} ;;
    esac
done

for m in $(cat /etc/modules.load); do
    insmod "/lib/modules/$m.ko" 2>/tmp/insmod.err || {
        grep -q 'File exists' /tmp/insmod.err || say "insmod $m: $(cat /tmp/insmod.err)"
    }
done

if ! mount -t 9p -o "trans=virtio,version=9p2000.L,msize=512000,cache=$CACHEMODE" "$TAG" /mnt; then
    say "cannot mount the host's / over 9p (tag $TAG)"
    off
fi
if [ -z "$JOB" ] || [ ! -x "/mnt$JOB/run.sh" ]; then
    say "job dir '$JOB' or its run.sh not found on the shared root"
    off
fi
OUT="/mnt$JOB/output.log"

# Record a VM-side failure where the host script reads it, then stop.
vmfail() {
    echo "vcan-vm[guest]: $*" >> "$OUT"
    say "$*"
    echo 125 > "/mnt$JOB/status.tmp" && mv "/mnt$JOB/status.tmp" "/mnt$JOB/status"
    off
}

ip link set dev lo up || vmfail "cannot bring up lo"
for v in $VCANS; do
    ip link add dev "$v" type vcan 2>>"$OUT" || vmfail "cannot create $v (ip link add dev $v type vcan)"
    ip link set dev "$v" up || vmfail "cannot bring up $v"
done

mount -t proc proc /mnt/proc || vmfail "mount /proc"
mount -t sysfs sysfs /mnt/sys || vmfail "mount /sys"
mount -t devtmpfs devtmpfs /mnt/dev || vmfail "mount /dev"
mkdir -p /mnt/dev/pts /mnt/dev/shm
mount -t devpts -o newinstance,ptmxmode=0666 devpts /mnt/dev/pts || true
mount -t tmpfs -o mode=1777 shm /mnt/dev/shm || true

say "running job $JOB"
env -i /bin/busybox chroot /mnt "$JOB/run.sh" >> "$OUT" 2>&1 < /dev/null
rc=$?
echo "$rc" > "/mnt$JOB/status.tmp" && mv "/mnt$JOB/status.tmp" "/mnt$JOB/status"
say "job finished with status $rc"
off
INIT
)

build_initramfs() {
    local kver=$1 kdir="$CACHE/kernel/$1" bb key img="$CACHE/initramfs-$1.cpio.gz"
    bb=$(busybox_path)
    key=$( { echo "$INIT_VERSION"; echo "$GUEST_INIT"; cat "$kdir/modules.load"; sha256sum "$bb"; } \
           | sha256sum | cut -d' ' -f1)
    if [[ -f $img && -f $img.key && $(cat "$img.key") == "$key" ]]; then
        echo "$img"
        return
    fi
    log "building initramfs for $kver"
    local root
    root=$(mktemp -d "$CACHE/initramfs.XXXXXX")
    mkdir -p "$root"/{bin,dev,etc,lib/modules,mnt,proc,sys,tmp}
    cp "$bb" "$root/bin/busybox"
    printf '%s\n' "$GUEST_INIT" > "$root/init"
    chmod 755 "$root/init" "$root/bin/busybox"
    cp "$kdir"/modules/*.ko "$root/lib/modules/"
    cp "$kdir/modules.load" "$root/etc/modules.load"
    (cd "$root" && find . -print0 | cpio --null -o -H newc --quiet --owner 0:0 | gzip -1) > "$img.new"
    rm -rf "$root"
    mv "$img.new" "$img"
    echo "$key" > "$img.key"
    echo "$img"
}

prepare_vm() {
    mkdir -p "$CACHE"
    # One preparer at a time (parallel CI lanes share the cache).
    exec 9> "$CACHE/.lock"
    flock 9
    local kver="" deb="" k
    if [[ -z ${PMSM_VM_REFRESH:-} && -f $CACHE/kernel.env ]]; then
        kver=$(sed -n 's/^KVER=//p' "$CACHE/kernel.env")
        deb=$(sed -n 's/^DEB=//p' "$CACHE/kernel.env")
        k="$CACHE/kernel/$kver"
        # Valid only if complete and unpacked for today's module list.
        if [[ ! -f $k/vmlinuz || ! -f $k/modules.load || ! -f $k/wanted \
              || $(cat "$k/wanted") != "${WANT_MODULES[*]}" ]]; then
            kver=""
        fi
    fi
    if [[ -z $kver ]]; then
        # Re-use the kept .deb when there is one (no network needed).
        if [[ -n ${PMSM_VM_REFRESH:-} || -z $deb || ! -f $deb ]]; then
            deb=$(download_kernel)
        fi
        extract_kernel "$deb"
        kver=$(sed -n 's/^KVER=//p' "$CACHE/kernel.env")
    fi
    KERNEL="$CACHE/kernel/$kver/vmlinuz"
    INITRD=$(build_initramfs "$kver")
    flock -u 9
    exec 9>&-
}

# --------------------------------------------------------------------------
# 3. Run
# --------------------------------------------------------------------------
ensure_host_tools
prepare_vm
T_PREP=$(elapsed_since "$T_START")

# Per-run job dir on the host; the guest sees it at the same path.  Its path
# goes on the kernel command line, so keep it to safe characters.
WORKDIR=${PMSM_VM_WORKDIR:-${TMPDIR:-/tmp}}
mkdir -p "$WORKDIR"
JOB=$(mktemp -d "$(realpath "$WORKDIR")/vcan-vm.XXXXXXXX")
[[ $JOB =~ ^/[A-Za-z0-9_./-]+$ ]] || die 2 "job dir path '$JOB' has unsafe characters: set PMSM_VM_WORKDIR"
chmod 755 "$JOB"

QEMU_PID="" TAIL_PID=""
# shellcheck disable=SC2317  # invoked through the EXIT trap
cleanup() {
    if [[ -n $QEMU_PID ]]; then kill -KILL "$QEMU_PID" 2>/dev/null || true; wait "$QEMU_PID" 2>/dev/null || true; fi
    if [[ -n $TAIL_PID ]]; then kill "$TAIL_PID" 2>/dev/null || true; wait "$TAIL_PID" 2>/dev/null || true; fi
    if [[ -n ${PMSM_VM_KEEP:-} ]]; then
        log "job dir kept: $JOB"
    else
        rm -rf "$JOB"
    fi
}
trap cleanup EXIT
trap 'log "interrupted"; exit 130' INT
trap 'log "terminated"; exit 143' TERM

# The runner: cd to the caller's cwd, set the essential environment, exec the
# command.  Every value is quoted with printf %q, so arguments with spaces or
# quotes arrive intact.
{
    printf '#!%s\n' "$BASH"
    printf '# generated by docker/vcan-vm.sh\n'
    for var in PATH HOME USER LOGNAME LANG LC_ALL TZ TERM VIRTUAL_ENV PYTHONPATH CI \
               PYTEST_ADDOPTS PYTHONHASHSEED PYTHONDONTWRITEBYTECODE ${PMSM_VM_ENV:-} \
               $(compgen -e | grep -E '^(PMSM_|NUMBA_)' | grep -v '^PMSM_VM_' || true); do
        [[ -n ${!var+set} ]] && printf 'export %s=%q\n' "$var" "${!var}"
    done
    printf 'export PMSM_IN_VCAN_VM=1\n'
    # the guest's /tmp is the host's over 9p, which cannot truncate deleted open files (pytest's
    # output capture does that): temporary files go to the guest's own tmpfs
    printf 'export TMPDIR=/dev/shm\n'
    printf 'cd -- %q || { echo "vcan-vm: cannot cd to %q in the VM" >&2; exit 125; }\n' "$PWD" "$PWD"
    printf 'exec'
    printf ' %q' "$@"
    printf '\n'
} > "$JOB/run.sh"
chmod 755 "$JOB/run.sh"
: > "$JOB/output.log"

# security_model=passthrough needs root (it sets owners); otherwise "none".
SECMODEL=passthrough
[[ $EUID -eq 0 ]] || SECMODEL=none

QEMU=(qemu-system-x86_64
      -accel "$ACCEL" -cpu "$CPU" -m "$MEM" -smp "$SMP"
      -nographic -no-reboot -nic none
      -kernel "$KERNEL" -initrd "$INITRD"
      -virtfs "local,path=/,mount_tag=$TAG,security_model=$SECMODEL,id=$TAG,multidevs=remap"
      -append "console=ttyS0 loglevel=3 panic=-1 pmsm_job=$JOB pmsm_tag=$TAG pmsm_9pcache=${PMSM_VM_9P_CACHE:-none} pmsm_vcans=${VCANS// /,}")

CMD_STR=$(printf '%q ' "$@"); CMD_STR=${CMD_STR% }
log "booting VM (accel=$ACCEL, ${SMP} cpu, ${MEM} MiB, timeout ${TIMEOUT}s; prep ${T_PREP}s): $CMD_STR"
T_VM=$(date +%s.%N)
# stdin from /dev/null: qemu must not grab the terminal; console -> file.
"${QEMU[@]}" < /dev/null > "$JOB/console.log" 2>&1 &
QEMU_PID=$!
# Stream COMMAND's output as the guest writes it (tail reads once more after
# qemu is gone, so nothing written before power-off is lost).
tail -n +1 -F --pid="$QEMU_PID" "$JOB/output.log" 2>/dev/null &
TAIL_PID=$!

TIMED_OUT=0
while kill -0 "$QEMU_PID" 2>/dev/null; do
    if awk -v a="$T_VM" -v b="$(date +%s.%N)" -v t="$TIMEOUT" 'BEGIN { exit !(b - a >= t) }'; then
        TIMED_OUT=1
        kill -TERM "$QEMU_PID" 2>/dev/null || true
        for _ in 1 2 3 4 5; do kill -0 "$QEMU_PID" 2>/dev/null || break; sleep 1; done
        kill -KILL "$QEMU_PID" 2>/dev/null || true
        break
    fi
    sleep 0.5
done
QEMU_RC=0
wait "$QEMU_PID" || QEMU_RC=$?
QEMU_PID=""
wait "$TAIL_PID" 2>/dev/null || true
TAIL_PID=""
DUR=$(elapsed_since "$T_VM")

show_console() {
    log "---- VM console ($JOB/console.log) ----"
    tail -n 60 "$JOB/console.log" >&2 || true
    log "---- end of VM console ----"
}

if [[ $TIMED_OUT == 1 ]]; then
    show_console
    log "TIMEOUT: $CMD_STR did not finish within ${TIMEOUT}s (PMSM_VM_TIMEOUT); qemu killed"
    log "$CMD_STR finished with status 124 in $DUR s"
    exit 124
fi
if [[ ! -s $JOB/status ]]; then
    show_console
    die 125 "the VM stopped (qemu status $QEMU_RC) without recording a status for $CMD_STR"
fi
STATUS=$(cat "$JOB/status")
# 125 is what the guest records when it could not set up the VM (or cd).
if [[ $STATUS == 125 || -n ${PMSM_VM_VERBOSE:-} ]]; then show_console; fi
log "$CMD_STR finished with status $STATUS in $DUR s (boot + run; host prep ${T_PREP}s)"
exit "$STATUS"
