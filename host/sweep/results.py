"""A sweep's results: the row table (CSV), the spec a run must meet, summary.json and report.md.

Numbers are written with ``repr`` (the shortest text that reads back as the same float), so a row read
from ``rows.csv`` compares bit for bit with a re-run (``pmsm-host simulate --from-sweep``). There is no
Parquet copy: pyarrow is not a dependency here, and a 1000-plant × 5-controller table is 1.3 MB of CSV
that numpy, pandas and spreadsheets read as is; ~40 MB of pyarrow would not pay for that.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from host.analysis.metrics import METRIC_KEYS
from host.errors import HostError
from host.scenario import Scenario

HEAD_COLUMNS: tuple[str, ...] = ("run", "controller", "plant")
TAIL_COLUMNS: tuple[str, ...] = ("status", "fault", "error")
INT_COLUMNS: frozenset[str] = frozenset({"run", "plant", "noise_seed", "encoder_counts", "adc_bits",
                                         "speed_loop_divider"})


def columns(keys: Sequence[str]) -> tuple[str, ...]:
    """Column order of rows.csv for a sweep varying ``keys``."""
    inputs = tuple(dict.fromkeys([*keys, "noise_seed"]))
    return (*HEAD_COLUMNS, *inputs, *METRIC_KEYS, *TAIL_COLUMNS)


def _text(value: object) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value)
    return str(value)


class RowWriter:
    """Appends rows to ``rows.partial.csv`` as they arrive (nothing lost if the sweep stops), then writes
    ``rows.csv`` sorted by run on :meth:`finish`: if the rows came in run order (the local engine's
    batches do), the partial file already is that file and is renamed; otherwise (a Dask cluster returns
    batches as they finish) it is written again in order."""

    def __init__(self, out: Path, cols: Sequence[str]) -> None:
        self.cols = tuple(cols)
        self.partial = out / "rows.partial.csv"
        self.final = out / "rows.csv"
        self._fh = self.partial.open("w", newline="", encoding="utf-8")
        self._w = csv.writer(self._fh)
        self._w.writerow(self.cols)
        self.rows: dict[int, tuple[Any, ...]] = {}
        self._last_run = -1
        self._in_order = True

    def add(self, rows: Iterable[Mapping[str, Any]]) -> None:
        for row in rows:
            values = tuple(row.get(c) for c in self.cols)
            run = int(row["run"])
            self._in_order = self._in_order and run > self._last_run
            self._last_run = max(self._last_run, run)
            self.rows[run] = values
            self._w.writerow([_text(v) for v in values])
        self._fh.flush()

    def finish(self) -> list[dict[str, Any]]:
        """Write rows.csv in run order, remove the partial file; returns the rows as dicts."""
        self._fh.close()
        ordered = [self.rows[k] for k in sorted(self.rows)]
        if self._in_order:  # the partial file holds exactly these lines in this order
            self.partial.replace(self.final)
        else:
            with self.final.open("w", newline="", encoding="utf-8") as fh:
                w = csv.writer(fh)
                w.writerow(self.cols)
                w.writerows([_text(v) for v in values] for values in ordered)
            self.partial.unlink()
        return [dict(zip(self.cols, values, strict=True)) for values in ordered]


def read_rows(path: Path) -> list[dict[str, Any]]:
    """rows.csv back as dicts with floats, ints and None (empty cells) restored."""
    out = []
    with path.open(newline="", encoding="utf-8") as fh:
        for raw in csv.DictReader(fh):
            row: dict[str, Any] = {}
            for key, text in raw.items():
                if key in ("controller", *TAIL_COLUMNS):
                    row[key] = text
                elif text == "":
                    row[key] = None
                elif key in INT_COLUMNS:
                    row[key] = int(text) if text.lstrip('-').isdigit() else int(float(text))
                else:
                    row[key] = float(text)
            out.append(row)
    return out


# ----------------------------------------------------------------------------------------- the spec

@dataclass(frozen=True, slots=True)
class Spec:
    """What a run must achieve to pass: no fault, and each metric at or below its limit."""

    limits: tuple[tuple[str, float], ...]
    source: str

    def passes(self, row: Mapping[str, Any]) -> bool:
        if row["status"] != "ok":
            return False
        for key, limit in self.limits:
            value = row.get(key)
            if value is None or not value <= limit:
                return False
        return True

    def describe(self) -> str:
        return ", ".join(f"{k} <= {v:g}" for k, v in self.limits) or "no fault"


def parse_spec(texts: Sequence[str]) -> dict[str, float]:
    """``METRIC<=VALUE`` options → {metric: limit}."""
    out: dict[str, float] = {}
    for text in texts:
        key, sep, value = text.partition("<=")
        key = key.strip()
        if not sep or key not in METRIC_KEYS:
            raise HostError(f"--spec {text!r}: expected METRIC<=VALUE with METRIC one of {', '.join(METRIC_KEYS)}")
        try:
            out[key] = float(value)
        except ValueError:
            raise HostError(f"--spec {text!r}: {value.strip()!r} is not a number") from None
    return out


def scenario_metrics(sc: Scenario) -> tuple[str, ...]:
    """The metrics the scenario's windows compute, in report order."""
    asked = {key for w in sc.windows for key in w.metrics}
    return tuple(k for k in METRIC_KEYS if k in asked)


