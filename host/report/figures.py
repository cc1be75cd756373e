"""PNG counterparts of the paper's Figs. 5-9: speed and i_q of the compared controllers.

Figs. 5-8 have two rows (speed, i_q) and two columns (whole run, zoom on the event); Fig. 9 has one
row per disturbance profile (a-d) with the whole run, a speed zoom and an i_q zoom. The speed is the
true rotor speed (in Case 6(4) the controller sees it with noise).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

FIGURE_CONTROLLERS: tuple[str, ...] = ("pi-paper", "ptsmc", "ptasmsc-v2", "pi")
"""Controllers drawn: the paper's three, and our fair PI (thin, grey)."""

STYLE: Mapping[str, dict[str, object]] = {
    "pi-paper": {"color": "tab:red", "lw": 1.4, "label": "Conv. PI (pi-paper)"},
    "ptsmc": {"color": "tab:blue", "lw": 1.4, "label": "Standard PTSMC"},
    "ptasmsc-v2": {"color": "tab:green", "lw": 1.6, "label": "Proposed PTASMSC (V2)"},
    "pi": {"color": "0.55", "lw": 1.0, "ls": "-.", "label": "fair PI (ours, anti-windup)"},
    "ptasmsc-v1": {"color": "tab:purple", "lw": 1.0, "ls": ":", "label": "PTASMSC V1"},
}


@dataclass(frozen=True, slots=True)
class Panel:
    """One case in a figure: the case, its zoom window (s) and a short title."""

    case: str
    zoom: tuple[float, float]
    title: str


@dataclass(frozen=True, slots=True)
class FigureSpec:
    """One output PNG."""

    name: str
    title: str
    panels: tuple[Panel, ...]


FIGURES: tuple[FigureSpec, ...] = (
    FigureSpec("fig5_case2_step", "Fig. 5 counterpart — Case 2: 200 rad/s step at t = 0, no load",
               (Panel("case2_step", (0.0, 0.05), "start-up"),)),
    FigureSpec("fig6_case3_reversal", "Fig. 6 counterpart — Case 3: +250 → −250 rad/s at 0.4 s, no load",
               (Panel("case3_reversal", (0.39, 0.48), "reversal"),)),
    FigureSpec("fig7_case4_load_step", "Fig. 7 counterpart — Case 4: 250 rad/s, 5 N·m load step at 0.4 s",
               (Panel("case4_load_step", (0.398, 0.44), "load step"),)),
    FigureSpec("fig8_case5_multistep", "Fig. 8 counterpart — Case 5: 50 → 200 (0.26 s) → 100 rad/s (0.52 s)",
               (Panel("case5_multistep", (0.255, 0.31), "step 50 → 200 rad/s"),)),
    FigureSpec("fig9_case6_disturbances", "Fig. 9 counterpart — Case 6: 200 rad/s under four disturbance profiles",
               (Panel("case6a_step_load", (0.398, 0.44), "(a) 5 N·m step load at 0.4 s"),
                Panel("case6b_sine_load", (0.6, 0.8), "(b) T_L = 3 + 2 sin(10πt) N·m from 0.4 s"),
                Panel("case6c_cogging", (0.5, 0.505), "(c) cogging 6th + 12th harmonic"),
                Panel("case6d_noise_shift", (0.29, 0.35), "(d) noise σ² = 1.5; R_s ×2, J ×1.5 at 0.3 s"))),
)
"""Every figure, its cases and zoom windows."""


def zooms_for(case: str) -> tuple[tuple[float, float], ...]:
    """Zoom windows of a case (kept at the full sample rate by the runner)."""
    return tuple(p.zoom for f in FIGURES for p in f.panels if p.case == case)


def figure_cases() -> set[str]:
    """Cases that appear in some figure."""
    return {p.case for f in FIGURES for p in f.panels}


Series = Mapping[str, np.ndarray]


def _sel(s: Series, t0: float | None = None, t1: float | None = None) -> np.ndarray:
    t = s["t"]
    if t0 is None:
        return np.ones(t.size, dtype=bool)
    return (t >= t0) & (t <= t1)


