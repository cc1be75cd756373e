"""Plant accuracy figures (issue 12, target 1): every report metric of a plant against RK4 × 32.

    .venv/bin/python benchmarks/bench_plant_accuracy.py [--plants exact:1 rk4:4 rk4:1] [--adc 12 0] [--json]

For each plant (integrator:steps per tick) and ADC setting (bits; 0 = ideal), runs every scenario
with every controller (the report's base runs), compares each metric with the same run on an RK4 ×
32 plant and prints, per metric, the largest relative deviation and where it is. The step-metric
bound of tests/test_plant_accuracy.py is 0.5 %, the ripple one 5 %; with the 12-bit ADC the
steady ripples are quantisation limit cycles (see that test's docstring). Prints figures; checks
nothing.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
RIPPLE = {"iq_ripple_pp_a", "iq_thd_pct", "speed_ripple_pp_rad_s", "torque_ripple_pct", "tracking_std_rad_s",
          "phase_lag_deg"}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--plants", nargs="+", default=["exact:1", "rk4:4"], help="integrator:steps (default "
                        "exact:1 rk4:4)")
    parser.add_argument("--adc", nargs="+", type=int, default=[12, 0], help="ADC bits (default 12 0)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()
    from firmware_sim.config import CONTROLLER_NAMES
    from host.scenario import load_scenario, scenario_paths
    from host.simulate import simulate

    scenarios = [load_scenario(p) for p in scenario_paths(REPO / "scenarios")]
    out: dict[str, dict[str, object]] = {}
    for bits in args.adc:
        ref_time = 0.0
        refs = {}
        for sc in scenarios:
            for ctrl in CONTROLLER_NAMES:
                t0 = time.perf_counter()
                refs[sc.name, ctrl] = simulate(sc, ctrl, {"adc_bits": bits, "plant_integrator": "rk4",
                                                          "plant_substeps": 32}).metrics
                ref_time += time.perf_counter() - t0
        for plant in args.plants:
            integrator, steps = plant.split(":")
            worst: dict[str, tuple[float, str, str, float, float]] = {}
            run_time = 0.0
            for sc in scenarios:
                steady = {k for w in sc.windows if w.event == "steady" for k in w.metrics}
                for ctrl in CONTROLLER_NAMES:
                    t0 = time.perf_counter()
                    got = simulate(sc, ctrl, {"adc_bits": bits, "plant_integrator": integrator,
                                              "plant_substeps": int(steps)}).metrics
                    run_time += time.perf_counter() - t0
                    for key, r in refs[sc.name, ctrl].items():
                        e = got[key]
                        if r is None or e is None or r == 0:
                            continue
                        name = f"{key} (steady)" if key in steady and key not in RIPPLE else key
                        rel = abs(e - r) / abs(r)
                        if rel >= worst.get(name, (-1.0,))[0]:
                            worst[name] = (rel, sc.name, ctrl, e, r)
            out[f"{plant} adc{bits}"] = {"simulate_s": round(run_time, 2), "reference_simulate_s": round(ref_time, 2),
                                         "worst": {k: {"rel": v[0], "case": v[1], "controller": v[2], "value": v[3],
                                                       "reference": v[4]} for k, v in sorted(worst.items())}}
    if args.json:
        print(json.dumps(out))
        return
    for label, res in out.items():
        print(f"{label}: largest deviation from RK4 x 32 per metric (simulate {res['simulate_s']} s, "
              f"reference {res['reference_simulate_s']} s for {len(scenarios) * 5} runs)")
        for key, w in res["worst"].items():  # type: ignore[union-attr]
            kind = "ripple" if key.split()[0] in RIPPLE or "steady" in key else "step"
            print(f"  {key:30s} {kind:6s} {100 * w['rel']:8.3f} %  {w['case']:20s} {w['controller']:11s} "
                  f"{w['value']:.6g} vs {w['reference']:.6g}")


if __name__ == "__main__":
    main()
