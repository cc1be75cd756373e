#!/usr/bin/env bash
# docker/container-lane.sh: build the project's image with podman and check it (CI's container lane).
#
# Needs no Docker engine and no container registry.  In order:
#   1. installs what is missing with apt-get (podman, buildah, and debootstrap
#      when a local base has to be made);
#   2. picks the image's base: the registry's python:3.11-slim if it is in the
#      lane's storage or can be pulled within a few seconds, otherwise a local
#      Debian bookworm base (debootstrap --variant=minbase + python3 3.11,
#      python3-venv, can-utils, iproute2) imported with `podman import` and
#      cached, as a tarball and as an image, under the cache folder below;
#   3. builds docker/Dockerfile with `podman build --storage-driver vfs
#      --isolation chroot`, the host's CA certificates and pip configuration
#      mounted read-only into the build (for TLS-intercepting proxies);
#   4. in the image (run with `buildah run --isolation chroot`): `pmsm-drive
#      --help`, `pmsm-host --help`, the DBCs loaded from the installed package,
#      the embedded demo (its metrics must equal the same run outside the
#      image), and the drive and the host as two containers talking over
#      python-can's udp_multicast inside a private network namespace
#      (`unshare -n`: only lo, nothing leaves the machine), the host writing
#      its log to a mounted folder that is then analysed outside the image
#      (`pmsm-host analyze`);
#   5. prints each step's duration, the lane's duration and the image size.
#
# Outside the image it uses the checkout's .venv (made with `make .venv/.installed`
# when missing).  Exit status: 0 when every check passed; 1 a check failed;
# 2 usage; 124 a step timed out; 125 the lane could not be set up (packages,
# base, build).
#
# Environment:
#   PMSM_CONTAINER_CACHE     cache folder (default ${XDG_CACHE_HOME:-~/.cache}/pmsm-drive-emu/container):
#                            podman storage, the local base's tarball, scratch
#   PMSM_CONTAINER_BASE      auto (default): registry image if at hand, else local;
#                            local: always the local base; or an image reference to build from
#   PMSM_CONTAINER_PULL_TIMEOUT  seconds the registry gets in auto mode (default 20)
#   PMSM_CONTAINER_MIRROR    Debian mirror for debootstrap (default: the host's
#                            apt source for bookworm, else deb.debian.org)
#   PMSM_CONTAINER_KEEP=1    keep the run's scratch folder (logs, outputs)
#
# Root is needed (apt-get, debootstrap, podman's storage); as non-root the lane
# exits 125 saying so.

set -euo pipefail

readonly ME="container-lane"
REPO=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
readonly REPO
CACHE=${PMSM_CONTAINER_CACHE:-${XDG_CACHE_HOME:-${HOME:-/root}/.cache}/pmsm-drive-emu/container}
BASE_MODE=${PMSM_CONTAINER_BASE:-auto}
PULL_TIMEOUT=${PMSM_CONTAINER_PULL_TIMEOUT:-20}
readonly REGISTRY_BASE="docker.io/library/python:3.11-slim"
readonly IMAGE="localhost/pmsm-drive-emu:lane"
readonly SCENARIO="scenarios/case2_step.toml"
readonly CONTROLLER="ptasmsc-v2"
readonly GROUP="239.74.163.3"   # udp_multicast group, only ever inside the private namespace
# The local base's recipe; the tag carries its hash, so a changed recipe makes a new base.
readonly BASE_SUITE="bookworm"
readonly BASE_PACKAGES="python3,python3-venv,ca-certificates,can-utils,iproute2"
readonly BASE_RECIPE_VERSION="1"

log() { printf '%s: %s\n' "$ME" "$*" >&2; }
die() { local rc=$1; shift; log "error: $*"; exit "$rc"; }

case ${1:-} in
    -h|--help) sed -n '2,/^$/{s/^# \{0,1\}//;p}' "$0"; exit 0 ;;
    "") ;;
    *) log "takes no arguments (got '$1'); see --help"; exit 2 ;;
