"""Report section "Beyond the paper": the load-torque observer (``*-dob``) controllers.

Computed targets (issue 15): the Case 4 drop of ``ptasmsc-v2-dob`` against ``ptasmsc-v2`` (at least
3× smaller), its distance to a drop bound computed for the drive's actual current loop and what
sets the rest, Case 6(4) tracking with noise (no worse than 1.5× ``ptasmsc-v2``) and stability over
its parameter shifts, and a figure of the estimate T̂_L against the true T_L.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from firmware_sim.config import CONTROLLER_NAMES, DriveCfg
from firmware_sim.control.presets import split_observer
from firmware_sim.plant.motor import MotorPars
from host.report.bounds import current_slew_time, min_load_drop
from host.report.runner import RunSpec
from host.report.verdicts import SHORT, fmt
from host.scenario import Scenario, base_load_torque, speed_reference

if TYPE_CHECKING:
    from host.report.markdown import ReportData

OBSERVER_CONTROLLERS: tuple[str, ...] = tuple(n for n in CONTROLLER_NAMES if split_observer(n)[1])
"""The controllers with the load-torque observer."""
LOAD_CASE = "case4_load_step"
NOISE_CASE = "case6d_noise_shift"
TARGET_DROP_RATIO = 3.0
TARGET_NOISE_RATIO = 1.5
FIGURE_CONTROLLER = "ptasmsc-v2-dob"
FIGURE_PANELS: tuple[tuple[str, tuple[float, float], str], ...] = (
    (LOAD_CASE, (0.398, 0.41), "Case 4: 5 N·m step at 0.4 s (250 rad/s)"),
    ("case6b_sine_load", (0.6, 0.8), "Case 6(2): T_L = 3 + 2 sin(10πt) N·m"),
    (NOISE_CASE, (0.25, 0.6), "Case 6(4): speed noise σ² = 1.5, R_s ×2 and J ×1.5 at 0.3 s"),
)
FIGURE_NAME = "observer_load_estimate"


@dataclass(frozen=True, slots=True)
class ObserverVariant:
    """A drive-setting variant run on the load and noise cases to show what sets the DOB's drop."""

    name: str
    label: str
    overrides: tuple[tuple[str, object], ...]
    controllers: tuple[str, ...]


VARIANTS: tuple[ObserverVariant, ...] = (
    *(ObserverVariant(f"obs{bw}", f"ω_o = {bw} rad/s", (("observer_bandwidth_rad_s", float(bw)),), (FIGURE_CONTROLLER,))
      for bw in (1000, 2000, 8000)),
    ObserverVariant("obs_fixed", "ω_o fixed (no noise adaptation)", (("observer_noise_floor_rad_s", 0.0),),
                    (FIGURE_CONTROLLER,)),
    ObserverVariant("cur4000", "current loop α_c = 4000 rad/s", (("current_bandwidth_rad_s", 4000.0),),
                    ("ptasmsc-v2", FIGURE_CONTROLLER)),
)


def specs(scenarios: Mapping[str, Scenario]) -> list[RunSpec]:
    """The observer variants' runs (on the load and noise cases that were selected)."""
    out = []
    for case in (LOAD_CASE, NOISE_CASE):
        if case not in scenarios:
            continue
        for var in VARIANTS:
            out += [RunSpec(case, str(scenarios[case].path), c, var.name, var.overrides) for c in var.controllers]
    return out


def keeps_series(case: str, controller: str) -> bool:
    """Whether a base run feeds the observer figure."""
    return controller == FIGURE_CONTROLLER and any(case == p[0] for p in FIGURE_PANELS)


def zooms_for(case: str) -> tuple[tuple[float, float], ...]:
    return tuple(z for c, z, _ in FIGURE_PANELS if c == case)


# ------------------------------------------------------------------------------------- the bound

