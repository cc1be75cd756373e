"""Shared helpers for the tests that need a real SocketCAN interface.

These tests run only where a ``vcan0`` (or ``$PMSM_VCAN_CHANNEL``) interface
exists: on a host with the vcan module loaded, or inside the throw-away VM of
``docker/vcan-vm.sh`` (``docker/with-vcan.sh`` picks whichever is available)::

    docker/with-vcan.sh .venv/bin/python -m pytest tests/vcan -q
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

VCAN_CHANNEL = os.environ.get("PMSM_VCAN_CHANNEL", "vcan0")

# Generous: inside the TCG VM code runs ~16x slower than on the host.
VCAN_TIMEOUT_S = float(os.environ.get("PMSM_VCAN_TIMEOUT", "10"))


def vcan_available(channel: str = VCAN_CHANNEL) -> bool:
    """True when the network interface exists (it is created up by the scripts)."""
    return Path("/sys/class/net", channel).exists()


NO_VCAN_REASON = (
    f"no {VCAN_CHANNEL} interface (/sys/class/net/{VCAN_CHANNEL} missing): run through "
    "docker/with-vcan.sh or docker/vcan-vm.sh to get one"
)


@pytest.fixture
def vcan_channel() -> str:
    """Name of the vcan interface; skips the test when it does not exist."""
    if not vcan_available():
        pytest.skip(NO_VCAN_REASON)
    return VCAN_CHANNEL


@pytest.fixture
def vcan_timeout() -> float:
    """Seconds to wait for a frame (``$PMSM_VCAN_TIMEOUT``, default 10)."""
    return VCAN_TIMEOUT_S
