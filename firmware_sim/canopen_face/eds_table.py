"""The object table of docs/canopen.md, generated from the EDS (``python -m firmware_sim.canopen_face.eds_table``).

``python -m firmware_sim.canopen_face.eds_table docs/canopen.md`` rewrites the table between the
``<!-- eds-table:begin -->`` and ``<!-- eds-table:end -->`` markers; ``--check`` exits 1 if it is stale.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from canopen import objectdictionary as odm

from firmware_sim.canopen_face.objects import load_od, variables

BEGIN, END = "<!-- eds-table:begin -->", "<!-- eds-table:end -->"
TYPE_NAMES = {odm.BOOLEAN: "BOOLEAN", odm.INTEGER8: "INTEGER8", odm.INTEGER16: "INTEGER16", odm.INTEGER32: "INTEGER32",
              odm.UNSIGNED8: "UNSIGNED8", odm.UNSIGNED16: "UNSIGNED16", odm.UNSIGNED32: "UNSIGNED32",
              odm.REAL32: "REAL32", odm.VISIBLE_STRING: "VISIBLE_STRING", odm.UNSIGNED64: "UNSIGNED64"}


def _cell(text: object) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _default(var: odm.ODVariable) -> str:
    raw = getattr(var, "default_raw", None)
    if raw is None:
        return ""
    return raw.replace("$NODEID+", "$NODEID + ")


def object_table(node_id: int | None = None) -> str:
    """Markdown table of every entry of the EDS ($NODEID left symbolic)."""
    od = load_od(node_id or 1)
    rows = ["| Index | Sub | Name | Type | Access | PDO | Default | Range | Unit | Description |",
            "|---|---|---|---|---|---|---|---|---|---|"]
    for var in variables(od):
        parent = var.parent
        name = f"{parent.name}: {var.name}" if isinstance(parent, odm.ODRecord | odm.ODArray) else var.name
        rng = ""
        if var.min is not None or var.max is not None:
            rng = f"{'' if var.min is None else var.min}..{'' if var.max is None else var.max}"
        rows.append("| " + " | ".join(_cell(c) for c in (
            f"0x{var.index:04X}", var.subindex, name, TYPE_NAMES.get(var.data_type, hex(var.data_type)),
            var.access_type, "yes" if var.pdo_mappable else "", _default(var), rng, var.unit or "",
            var.description or "")) + " |")
    return "\n".join(rows) + "\n"


def render(text: str) -> str:
    """``text`` with the table between the markers regenerated."""
    if BEGIN not in text or END not in text:
        raise ValueError(f"the document has no {BEGIN} ... {END} markers")
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    return f"{head}{BEGIN}\n{object_table()}{END}{tail}"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m firmware_sim.canopen_face.eds_table", description=__doc__)
    p.add_argument("document", type=Path, help="markdown file with the table markers (docs/canopen.md)")
    p.add_argument("--check", action="store_true", help="exit 1 if the table is not up to date")
    args = p.parse_args(argv)
    try:
        text = args.document.read_text(encoding="utf-8")
        new = render(text)
    except (OSError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.check:
        if new != text:
            print(f"{args.document}: the object table is stale; regenerate it", file=sys.stderr)
            return 1
        return 0
    args.document.write_text(new, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