esac
case $BASE_MODE in auto|local) ;; *[!A-Za-z0-9._/:@-]*|"") die 2 "PMSM_CONTAINER_BASE: bad image reference '$BASE_MODE'" ;; esac
[[ $PULL_TIMEOUT =~ ^[0-9]+$ && $PULL_TIMEOUT -gt 0 ]] || die 2 "PMSM_CONTAINER_PULL_TIMEOUT must be a positive integer"
[[ $EUID -eq 0 ]] || die 125 "run as root (apt-get, debootstrap and podman's vfs storage need it)"

now() { date +%s.%N; }
since() { awk -v a="$1" -v b="$(now)" 'BEGIN { printf "%.1f", b - a }'; }
T_START=$(now)
STEP_NAME="" STEP_T0=""
SUMMARY=()
step() {  # step NAME: close the previous step (recording its duration) and open the next
    if [[ -n $STEP_NAME ]]; then SUMMARY+=("$(printf '%-42s %6s s' "$STEP_NAME" "$(since "$STEP_T0")")"); fi
    STEP_NAME=$1 STEP_T0=$(now)
    [[ -n $STEP_NAME ]] && echo "== $ME: $STEP_NAME"
    return 0
}

# ---------------------------------------------------------------------------
# 1. Host packages
# ---------------------------------------------------------------------------
APT_UPDATED=0
apt_install() {  # apt_install PKG...: install, refreshing the package lists once if needed
    [[ $# -gt 0 ]] || return 0
    local aptlog="$CACHE/apt.log"
    log "apt-get install $*"
    if ! compgen -G '/var/lib/apt/lists/*_Packages*' > /dev/null; then
        DEBIAN_FRONTEND=noninteractive timeout 300 apt-get update -qq > "$aptlog" 2>&1 || true
        APT_UPDATED=1
    fi
    if ! DEBIAN_FRONTEND=noninteractive timeout 600 apt-get install -y -q --no-install-recommends "$@" \
            > "$aptlog" 2>&1; then
        if [[ $APT_UPDATED == 0 ]]; then
            DEBIAN_FRONTEND=noninteractive timeout 300 apt-get update -qq > "$aptlog" 2>&1 || true
            APT_UPDATED=1
        fi
        DEBIAN_FRONTEND=noninteractive timeout 600 apt-get install -y -q --no-install-recommends "$@" \
            > "$aptlog" 2>&1 || { tail -n 30 "$aptlog" >&2; die 125 "apt-get install $* failed"; }
    fi
}
need_commands() {  # need_commands CMD:PKG...: install the packages of the commands that are missing
    local pair need=()
    for pair in "$@"; do
        command -v "${pair%%:*}" > /dev/null || need+=("${pair#*:}")
    done
    [[ ${#need[@]} -eq 0 ]] || apt_install "${need[@]}"
}

# ---------------------------------------------------------------------------
# podman/buildah on the lane's own storage (vfs: works on any filesystem, no
# fuse-overlayfs; cgroupfs + file events: no systemd needed)
# ---------------------------------------------------------------------------
STORE="$CACHE/storage"
RUNROOT="$CACHE/run"
STORE_OPTS=(--root "$STORE" --runroot "$RUNROOT" --storage-driver vfs)
PODMAN=(podman "${STORE_OPTS[@]}" --cgroup-manager cgroupfs --events-backend file --tmpdir "$RUNROOT/libpod")
BUILDAH=(buildah "${STORE_OPTS[@]}")
image_exists() { "${PODMAN[@]}" image exists "$1"; }

# ---------------------------------------------------------------------------
# 2. The base image
# ---------------------------------------------------------------------------
host_mirror() {  # the host's own apt source for $BASE_SUITE (deb822 .sources or one-line sources.list)
    local f
    for f in /etc/apt/sources.list.d/*.sources; do
        [[ -f $f ]] || continue
        awk -v s="$BASE_SUITE" '
            /^[[:space:]]*$/ { u = ""; next }
            /^URIs:/ { u = $2 }
            /^Suites:/ { for (i = 2; i <= NF; i++) if ($i == s && u != "") { print u; exit } }' "$f"
    done | head -n1
    for f in /etc/apt/sources.list /etc/apt/sources.list.d/*.list; do
        [[ -f $f ]] || continue
        awk -v s="$BASE_SUITE" '$1 == "deb" { for (i = 2; i < NF; i++) if ($i !~ /^\[/ && $(i + 1) == s) { print $i; exit } }' "$f"
    done | head -n1
}

make_local_base() {  # make_local_base TAG: debootstrap + podman import, cached as a tarball
    local tag=$1 key=$2 tarball="$CACHE/base-$BASE_SUITE-$2.tar"
    if [[ ! -s $tarball ]]; then
        need_commands debootstrap:debootstrap
        [[ -f /usr/share/keyrings/debian-archive-keyring.gpg ]] || apt_install debian-archive-keyring
        local mirror=${PMSM_CONTAINER_MIRROR:-}
        [[ -n $mirror ]] || mirror=$(host_mirror | head -n1)
        [[ -n $mirror ]] || mirror="http://deb.debian.org/debian"
        local root="$CACHE/rootfs.new"
        rm -rf "$root"
        log "debootstrap --variant=minbase $BASE_SUITE (+ $BASE_PACKAGES); log: $CACHE/debootstrap.log"
        if ! timeout 900 nice debootstrap --variant=minbase --include="$BASE_PACKAGES" \
                "$BASE_SUITE" "$root" "$mirror" > "$CACHE/debootstrap.log" 2>&1; then
            tail -n 30 "$CACHE/debootstrap.log" >&2
            rm -rf "$root"
            die 125 "debootstrap failed (set PMSM_CONTAINER_MIRROR to a reachable Debian mirror?)"
        fi
        "$root/usr/bin/python3" -c 'import sys, venv; assert sys.version_info >= (3, 11)' \
            || die 125 "the debootstrapped python3 is not a Python >= 3.11 with venv"
        # what an image does not need: downloaded packages, package lists, logs
        rm -rf "${root:?}"/var/cache/apt/archives/*.deb "${root:?}"/var/lib/apt/lists/* "${root:?}"/var/log/* \
               "${root:?}"/tmp/* "${root:?}"/dev/*
        tar --numeric-owner -C "$root" -cf "$tarball.new" .
        mv "$tarball.new" "$tarball"
        rm -rf "$root"
    fi
    log "podman import $tarball -> $tag"
    timeout 300 "${PODMAN[@]}" import --quiet \
        --change "ENV PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin" \
        --change "ENV LANG=C.UTF-8" \
        --change "LABEL org.opencontainers.image.description=\"pmsm-drive-emu local base: Debian $BASE_SUITE minbase + $BASE_PACKAGES\"" \
        --change 'CMD ["/bin/bash"]' \
        "$tarball" "$tag" > /dev/null || die 125 "podman import of $tarball failed"
}

pick_base() {  # sets BASE_REF
    if [[ $BASE_MODE != auto && $BASE_MODE != local ]]; then
        BASE_REF=$BASE_MODE
        if ! image_exists "$BASE_REF"; then
            timeout 600 "${PODMAN[@]}" pull "$BASE_REF" || die 125 "cannot pull $BASE_REF"
        fi
        return
    fi
    if [[ $BASE_MODE == auto ]]; then
        if image_exists "$REGISTRY_BASE"; then BASE_REF=$REGISTRY_BASE; return; fi
        # A registry that is not there answers at once here; one that hangs gets PULL_TIMEOUT seconds.
        if timeout "$PULL_TIMEOUT" "${PODMAN[@]}" pull -q "$REGISTRY_BASE" > "$CACHE/pull.log" 2>&1; then
            BASE_REF=$REGISTRY_BASE
            return
        fi
        log "no registry: $(tail -n1 "$CACHE/pull.log" | cut -c1-160) -> local base"
    fi
    local key
    key=$(printf '%s\n' "$BASE_RECIPE_VERSION" "$BASE_SUITE" "$BASE_PACKAGES" minbase | sha256sum | cut -c1-12)
    BASE_REF="localhost/pmsm-drive-emu-base:$BASE_SUITE-$key"
    image_exists "$BASE_REF" || make_local_base "$BASE_REF" "$key"
}

# ---------------------------------------------------------------------------
# 3. Build
# ---------------------------------------------------------------------------
readonly KEY_LABEL="org.pmsm-drive-emu.lane-key"
build_key() {  # what the image is made of: Dockerfile, ignore file, base image, build arguments, files
    # The files are those the Dockerfile's `source` stage copies, as git sees them (tracked or new,
    # not ignored: .gitignore leaves out caches and bytecode, as the ignore file does); without git
    # there is no key and the image is always built.
    git -C "$REPO" rev-parse --is-inside-work-tree > /dev/null 2>&1 || return 0
    local paths
    mapfile -t paths < <(awk '/^FROM /{ s = ($3 == "AS" && $4 == "source") } s && $1 == "COPY" { for (i = 2; i < NF; i++) print $i }' \
                         "$REPO/docker/Dockerfile")
    [[ ${#paths[@]} -gt 0 ]] || return 0
    {
        cat "$REPO/docker/Dockerfile" "$REPO/docker/Dockerfile.dockerignore"
        "${PODMAN[@]}" image inspect --format '{{.Id}}' "$BASE_REF"
        printf '%s\n' "$@"
        (cd "$REPO" && git ls-files -z --cached --others --exclude-standard -- "${paths[@]}" | LC_ALL=C sort -z \
            | while IFS= read -r -d '' f; do
                  if [[ -L $f ]]; then printf 'link %s -> %s\n' "$f" "$(readlink "$f")"
                  elif [[ -f $f ]]; then printf '%s %s\n' "$(sha256sum < "$f" | cut -c1-64)" "$f"; fi
              done)
    } | sha256sum | cut -c1-16
}

build_image() {
    local mounts=() args=() f
    # CA certificates and pip configuration of the host, read-only, at the same paths (the
    # standard way through a TLS-intercepting proxy; harmless where there is none).
    [[ -d /etc/ssl/certs ]] && mounts+=(-v /etc/ssl/certs:/etc/ssl/certs:ro)
    for f in /etc/pip.conf /etc/xdg/pip; do
        [[ -e $f ]] && mounts+=(-v "$f:$f:ro")
    done
    for f in "${HOME:-/root}/.config/pip/pip.conf" "${HOME:-/root}/.pip/pip.conf"; do
        [[ -f $f ]] && mounts+=(-v "$f:/root/${f#"${HOME:-/root}"/}:ro")
    done
    if [[ -n ${PIP_CONFIG_FILE:-} && -f $PIP_CONFIG_FILE ]]; then
        mounts+=(-v "$PIP_CONFIG_FILE:/etc/pip.conf:ro")
    fi
    for f in PIP_INDEX_URL PIP_EXTRA_INDEX_URL PIP_TRUSTED_HOST PIP_CERT; do
        [[ -n ${!f:-} ]] && args+=(--build-arg "$f=${!f}")
    done
    args+=(--build-arg "BASE=$BASE_REF")

    # With vfs storage even a build whose every step is cached copies each layer (minutes for this
    # image): an image made from the very same inputs is used as it is.
    local key have=""
    key=$(build_key "${args[@]}")
    if [[ -n $key ]] && image_exists "$IMAGE"; then
        have=$("${PODMAN[@]}" image inspect --format "{{index .Labels \"$KEY_LABEL\"}}" "$IMAGE" 2>/dev/null || true)
    fi
    if [[ -n $key && $have == "$key" && -z ${PMSM_CONTAINER_REBUILD:-} ]]; then
        echo "    $IMAGE is up to date: built by podman from this Dockerfile, base, build arguments and files"
        echo "    (key $key); no rebuild (PMSM_CONTAINER_REBUILD=1 forces one)"
        return
    fi
    log "podman build (base $BASE_REF); log: $CACHE/build.log"
    if ! (cd "$REPO" && timeout 1800 nice "${PODMAN[@]}" build --isolation chroot --pull=never --layers \
            "${args[@]}" "${mounts[@]}" ${key:+--label "$KEY_LABEL=$key"} \
            --ignorefile docker/Dockerfile.dockerignore -f docker/Dockerfile -t "$IMAGE" .) \
            > "$CACHE/build.log" 2>&1; then
        tail -n 40 "$CACHE/build.log" >&2
        die 125 "podman build failed"
    fi
    grep -E '^(STEP|--> Using cache|COMMIT)' "$CACHE/build.log" | cut -c1-110 | sed 's/^/    /' || true
    # the previous lane image and its layers, now untagged
    "${PODMAN[@]}" image prune -f > /dev/null 2>&1 || true
}

# ---------------------------------------------------------------------------
# 4. Checks in the image
# ---------------------------------------------------------------------------
CONTAINERS=()
new_container() {  # new_container NAME: a working container of the image (buildah from)
    "${BUILDAH[@]}" rm "$1" > /dev/null 2>&1 || true
    timeout 300 "${BUILDAH[@]}" from --pull-never --name "$1" "$IMAGE" > /dev/null || die 125 "buildah from $IMAGE failed"
    CONTAINERS+=("$1")
}
in_image() {  # in_image [buildah run options] CONTAINER -- COMMAND...: run COMMAND in a working container
    # (`podman run` needs setrlimit, which some sandboxes refuse; buildah's chroot isolation does not)
    "${BUILDAH[@]}" run --isolation chroot "$@"
}

WORK="" NETNS_PID=""
# shellcheck disable=SC2317  # invoked through the EXIT trap
cleanup() {
    if [[ -n $NETNS_PID ]]; then kill -TERM "$NETNS_PID" 2>/dev/null || true; wait "$NETNS_PID" 2>/dev/null || true; fi
    local c
    for c in "${CONTAINERS[@]}"; do "${BUILDAH[@]}" rm "$c" > /dev/null 2>&1 || true; done
    if [[ -n $WORK ]]; then
        if [[ -n ${PMSM_CONTAINER_KEEP:-} ]]; then log "scratch kept: $WORK"; else rm -rf "$WORK"; fi
    fi
}
trap cleanup EXIT
trap 'log "interrupted"; exit 130' INT
trap 'log "terminated"; exit 143' TERM

FAILED=0
check() {  # check WHAT COMMAND...: run a check, report it, remember a failure
    local what=$1; shift
    if "$@"; then echo "    ok: $what"; else echo "    FAILED: $what" >&2; FAILED=1; fi
}

# ---------------------------------------------------------------------------
# Main (a function: bash reads all of it before running it, so an edit of this
# file while a lane runs cannot change what that lane does)
# ---------------------------------------------------------------------------
# shellcheck disable=SC2317  # the check functions below are called through check()
main() {
mkdir -p "$CACHE"
exec 8> "$CACHE/.lock"
flock -w 1800 8 || die 125 "another container lane holds $CACHE/.lock"

step "host packages"
need_commands podman:podman buildah:buildah unshare:util-linux ip:iproute2 timeout:coreutils
# the run state and working containers of an interrupted lane (the lock says none is running; the
# storage is the lane's own)
rm -rf "$RUNROOT"
mkdir -p "$RUNROOT"
if [[ -d $STORE ]]; then "${BUILDAH[@]}" rm --all > /dev/null 2>&1 || true; fi

step "base image"
pick_base
log "base: $BASE_REF"

step "build"
build_image
IMAGE_SIZE=$("${PODMAN[@]}" image inspect --format '{{.Size}}' "$IMAGE")

step "outside the image: venv"
if [[ ! -x $REPO/.venv/bin/pmsm-host ]]; then
    log "no $REPO/.venv: make .venv/.installed"
    make -C "$REPO" .venv/.installed > "$CACHE/venv.log" 2>&1 || { tail -n 30 "$CACHE/venv.log" >&2; die 125 "make .venv/.installed failed"; }
fi
OUT_BIN="$REPO/.venv/bin"
WORK=$(mktemp -d "$CACHE/work.XXXXXX")
mkdir -p "$WORK/image" "$WORK/outside" "$WORK/logs"
new_container pmsm-lane-drive
new_container pmsm-lane-host
# `buildah run` puts a scratch volume on each VOLUME of the image and lets it win over `-v` at the same
# path; the host container's /logs must be the folder mounted from here, as with `docker run -v`.
"${BUILDAH[@]}" config --volume /logs- pmsm-lane-host

step "--help in the image"
help_ok() {  # help_ok PROGRAM: PROGRAM --help exits 0 and prints its usage
    in_image pmsm-lane-host -- "$1" --help > "$WORK/$1.help" 2>&1 && grep -q "^usage: $1" "$WORK/$1.help"
}
check "pmsm-drive --help" help_ok pmsm-drive
check "pmsm-host --help" help_ok pmsm-host
dbc_ok() {  # the databases load from the installed package, not from a source tree
    in_image --workingdir /tmp pmsm-lane-host -- python3 -c '
import firmware_sim.can_node.database as d
path = d.DRIVE_DBC.resolve()
assert "/site-packages/" in str(path), f"DBCs not from the installed package: {path}"
d.load_drive_db(); d.load_bench_db()
print("    DBCs from", path.parent)'
}
check "DBCs are package data of the installed project" dbc_ok

step "embedded demo: image vs outside"
VERSIONS='import importlib.metadata as m, platform
print(platform.python_version(), *(p + "=" + m.version(p) for p in ("numpy", "numba", "llvmlite", "python-can", "cantools")))'
V_IN=$(in_image pmsm-lane-host -- python3 -c "$VERSIONS")
V_OUT=$("$OUT_BIN/python" -c "$VERSIONS")
echo "    image:   Python $V_IN"
echo "    outside: Python $V_OUT"
DEMO=(run "$SCENARIO" --controller "$CONTROLLER" --json)
demo_in() {
    timeout 600 "${BUILDAH[@]}" run --isolation chroot -v "$WORK/image:/out" pmsm-lane-host -- \
        pmsm-host "${DEMO[@]}" --out /out/demo > "$WORK/image/demo.json" 2> "$WORK/image/demo.err" \
        || { tail -n 20 "$WORK/image/demo.err" >&2; return 1; }
}
demo_out() {
    (cd "$REPO" && timeout 600 "$OUT_BIN/pmsm-host" "${DEMO[@]}" --out "$WORK/outside/demo") \
        > "$WORK/outside/demo.json" 2> "$WORK/outside/demo.err" \
        || { tail -n 20 "$WORK/outside/demo.err" >&2; return 1; }
}
check "embedded demo in the image" demo_in
check "embedded demo outside" demo_out
# The same packages compute the same floats: then nothing but exact equality will do. Different
# releases (the image's pip resolved on another day than the venv's) get the tolerance the test
# suite uses between processes.
TOL=(--rel 0 --abs 0)
[[ ${V_IN#* } == "${V_OUT#* }" ]] || { TOL=(--rel 1e-3 --abs 1e-5); log "package versions differ: tolerance ${TOL[*]}"; }
check "demo metrics: image == outside" "$OUT_BIN/python" "$REPO/docker/compare_metrics.py" "${TOL[@]}" \
    --label demo "$WORK/image/demo.json" "$WORK/outside/demo.json"

step "drive and host containers over a bus"
# Both containers run inside one private network namespace made here (`unshare -n`): it has only lo,
# with multicast routed to it, so udp_multicast frames never leave this machine.  The drive's
# container gets $WORK/bus (its stderr, its exit status, the stop signal); the host's gets $WORK/logs,
# where its candump log lands for the analysis outside.
mkdir -p "$WORK/bus"
BUS_SCRIPT=$(cat <<'SH'
set -u
ip link set lo up && ip link set lo multicast on && ip route add 224.0.0.0/4 dev lo || exit 97
if ip -o link show | grep -qv ': lo:'; then echo "not a private network namespace" >&2; exit 97; fi
# the drive: stopped with SIGTERM once /bus/stop appears, its own exit status kept in /bus/drive.rc
"${BUILDAH[@]}" run --isolation chroot -v "$WORK/bus:/bus" pmsm-lane-drive -- sh -c '
    pmsm-drive --interface udp_multicast --channel "$1" --pacing lockstep 2> /bus/drive.err &
    p=$!
    while [ ! -e /bus/stop ] && kill -0 "$p" 2> /dev/null; do sleep 0.1; done
    kill -TERM "$p" 2> /dev/null
    wait "$p"; echo $? > /bus/drive.rc' sh "$GROUP" &
DRIVE=$!
trap 'touch "$WORK/bus/stop"; wait "$DRIVE"' EXIT
ready=0
for _ in $(seq 1 2400); do   # 240 s: numba compiles the drive first
    grep -q "pmsm-drive: node" "$WORK/bus/drive.err" 2> /dev/null && { ready=1; break; }
    kill -0 "$DRIVE" 2> /dev/null || break
    sleep 0.1
done
[ "$ready" = 1 ] || { echo "the drive did not come up" >&2; cat "$WORK/bus/drive.err" >&2; exit 98; }
"${BUILDAH[@]}" run --isolation chroot -v "$WORK/logs:/logs" pmsm-lane-host -- \
    timeout -s INT 300 pmsm-host run "$SCENARIO" --interface udp_multicast --channel "$GROUP" \
        --controller "$CONTROLLER" --json --log /logs/run.log --out /logs/out \
    > "$WORK/logs/host.json" 2> "$WORK/logs/host.err"
echo $? > "$WORK/logs/host.rc"
SH
)
bus_run() {
    # shellcheck disable=SC2016  # $BUILDAH_DECL is for the inner shell
    # BUILDAH is an array: hand it over as a declaration the inner shell re-reads
    timeout -s TERM 600 unshare -n env WORK="$WORK" GROUP="$GROUP" SCENARIO="$SCENARIO" CONTROLLER="$CONTROLLER" \
        BUILDAH_DECL="$(declare -p BUILDAH)" bash -c 'eval "$BUILDAH_DECL"; '"$BUS_SCRIPT" \
        || { echo "    bus script exited $?" >&2; return 1; }
}
file_is() { [[ -f $1 && $(cat "$1") == "$2" ]] || { echo "    $1: '$(cat "$1" 2>/dev/null)', expected '$2'" >&2; return 1; }; }
check "drive and host containers ran over udp_multicast in a private netns" bus_run
check "host container exited 0" file_is "$WORK/logs/host.rc" 0
check "drive container exited 0 on SIGTERM" file_is "$WORK/bus/drive.rc" 0
[[ -s $WORK/logs/host.err ]] && sed 's/^/    host: /' "$WORK/logs/host.err" | tail -n 5
log_complete() {  # the log and its meta file are on the host side of the mount, and complete
    "$OUT_BIN/python" -c '
import json, sys
meta = json.load(open(sys.argv[1] + ".meta.json"))
lines = sum(1 for _ in open(sys.argv[1]))
print("    " + sys.argv[1] + ":", lines, "lines, meta:", meta["frames"], "frames, complete:", meta["complete"])
sys.exit(0 if meta["complete"] and lines >= meta["frames"] > 1000 else 1)' "$WORK/logs/run.log"
}
check "the host's log, read outside the image, is complete" log_complete
analyze_out() {
    (cd "$REPO" && timeout 300 "$OUT_BIN/pmsm-host" analyze "$WORK/logs/run.log" --scenario "$SCENARIO" --json \
        --out "$WORK/outside/analyzed") > "$WORK/outside/analyzed.json" 2> "$WORK/outside/analyzed.err" \
        || { tail -n 20 "$WORK/outside/analyzed.err" >&2; return 1; }
}
check "pmsm-host analyze of that log outside the image" analyze_out
check "analysis outside == what the host container printed" "$OUT_BIN/python" "$REPO/docker/compare_metrics.py" \
    --label analyze "$WORK/outside/analyzed.json" "$WORK/logs/host.json"
# Across processes the frames are those of the embedded run, the stamps are not: iae depends on the
# sub-µs part of each run's wall-clock epoch (see tests/test_udp_multicast.py), so it is left out.
check "bus run metrics == embedded demo (rel 1e-3, abs 1e-5)" "$OUT_BIN/python" "$REPO/docker/compare_metrics.py" \
    --rel 1e-3 --abs 1e-5 --ignore iae --label bus "$WORK/logs/host.json" "$WORK/outside/demo.json"

step "remove the working containers"
local c
for c in "${CONTAINERS[@]}"; do "${BUILDAH[@]}" rm "$c" > /dev/null 2>&1 || true; done
CONTAINERS=()

step ""
echo "== $ME: summary"
printf '    %s\n' "${SUMMARY[@]}"
echo "    base:  $BASE_REF"
echo "    image: $IMAGE, $(awk -v b="$IMAGE_SIZE" 'BEGIN { printf "%.0f MB (%d bytes)", b / 1e6, b }')"
if [[ $FAILED == 0 ]]; then
    echo "$ME: all checks passed in $(since "$T_START") s"
else
    echo "$ME: FAILED (see above) after $(since "$T_START") s"
    return 1
fi
}

main "$@"; exit $?
