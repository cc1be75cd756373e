"""Verdicts: the paper's numbers against ours and against the physical bounds, decided in code.

A claim is

- **physically impossible as stated** when the paper's number lies beyond a hard bound of
  :mod:`host.report.bounds` (e.g. a speed drop smaller than (T_L/J)·t_d,min);
- **reproduced** when ours agrees within ``max(REL_TOL·|paper|, ABS_TOL[metric])`` (for a one-sided
  claim "< x" / "> x": when ours lies on the claimed side, within ABS_TOL);
- **not reproduced** otherwise, with the numbers and what they imply;
- **not testable** when the paper's words name nothing measurable in the case.

Qualitative rows are verdicts on comparisons between controllers (:class:`~host.report.claims.Check`):
"a clearly greater than b" means a − b > max(2 % of the larger magnitude, one resolution step).
Every reason string is built from the numbers, so a verdict changes when the numbers change.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from itertools import pairwise

import numpy as np

from firmware_sim.control.presets import PTASMSC_V1, PTASMSC_V2
from firmware_sim.plant.motor import MotorPars
from host.report import claims as cl
from host.report.bounds import Bound, cogging_needed
from host.scenario import Scenario, speed_reference

REPRODUCED = "reproduced"
NOT_REPRODUCED = "not reproduced"
IMPOSSIBLE = "physically impossible as stated"
NOT_TESTABLE = "not testable"

REL_TOL = 0.20
"""Relative agreement for "reproduced"."""
ABS_TOL: Mapping[str, float] = {
    "overshoot_pct": 0.5, "rise_time_s": 0.002, "settling_time_s": 0.005, "speed_drop_rad_s": 0.05,
    "speed_drop_pct": 0.02, "recovery_time_s": 0.002, "iq_peak_a": 1.0, "iq_ripple_pp_a": 0.05,
    "speed_ripple_pp_rad_s": 0.01, "tracking_std_rad_s": 0.02, "iae": 0.01, "phase_lag_deg": 0.5,
    "iq_thd_pct": 0.5, "torque_ripple_pct": 1.0,
}
"""Absolute agreement floor per metric (in the metric's unit)."""
RESOLUTION: Mapping[str, float] = {
    "overshoot_pct": 0.01, "rise_time_s": 1e-4, "settling_time_s": 1e-4, "speed_drop_rad_s": 1e-3,
    "speed_drop_pct": 1e-3, "recovery_time_s": 1e-4, "iq_peak_a": 0.05, "iq_ripple_pp_a": 0.005,
    "speed_ripple_pp_rad_s": 1e-3, "tracking_std_rad_s": 1e-3, "iae": 1e-3, "phase_lag_deg": 0.05,
    "iq_thd_pct": 0.01, "torque_ripple_pct": 0.05,
}
"""Smallest difference that counts in a comparison between controllers (one tick for times)."""
GAIN_TOL = 0.01
"""Relative agreement of a computed gain with the printed one."""

UNITS: Mapping[str, str] = {
    "overshoot_pct": "%", "rise_time_s": "s", "settling_time_s": "s", "speed_drop_rad_s": "rad/s",
    "speed_drop_pct": "%", "recovery_time_s": "s", "iq_peak_a": "A", "iq_ripple_pp_a": "A",
    "speed_ripple_pp_rad_s": "rad/s", "tracking_std_rad_s": "rad/s", "iae": "rad", "phase_lag_deg": "deg",
    "iq_thd_pct": "%", "torque_ripple_pct": "%",
}
SHORT: Mapping[str, str] = {
    "overshoot_pct": "overshoot", "rise_time_s": "rise time", "settling_time_s": "settling time",
    "speed_drop_rad_s": "speed drop", "speed_drop_pct": "drop ratio", "recovery_time_s": "recovery time",
    "iq_peak_a": "i_q peak", "iq_ripple_pp_a": "i_q ripple p-p", "speed_ripple_pp_rad_s": "speed ripple p-p",
    "tracking_std_rad_s": "tracking std", "iae": "IAE", "phase_lag_deg": "phase lag", "iq_thd_pct": "i_q THD",
    "torque_ripple_pct": "torque ripple",
}
NAMES: Mapping[str, str] = {"pi-paper": "Conv. PI", "ptsmc": "PTSMC", "ptasmsc-v2": "PTASMSC", "pi": "fair PI",
                            "ptasmsc-v1": "PTASMSC V1"}

Metrics = Mapping[str, float | None]


def fmt(x: float | None, metric: str | None = None) -> str:
    """4 significant digits and the unit; a dash for None."""
    if x is None:
        return "—"
    if isinstance(x, float) and not math.isfinite(x):
        return "∞"
    unit = UNITS.get(metric or "", "")
    return f"{x:.4g} {unit}".strip() if unit != "%" else f"{x:.4g} %"


@dataclass(frozen=True, slots=True)
class Verdict:
    """One claim and what became of it."""

    section: str
    case: str
    claim: str
    status: str
    reason: str


def agrees(metric: str, paper: float, ours: float) -> bool:
    """Ours within max(REL_TOL·|paper|, ABS_TOL[metric]) of the paper's value."""
    return abs(ours - paper) <= max(REL_TOL * abs(paper), ABS_TOL.get(metric, 0.0))


def clearly(metric: str, a: float, op: str, b: float) -> bool:
    """a clearly greater (op '>') or smaller ('<') than b."""
    margin = max(0.02 * max(abs(a), abs(b)), RESOLUTION.get(metric, 0.0))
    return a - b > margin if op == ">" else b - a > margin


def _bounds_for(bounds: Sequence[Bound], metric: str, controller: str) -> list[Bound]:
    return [b for b in bounds if b.metric == metric and b.controller in (None, controller)]


def judge_number(controller: str, metric: str, paper: float, ours: float | None, bounds: Sequence[Bound],
                 one_sided: str | None = None, flag: str | None = None, sc: Scenario | None = None,
                 test_load_nm: float = 5.0) -> tuple[str, str]:
    """(status, reason) for one numeric claim."""
    rel = _bounds_for(bounds, metric, controller)
    notes: list[str] = []
    for b in rel:
        if b.kind == "lower" and one_sided in (None, "<") and paper < b.value:
            reason = f"the paper's {fmt(paper, metric)} is below the minimum {fmt(b.value, metric)} ({b.label})"
            return IMPOSSIBLE, reason + _drop_detail(metric, paper, bounds)
        if b.kind == "upper" and one_sided in (None, ">") and paper > b.value:
            return IMPOSSIBLE, (f"the paper's {fmt(paper, metric)} is above the maximum {fmt(b.value, metric)} "
                                f"({b.label})")
    for b in rel:
        if b.kind == "lower":
            notes.append(f"possible: above the minimum {fmt(b.value, metric)}")
        elif b.kind == "estimate":
            notes.append(f"linear-model estimate {fmt(b.value, metric)}")
    notes += _cogging_note(metric, paper, bounds, sc, test_load_nm)
    if flag:
        notes.append(f"our window is flagged: {flag}")
    tail = f" ({'; '.join(notes)})" if notes else ""
    if ours is None:
        return NOT_REPRODUCED, f"ours is undefined (not settled / not recovered inside the window){tail}"
    if one_sided == "<":
        ok = ours <= paper
        side = f"ours {fmt(ours, metric)} {'<=' if ok else '>'} the claimed '< {fmt(paper, metric)}'"
        return (REPRODUCED if ok else NOT_REPRODUCED), side + tail
    if one_sided == ">":
        ok = ours >= paper - ABS_TOL.get(metric, 0.0)
        side = f"ours {fmt(ours, metric)} {'>=' if ok else '<'} the claimed '> {fmt(paper, metric)}'"
        return (REPRODUCED if ok else NOT_REPRODUCED), side + tail
    if agrees(metric, paper, ours):
        return REPRODUCED, f"ours {fmt(ours, metric)} vs {fmt(paper, metric)}{tail}"
    return NOT_REPRODUCED, f"ours {fmt(ours, metric)} vs {fmt(paper, metric)}: {_ratio(paper, ours)}{tail}"


def _ratio(paper: float, ours: float) -> str:
    if paper == 0:
        return "the paper's is 0"
    if ours == 0:
        return "ours is 0"
    r = ours / paper
    return f"ours {r:.3g}× the paper's" if r >= 1 else f"ours {1 / r:.3g}× smaller"


def _drop_detail(metric: str, paper: float, bounds: Sequence[Bound]) -> str:
    if metric != "speed_drop_rad_s":
        return ""
    rate = next((b.value for b in bounds if b.key == "decel_rate"), None)
    td = next((b for b in bounds if b.key == "td_min"), None)
    if rate is None or td is None:
        return ""
    return (f"; it needs a total delay of at most {paper / rate * 1e6:.0f} µs, this drive's minimum is "
            f"{td.value:.0f} µs ({td.formula}) — only load-torque feedforward with an ideal current source could")


def _cogging_note(metric: str, paper: float, bounds: Sequence[Bound], sc: Scenario | None,
                  test_load_nm: float) -> list[str]:
    if metric != "speed_ripple_pp_rad_s" or sc is None or sc.cogging is None:
        return []
    pp = next((b for b in bounds if b.key == "cog_pp"), None)
    if pp is None:
        return []
    motor = MotorPars()
    omega = abs(float(speed_reference(sc, np.array([sc.duration_s]))[0][0]))
    order = min(n for n, _ in sc.cogging.amplitudes_nm)
    need = cogging_needed(motor, omega, paper, order)
    out = [f"our cogging gives at most {fmt(pp.value, metric)} by inertia"]
    if need > test_load_nm:
        out.append(f"implausible: it needs {need:.3g} N·m of {order}th-harmonic cogging, "
                   f"{need / test_load_nm:.2g}× the {test_load_nm:g} N·m test load")
    else:
        out.append(f"it implies {need:.3g} N·m of {order}th-harmonic cogging")
    return out


def _value(results: Mapping[tuple[str, str], Metrics], case: str, ctrl: str, metric: str) -> float | None:
    m = results.get((case, ctrl))
    return None if m is None else m.get(metric)


def _check_holds(chk: cl.Check, results, case: str, sc: Scenario | None) -> tuple[bool | None, str]:
    a = _value(results, case, chk.a, chk.metric)
    if isinstance(chk.b, str) and chk.b == "noise_std":
        b_val: float | None = sc.noise.speed_std_rad_s if sc is not None else None
        b_name = "the sensor noise std"
    elif isinstance(chk.b, str):
        b_val = _value(results, case, chk.b, chk.metric)
        b_name = f"{NAMES.get(chk.b, chk.b)}'s"
    else:
        b_val, b_name = float(chk.b), ""
    if a is None or b_val is None:
        return None, f"{SHORT[chk.metric]} of {NAMES.get(chk.a, chk.a)} or the comparison is undefined"
    ok = clearly(chk.metric, a, chk.op, b_val)
    word = "greater" if chk.op == ">" else "smaller"
    text = (f"{NAMES.get(chk.a, chk.a)} {SHORT[chk.metric]} {fmt(a, chk.metric)} is "
            f"{'' if ok else 'not '}clearly {word} than {b_name} {fmt(b_val, chk.metric)}")
    return ok, text


def judge_checks(checks: Sequence[cl.Check], results, case: str, sc: Scenario | None) -> tuple[str, str]:
    """(status, reason) for a qualitative row: reproduced when every comparison holds."""
    parts = [_check_holds(c, results, case, sc) for c in checks]
    ok = all(p[0] for p in parts)
    failing = [t for good, t in parts if not good]
    shown = [t for _, t in parts] if ok else failing
    return (REPRODUCED if ok else NOT_REPRODUCED), "; ".join(shown)


def order_checks(row: cl.Row, sc: Scenario) -> tuple[cl.Check, ...]:
    """The ranking the paper's three numbers imply, as checks (empty unless all three are given)."""
    vals = [(c, sc.paper.get(c, {}).get(row.metric or "")) for c, _ in cl.PAPER_COLUMNS]
    if row.metric is None or any(v is None for _, v in vals) or row.one_sided:
        return ()
    ranked = sorted(vals, key=lambda cv: -float(cv[1]))  # type: ignore[arg-type]
    return tuple(cl.Check(row.metric, a, ">", b) for (a, va), (b, vb) in pairwise(ranked)
                 if va != vb)


STEADY_METRICS = frozenset({"iq_ripple_pp_a", "speed_ripple_pp_rad_s", "tracking_std_rad_s", "torque_ripple_pct"})
"""Metrics of a steady window that a reference step inside it corrupts (IAE over a whole run is meant to
include the steps)."""


def window_flags(sc: Scenario) -> dict[str, str]:
    """Metric key -> why its window is suspect (a speed-reference step inside a window that assumes none)."""
    flags: dict[str, str] = {}
    events = [ev.t_s for ev in sc.speed]
    for w in sc.windows:
        if w.event == "speed_step":
            inside = [t for t in events if w.event_t_s is not None and w.event_t_s < t <= w.t_end_s + 1e-9]
            why = (f"window '{w.name}' ({w.t_start_s:g}-{w.t_end_s:g} s) reaches the next reference step at "
                   f"{inside[0]:g} s, so the step's final value is taken after it") if inside else ""
            keys = list(w.metrics)
        else:
            inside = [t for t in events if w.t_start_s - 1e-9 <= t <= w.t_end_s + 1e-9 and t > 0]
            why = (f"steady window '{w.name}' ({w.t_start_s:g}-{w.t_end_s:g} s) contains the reference step at "
                   f"{inside[0]:g} s") if inside else ""
            keys = [k for k in w.metrics if k in STEADY_METRICS]
        if why:
            for k in keys:
                flags[k] = why
    return flags


def table_verdicts(scenarios: Mapping[str, Scenario], results: Mapping[tuple[str, str], Metrics],
                   bounds: Mapping[str, Sequence[Bound]]) -> list[Verdict]:
    """One verdict per (row, paper controller) of Tables 5/6 and Case 1, plus one per ranking and per text claim."""
    out: list[Verdict] = []
    test_load = max((abs(st.torque_nm) for s in scenarios.values() for st in s.load_steps), default=5.0)
    for row in cl.ROWS:
        sc = scenarios.get(row.case)
        if sc is None:
            continue
        b = bounds.get(row.case, ())
        flags = window_flags(sc)
        if row.metric is not None and not row.words:
            sided = dict(row.one_sided)
            for ctrl, col in cl.PAPER_COLUMNS:
                paper = sc.paper.get(ctrl, {}).get(row.metric)
                if paper is None:
                    continue
                ours = _value(results, row.case, ctrl, row.metric)
                if (row.case, ctrl) not in results:
                    continue
                status, reason = judge_number(ctrl, row.metric, float(paper), ours, b, sided.get(ctrl),
                                              flags.get(row.metric), sc, test_load)
                out.append(Verdict(row.table, row.case, f"{row.label}, {col}: {fmt(paper, row.metric)}", status,
                                   reason))
            checks = order_checks(row, sc)
            if checks and all((row.case, c.a) in results and (row.case, str(c.b)) in results for c in checks):
                status, reason = judge_checks(checks, results, row.case, sc)
                order = " > ".join([NAMES[checks[0].a]] + [NAMES[str(c.b)] for c in checks])
                out.append(Verdict(row.table, row.case, f"{row.label}, ranking {order}", status, reason))
        else:
            label = f"{row.label}: " + " / ".join(f"{NAMES[c]} '{w}'" for c, w in row.words)
            if not row.checks:
                out.append(Verdict(row.table, row.case, label, NOT_TESTABLE, row.note or "nothing measurable"))
                continue
            needed = {c.a for c in row.checks}
            needed |= {c.b for c in row.checks if isinstance(c.b, str) and c.b != "noise_std"}
            if not all((row.case, c) in results for c in needed):
                continue
            status, reason = judge_checks(row.checks, results, row.case, sc)
            if row.note:
                reason += f" ({row.note})"
            out.append(Verdict(row.table, row.case, label, status, reason))
    for tc in cl.TEXT_CLAIMS:
        sc = scenarios.get(tc.case)
        if sc is None or (tc.case, tc.controller) not in results:
            continue
        status, reason = judge_number(tc.controller, tc.metric, tc.value,
                                      _value(results, tc.case, tc.controller, tc.metric), bounds.get(tc.case, ()),
                                      None, window_flags(sc).get(tc.metric), sc, test_load)
        out.append(Verdict(tc.source, tc.case, f"{SHORT[tc.metric]}, {NAMES[tc.controller]}: "
                           f"{fmt(tc.value, tc.metric)}", status, reason))
    return out


@dataclass(frozen=True, slots=True)
class GainRow:
    """Table 3/4 gain c1 of one version: printed, by the equations, by the table's formula."""

    version: str
    printed: float
    equations: float
    table_formula: float


def gain_rows() -> list[GainRow]:
    """c1 (= c4) of V1 and V2: printed in Table 3/4, from eqs. 16/18, from the table's own formula."""
    p1, p2 = cl.TABLE4_C1
    rows = []
    for version, pars, printed in (("V1", PTASMSC_V1, p1), ("V2", PTASMSC_V2, p2)):
        eq = replace(pars, gains="equations").gain_values()[0]
        tab = replace(pars, gains="paper-table").gain_values()[0]
        rows.append(GainRow(version, printed, eq, tab))
    return rows


def table4_verdicts() -> list[Verdict]:
    """Verdicts on Table 4 (and the Case 1 text): c1 values, the 7.8× ratio, μ, ε, the reaching condition."""
    out = []
    rows = gain_rows()
    for r in rows:
        ok = abs(r.equations - r.printed) <= GAIN_TOL * r.printed
        tab_ok = abs(r.table_formula - r.printed) <= GAIN_TOL * r.printed
        reason = (f"eqs. 16/18 give c1 = {r.equations:.4g} s⁻¹; the table's formula (2 ln3/A1 + ln3/A2)/T_p gives "
                  f"{r.table_formula:.4g}" + (" — the printed value comes from the factor-2 slip" if tab_ok and not ok
                                              else ""))
        out.append(Verdict("Table 4", "case1_tuning", f"c1 {r.version} = {r.printed:g} s⁻¹",
                           REPRODUCED if ok else NOT_REPRODUCED, reason))
    v1, v2 = rows
    eq_ratio, tab_ratio = v1.equations / v2.equations, v1.table_formula / v2.table_formula
    ok = abs(eq_ratio - cl.TABLE4_C1_RATIO) <= GAIN_TOL * cl.TABLE4_C1_RATIO
    out.append(Verdict("Table 4", "case1_tuning", f"c1 reduced {cl.TABLE4_C1_RATIO:g}× from V1 to V2",
                       REPRODUCED if ok else NOT_REPRODUCED,
                       f"by the equations {eq_ratio:.3g}×; by the printed (slipped) gains {tab_ratio:.3g}×"))
    bl1, bl2 = 1.0 / PTASMSC_V1.mu, 1.0 / PTASMSC_V2.mu
    ok = math.isclose(bl1, cl.TABLE4_BOUNDARY[0]) and math.isclose(bl2, cl.TABLE4_BOUNDARY[1])
    out.append(Verdict("Table 4", "case1_tuning", f"boundary layer 1/μ {cl.TABLE4_BOUNDARY[0]:g} → "
                       f"{cl.TABLE4_BOUNDARY[1]:g} rad/s (2× wider)", REPRODUCED if ok else NOT_REPRODUCED,
                       f"μ = {PTASMSC_V1.mu:g} → {PTASMSC_V2.mu:g}: 1/μ = {bl1:g} → {bl2:g} rad/s, {bl2 / bl1:g}×"))
    ratio = PTASMSC_V2.eps / PTASMSC_V1.eps
    out.append(Verdict("Table 4", "case1_tuning", f"ε increased {cl.TABLE4_EPS_RATIO:g}×",
                       REPRODUCED if math.isclose(ratio, cl.TABLE4_EPS_RATIO) else NOT_REPRODUCED,
                       f"ε = {PTASMSC_V1.eps:g} → {PTASMSC_V2.eps:g} rad/s², {ratio:g}×"))
    return out


def reaching_verdict(load_rate: float | None) -> Verdict:
    """The claim that V2's ε = 50 "ensures robust, invariant tracking" against load steps."""
    eps = PTASMSC_V2.eps
    need = max(cl.D_MAX, load_rate or 0.0)
    ok = eps >= need
    extra = f" and a 5 N·m step is T_L/J = {load_rate:.4g} rad/s²" if load_rate else ""
    return Verdict("Case 1 text", "case1_tuning", f"V2's ε = {eps:g} rad/s² ensures invariance to load steps",
                   REPRODUCED if ok else NOT_REPRODUCED,
                   f"the reaching condition ε >= d_max is {'met' if ok else 'violated'}: d_max = {cl.D_MAX:g} "
                   f"rad/s²{extra}; the proofs' guarantees {'cover' if ok else 'cover none of'} the load tests "
                   "(the s-integral is what rejects the load)")
