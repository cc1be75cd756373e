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
# with debootstrap (`--build-arg BASE=localhost/pmsm-drive-emu-base:bookworm-<hash>`),
# which already carries can-utils and iproute2.
#
# Behind a TLS-intercepting proxy, give the build the host's CA certificates
# and pip configuration read-only (docker/README.md, "Proxies and
# certificates"); PIP_INDEX_URL, PIP_EXTRA_INDEX_URL, PIP_TRUSTED_HOST and
# PIP_CERT can also be passed as build arguments.  They reach the pip step
# only and are not kept in the image's environment (the image's history may
# show them: pass no secret this way).
#
# The build context is the repository root; docker/Dockerfile.dockerignore
# (BuildKit reads it for this Dockerfile; the lane hands it to podman with
# --ignorefile) keeps .venv, .git and out/
# from being sent; the COPY lines below take only what the image needs either way.
ARG BASE=python:3.11-slim

# The project's files, alone in a stage of their own, so that the image gets them in one step (each
# step of a build is a layer; with podman's vfs storage every layer is a full copy of the image).
# Explicit paths: the image is the same whichever builder is used and whatever lies around in the
# work tree.  firmware_sim/can_node/dbc is a link to ../../dbc, which lands at /app/dbc.
FROM scratch AS source
COPY pyproject.toml README.md /app/
COPY dbc /app/dbc
COPY scenarios /app/scenarios
COPY host /app/host
COPY firmware_sim /app/firmware_sim

FROM ${BASE}
# Settings first, so that every later layer (and the build cache) shares them.
ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    VIRTUAL_ENV=/opt/pmsm-drive-emu \
    PATH=/opt/pmsm-drive-emu/bin:$PATH \
    NUMBA_CACHE_DIR=/tmp/numba-cache
WORKDIR /app
VOLUME ["/logs"]
# Default: the drive.  The host supervisor is `--entrypoint pmsm-host`.
ENTRYPOINT ["pmsm-drive"]
CMD ["--interface", "socketcan", "--channel", "vcan0", "--node-id", "1", "--pacing", "realtime"]

# System tools, the venv and the project's dependencies, read from pyproject.toml alone: a change of
# the code reuses this layer.
# - can-utils (candump/cansend/canplayer, to look at the bus from inside a container) and iproute2
#   (`ip link`): installed only when the base lacks them (the local base has them, and may have no
#   reachable package mirror configured);
# - the project lives in its own venv, the same on every base (a distribution's python3 refuses
#   `pip install` into the system site, PEP 668);
# - the build backend (build-system.requires) goes into the venv too, so that the project's own
#   install below needs no network.
ARG PIP_INDEX_URL
ARG PIP_EXTRA_INDEX_URL
ARG PIP_TRUSTED_HOST
ARG PIP_CERT
COPY --from=source /app/pyproject.toml /app/
RUN if command -v candump > /dev/null && command -v ip > /dev/null; then \
        echo "can-utils and iproute2 are in the base image"; \
    else \
        apt-get update \
        && apt-get install -y --no-install-recommends can-utils iproute2 \
        && rm -rf /var/lib/apt/lists/*; \
    fi \
 && python3 -c 'import sys; assert sys.version_info >= (3, 11), "BASE needs Python >= 3.11, has " + sys.version' \
 && python3 -m venv "$VIRTUAL_ENV" \
 && python -c 'import tomllib; p = tomllib.load(open("pyproject.toml", "rb")); \
print("\n".join(p["build-system"]["requires"] + p["project"]["dependencies"]))' > /tmp/requirements.txt \
 && pip install -r /tmp/requirements.txt \
 && rm /tmp/requirements.txt

# The project itself.  `pip install .` (not -e): the image runs the installed package, as a user's
# would, with the DBCs as its package data.
COPY --from=source /app /app
RUN pip install --no-deps --no-build-isolation . \
 && rm -rf build ./*.egg-info \
 && pip check \
 && pmsm-drive --help > /dev/null \
 && pmsm-host --help > /dev/null