def _plot(ax, runs: Sequence[tuple[str, Series]], key: str, t0: float | None = None, t1: float | None = None
          ) -> None:
    """Plot signal ``key`` (omega or i_q) of every run, with the speed reference for omega."""
    for k, (ctrl, s) in enumerate(runs):
        sel = _sel(s, t0, t1)
        if key == "omega" and k == 0:
            ax.plot(s["t"][sel], s["omega_ref"][sel], "k--", lw=1.0, label="reference ω*")
        ax.plot(s["t"][sel], s[key][sel], **STYLE.get(ctrl, {"label": ctrl}))
    ax.grid(True, alpha=0.3)
    ax.ticklabel_format(axis="y", useOffset=False)
    if t0 is not None:
        ax.set_xlim(t0, t1)
    ax.set_ylabel("speed ω (rad/s)" if key == "omega" else "q-axis current i_q (A)")
    ax.set_xlabel("time (s)")


def _zoom_ylim(ax, runs, key: str, t0: float, t1: float, pad: float = 0.08) -> None:
    """y-limits from the data inside the zoom window (the reference included)."""
    vals = []
    for _, s in runs:
        sel = _sel(s, t0, t1)
        vals.append(s[key][sel])
        if key == "omega":
            vals.append(s["omega_ref"][sel])
    v = np.concatenate(vals) if vals else np.zeros(1)
    lo, hi = float(np.min(v)), float(np.max(v))
    span = max(hi - lo, 1e-3)
    ax.set_ylim(lo - pad * span, hi + pad * span)


def _runs_for(series: Mapping[tuple[str, str], Series], case: str) -> list[tuple[str, Series]]:
    # draw the fair PI first (underneath), then the paper's three
    order = ("pi", "pi-paper", "ptsmc", "ptasmsc-v2", "ptasmsc-v1")
    return [(c, series[(case, c)]) for c in order if (case, c) in series]


def draw_figure(spec: FigureSpec, series: Mapping[tuple[str, str], Series], path: Path) -> Path | None:
    """Draw one figure from {(case, controller): series}; None if none of its cases ran."""
    panels = [p for p in spec.panels if _runs_for(series, p.case)]
    if not panels:
        return None
    if len(spec.panels) == 1:
        p = panels[0]
        runs = _runs_for(series, p.case)
        fig, axes = plt.subplots(2, 2, figsize=(13, 7.5))
        for r, key in enumerate(("omega", "i_q")):
            _plot(axes[r, 0], runs, key)
            _plot(axes[r, 1], runs, key, *p.zoom)
            _zoom_ylim(axes[r, 1], runs, key, *p.zoom)
        z = f"zoom {p.zoom[0]:g}-{p.zoom[1]:g} s"
        axes[0, 0].set_title("(a) speed, whole run", fontsize=10)
        axes[1, 0].set_title("(b) q-axis current, whole run", fontsize=10)
        axes[0, 1].set_title(f"(a) speed, {z} ({p.title})", fontsize=10)
        axes[1, 1].set_title(f"(b) q-axis current, {z}", fontsize=10)
    else:
        fig, axes = plt.subplots(len(panels), 3, figsize=(16, 3.3 * len(panels) + 0.8), squeeze=False)
        for r, p in enumerate(panels):
            runs = _runs_for(series, p.case)
            ax_full, ax_zw, ax_zi = axes[r]
            _plot(ax_full, runs, "omega")
            _plot(ax_zw, runs, "omega", *p.zoom)
            _plot(ax_zi, runs, "i_q", *p.zoom)
            _zoom_ylim(ax_zw, runs, "omega", *p.zoom)
            _zoom_ylim(ax_zi, runs, "i_q", *p.zoom)
            z = f"zoom {p.zoom[0]:g}-{p.zoom[1]:g} s"
            ax_full.set_title(f"{p.title}: speed, whole run", fontsize=10)
            ax_zw.set_title(f"speed, {z}", fontsize=10)
            ax_zi.set_title(f"q-axis current, {z}", fontsize=10)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.suptitle(spec.title, fontsize=12)
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=9, frameon=False)
    fig.tight_layout(rect=(0, 0.045, 1, 0.97))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def draw_all(series: Mapping[tuple[str, str], Series], out_dir: Path) -> list[Path]:
    """Every figure whose cases ran; returns the written paths."""
    written = []
    for spec in FIGURES:
        p = draw_figure(spec, series, out_dir / f"{spec.name}.png")
        if p is not None:
            written.append(p)
    return written
