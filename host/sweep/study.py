"""The committed robustness study (docs/robustness/): the five base controllers around Case 2 and Case 4.

    .venv/bin/python -m host.sweep.study [--runs 1000] [--out docs/robustness] [--jobs 2]

Each case is a Monte Carlo sweep over the true plant (J 0.5-1.5×, R_s 0.5-2×, psi_f 0.8-1.2×, uniform;
the firmware keeps the nominal model) with the same plants for every controller. The spec a plant must
meet: Case 2, the paper's PTSMC row of Table 5 (overshoot <= 1.22 %, settling <= 0.06 s); Case 4, a speed
drop of at most 2 % of the 250 rad/s reference (5 rad/s) and a recovery within the paper's PI figure
(0.045 s) -- the paper's PTSMC drop (0.6 rad/s) is below what a feedback loop with this drive's delay can
reach (scenarios/case4_load_step.toml). Writes one sweep folder per case and report.md linking them.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

import numpy as np

from host.sweep import run_sweep
from host.sweep.space import Space

REPO = Path(__file__).resolve().parents[2]
CONTROLLERS = ("pi-paper", "pi", "ptsmc", "ptasmsc-v1", "ptasmsc-v2")
VARY = ("J=uniform:0.5:1.5", "R_s=uniform:0.5:2", "psi_f=uniform:0.8:1.2")
CASES: dict[str, tuple[str, dict[str, float]]] = {
    "case2_step": ("Case 2 (200 rad/s step, no load)", {"overshoot_pct": 1.22, "settling_time_s": 0.06}),
    "case4_load_step": ("Case 4 (250 rad/s, 5 N·m load step at 0.4 s)",
                        {"speed_drop_rad_s": 5.0, "recovery_time_s": 0.045}),
}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m host.sweep.study", description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=1000, help="plants per case (default 1000)")
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--out", type=Path, default=REPO / "docs" / "robustness")
    ap.add_argument("--jobs", type=int, default=2, help="lanes (threads that each run whole batches)")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    given = argv if argv is not None else sys.argv[1:]
    command = shlex.join(["python", "-m", "host.sweep.study", *(a for a in given if a != "--no-progress")])
    lines = ["# Robustness of the five base controllers around Case 2 and Case 4", "",
             f"Regenerate with `.venv/bin/{command}` (writes this folder).", "",
             f"Each case: {args.runs} plants drawn uniformly, J 0.5–1.5×, R_s 0.5–2×, psi_f 0.8–1.2× of Table 2 "
             f"(seed {args.seed}); the firmware keeps the nominal model and its tuning, so this is the "
             "mismatch the paper's Case 6(4) shows with one plant. Every controller runs the same plants. "
             "A plant passes if the run does not fault and meets the case's spec (below; "
             "host/sweep/study.py says where each limit comes from).", ""]
    space = Space.from_options(list(VARY), [], args.runs, args.seed)
    for name, (title, spec) in CASES.items():
        out = args.out / name
        res = run_sweep(REPO / "scenarios" / f"{name}.toml", CONTROLLERS, space, out, spec_limits=spec,
                        jobs=args.jobs, batch_size=16, progress=not args.no_progress, command=command)
        lines += [f"## {title}", "", f"Spec: no fault, {res.spec.describe()}. "
                  f"{len(res.rows)} runs in {res.elapsed_s:.0f} s. Full tables and figures: "
                  f"[{name}/report.md]({name}/report.md).", "",
                  "| controller | plants meeting the spec | " + " | ".join(f"{k} p50 / p95 / worst" for k in spec)
                  + " |", "|---|---|" + "---|" * len(spec)]
        for c, e in res.summary.items():
            cells = []
            for k in spec:
                s = e["metrics"].get(k)
                cells.append("–" if s is None else f"{s['p50']:.3g} / {s['p95']:.3g} / {s['worst']['value']:.3g}")
            lines.append(f"| {c} | {100 * e['pass_rate']:.1f} % | " + " | ".join(cells) + " |")
        lines += ["", "Where they fail (median of each input over the plants that miss the spec, against the "
                  "median over all plants):", ""]
        keys = [k for k, _ in space.vary]
        for c in CONTROLLERS:
            mine = [r for r in res.rows if r["controller"] == c]
            failed = [r for r in mine if not res.spec.passes(r)]
            if not failed or len(failed) == len(mine):
                lines.append(f"- {c}: {'none fail' if not failed else 'every plant fails'}")
                continue
            cells = ", ".join(f"{k} {np.median([r[k] for r in failed]):.2f} (all {np.median([r[k] for r in mine]):.2f})"
                              for k in keys)
            lines.append(f"- {c}: {len(failed)} plants; {cells}")
        lines += ["", *(f"![{k}]({name}/figures/ecdf_{k}.png)" for k in spec), ""]
        print(f"{name}: " + ", ".join(f"{c} {100 * e['pass_rate']:.1f} %" for c, e in res.summary.items()))
    (args.out / "report.md").write_text("\n".join(lines), encoding="utf-8")
    print(f"wrote {args.out / 'report.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
