"""The public API: ``__all__`` of firmware_sim, host and host.testing resolves, is typed, and docs/api.md is current."""

from __future__ import annotations

import enum
import importlib
import inspect
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("firmware_sim", "host", "host.testing")


@pytest.mark.parametrize("package", PACKAGES)
def test_every_public_name_resolves_and_is_typed(package):
    module = importlib.import_module(package)
    exports = getattr(module, "_EXPORTS", None)
    if exports is not None:
        assert set(module.__all__) == set(exports)
    for name in module.__all__:
        obj = getattr(module, name)
        if not callable(obj) or (inspect.isclass(obj) and issubclass(obj, enum.Enum)):
            continue
        assert obj.__doc__, f"{package}.{name} has no docstring"
        target = obj.__init__ if inspect.isclass(obj) and "__init__" in vars(obj) else obj
        try:
            sig = inspect.signature(target)
        except (TypeError, ValueError):
            continue
        untyped = [p.name for p in sig.parameters.values() if p.name not in ("self", "cls")
                   and p.annotation is inspect.Parameter.empty and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)]
        assert untyped == [], f"{package}.{name}: parameters without type hints: {untyped}"


def test_unknown_public_name_is_an_attribute_error():
    import firmware_sim

    with pytest.raises(AttributeError, match="no attribute 'Nope'"):
        _ = firmware_sim.Nope


def test_importing_the_packages_does_not_compile_the_drive():
    code = "import firmware_sim, host, sys; print('numba' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=REPO)
    assert out.stdout.strip() == "False"


def test_api_reference_is_current():
    proc = subprocess.run([sys.executable, str(REPO / "docs" / "gen_api.py"), "--check"], capture_output=True,
                          text=True, cwd=REPO)
    assert proc.returncode == 0, proc.stderr + " (run: python docs/gen_api.py)"


def test_api_reference_covers_every_public_name():
    text = (REPO / "docs" / "api.md").read_text()
    for package in PACKAGES:
        for name in importlib.import_module(package).__all__:
            assert f"`{package}.{name}" in text, f"{package}.{name} missing from docs/api.md"


def test_host_help_does_not_compile_the_drive():
    """``pmsm-host --help`` builds every subcommand's parser; none of them may import numba or matplotlib
    (issue 12 target 4: start-up <= 0.3 s)."""
    code = ("import sys\nfrom host.cli.main import main\ntry:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
            "print(sorted(m for m in ('numba', 'matplotlib') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=REPO)
    assert out.stdout.strip().splitlines()[-1] == "[]"
