# syntax=docker/dockerfile:1
# Image of pmsm-drive-emu: the emulated drive (`pmsm-drive`) and the host
# supervisor (`pmsm-host`).  One image, two entry points; docker/compose.yaml
# runs one container of each on the host's vcan0.
#
#   docker build -f docker/Dockerfile -t pmsm-drive-emu .        (from the repo root)
#   docker run --rm --network host pmsm-drive-emu \
#       --interface socketcan --channel vcan0 --node-id 1 --pacing realtime
#   docker run --rm --network host -v "$PWD/out/logs:/logs" --entrypoint pmsm-host pmsm-drive-emu \
#       run scenarios/case2_step.toml --interface socketcan --channel vcan0 --pacing realtime --log /logs/run.log
#
# BASE: any Debian-like image with Python >= 3.11 as `python3` (with its venv
# module).  The default is the registry's python:3.11-slim; without a registry,
# docker/container-lane.sh builds from a local Debian bookworm base it makes
# with debootstrap (`--build-arg BASE=localhost/pmsm-drive-emu-base:bookworm`),
# which already carries can-utils and iproute2.
#
# Behind a TLS-intercepting proxy, give the build the host's CA certificates
# and pip configuration read-only (docker/README.md, "Proxies and
# certificates"); PIP_INDEX_URL, PIP_EXTRA_INDEX_URL, PIP_TRUSTED_HOST and
# PIP_CERT can also be passed as build arguments.  They are used by the pip
# step only and are not kept in the image's environment.
#
# The build context is the repository root; docker/Dockerfile.dockerignore
# (BuildKit and podman read it for this Dockerfile) keeps .venv, .git and out/
# from being sent; the COPY lines below take only what the image needs either way.
ARG BASE=python:3.11-slim
FROM ${BASE}

# can-utils: candump/cansend/canplayer for looking at the bus from inside a
# container; iproute2: `ip link` to check the interface.  Installed only when
# the base lacks them (the local base has them, and may have no reachable
# package mirror configured).
RUN if command -v candump > /dev/null && command -v ip > /dev/null; then \
        echo "can-utils and iproute2 are in the base image"; \
    else \
        apt-get update \
        && apt-get install -y --no-install-recommends can-utils iproute2 \
        && rm -rf /var/lib/apt/lists/*; \
    fi \
 && python3 -c 'import sys; assert sys.version_info >= (3, 11), "BASE needs Python >= 3.11, has " + sys.version'

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    VIRTUAL_ENV=/opt/pmsm-drive-emu \
    PATH=/opt/pmsm-drive-emu/bin:$PATH

# The project lives in its own venv: the same on every base (a distribution's
# python3 refuses `pip install` into the system site, PEP 668).
RUN python3 -m venv "$VIRTUAL_ENV"

WORKDIR /app
# What `pip install .` and the runs need (explicit, so the image is the same
# whichever builder is used and whatever lies around in the work tree).
COPY pyproject.toml README.md /app/
COPY firmware_sim /app/firmware_sim
COPY host /app/host
COPY dbc /app/dbc
COPY scenarios /app/scenarios
# firmware_sim/can_node/dbc is a link to /app/dbc: the wheel carries the databases as package data.
# `pip install .` (not -e): the image runs the installed package, as a user's would.
ARG PIP_INDEX_URL
ARG PIP_EXTRA_INDEX_URL
ARG PIP_TRUSTED_HOST
ARG PIP_CERT
RUN pip install . \
 && pmsm-drive --help > /dev/null \
 && pmsm-host --help > /dev/null

# numba's on-disk cache of compiled functions: somewhere writable.
ENV NUMBA_CACHE_DIR=/tmp/numba-cache
VOLUME ["/logs"]

# Default: the drive.  The host supervisor is `--entrypoint pmsm-host`.
ENTRYPOINT ["pmsm-drive"]
CMD ["--interface", "socketcan", "--channel", "vcan0", "--node-id", "1", "--pacing", "realtime"]