def current_loop_rise_time(motor: MotorPars, cfg: DriveCfg, omega: float, i_q0: float, delta_i: float) -> float:
    """Shortest time (s) for the drive's current loop to raise i_q by delta_i from i_q0 at speed ω.

    The fastest command is i_q* = I_max at once. The d/q PI with decoupling (kp = α_c L̂, ki = α_c R̂)
    then gives di_q/dt = α_c (I_max − i_q), so ΔI takes (1/α_c)·ln((I_max − i0)/(I_max − i0 − ΔI));
    and never faster than the inverter's voltage headroom allows (``current_slew_time``).
    """
    return max(pi_rise_time(cfg, i_q0, delta_i), current_slew_time(motor, cfg, omega, i_q0, delta_i))


def pi_rise_time(cfg: DriveCfg, i_q0: float, delta_i: float) -> float:
    """(1/α_c)·ln((I_max − i0)/(I_max − i0 − ΔI)) (s): the current PI's rise under i_q* = I_max, unlimited voltage."""
    room = cfg.current_limit_a - i_q0
    if delta_i >= room:
        return math.inf
    return math.log(room / (room - delta_i)) / cfg.current_bandwidth


@dataclass(frozen=True, slots=True)
class DropBudget:
    """The Case 4 load step's drop bound for the actual current loop, and the DOB's delay budget (s)."""

    step_nm: float
    omega: float
    J: float
    T_s: float
    T_speed: float
    rise: float
    rise_pi: float
    slew: float
    observer: float
    current_lag: float

    @property
    def bound(self) -> float:
        """(T_L/J)·(T_s + t_rise/2): no controller without load knowledge on this current loop loses less."""
        return min_load_drop(MotorPars(), self.step_nm, self.T_s + self.rise / 2.0, self.J)

    @property
    def aligned(self) -> float:
        """The same for a load on a speed-sample instant (the scenarios): + T_speed."""
        return min_load_drop(MotorPars(), self.step_nm, self.T_speed + self.T_s + self.rise / 2.0, self.J)


def drop_budget(sc: Scenario, cfg: DriveCfg, motor: MotorPars | None = None) -> DropBudget | None:
    """The :class:`DropBudget` of the scenario's first load-step window (None if it has none)."""
    motor = motor or MotorPars()
    w = next((w for w in sc.windows if w.event == "load_step" and w.event_t_s is not None), None)
    if w is None:
        return None
    ev = w.event_t_s
    omega = abs(float(speed_reference(sc, np.array([ev]))[0][0]))
    before, after = (float(x) for x in base_load_torque(sc, np.array([ev - 1e-9, ev])))
    i0 = (before + motor.B * omega) / motor.K_t
    di = (after - before) / motor.K_t
    T_speed = cfg.T_s * cfg.speed_loop_divider
    return DropBudget(step_nm=after - before, omega=omega, J=motor.J, T_s=cfg.T_s, T_speed=T_speed,
                      rise=current_loop_rise_time(motor, cfg, omega, i0, di), rise_pi=pi_rise_time(cfg, i0, di),
                      slew=current_slew_time(motor, cfg, omega, i0, di),
                      observer=2.0 / cfg.observer_bandwidth_rad_s, current_lag=1.0 / cfg.current_bandwidth)


# ------------------------------------------------------------------------------------- the section

def _metric(data: ReportData, case: str, ctrl: str, key: str, variant: str = "base") -> float | None:
    m = data.results.get((case, ctrl, variant))
    return None if m is None else m.get(key)


def _check(ok: bool | None) -> str:
    return "—" if ok is None else ("**met**" if ok else "**not met**")


