"""PNG plots of runs: speed with its reference, and i_q with i_q* (what a person looks at first).

A long run is plotted from a decimated envelope (:class:`host.series_io.PlotEnvelope`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np


def plot_runs(runs: Sequence[tuple[str, Mapping[str, np.ndarray]]], path: Path, title: str,
              zoom: tuple[float, float] | None = None) -> Path:
    """Plot speed (rad/s) and i_q (A) of one or more labelled runs over time; writes ``path``.

    With ``zoom`` = (t0, t1) a second column shows that interval enlarged (an event).
    """
    # here, not at import: `pmsm-host --help` must not pay for matplotlib; a Figure with the Agg canvas,
    # not pyplot (no global figure registry, and pyplot's import is the slower part of a first plot)
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    cols = 2 if zoom else 1
    fig = Figure(figsize=(7 * cols, 8))
    FigureCanvasAgg(fig)
    axes = fig.subplots(3, cols, sharex="col", squeeze=False)
    for c in range(cols):
        ax_w, ax_i, ax_t = axes[0, c], axes[1, c], axes[2, c]
        for k, (label, s) in enumerate(runs):
            t = s["t"]
            sel = slice(None) if c == 0 else (t >= zoom[0]) & (t <= zoom[1])  # type: ignore[index]
            if k == 0:
                ax_w.plot(t[sel], s["omega_ref"][sel], "k--", lw=1, label="reference ω*")
            ax_w.plot(t[sel], s["omega"][sel], lw=1.2, label=label)
            line = ax_i.plot(t[sel], s["i_q"][sel], lw=1, label=f"{label} i_q")[0]
            ax_i.plot(t[sel], s["i_q_ref"][sel], lw=0.8, ls=":", color=line.get_color())
            ax_t.plot(t[sel], s["T_e"][sel], lw=1, color=line.get_color(), label=f"{label} T_e")
            if k == 0:
                ax_t.plot(t[sel], s["T_L"][sel], "k--", lw=1, label="load T_L")
        ax_w.set_ylabel("speed ω (rad/s)")
        ax_i.set_ylabel("q current (A)\n(dotted: i_q*)")
        ax_t.set_ylabel("torque (N·m)")
        ax_t.set_xlabel("time (s)")
        for ax in (ax_w, ax_i, ax_t):
            ax.grid(True, alpha=0.3)
        ax_w.legend(fontsize=8, loc="best")
        ax_t.legend(fontsize=7, loc="best")
        if c == 1:
            ax_w.set_title(f"zoom {zoom[0]:g}-{zoom[1]:g} s", fontsize=10)  # type: ignore[index]
    fig.suptitle(title)
    fig.subplots_adjust(left=0.11 / cols, right=1 - 0.02 / cols, bottom=0.07, top=0.93, hspace=0.12,
                        wspace=0.18)  # fixed margins: tight_layout would render the figure twice
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    return path
