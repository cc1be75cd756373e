"""Issue 9 item 15: every command of the README's command table that needs no vcan runs and exits 0.

The commands run in order, as a reader would type them, with the venv's console scripts, in a
scratch folder (so ``out/`` and ``docs/repro`` land there). Commands on a real interface
(socketcan, vcan) are run by the vcan lane, and ``docker/...`` scripts by CI.
"""

from __future__ import annotations

import re
import shlex
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
BIN = REPO / ".venv" / "bin"
_NEEDS_BUS = ("socketcan", "vcan", "with-vcan", "udp_multicast")


def readme_commands() -> list[str]:
    """The commands of the table under "## Commands" (first column, in backticks)."""
    text = (REPO / "README.md").read_text(encoding="utf-8")
    section = text.split("## Commands", 1)[1].split("\n## ", 1)[0]
    return [m.group(1) for m in re.finditer(r"^\| `([^`]+)` \|", section, flags=re.MULTILINE)]


def test_the_readme_lists_commands():
    commands = readme_commands()
    assert len(commands) >= 8 and any(c.startswith("pmsm-host analyze") for c in commands)


@pytest.mark.slow
def test_every_readme_command_without_a_bus_runs(tmp_path):
    ran = []
    for command in readme_commands():
        if any(word in command for word in _NEEDS_BUS) or not command.startswith("pmsm-"):
            continue
        argv = shlex.split(command.replace("...", ""))
        argv[0] = str(BIN / argv[0])
        done = subprocess.run(argv, cwd=tmp_path, capture_output=True, text=True, timeout=900)
        assert done.returncode == 0, f"{command}: exit {done.returncode}\n{done.stderr[-3000:]}"
        assert "Traceback" not in done.stderr, command
        ran.append(command)
    assert len(ran) >= 7, ran
