# syntax=docker/dockerfile:1
# Image of pmsm-drive-emu: the emulated drive (`pmsm-drive`) and the host
# supervisor (`pmsm-host`), talking SocketCAN.  One image, two entry points;
# docker/compose.yaml runs one container of each on the host's vcan0.
#
#   docker build -f docker/Dockerfile -t pmsm-drive-emu .        (from the repo root)
#   docker run --rm --network host pmsm-drive-emu \
#       --interface socketcan --channel vcan0 --node-id 1 --pacing realtime
#   docker run --rm --network host -v "$PWD/out/logs:/logs" --entrypoint pmsm-host pmsm-drive-emu \
#       run scenarios/case2_step.toml --interface socketcan --channel vcan0 --pacing realtime --log /logs/run.log
#
# The build context is the repository root; docker/Dockerfile.dockerignore
# (BuildKit reads it for this Dockerfile) keeps .venv, .git and out/ from being
# sent; the COPY lines below take only what the image needs either way.
FROM python:3.11-slim

# can-utils: candump/cansend/canplayer for looking at the bus from inside a
# container; iproute2: `ip link` to check the interface.
RUN apt-get update \
 && apt-get install -y --no-install-recommends can-utils iproute2 \
 && rm -rf /var/lib/apt/lists/*

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

WORKDIR /app
# What `pip install .` and the runs need (explicit, so the image is the same
# whichever builder is used and whatever lies around in the work tree).
COPY pyproject.toml README.md /app/
COPY firmware_sim /app/firmware_sim
COPY host /app/host
COPY dbc /app/dbc
COPY scenarios /app/scenarios
# firmware_sim/can_node/dbc is a link to /app/dbc: the wheel carries the databases as package data.
RUN pip install . \
 && pmsm-drive --help > /dev/null \
 && pmsm-host --help > /dev/null

# numba's on-disk cache of compiled functions: somewhere writable.
ENV NUMBA_CACHE_DIR=/tmp/numba-cache
VOLUME ["/logs"]

# Default: the drive.  The host supervisor is `--entrypoint pmsm-host`.
ENTRYPOINT ["pmsm-drive"]
CMD ["--interface", "socketcan", "--channel", "vcan0", "--node-id", "1", "--pacing", "realtime"]