def observer_section(data: ReportData, figure: Path | None, out_dir: Path) -> list[str]:
    """Markdown lines of the observer section (empty when no DOB controller ran)."""
    dobs = [c for c in data.controllers if c in OBSERVER_CONTROLLERS]
    if not dobs:
        return []
    cfg = data.cfgs.get(LOAD_CASE) or next(iter(data.cfgs.values()), DriveCfg())
    lines = ["## 8. Beyond the paper: a load-torque observer in F(ω, t) (the `*-dob` controllers)", "",
             "The paper's F(ω, t) assumes T_L = 0. The `*-dob` controllers run the same laws with the estimate T̂_L of "
             "a discrete extended-state observer on the measured speed and i_q (`firmware_sim/control/observer.py`, "
             "float32, in the compiled tick) fed forward: T̂_L/Ĵ into F for the SMCs, T̂_L/K̂_t into the PI. Both "
             f"observer poles sit at exp(−ω_o·T_speed), ω_o = {cfg.observer_bandwidth_rad_s:g} rad/s; while the "
             f"innovation's RMS exceeds {cfg.observer_noise_floor_rad_s:g} rad/s the bandwidth falls as floor/RMS "
             "(noise would otherwise reach the rotor through ω_o); the feed-forward has a lead τ_c·dT̂_L/dt, "
             "τ_c = 1/α_c, that cancels the current loop's lag. It uses the measured i_q, so current and voltage "
             "saturation do not wind it up.", ""]
    # targets
    rows = []
    base_drop = _metric(data, LOAD_CASE, "ptasmsc-v2", "speed_drop_rad_s")
    dob_drop = _metric(data, LOAD_CASE, "ptasmsc-v2-dob", "speed_drop_rad_s")
    if base_drop is not None and dob_drop is not None and dob_drop > 0:
        ratio = base_drop / dob_drop
        rows.append([f"Case 4 drop, PTASMSC-V2 / PTASMSC-V2-DOB ≥ {TARGET_DROP_RATIO:g}",
                     f"{fmt(base_drop, 'speed_drop_rad_s')} / {fmt(dob_drop, 'speed_drop_rad_s')} = {ratio:.3g}×",
                     _check(ratio >= TARGET_DROP_RATIO)])
    base_std = _metric(data, NOISE_CASE, "ptasmsc-v2", "tracking_std_rad_s")
    dob_std = _metric(data, NOISE_CASE, "ptasmsc-v2-dob", "tracking_std_rad_s")
    if base_std is not None and dob_std is not None and base_std > 0:
        ratio = dob_std / base_std
        rows.append([f"Case 6(4) tracking std, PTASMSC-V2-DOB / PTASMSC-V2 ≤ {TARGET_NOISE_RATIO:g}",
                     f"{fmt(dob_std, 'tracking_std_rad_s')} / {fmt(base_std, 'tracking_std_rad_s')} = {ratio:.3g}×",
                     _check(ratio <= TARGET_NOISE_RATIO)])
    if NOISE_CASE in data.scenarios:
        stable = [c for c in dobs if (NOISE_CASE, c, "base") in data.results]
        bad = [c for c in stable if not _finite(_metric(data, NOISE_CASE, c, "tracking_std_rad_s"))
               or (_metric(data, NOISE_CASE, c, "tracking_std_rad_s") or 0) > 1.0]
        rows.append(["Case 6(4): stable over R_s ×2, J ×1.5 (no divergence, tracking std < 1 rad/s)",
                     ", ".join(f"{c} {fmt(_metric(data, NOISE_CASE, c, 'tracking_std_rad_s'), 'tracking_std_rad_s')}"
                               for c in stable), _check(not bad) if stable else "—"])
    if rows:
        lines += ["### 8.1 Targets", "", *_table(["Target", "Measured", "Verdict"], rows), ""]
    lines += _budget_lines(data, dob_drop)
    lines += _rows_per_controller(data, dobs)
    lines += _variant_lines(data)
    if figure is not None:
        rel = figure.relative_to(out_dir) if figure.is_relative_to(out_dir) else figure
        lines += ["### 8.5 The estimate against the true load", "",
                  f"T̂_L of `{FIGURE_CONTROLLER}` (the firmware's estimate on each tick; it sees a load one tick "
                  "after the load starts slowing the rotor) and the plant's T_L (base load, sine, cogging).", "",
                  f"![{figure.stem}]({rel.as_posix()})", ""]
    return lines


def _finite(x: float | None) -> bool:
    return x is not None and math.isfinite(x)


