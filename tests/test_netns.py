"""firmware_sim.testing.netns: the private namespace udp_multicast tests run in (never the host's network)."""

from __future__ import annotations

import os
import subprocess
import time

import pytest

from firmware_sim.testing import netns

pytestmark = pytest.mark.netns


def test_prologue_routes_multicast_to_lo_only(private_netns, tmp_path):
    proc = netns.run_script(netns.PROLOGUE + "ip -o link show lo; ip route show table all type multicast; "
                            "ip route show 224.0.0.0/4", os.environ, tmp_path, 30)
    assert proc.returncode == 0, proc.stderr
    assert "MULTICAST" in proc.stdout and "UP" in proc.stdout
    assert "224.0.0.0/4 dev lo" in proc.stdout


def test_prologue_refuses_a_namespace_with_another_link(private_netns, tmp_path):
    script = "ip link add pmsmtest0 type veth peer name pmsmtest1 || exit 3\n" + netns.PROLOGUE + "echo went on"
    proc = netns.run_script(script, os.environ, tmp_path, 30)
    if proc.returncode == 3:
        pytest.skip("cannot add a veth pair here")
    assert proc.returncode == 97
    assert "not a private network namespace" in proc.stderr and "went on" not in proc.stdout


def test_a_script_that_outlives_its_timeout_is_killed_with_its_children(private_netns, tmp_path):
    marker = tmp_path / "child.pid"
    with pytest.raises(subprocess.TimeoutExpired):
        netns.run_script(f"sleep 60 & echo $! > {marker}; wait", os.environ, tmp_path, 1.0)
    pid = int(marker.read_text())
    deadline = time.monotonic() + 5.0
    while _alive(pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not _alive(pid), f"the script's child {pid} still runs"


def _alive(pid: int) -> bool:
    """The process exists and is not a zombie waiting to be reaped."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False
