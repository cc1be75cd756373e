"""Sweep figures (PNG): ECDF of each metric per controller, each metric against each varied input, and a
pass/fail map over the first two grid keys. matplotlib is imported only when figures are drawn."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from host.sweep.results import Spec


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def draw_figures(out: Path, rows: Sequence[Mapping[str, Any]], controllers: Sequence[str], keys: Sequence[str],
                 grid_keys: Sequence[str], metrics: Sequence[str], spec: Spec) -> list[Path]:
    """Draw every figure into out/figures; returns the paths relative to ``out``."""
    plt = _pyplot()
    fig_dir = out / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    paths: list[Path] = []

    def save(fig, name: str) -> None:
        fig.tight_layout()
        fig.savefig(fig_dir / name, dpi=90)
        plt.close(fig)
        paths.append(Path("figures") / name)

    by_c = {c: [r for r in rows if r["controller"] == c] for c in controllers}
    for key in metrics:
        fig, ax = plt.subplots(figsize=(6, 4))
        for c, mine in by_c.items():
            v = np.sort([r[key] for r in mine if r.get(key) is not None])
            if v.size:
                ax.step(v, np.arange(1, v.size + 1) / len(mine), where="post", label=c)
        limit = dict(spec.limits).get(key)
        if limit is not None:
            ax.axvline(limit, color="k", ls="--", lw=1, label="spec")
        ax.set_xlabel(key)
        ax.set_ylabel("fraction of plants")
        ax.set_title(f"ECDF of {key}")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
        save(fig, f"ecdf_{key}.png")
        for inp in keys:
            fig, ax = plt.subplots(figsize=(6, 4))
            for c, mine in by_c.items():
                pts = [(r[inp], r[key]) for r in mine if r.get(key) is not None and r.get(inp) is not None]
                if pts:
                    x, y = zip(*pts, strict=True)
                    ax.plot(x, y, ".", ms=3, alpha=0.6, label=c)
            ax.set_xlabel(inp)
            ax.set_ylabel(key)
            ax.set_title(f"{key} against {inp}")
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=8, markerscale=3)
            save(fig, f"{key}_vs_{inp}.png")
    if grid_keys:
        gx = grid_keys[0]
        gy = grid_keys[1] if len(grid_keys) > 1 else None
        fig, axes = plt.subplots(1, len(controllers), figsize=(3.2 * len(controllers), 3.2), squeeze=False)
        for ax, (c, mine) in zip(axes[0], by_c.items(), strict=True):
            xs = sorted({r[gx] for r in mine})
            ys = sorted({r[gy] for r in mine}) if gy else [0.0]
            frac = np.full((len(ys), len(xs)), np.nan)
            for i, yv in enumerate(ys):
                for j, xv in enumerate(xs):
                    cell = [r for r in mine if r[gx] == xv and (gy is None or r[gy] == yv)]
                    if cell:
                        frac[i, j] = np.mean([spec.passes(r) for r in cell])
            ax.imshow(frac, origin="lower", vmin=0, vmax=1, cmap="RdYlGn", aspect="auto")
            ax.set_xticks(range(len(xs)), [f"{v:g}" for v in xs], fontsize=7)
            ax.set_yticks(range(len(ys)), [f"{v:g}" for v in ys] if gy else [""], fontsize=7)
            ax.set_xlabel(gx)
            if gy:
                ax.set_ylabel(gy)
            ax.set_title(c, fontsize=9)
        fig.suptitle("fraction of runs meeting the spec (green = all)")
        save(fig, "pass_fail_map.png")
    return paths
