"""A private network namespace for python-can's ``udp_multicast``, so that tests never reach the network.

``udp_multicast`` is real IP multicast: outside a private namespace its frames would leave the machine.
A script that opens such a bus therefore runs under ``unshare -n`` (``unshare -rn`` without root: a user
namespace too), starting with :data:`PROLOGUE`: it brings ``lo`` up with multicast on, routes
224.0.0.0/4 to it, and exits 97 unless ``lo`` is the only link (the namespace asked for, not the host's).

    reason = unavailable()          # None, or why this machine cannot (a test skips with it)
    proc = run_script(PROLOGUE + "pmsm-drive --interface udp_multicast ...", env=..., cwd=tmp_path)

Used by the udp_multicast tests and the benchmarks that run drive and host as separate processes.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
from collections.abc import Mapping
from pathlib import Path

PROLOGUE = r"""
set -u
ip link set lo up
ip link set lo multicast on
ip route add 224.0.0.0/4 dev lo
# go on only in the private namespace asked for: nothing but lo
if ip -o link show | grep -qv ': lo:'; then echo "not a private network namespace" >&2; exit 97; fi
"""
"""Bash lines a namespace script starts with (``set -u`` included)."""


def unshare_argv() -> list[str]:
    """``unshare -n`` for root, ``unshare -rn`` (a user namespace too) for anyone else."""
    return ["unshare", "-n"] if os.geteuid() == 0 else ["unshare", "-rn"]


def unavailable() -> str | None:
    """Why no private namespace with multicast on ``lo`` can be made here, or None when one can."""
    missing = [tool for tool in ("unshare", "ip") if shutil.which(tool) is None]
    if missing:
        return f"{' and '.join(missing)} not installed (util-linux, iproute2)"
    argv = unshare_argv()
    probe = subprocess.run([*argv, "bash", "-c", PROLOGUE], capture_output=True, text=True, timeout=30, check=False)
    if probe.returncode != 0:
        return f"{' '.join(argv)} is not permitted here: {probe.stderr.strip() or probe.returncode}"
    return None


def run_script(script: str, env: Mapping[str, str], cwd: Path, timeout_s: float = 300.0) -> subprocess.CompletedProcess:
    """Run the bash ``script`` (start it with :data:`PROLOGUE`) in a new private namespace and session.

    On time-out the whole session (the script and everything it started) gets SIGTERM and
    ``subprocess.TimeoutExpired`` is raised with what was printed so far.
    """
    proc = subprocess.Popen([*unshare_argv(), "bash", "-c", script], env=dict(env), cwd=cwd,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        out, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGTERM)  # the session started here, and only that
        out, err = proc.communicate()
        raise subprocess.TimeoutExpired(proc.args, timeout_s, out, err) from None
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)