def default_spec(sc: Scenario, given: Mapping[str, float]) -> Spec:
    """``--spec`` limits if any; else, per scenario metric, the loosest value the paper claims for any
    controller in this scenario (a plant passes if the controller stays as good as the paper's worst)."""
    if given:
        return Spec(tuple(given.items()), "--spec")
    limits: dict[str, float] = {}
    for claims in sc.paper.values():
        for key, value in claims.items():
            if key in scenario_metrics(sc):
                limits[key] = max(value, limits.get(key, -math.inf))
    return Spec(tuple((k, limits[k]) for k in METRIC_KEYS if k in limits),
                "the loosest value the paper claims for this scenario")


# ------------------------------------------------------------------------------------ summary, report

def _pct(values: np.ndarray, q: float) -> float:
    return float(np.percentile(values, q))


def summarise(rows: Sequence[Mapping[str, Any]], controllers: Sequence[str], keys: Sequence[str],
              metrics: Sequence[str], spec: Spec) -> dict[str, Any]:
    """Per controller: runs, pass/failure rate, counts by status, and per metric p5/p50/p95 (over the
    runs where it is defined) and the worst (largest) case with its inputs."""
    out: dict[str, Any] = {}
    for c in controllers:
        mine = [r for r in rows if r["controller"] == c]
        n = len(mine)
        passed = sum(spec.passes(r) for r in mine)
        entry: dict[str, Any] = {
            "runs": n, "pass_rate": passed / n if n else None, "failure_rate": 1 - passed / n if n else None,
            "status": {s: sum(r["status"] == s for r in mine) for s in ("ok", "fault", "diverged", "invalid")},
            "metrics": {},
        }
        for key in metrics:
            vals = [(r[key], r) for r in mine if r.get(key) is not None]
            if not vals:
                entry["metrics"][key] = None
                continue
            arr = np.array([v for v, _ in vals])
            worst_v, worst_r = max(vals, key=lambda vr: vr[0])
            entry["metrics"][key] = {
                "n": len(vals), "p5": _pct(arr, 5), "p50": _pct(arr, 50), "p95": _pct(arr, 95),
                "worst": {"value": worst_v, "run": worst_r["run"],
                          "inputs": {k: worst_r.get(k) for k in keys}},
            }
        out[c] = entry
    return out


def write_summary(path: Path, header: Mapping[str, Any], summary: Mapping[str, Any]) -> None:
    path.write_text(json.dumps({**header, "controllers": summary}, indent=2) + "\n", encoding="utf-8")


def _fmt(value: float | None) -> str:
    if value is None:
        return "–"
    return f"{value:.4g}"


def report_markdown(sc: Scenario, header: Mapping[str, Any], summary: Mapping[str, Any], spec: Spec,
                    metrics: Sequence[str], figures: Sequence[Path]) -> str:
    """report.md: which controller meets the spec for what fraction of plants, then the distributions."""
    lines = [f"# Sweep of {sc.name}", "", sc.description, "",
             f"Command: `{header['command']}`", "",
             f"{header['plants']} plants per controller ({header['inputs']}), seed {header['seed']}; "
             f"{header['rows']} runs in {header['elapsed_s']:.1f} s ({header['engine']}).", "",
             "## Which controller meets the spec for what fraction of plants", "",
             f"Spec ({spec.source}): no fault or divergence, {spec.describe()}.", "",
             "| controller | plants meeting the spec | faults | diverged | invalid |", "|---|---|---|---|---|"]
    ranked = sorted(summary.items(), key=lambda kv: -(kv[1]["pass_rate"] or 0.0))
    for c, e in ranked:
        st = e["status"]
        lines.append(f"| {c} | {100 * (e['pass_rate'] or 0):.1f} % | {st['fault']} | {st['diverged']} | "
                     f"{st['invalid']} |")
    lines += ["", "## Metric distributions (p5 / p50 / p95, worst case)", ""]
    for key in metrics:
        lines += [f"### {key}", "", "| controller | p5 | p50 | p95 | worst | worst run's inputs |",
                  "|---|---|---|---|---|---|"]
        for c, e in summary.items():
            s = e["metrics"].get(key)
            if s is None:
                lines.append(f"| {c} | – | – | – | – | |")
                continue
            inputs = ", ".join(f"{k} = {_fmt(v)}" for k, v in s["worst"]["inputs"].items())
            lines.append(f"| {c} | {_fmt(s['p5'])} | {_fmt(s['p50'])} | {_fmt(s['p95'])} | "
                         f"{_fmt(s['worst']['value'])} (run {s['worst']['run']}) | {inputs} |")
        lines.append("")
    if figures:
        lines += ["## Figures", ""]
        lines += [f"![{p.stem}]({p.as_posix()})" for p in figures]
        lines.append("")
    return "\n".join(lines)