def _budget_lines(data: ReportData, dob_drop: float | None) -> list[str]:
    sc = data.scenarios.get(LOAD_CASE)
    if sc is None:
        return []
    cfg = data.cfgs[LOAD_CASE]
    b = drop_budget(sc, cfg)
    if b is None:
        return []
    us = 1e6
    rate = abs(b.step_nm) / b.J
    rows = [
        ["deceleration T_L/J", f"{rate:.4g} rad/s²", f"{rate / 1000:.3g} rad/s per ms of delay"],
        [f"current rise t_rise for ΔI = {b.step_nm / MotorPars().K_t:.2f} A with i_q* = I_max",
         f"{b.rise * us:.1f} µs", f"max(current PI (1/α_c)·ln((I_max − i0)/(I_max − i0 − ΔI)) = "
         f"{b.rise_pi * us:.1f} µs, voltage headroom L·ΔI/(V_dc/√3 − R i_q − ω_e ψ_f) = {b.slew * us:.1f} µs); "
         f"α_c = {cfg.current_bandwidth:g} rad/s: the {'voltage headroom' if b.slew >= b.rise_pi else 'current PI'} "
         "sets it"],
        ["**bound for this current loop** (T_L/J)·(T_s + t_rise/2), any arrival phase",
         fmt(b.bound, "speed_drop_rad_s"),
         f"T_s = {b.T_s * us:g} µs"],
        ["the same for a step on a speed sample (the scenarios), + T_speed", fmt(b.aligned, "speed_drop_rad_s"),
         f"T_speed = {b.T_speed * us:g} µs"],
    ]
    if dob_drop is not None:
        rows.append(["PTASMSC-V2-DOB measured", fmt(dob_drop, "speed_drop_rad_s"),
                     f"{dob_drop / b.aligned:.3g}× the aligned bound, {dob_drop - b.aligned:.3g} rad/s above it"])
    rows += [
        ["what sets the rest: observer, 2/ω_o (area of its double-pole step error)", f"{b.observer * us:.0f} µs",
         f"{min_load_drop(MotorPars(), b.step_nm, b.observer, b.J):.3g} rad/s if nothing else acted"],
        ["current loop lag 1/α_c (the lead cancels it up to the voltage limit)", f"{b.current_lag * us:.0f} µs",
         f"{min_load_drop(MotorPars(), b.step_nm, b.current_lag, b.J):.3g} rad/s if nothing else acted"],
    ]
    return ["### 8.2 Case 4: distance to the physical bound and what sets it", "",
            "The observer knows the load only from the speed it takes away, so the bound of §3 applies to it too; "
            "here it is computed for the drive's actual current loop (a PI with bandwidth α_c that can be commanded "
            "up to I_max at once, and the inverter's voltage headroom). The law's own terms act in parallel, so the "
            "budget rows are not additive; the variants below measure each share.", "",
            *_table(["Quantity", "Value", "Formula / inputs"], rows), ""]


def _rows_per_controller(data: ReportData, dobs: Sequence[str]) -> list[str]:
    lines = ["### 8.3 Every DOB controller beside its base law", ""]
    for case, sc in data.scenarios.items():
        keys = list(dict.fromkeys(k for claims in sc.paper.values() for k in claims))
        if not keys:
            continue
        rows = []
        for dob in dobs:
            base = split_observer(dob)[0]
            for ctrl in (base, dob):
                m = data.results.get((case, ctrl, "base"))
                if m is not None:
                    rows.append([ctrl] + [fmt(m.get(k), k) for k in keys])
        if rows:
            lines += [f"#### {case}", "", *_table(["Controller"] + [SHORT[k] for k in keys], rows), ""]
    return lines


def _variant_lines(data: ReportData) -> list[str]:
    rows = []
    for case, key in ((LOAD_CASE, "speed_drop_rad_s"), (NOISE_CASE, "tracking_std_rad_s")):
        if case not in data.scenarios:
            continue
        for ctrl, var, label in ((FIGURE_CONTROLLER, "base", "default settings"),
                                 *((c, v.name, v.label) for v in VARIANTS for c in v.controllers)):
            x = _metric(data, case, ctrl, key, var)
            if x is not None:
                rows.append([case, ctrl, label, fmt(x, key)])
    if not rows:
        return []
    return ["### 8.4 What sets it: observer bandwidth, noise adaptation, current-loop bandwidth", "",
            "The drop falls as the observer's bandwidth rises until the current loop and the sampling delays "
            "dominate; a faster current loop lowers it further. Without the noise adaptation a fixed ω_o passes "
            "the speed-sensor noise to the rotor (Case 6(4)).", "",
            *_table(["Case", "Controller", "Variant", "Metric"], rows), "", *_shares(data)]


