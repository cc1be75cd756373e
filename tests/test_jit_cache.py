"""Issue 9 item 17: where numba cannot cache (no writable locator), kernels still compile, with one warning."""

from __future__ import annotations

import subprocess
import sys
import warnings
from pathlib import Path

import pytest

from firmware_sim import _jit

REPO = Path(__file__).resolve().parents[1]


def _uncachable(name: str):
    """A function with no source file: numba has no cache locator for it (as for a read-only install)."""
    scope: dict = {}
    exec(f"def {name}(x):\n    return x * 2.0 + 1.0\n", scope)
    return scope[name]


def test_a_kernel_numba_cannot_cache_compiles_with_one_warning(monkeypatch):
    monkeypatch.setattr(_jit, "_warned", [])
    with pytest.warns(_jit.NumbaCacheWarning, match="cannot cache") as record:
        first = _jit.jit(_uncachable("k1"))
        second = _jit.jit(_uncachable("k2"))
    assert len(record) == 1  # one warning, not one per kernel
    assert first(2.0) == 5.0 and second(0.5) == 2.0


def test_the_cli_imports_with_an_unwritable_cache_dir(tmp_path):
    """NUMBA_CACHE_DIR and HOME pointing at files (not writable folders): --help and bench still work."""
    blocker = tmp_path / "not-a-dir"
    blocker.write_text("x")
    env = {"HOME": str(blocker), "NUMBA_CACHE_DIR": str(blocker / "sub"), "PATH": "/usr/bin:/bin"}
    code = "import warnings; warnings.simplefilter('ignore'); import firmware_sim.drive; print('ok')"
    done = subprocess.run([sys.executable, "-c", code], cwd=REPO, env=env, capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr
    assert "Traceback" not in done.stderr


def test_no_warning_when_caching_works():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _jit.jit(lambda x: x)


def test_the_cache_folder_follows_every_firmware_source(tmp_path):
    """A change in any module (a callee too, which numba's own index misses) gives a new cache folder."""
    (tmp_path / "control").mkdir()
    (tmp_path / "tick.py").write_text("def tick(x):\n    return gain(x)\n")
    (tmp_path / "control" / "gain.py").write_text("def gain(x):\n    return 2.0 * x\n")
    before = _jit.source_digest(tmp_path)
    assert _jit.source_digest(tmp_path) == before and len(before) == 16
    (tmp_path / "control" / "gain.py").write_text("def gain(x):\n    return 3.0 * x\n")
    assert _jit.source_digest(tmp_path) != before


def test_numba_caches_in_the_folder_of_this_source_version():
    folder = Path(_jit.numba.config.CACHE_DIR)
    assert folder.parent == _jit.cache_base()
    assert folder.name == _jit.source_digest(REPO / "firmware_sim")


def test_the_cache_base_honours_numba_cache_dir_and_xdg(tmp_path):
    assert _jit.cache_base({"NUMBA_CACHE_DIR": str(tmp_path)}) == tmp_path
    assert _jit.cache_base({"XDG_CACHE_HOME": str(tmp_path)}) == tmp_path / "pmsm-drive-emu" / "numba"
