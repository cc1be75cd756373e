"""Compare the metrics of two ``pmsm-host run/analyze --json`` outputs (the container lane's check).

``python docker/compare_metrics.py GOT WANT [--rel R] [--abs A] [--ignore KEY ...] [--label TEXT]``

GOT and WANT are files holding a command's stdout; the last line is its JSON object
(``{"scenario", "controller", "metrics": {...}}``). Both must name the same scenario and controller and
have the same metric keys; a metric that is null in one must be null in the other; every other value must
satisfy ``|got - want| <= max(rel * |want|, abs)``. ``--rel 0 --abs 0`` asks for exact equality. Prints one
line per metric that differs and a summary; exits 0 when they agree, 1 when not, 2 on unreadable input.
Standard library only, so it runs with any Python 3.11.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path


def last_json(path: Path) -> dict:
    """The JSON object on the last non-empty line of ``path``.

    :raises ValueError: if the file is empty or that line is not a JSON object with ``metrics``.
    """
    lines = [line for line in path.read_text().splitlines() if line.strip()]
    if not lines:
        raise ValueError(f"{path}: empty")
    obj = json.loads(lines[-1])
    if not isinstance(obj, dict) or not isinstance(obj.get("metrics"), dict):
        raise ValueError(f"{path}: last line is not a metrics object: {lines[-1][:120]}")
    return obj


def differences(got: dict, want: dict, rel: float, abs_: float, ignore: frozenset[str] = frozenset()) -> list[str]:
    """What differs between two metrics objects, one sentence each (empty when they agree)."""
    out = []
    for field in ("scenario", "controller"):
        if got.get(field) != want.get(field):
            out.append(f"{field}: {got.get(field)!r} != {want.get(field)!r}")
    g, w = got["metrics"], want["metrics"]
    if list(g) != list(w):
        out.append(f"metric keys differ: {sorted(set(g) ^ set(w))}")
    for key in w:
        if key in ignore or key not in g:
            continue
        a, b = g[key], w[key]
        if a is None or b is None:
            if (a is None) != (b is None):
                out.append(f"{key}: {a!r} vs {b!r} (null in one only)")
            continue
        if not (math.isfinite(a) and math.isfinite(b)):
            if not (a == b or (math.isnan(a) and math.isnan(b))):
                out.append(f"{key}: {a!r} vs {b!r}")
            continue
        if abs(a - b) > max(rel * abs(b), abs_):
            out.append(f"{key}: {a!r} vs {b!r} (diff {a - b:.3g})")
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("got", type=Path)
    parser.add_argument("want", type=Path)
    parser.add_argument("--rel", type=float, default=0.0, help="relative tolerance (default 0: exact)")
    parser.add_argument("--abs", type=float, default=0.0, dest="abs_", help="absolute tolerance (default 0)")
    parser.add_argument("--ignore", action="append", default=[], metavar="KEY", help="metric left out (repeatable)")
    parser.add_argument("--label", default="metrics", help="what is compared, for the printed lines")
    args = parser.parse_args(argv)
    try:
        got, want = last_json(args.got), last_json(args.want)
    except (OSError, ValueError) as exc:  # json.JSONDecodeError is a ValueError
        print(f"compare_metrics: {exc}", file=sys.stderr)
        return 2
    diffs = differences(got, want, args.rel, args.abs_, frozenset(args.ignore))
    compared = [k for k in want["metrics"] if k not in args.ignore]
    how = "exactly" if args.rel == 0 and args.abs_ == 0 else f"within rel {args.rel:g} / abs {args.abs_:g}"
    for line in diffs:
        print(f"    {args.label}: {line}")
    verdict = "equal" if not diffs else "DIFFERENT"
    left_out = f", left out: {', '.join(args.ignore)}" if args.ignore else ""
    print(f"    {args.label}: {len(compared)} metrics {verdict} {how}{left_out}")
    return 0 if not diffs else 1


if __name__ == "__main__":
    sys.exit(main())
