"""The scenarios shipped with the package, and finding a scenario by file or by name.

``scenarios/`` at the top of the repository is the single source; ``host/scenario_files`` links to it
so that an installed package (``pip install .``) carries the files too. A command takes either a
path (``scenarios/case2_step.toml``, ``./my.toml``) or the name of a shipped one (``case2_step``).
"""

from __future__ import annotations

import tomllib
from pathlib import Path

from host.errors import ScenarioError

_PACKAGED = Path(__file__).resolve().parent / "scenario_files"


def packaged_scenario_dir() -> Path:
    """Folder of the scenarios shipped with the package."""
    return _PACKAGED


def packaged_scenario_names() -> list[str]:
    """Names (file stems) of the shipped scenarios, sorted."""
    return sorted(p.stem for p in _PACKAGED.glob("*.toml"))


def find_scenario(text: str | Path) -> Path:
    """The scenario file ``text`` names: an existing path, else a shipped scenario of that name.

    Raises ScenarioError naming the known scenarios when neither exists.
    """
    path = Path(text)
    if path.is_file():
        return path
    name = str(text)
    is_name = "/" not in name and "\\" not in name and path.suffix in ("", ".toml")
    if is_name:
        shipped = _PACKAGED / f"{path.stem}.toml"
        if shipped.is_file():
            return shipped
        raise ScenarioError(text, None, "no such file, and no shipped scenario of that name (known: "
                            f"{', '.join(packaged_scenario_names())}; `pmsm-host scenarios` lists them)")
    raise ScenarioError(text, None, "no such file")


def describe(path: Path) -> tuple[str, str]:
    """(name, first line of the description) of a scenario file, without validating all of it."""
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError, RecursionError):
        return path.stem, "(unreadable)"
    description = str(raw.get("description", "")).strip().splitlines()
    return str(raw.get("name", path.stem)), description[0] if description else ""