def _shares(data: ReportData) -> list[str]:
    """One computed sentence: how much doubling the observer or the current-loop bandwidth changes the drop."""
    base = _metric(data, LOAD_CASE, FIGURE_CONTROLLER, "speed_drop_rad_s")
    fast_obs = _metric(data, LOAD_CASE, FIGURE_CONTROLLER, "speed_drop_rad_s", "obs8000")
    fast_cur = _metric(data, LOAD_CASE, FIGURE_CONTROLLER, "speed_drop_rad_s", "cur4000")
    noisy = _metric(data, NOISE_CASE, FIGURE_CONTROLLER, "tracking_std_rad_s", "obs8000")
    noisy0 = _metric(data, NOISE_CASE, FIGURE_CONTROLLER, "tracking_std_rad_s")
    cfg = data.cfgs.get(LOAD_CASE)
    if None in (base, fast_obs, fast_cur, noisy, noisy0) or cfg is None or not base:
        return []
    return [f"At the default settings the observer's bandwidth is the largest share: doubling ω_o to 8000 rad/s "
            f"takes the drop from {base:.3g} to {fast_obs:.3g} rad/s (×{fast_obs / base:.2f}) but raises the Case 6(4) "
            f"tracking std from {noisy0:.3g} to {noisy:.3g} rad/s; doubling the current loop's bandwidth to 4000 rad/s "
            f"gives ×{fast_cur / base:.2f}. The rest is the sampling and PWM delay (T_speed + T_s) and the voltage "
            "headroom of §8.2, which no controller on this drive avoids.", ""]


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    def esc(x: str) -> str:
        return str(x).replace("|", "\\|").replace("\n", " ")
    out = ["| " + " | ".join(esc(h) for h in header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    return out + ["| " + " | ".join(esc(c) for c in r) + " |" for r in rows]


# ------------------------------------------------------------------------------------- the figure

def draw_figure(series: Mapping[tuple[str, str], Mapping[str, np.ndarray]], out_dir: Path) -> Path | None:
    """T̂_L of FIGURE_CONTROLLER against T_L, one row per case that ran (whole run and zoom)."""
    panels = [p for p in FIGURE_PANELS if (p[0], FIGURE_CONTROLLER) in series
              and "T_L_hat" in series[(p[0], FIGURE_CONTROLLER)]]
    if not panels:
        return None
    fig, axes = plt.subplots(len(panels), 2, figsize=(13, 3.2 * len(panels) + 0.8), squeeze=False)
    for r, (case, (t0, t1), title) in enumerate(panels):
        s = series[(case, FIGURE_CONTROLLER)]
        t = np.asarray(s["t"])
        for c, sel in enumerate((np.ones(t.size, bool), (t >= t0) & (t <= t1))):
            ax = axes[r, c]
            ax.plot(t[sel], np.asarray(s["T_L"])[sel], "k-", lw=1.2, label="true T_L")
            ax.plot(t[sel], np.asarray(s["T_L_hat"])[sel], color="tab:orange", lw=1.0, label="estimate T̂_L")
            ax.grid(True, alpha=0.3)
            ax.set_xlabel("time (s)")
            ax.set_ylabel("torque (N·m)")
            ax.set_title(title if c == 0 else f"zoom {t0:g}-{t1:g} s", fontsize=10)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.suptitle(f"Load-torque observer of {FIGURE_CONTROLLER}: estimate against the true load", fontsize=12)
    fig.legend(handles, labels, loc="lower center", ncol=2, fontsize=9, frameon=False)
    fig.tight_layout(rect=(0, 0.04, 1, 0.97))
    path = out_dir / f"{FIGURE_NAME}.png"
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
