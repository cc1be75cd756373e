"""``pmsm-host scenarios``: list the scenarios shipped with the package, with their descriptions."""

from __future__ import annotations

import argparse
import json


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("scenarios", help="list the shipped scenarios (usable by name, e.g. `simulate case2_step`)",
                       description=__doc__)
    p.add_argument("--json", action="store_true", help="print one JSON object {name: {path, description}}")
    p.set_defaults(func=_do_scenarios)


def _do_scenarios(args: argparse.Namespace) -> int:
    from host.scenario_library import describe, packaged_scenario_dir

    paths = sorted(packaged_scenario_dir().glob("*.toml"))
    rows = [(p.stem, *describe(p)) for p in paths]
    if args.json:
        print(json.dumps({stem: {"path": str(p), "name": name, "description": text}
                          for p, (stem, name, text) in zip(paths, rows, strict=True)}))
        return 0
    width = max((len(stem) for stem, _, _ in rows), default=0)
    for stem, _, text in rows:
        print(f"{stem:<{width}}  {text}")
    print(f"({len(rows)} scenarios in {packaged_scenario_dir()})")
    return 0
