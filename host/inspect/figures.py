"""PNG figures of an inspection: bus load over time, period histograms, the state timeline over speed.

matplotlib is imported inside :func:`write_figures` only, so the JSON path never pays for it. A figure
without data is not drawn; :func:`write_figures` returns why, per figure.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from host.inspect.inspector import Inspection

__all__ = ["FIGURES", "write_figures"]

FIGURES = ("bus_load.png", "periods.png", "timeline.png")
_MAX_HISTOGRAMS = 16


def _bus_load(plt, report: dict, path: Path) -> str | None:
    bl = report["bus_load"]
    if not bl["judged"] or not bl.get("series", {}).get("t"):
        return bl.get("reason") or "no load series"
    s = bl["series"]
    fig, ax = plt.subplots(figsize=(9, 3.5))
    ax.step(s["t"], np.array(s["worst_case"]) * 100, where="post", label="worst-case stuffing")
    ax.step(s["t"], np.array(s["actual"]) * 100, where="post", label="actual stuffing")
    ax.axhline(bl["mean"]["worst_case"] * 100, ls="--", lw=0.8, color="C0", label="mean (worst case)")
    ax.axhline(100, color="k", lw=0.8)
    ax.set(xlabel="time since first frame (s)", ylabel=f"load of {bl['bitrate']} bit/s (%)",
           title=f"bus load ({bl['step_s'] * 1e3:g} ms bins; peak over {bl['window_s'] * 1e3:g} ms windows)")
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return None


def _periods(plt, ins: Inspection, report: dict, path: Path) -> str | None:
    rows = [(m, ins.timing[k]) for m, k in zip(report["messages"], sorted(ins.timing), strict=True)
            if ins.timing[k].periods.count >= 2]
    rows.sort(key=lambda r: (r[0]["cycle_ms"] is None, r[0]["id"]))
    rows = rows[:_MAX_HISTOGRAMS]
    if not rows:
        return "no identifier has two or more periods"
    cols = min(4, len(rows))
    nrows = (len(rows) + cols - 1) // cols
    fig, axes = plt.subplots(nrows, cols, figsize=(3.2 * cols, 2.4 * nrows), squeeze=False)
    for ax in axes.flat[len(rows):]:
        ax.set_visible(False)
    for ax, (m, timing) in zip(axes.flat, rows, strict=False):
        values, counts = timing.periods.histogram()
        ms = values * 1e3
        width = max((ms.max() - ms.min()) / 60, 0.01 * (m["cycle_ms"] or ms.max() or 1.0))
        ax.bar(ms, counts, width=width, color="C0", zorder=3)
        if m["cycle_ms"]:
            ax.axvline(m["cycle_ms"], color="k", lw=0.8)
            ax.axvspan(m["cycle_ms"] - m["tolerance_ms"], m["cycle_ms"] + m["tolerance_ms"], color="C2", alpha=0.2)
        name = (m["name"] or m["id"]) + (f"@{m['node']}" if m["node"] is not None else "")
        ax.set_title(f"{name}: {m['late']} late", fontsize=8)
        ax.set_yscale("log")
        ax.tick_params(labelsize=7)
        ax.set_xlabel("period (ms)", fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return None


def _timeline(plt, ins: Inspection, report: dict, path: Path) -> str | None:
    tl = report["timeline"]
    if not tl["judged"]:
        return tl["reason"]
    t0 = ins.first_t or 0.0
    speed_t = np.array(ins.speed.t) - t0
    states = [e for e in tl["events"] if e["kind"] == "state"]
    if speed_t.size == 0 and not states:
        return "no speed telemetry and no state change in the log"
    fig, ax = plt.subplots(figsize=(9, 3.8))
    if speed_t.size:
        ax.plot(speed_t, ins.speed.v, lw=0.9, color="k", label="speed")
    end = report["log"]["duration_s"] or 0.0
    names = sorted({e["state"] for e in states})
    colours = {n: f"C{i % 10}" for i, n in enumerate(names)}
    for i, e in enumerate(states):
        stop = states[i + 1]["t"] if i + 1 < len(states) else end
        ax.axvspan(e["t"], max(stop, e["t"]), color=colours[e["state"]], alpha=0.18, lw=0)
    for n in names:
        ax.plot([], [], color=colours[n], alpha=0.5, lw=6, label=n)
    for e in tl["events"]:
        if e["kind"] in ("fault", "emergency"):
            ax.axvline(e["t"], color="r", lw=1.0, ls="--")
            ax.annotate(e.get("fault") or e.get("code_hex", ""), (e["t"], 1.0), xycoords=("data", "axes fraction"),
                        fontsize=7, color="r", rotation=90, va="top")
    ax.set(xlabel="time since first frame (s)", ylabel="speed (rad/s)", title="drive states over the speed trace")
    ax.legend(loc="best", fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return None


def write_figures(ins: Inspection, report: dict, out: Path) -> dict[str, str | None]:
    """Draw the figures into ``out``; returns, per file name, None (written) or why it was not drawn."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    return {
        FIGURES[0]: _bus_load(plt, report, out / FIGURES[0]),
        FIGURES[1]: _periods(plt, ins, report, out / FIGURES[1]),
        FIGURES[2]: _timeline(plt, ins, report, out / FIGURES[2]),
    }
