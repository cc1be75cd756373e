"""``report.md``: paper vs ours, deviations, physical bounds, verdicts, sensitivity, how to regenerate."""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from firmware_sim.config import DriveCfg
from firmware_sim.control.presets import (
    FAIR_PI_INTEGRAL_RATIO,
    PAPER_PI_CROSSOVER_RAD_S,
    PAPER_PI_INTEGRAL_RATIO,
    PTASMSC_V1,
    PTASMSC_V2,
    PTSMC,
)
from firmware_sim.plant.motor import MotorPars
from host.report import claims as cl
from host.report import verdicts as vd
from host.report.bounds import Bound, ripple_from_lag
from host.report.observer import observer_section
from host.report.verdicts import NAMES, SHORT, Verdict, fmt
from host.scenario import Scenario, speed_reference

Metrics = Mapping[str, float | None]
STATUS_ORDER = (vd.IMPOSSIBLE, vd.NOT_REPRODUCED, vd.REPRODUCED, vd.NOT_TESTABLE)


@dataclass(frozen=True, slots=True)
class SensitivityVariant:
    """A drive-setting variant of the sensitivity study."""

    name: str
    label: str
    overrides: tuple[tuple[str, object], ...]
    controllers: tuple[str, ...] | None  # None: every controller


@dataclass
class ReportData:
    """Everything the writer needs."""

    scenarios: Mapping[str, Scenario]
    cfgs: Mapping[str, DriveCfg]
    controllers: Sequence[str]
    results: Mapping[tuple[str, str, str], Metrics]  # (case, controller, variant) -> metrics
    bounds: Mapping[str, Sequence[Bound]]
    verdicts: Sequence[Verdict]
    variants: Sequence[SensitivityVariant]
    figures: Sequence[Path]
    command: str
    n_runs: int
    observer_figure: Path | None = None


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    def esc(x: str) -> str:
        return str(x).replace("|", "\\|").replace("\n", " ")
    out = ["| " + " | ".join(esc(h) for h in header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(esc(c) for c in r) + " |" for r in rows]
    return out


def _base(data: ReportData) -> dict[tuple[str, str], Metrics]:
    return {(c, k): m for (c, k, v), m in data.results.items() if v == "base"}


# ------------------------------------------------------------------------------- 1. paper vs ours

def _ours_cell(base, case: str, ctrl: str, metric: str, flags: Mapping[str, str]) -> str:
    if (case, ctrl) not in base:
        return "(not run)"
    v = base[(case, ctrl)].get(metric)
    return fmt(v, metric) + (" †" if metric in flags else "")


def _bound_cell(bounds: Sequence[Bound], metric: str | None) -> str:
    if metric is None:
        return ""
    cells = []
    for b in bounds:
        if b.metric != metric or (b.kind == "info" and b.key != "cog_pp"):
            continue
        if b.kind == "lower":
            who = f"{NAMES.get(b.controller, b.controller)} " if b.controller else ""
            cells.append(f"{who}≥ {fmt(b.value, metric)}")
        elif b.kind == "estimate":
            cells.append(f"{NAMES.get(b.controller or '', '')} ≈ {fmt(b.value, metric)} (linear)")
        elif b.key == "cog_pp":
            cells.append(f"cogging alone ≤ {fmt(b.value, metric)}")
    return "; ".join(cells)


def _words_cell(base, case: str, ctrl: str, checks: Sequence[cl.Check]) -> str:
    if (case, ctrl) not in base:
        return "(not run)"
    metrics = list(dict.fromkeys(c.metric for c in checks))
    return "; ".join(f"{SHORT[m]} {fmt(base[(case, ctrl)].get(m), m)}" for m in metrics)


def paper_vs_ours(data: ReportData) -> list[str]:
    base = _base(data)
    lines = ["## 1. The paper's tables beside ours", "",
             "Paper columns map to controllers as the scenarios' `[paper]` tables say: \"Conv. PI\" = `pi-paper`, "
             "\"Standard PTSMC\" = `ptsmc`, \"Proposed PTASMSC\" = `ptasmsc-v2`. The last two columns are our own "
             "extra controllers (`pi`: a fairly tuned PI with anti-windup; `ptasmsc-v1`: Table 3's V1); the paper "
             "has no numbers for them. \"±x\" in the paper is recorded as a peak-to-peak 2x. Rows in words show the "
             "metrics that decide them. † marks a metric whose window is suspect (see §4.2). The bound column is "
             "computed in §3.", ""]
    lines += _gain_table()
    header = ["Case", "Row", "Conv. PI paper", "ours", "PTSMC paper", "ours", "PTASMSC paper", "ours",
              "fair PI (ours)", "V1 (ours)", "bound (§3)"]
    for table in ("Table 5", "Table 6", "Case 1 text"):
        rows = []
        for row in cl.ROWS:
            sc = data.scenarios.get(row.case)
            if row.table != table or sc is None:
                continue
            flags = vd.window_flags(sc)
            b = data.bounds.get(row.case, ())
            cells = [row.case, row.label + (f" ({row.note})" if row.note else "")]
            if row.words:
                words = dict(row.words)
                for ctrl, _ in cl.PAPER_COLUMNS:
                    cells += [words.get(ctrl, ""), _words_cell(base, row.case, ctrl, row.checks) if row.checks else "—"]
                for ctrl, _ in cl.EXTRA_COLUMNS:
                    cells.append(_words_cell(base, row.case, ctrl, row.checks) if row.checks else "—")
                cells.append("")
            else:
                metric = row.metric or ""
                sided = dict(row.one_sided)
                for ctrl, _ in cl.PAPER_COLUMNS:
                    p = sc.paper.get(ctrl, {}).get(metric)
                    pcell = "—" if p is None else (sided.get(ctrl, "") + " " + fmt(p, metric)).strip()
                    cells += [pcell, _ours_cell(base, row.case, ctrl, metric, flags)]
                for ctrl, _ in cl.EXTRA_COLUMNS:
                    cells.append(_ours_cell(base, row.case, ctrl, metric, flags))
                cells.append(_bound_cell(b, metric))
            rows.append(cells)
        if rows:
            lines += [f"### {table}", "", *_table(header, rows), ""]
    text_rows = []
    for tc in cl.TEXT_CLAIMS:
        if tc.case in data.scenarios:
            flags = vd.window_flags(data.scenarios[tc.case])
            text_rows.append([tc.case, tc.source, NAMES[tc.controller], SHORT[tc.metric], fmt(tc.value, tc.metric),
                              _ours_cell(base, tc.case, tc.controller, tc.metric, flags)])
    if text_rows:
        lines += ["### Numbers of the text that differ from the tables", ""]
        lines += [*_table(["Case", "Source", "Controller", "Metric", "Paper", "Ours"], text_rows), ""]
    return lines


def _gain_table() -> list[str]:
    rows = []
    for r, pars in zip(vd.gain_rows(), (PTASMSC_V1, PTASMSC_V2), strict=True):
        eq = replace(pars, gains="equations").gain_values()
        rows.append([r.version, f"{pars.k:g}", f"{pars.delta:g}", f"{pars.T_p1:g} s", f"{r.printed:g}",
                     f"{r.equations:.4g}", f"{r.table_formula:.4g}", f"{eq[1]:.4g}", f"{pars.mu:g} (1/μ = "
                     f"{1 / pars.mu:g} rad/s)", f"{pars.eps:g}"])
    v1, v2 = vd.gain_rows()
    rows.append(["V1/V2", "", "", "", f"{cl.TABLE4_C1_RATIO:g}× (printed)", f"{v1.equations / v2.equations:.3g}×",
                 f"{v1.table_formula / v2.table_formula:.3g}×", "", f"1/μ {PTASMSC_V1.mu / PTASMSC_V2.mu:g}× wider",
                 f"{PTASMSC_V2.eps / PTASMSC_V1.eps:g}×"])
    return ["### Tables 3-4 (Case 1): gains", "",
            "c1 = c4 in s⁻¹; 'eqs.' = eqs. 16/18, c1 = 2S/T_p with S = ln3/A1 + ln3/A2; 'table formula' = "
            "(2 ln3/A1 + ln3/A2)/T_p, which is what Table 3 printed. The drive uses the equations by default.", "",
            *_table(["Version", "k", "δ", "T_p", "c1 printed", "c1 eqs.", "c1 table formula", "c2 eqs.", "μ",
                     "ε (rad/s²)"], rows), ""]


# ------------------------------------------------------------------------------- 2. deviations

def deviations(data: ReportData) -> list[str]:
    cfg = next(iter(data.cfgs.values()), DriveCfg())
    m = MotorPars()
    v1, v2 = vd.gain_rows()
    pts = PTSMC
    speed_hz = cfg.tick_hz / cfg.speed_loop_divider
    lines = ["## 2. Where we deviate from the paper (or fill what it leaves open)", "",
             "From `IMPLEMENTATION-NOTES.md`; values read from `DriveCfg`, `MotorPars` and the presets.", ""]
    items = [
        f"Gains from eqs. 16/18 (c1 = {v1.equations:.4g} s⁻¹ V1, {v2.equations:.4g} s⁻¹ V2), not Table 3's printed "
        f"{v1.printed:g}/{v2.printed:g} (which apply the factor 2 to the first term of S only); the printed "
        "values are the option `gains=\"paper-table\"` (§5).",
        f"tanh(μ·) instead of the bare tanh(·) of eqs. 15/17: μ = {PTASMSC_V1.mu:g} (V1), {PTASMSC_V2.mu:g} (V2), "
        "as Remark 5 and Table 3 use.",
        f"Table 3's undefined \"sign smooth ν = {PTASMSC_V2.nu:g}\" (V2) read as sign(|x|−1) → tanh(ν(|x|−1)) in the "
        "switching exponent; exact sign() for V1.",
        f"β1 = {PTASMSC_V2.beta1:g}, β2 = {PTASMSC_V2.beta2:g}, b = {PTASMSC_V2.b:g} chosen (the paper gives none; "
        "β1 > β2 > 1, 0 < b < 2k−1−δ), and e = 0 guarded in β2/|e|^b.",
        f"i_q* clipped to ±{cfg.current_limit_a:g} A and the s-integral integrated conditionally while clipped "
        "(the paper has no current limit and no anti-windup; unclipped the law asks ~1e5 A at a 200 rad/s step).",
        f"Standard PTSMC (unspecified in the paper): the same law with k = {pts.k:g} and h(e) replaced by its lower "
        f"bound 2; δ = {pts.delta:g}, T_p = {pts.T_p1:g} s, μ = {pts.mu:g}, ε = {pts.eps:g} as V2.",
        "Feedforward F = dω*/dt + B̂ω/Ĵ with the nominal T_L = 0 (no load estimate); dω*/dt = 0 for step "
        "references (no impulse).",
        f"Conv. PI (`pi-paper`): crossover {PAPER_PI_CROSSOVER_RAD_S:g} rad/s, integral corner at crossover/"
        f"{PAPER_PI_INTEGRAL_RATIO:g}, no anti-windup — tuned to behave like the paper's PI (~19 % / ~0.13 s). "
        f"Fair PI (`pi`): crossover {cfg.speed_bandwidth_rad_s:g} rad/s, corner /{FAIR_PI_INTEGRAL_RATIO:g}, "
        "with anti-windup.",
        f"Drive settings the paper leaves open: {cfg.tick_hz / 1000:g} kHz tick (PWM, current loop), speed loop "
        f"every {cfg.speed_loop_divider} tick(s) ({speed_hz / 1000:g} kHz), one-tick computation delay (the PWM "
        f"register takes effect next period) with a 1.5-tick angle advance, current-loop bandwidth "
        f"α_c = {cfg.current_bandwidth:g} rad/s (10 × the {cfg.speed_bandwidth_rad_s:g} rad/s speed bandwidth, as the "
        f"paper's \"ten times\"), average-value inverter on V_dc = {cfg.v_dc_v:g} V (|v| ≤ V_dc/√3 = "
        f"{cfg.v_dc_v / math.sqrt(3):.1f} V), current limit {cfg.current_limit_a:g} A, "
        f"{cfg.adc_bits}-bit current ADC (±{cfg.adc_full_scale_a:g} A), "
        f"{'ideal speed/angle sensing' if cfg.encoder_counts == 0 else f'{cfg.encoder_counts}-count encoder'}, "
        f"{cfg.precision} firmware, {cfg.plant_description}; trips at "
        f"{cfg.overcurrent_trip_a:g} A and {cfg.overspeed_trip_rad_s:g} rad/s.",
        f"Motor: Table 2 (R = {m.R_s:g} Ω, L = {m.L:g} H, ψ_f = {m.psi_f:g} V·s, p = {m.n_p}, J = {m.J:g} kg·m², "
        f"B = {m.B:g} N·m·s/rad, K_t = 1.5 p ψ_f = {m.K_t:.4f} N·m/A); the firmware knows it exactly except where "
        "Case 6(4) shifts the plant.",
        "Metric definitions the paper omits: settling band ±2 % of the step, rise 10-90 %, recovery band ±0.5 % of "
        "the reference, \"±x\" = peak-to-peak 2x, phase lag of the T_e fundamental behind T_L, THD of i_q over "
        "harmonics 2-100 of the load frequency, torque-ripple factor (T_e max − min)/mean|T_e|.",
        "Case choices: cogging 0.10 N·m (6th) + 0.05 N·m (12th electrical harmonic); σ² = 1.5 read as the variance "
        "of the speed measurement, (rad/s)²; Case 6(4) uses Table 6 (+100 % R_s, +50 % J), not the text (J and ψ_f); "
        "the sine load starts at 0.4 s; Case 4's drop ratio is on the 250 rad/s base (the paper's on 200).",
        f"Not a deviation but a fact: the reaching condition ε ≥ d_max is met by neither version (ε = "
        f"{PTASMSC_V1.eps:g}, {PTASMSC_V2.eps:g} rad/s² against d_max = {cl.D_MAX:g}), so the proofs cover none of "
        "the load tests.",
    ]
    return lines + [f"- {x}" for x in items] + [""]


# ------------------------------------------------------------------------------- 3. bounds

def bounds_section(data: ReportData) -> list[str]:
    lines = ["## 3. Physical bounds for these settings", "",
             "Computed from `DriveCfg` and `MotorPars` for each case (`host/report/bounds.py`). \"lower\": no "
             "controller on this drive can show less; \"estimate\": what the named linear PI should show; \"info\": "
             "inputs of the others. Cases without paper claims (Case 7) are in `results.json`.", "",
             "Delay used for the load-step drop: the scenarios' load steps fall on a speed-loop sample, so the first "
             "sample that sees the load is one speed period T_speed later; the voltage computed there acts one tick "
             "T_s later (PWM register); then i_q can rise no faster than the inverter's voltage headroom allows "
             "(t_slew). The verdicts use the phase-independent t_d,min = T_s + t_slew/2 (a load arriving just before a "
             "sample), which no sampled controller without load feedforward can beat; the aligned value and the "
             "linear-loop value (T_speed + T_s + T_s/2 + 1/α_c: what a PI that commands only the needed current "
             "loses) are shown beside it.", ""]
    claim_cases = {r.case for r in cl.ROWS}
    for case, bounds in data.bounds.items():
        sc = data.scenarios[case]
        if not bounds or not (any(sc.paper.values()) or case in claim_cases):
            continue
        rows = []
        for b in bounds:
            claims = []
            if b.metric is not None:
                for ctrl, _ in cl.PAPER_COLUMNS:
                    p = sc.paper.get(ctrl, {}).get(b.metric)
                    if p is not None and (b.controller in (None, ctrl)):
                        claims.append(f"{NAMES[ctrl]} {fmt(p, b.metric)}")
            rows.append([b.label, f"{b.value:.4g} {b.unit}", b.kind, b.formula, ", ".join(claims)])
        header = ["Quantity", "Value", "Kind", "Formula / inputs", "Paper claims"]
        lines += [f"### {case}", "", *_table(header, rows), ""]
    return lines


# ------------------------------------------------------------------------------- 4. verdicts

def verdict_section(data: ReportData) -> list[str]:
    counts = Counter(v.status for v in data.verdicts)
    summary = ", ".join(f"{counts[s]} {s}" for s in STATUS_ORDER if counts[s])
    lines = ["## 4. Verdicts", "",
             f"{len(data.verdicts)} claims: {summary}. Decided in `host/report/verdicts.py`: reproduced = within "
             f"max({vd.REL_TOL:.0%} of the paper's value, a per-metric floor); one-sided claims (\"< x\", \"> x\") "
             "by side; physically impossible = beyond a lower bound of §3; rows in words by the comparisons shown.",
             "", "### 4.1 Per claim", ""]
    section = None
    for v in data.verdicts:
        head = f"{v.section}, {v.case}"
        if head != section:
            lines += ["", f"**{head}**", ""]
            section = head
        lines.append(f"- **{v.status}** — {v.claim}: {v.reason}")
    lines += ["", "### 4.2 Our numbers that look suspicious", ""]
    lines += [f"- {x}" for x in suspicious(data)] or ["- none found"]
    return [*lines, ""]


def _step_levels(sc: Scenario, w) -> tuple[float, float]:
    ev = w.event_t_s
    ref = speed_reference(sc, np.array([ev - 1e-9, ev]))[0]
    return float(ref[0]), float(ref[1])


def suspicious(data: ReportData) -> list[str]:
    """Automatic sanity checks on our own numbers (reported, not tuned away)."""
    out = []
    base = _base(data)
    for case, sc in data.scenarios.items():
        flags = vd.window_flags(sc)
        seen = set()
        for _metric, why in flags.items():
            if why in seen:
                continue
            seen.add(why)
            keys = [k for k, w in flags.items() if w == why]
            out.append(f"{case}: {why}; affected: {', '.join(keys)}.")
        cfg = data.cfgs.get(case)
        for (c, ctrl), m in base.items():
            if c != case or cfg is None:
                continue
            peak = m.get("iq_peak_a")
            if peak is not None and peak > cfg.current_limit_a * 1.01:
                out.append(f"{case}, {ctrl}: i_q peak {peak:.4g} A exceeds the {cfg.current_limit_a:g} A limit by "
                           "more than 1 %.")
            for b in data.bounds.get(case, ()):
                v = m.get(b.metric or "")
                if b.kind == "lower" and b.controller is None and v is not None and v < b.value * 0.999:
                    why = ("a consequence of the window flagged above" if b.metric in flags
                           else "a metric or model error")
                    out.append(f"{case}, {ctrl}: {SHORT[b.metric or '']} {fmt(v, b.metric)} is below the physical "
                               f"minimum {fmt(b.value, b.metric)} — {why}.")
            top = next((b.value for b in data.bounds.get(case, ()) if b.key == "top_speed"), None)
            os_ = m.get("overshoot_pct")
            for w in sc.windows:
                if top is None or os_ is None or w.event != "speed_step" or "overshoot_pct" not in w.metrics:
                    continue
                w0, w1 = _step_levels(sc, w)
                peak = abs(w1) + os_ / 100.0 * abs(w1 - w0) if abs(w1) >= abs(w0) or w0 * w1 < 0 else None
                if peak is not None and peak >= 0.97 * top and "overshoot_pct" not in flags:
                    out.append(f"{case}, {ctrl}: the overshoot {fmt(os_, 'overshoot_pct')} takes |ω| to {peak:.0f} "
                               f"rad/s, at the {top:.0f} rad/s top speed the {cfg.v_dc_v:g} V inverter allows: the "
                               "inverter's voltage limit, not the controller, caps this overshoot.")
            lag, ripple = m.get("phase_lag_deg"), m.get("speed_ripple_pp_rad_s")
            if sc.sine_load is not None and lag is not None and ripple is not None:
                need = ripple_from_lag(MotorPars(), sc.sine_load.amplitude_nm, sc.sine_load.freq_hz, lag)
                if ripple < need * 0.999:
                    out.append(f"{case}, {ctrl}: speed ripple {fmt(ripple, 'speed_ripple_pp_rad_s')} is below the "
                               f"{fmt(need, 'speed_ripple_pp_rad_s')} its own {lag:.3g}° phase lag implies.")
    for (case, ctrl, var), m in data.results.items():
        cfg = data.cfgs.get(case)
        ripple = m.get("iq_ripple_pp_a")
        if cfg is not None and ripple is not None and ripple >= cfg.current_limit_a:
            label = next((v.label for v in data.variants if v.name == var), var)
            out.append(f"{case}, {ctrl} ({label}): i_q ripple {ripple:.3g} A p-p in a steady window — a limit cycle "
                       f"between the ±{cfg.current_limit_a:g} A limits (the loop is unstable in this setting).")
    # a PI that beats its own linear estimate by a wide margin, or misses it
    for case, bounds in data.bounds.items():
        for b in bounds:
            if b.kind != "estimate" or b.controller is None:
                continue
            v = base.get((case, b.controller), {}).get(b.metric or "")
            if v is not None and not 0.5 <= v / b.value <= 2.0:
                out.append(f"{case}, {b.controller}: {SHORT[b.metric or '']} {fmt(v, b.metric)} is more than 2× off "
                           f"its linear-model estimate {fmt(b.value, b.metric)}.")
    return out


# ------------------------------------------------------------------------------- 5. sensitivity

def sensitivity_section(data: ReportData) -> list[str]:
    lines = ["## 5. Sensitivity: speed-loop rate, gain source and inverter model", "",
             "Key metrics (those the paper gives numbers for) with the speed loop at "
             f"{_rate(data, 1)} and at 1 kHz (`speed_loop_divider=10`, current loop unchanged), and, for PTASMSC "
             "V1/V2, with Table 3's printed gains (`gains=\"paper-table\"`) instead of the equations; and with "
             "the switching inverter (`inverter=\"switching\"`: SVPWM at the tick rate, the switch intervals "
             "integrated exactly, dead time and device drop) instead of the average-value one.", ""]
    variants = [SensitivityVariant("base", "base", (), None), *data.variants]
    for case, sc in data.scenarios.items():
        metrics = _paper_metrics(sc)
        if not metrics or not any(k[0] == case and k[2] != "base" for k in data.results):
            continue
        runs = [(ctrl, var, data.results[(case, ctrl, var.name)]) for ctrl in data.controllers for var in variants
                if (case, ctrl, var.name) in data.results]
        metrics = [k for k in metrics if any(m.get(k) is not None for *_, m in runs)]
        if not metrics:
            lines += [f"### {case}", "", "No key metric is defined in any run (see §4.2).", ""]
            continue
        rows = [[NAMES.get(ctrl, ctrl), var.label] + [fmt(m.get(k), k) for k in metrics] for ctrl, var, m in runs]
        lines += [f"### {case}", "", *_table(["Controller", "Variant"] + [SHORT[k] for k in metrics], rows), ""]
    return lines


def _rate(data: ReportData, divider: int) -> str:
    cfg = next(iter(data.cfgs.values()), DriveCfg())
    return f"{cfg.tick_hz / divider / 1000:g} kHz"


def _paper_metrics(sc: Scenario) -> list[str]:
    keys: dict[str, None] = {}
    for ctrl in sc.paper.values():
        keys.update(dict.fromkeys(ctrl))
    return list(keys)


# ------------------------------------------------------------------------------- rest

def figures_section(data: ReportData, out_dir: Path) -> list[str]:
    if not data.figures:
        return []
    lines = ["## 6. Figures (counterparts of the paper's Figs. 5-9)", "",
             "True rotor speed and q-axis current; left: the whole run, right: a zoom on the event.", ""]
    for p in data.figures:
        rel = p.relative_to(out_dir) if p.is_relative_to(out_dir) else p
        lines += [f"![{p.stem}]({rel.as_posix()})", ""]
    return lines


def all_metrics_section(data: ReportData) -> list[str]:
    base = _base(data)
    lines = ["## Appendix: every metric of every base run", ""]
    for case, sc in data.scenarios.items():
        keys = [k for w in sc.windows for k in w.metrics]
        rows = [[NAMES.get(c, c)] + [fmt(base[(case, c)].get(k), k) for k in keys]
                for c in data.controllers if (case, c) in base]
        if rows:
            header = ["Controller"] + [SHORT[k] for k in keys]
            lines += [f"### {case} — {sc.description}", "", *_table(header, rows), ""]
    return lines


def write_report(data: ReportData, path: Path) -> Path:
    """Write report.md."""
    counts = Counter(v.status for v in data.verdicts)
    lines = ["# Reproduction of the PTASMSC paper (Section 4, Tables 4-6, Figs. 5-9)", "",
             f"Generated by `{data.command}`: {data.n_runs} simulation runs of the emulated drive (firmware + "
             f"plant, offline), {len(data.scenarios)} cases × {len(data.controllers)} controllers plus the "
             "sensitivity variants. Every number below is computed; nothing is typed in by hand.", "",
             "Verdicts in one line: " + ", ".join(f"{counts[s]} {s}" for s in STATUS_ORDER if counts[s]) + ".", ""]
    lines += paper_vs_ours(data)
    lines += deviations(data)
    lines += bounds_section(data)
    lines += verdict_section(data)
    lines += sensitivity_section(data)
    lines += figures_section(data, path.parent)
    lines += ["## 7. How to regenerate", "", "```sh", data.command, "```", "",
              "Options: `--out DIR` (default `docs/repro`), `--cases NAME ...`, `--controllers NAME ...`, `--jobs N` "
              "(default: all cores). Writes `report.md`, `results.json` (every run: case, controller, variant, the "
              "DriveCfg and overrides, metrics) and the PNG figures.", ""]
    lines += observer_section(data, data.observer_figure, path.parent)
    lines += all_metrics_section(data)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines).rstrip() + "\n", encoding="utf-8")
    return path
