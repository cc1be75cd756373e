"""What the paper claims: every row of Tables 5 and 6, Table 4's gain rows, and a few text claims.

The *numbers* of Tables 5 and 6 are not repeated here: they live in each scenario's ``[paper]``
table (``Scenario.paper``), which maps the paper's columns to controller names ("Conv. PI" =
``pi-paper``, "Standard PTSMC" = ``ptsmc``, "Proposed PTASMSC" = ``ptasmsc-v2``). A numeric row here
only names the metric. Rows the paper fills with words carry the words and the comparisons between
our measured metrics that would make them true (:class:`Check`).
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import pairwise

PAPER_COLUMNS: tuple[tuple[str, str], ...] = (
    ("pi-paper", "Conv. PI"), ("ptsmc", "Standard PTSMC"), ("ptasmsc-v2", "Proposed PTASMSC"))
"""(controller, the paper's column heading)."""

EXTRA_COLUMNS: tuple[tuple[str, str], ...] = (("pi", "fair PI"), ("ptasmsc-v1", "PTASMSC V1"))
"""Our additional controllers (no paper values)."""


@dataclass(frozen=True, slots=True)
class Check:
    """Our metric of controller ``a`` is clearly greater (``op`` = ">") or smaller ("<") than ``b``.

    ``b`` is another controller, a number, or ``"noise_std"`` (the scenario's speed-noise std).
    """

    metric: str
    a: str
    op: str
    b: str | float


@dataclass(frozen=True, slots=True)
class Row:
    """One row of a paper table for one case.

    ``metric`` set and ``words`` empty: a numeric row, the values come from the scenario.
    ``words``: the paper's words per controller; ``checks`` make them testable (none: not testable).
    ``bound`` marks the paper's value as a one-sided claim: "<" (the paper prints "< x"), ">" ("> x").
    """

    table: str
    case: str
    label: str
    metric: str | None = None
    words: tuple[tuple[str, str], ...] = ()
    checks: tuple[Check, ...] = ()
    one_sided: tuple[tuple[str, str], ...] = ()
    note: str = ""


def _order(metric: str, *ctrls: str) -> tuple[Check, ...]:
    """ctrls from largest to smallest value of metric."""
    return tuple(Check(metric, a, ">", b) for a, b in pairwise(ctrls))


_PTS = ("pi-paper", "ptsmc", "ptasmsc-v2")

ROWS: tuple[Row, ...] = (
    # ---------------------------------------------------------------------------- Table 5
    Row("Table 5", "case2_step", "Maximum overshoot (os%)", "overshoot_pct"),
    Row("Table 5", "case2_step", "Startup settling time (t_s)", "settling_time_s"),
    Row("Table 5", "case2_step", "Dynamic tracking quality", words=(
        ("pi-paper", "Substantial overshoot and oscillations"), ("ptsmc", "Overshoot eliminated; longer rise time"),
        ("ptasmsc-v2", "Highly efficient, rapid and stable")),
        checks=(Check("overshoot_pct", "pi-paper", ">", "ptsmc"), Check("rise_time_s", "ptsmc", ">", "ptasmsc-v2"),
                Check("settling_time_s", "ptsmc", ">", "ptasmsc-v2"))),
    Row("Table 5", "case3_reversal", "Overshoot mitigation", words=(
        ("pi-paper", "Poor (linear overshoot present)"), ("ptsmc", "High (sluggish step response)"),
        ("ptasmsc-v2", "Complete overshoot mitigation")),
        checks=(*_order("overshoot_pct", *_PTS), Check("rise_time_s", "ptsmc", ">", "ptasmsc-v2"))),
    Row("Table 5", "case3_reversal", "Stabilization duration", words=(
        ("pi-paper", "Slow tracking recovery"), ("ptsmc", "Delayed transition settling"),
        ("ptasmsc-v2", "Fastest stabilization")), checks=_order("settling_time_s", *_PTS)),
    Row("Table 5", "case3_reversal", "Transient current stress (i_q)", words=(
        ("pi-paper", "High peak current stress"), ("ptsmc", "Continuous periodic ripple"),
        ("ptasmsc-v2", "Optimized peak current containment")),
        checks=(Check("iq_peak_a", "pi-paper", ">", "ptasmsc-v2"),
                Check("iq_ripple_pp_a", "ptsmc", ">", "ptasmsc-v2"))),
    Row("Table 5", "case4_load_step", "Speed drop (rad/s, text of Case 4)", "speed_drop_rad_s"),
    Row("Table 5", "case4_load_step", "Speed drop ratio (Δω%)", "speed_drop_pct",
        note="the paper divides by 200 rad/s; Case 4 runs at 250 rad/s, ours use 250"),
    Row("Table 5", "case4_load_step", "Disturbance recovery time (t_rec)", "recovery_time_s"),
    Row("Table 5", "case4_load_step", "Peak quadrature current (i_q,max)", "iq_peak_a",
        one_sided=(("ptsmc", ">"),), note="over the whole run (start-up included); PTSMC printed as '> 35 A'"),
    Row("Table 5", "case5_multistep", "PI convergence time (text: 'nearly 0.2 s')", "settling_time_s"),
    Row("Table 5", "case5_multistep", "Transition tracking accuracy", words=(
        ("pi-paper", "Degradation during transitions"), ("ptsmc", "Sluggish transient adjustments"),
        ("ptasmsc-v2", "Highly precise tracking")), checks=_order("iae", *_PTS)),
    Row("Table 5", "case5_multistep", "Steady-state chattering (i_q)", words=(
        ("pi-paper", "Medium chattering level"), ("ptsmc", "Low (with periodic ripple)"), ("ptasmsc-v2", "Negligible")),
        checks=_order("iq_ripple_pp_a", *_PTS)),
    Row("Table 5", "case5_multistep", "Stator current profile", words=(
        ("pi-paper", "Oscillatory under varying steps"), ("ptsmc", "Noticeable high-frequency ripple"),
        ("ptasmsc-v2", "Smooth current trajectory")),
        checks=(Check("iq_ripple_pp_a", "ptsmc", ">", "ptasmsc-v2"),
                Check("iq_ripple_pp_a", "pi-paper", ">", "ptasmsc-v2"))),
    # ---------------------------------------------------------------------------- Table 6
    Row("Table 6", "case6a_step_load", "(1) Peak speed droop (rad/s)", "speed_drop_rad_s"),
    Row("Table 6", "case6a_step_load", "(1) Peak speed droop ratio (%)", "speed_drop_pct"),
    Row("Table 6", "case6a_step_load", "(1) Recovery/settling time (s)", "recovery_time_s"),
    Row("Table 6", "case6a_step_load", "(1) Current chattering (i_q* ripple)", words=(
        ("pi-paper", "Negligible"), ("ptsmc", "Severe"), ("ptasmsc-v2", "Minimized")),
        checks=(Check("iq_ripple_pp_a", "ptsmc", ">", "pi-paper"),
                Check("iq_ripple_pp_a", "ptsmc", ">", "ptasmsc-v2"))),
    Row("Table 6", "case6b_sine_load", "(2) Tracking error ripple (rad/s p-p = 2 × '±x')", "speed_ripple_pp_rad_s"),
    Row("Table 6", "case6b_sine_load", "(2) Phase lag (deg)", "phase_lag_deg", one_sided=(("ptasmsc-v2", "<"),)),
    Row("Table 6", "case6b_sine_load", "(2) THD of i_q (%)", "iq_thd_pct"),
    Row("Table 6", "case6c_cogging", "(3) Speed modulation ripple (rad/s p-p = 2 × '±x')", "speed_ripple_pp_rad_s",
        one_sided=(("ptasmsc-v2", "<"),)),
    Row("Table 6", "case6c_cogging", "(3) Torque ripple factor (%)", "torque_ripple_pct"),
    Row("Table 6", "case6c_cogging", "(3) Steady-state bounds (rad/s p-p = 2 × '±x')", "speed_ripple_pp_rad_s",
        one_sided=(("ptasmsc-v2", "<"),), note="the same numbers as the ripple row"),
    Row("Table 6", "case6d_noise_shift", "(4) Tracking standard dev. (rad/s)", "tracking_std_rad_s"),
    Row("Table 6", "case6d_noise_shift", "(4) Convergence time (T_p) boundary", words=(
        ("pi-paper", "Violated"), ("ptsmc", "Preserved"), ("ptasmsc-v2", "Fully bounded")),
        note="no reference step in this case, so there is no convergence time to measure"),
    Row("Table 6", "case6d_noise_shift", "(4) System stability status", words=(
        ("pi-paper", "Unstable/oscillatory"), ("ptsmc", "Stable (high chatter)"), ("ptasmsc-v2", "Highly stable")),
        checks=(Check("tracking_std_rad_s", "pi-paper", ">", "noise_std"),
                Check("iq_ripple_pp_a", "ptsmc", ">", "ptasmsc-v2")),
        note="'unstable' read as: the true-speed error exceeds the sensor noise itself"),
    # ------------------------------------------------------------------- Case 1 (text)
    Row("Case 1 text", "case1_tuning", "V2 chattering, i_q p-p (Fig. 4a)", "iq_ripple_pp_a"),
)
"""Every claim row, in the order of the paper."""


@dataclass(frozen=True, slots=True)
class TextClaim:
    """A number from the paper's text that differs from its tables."""

    case: str
    controller: str
    metric: str
    value: float
    source: str


TEXT_CLAIMS: tuple[TextClaim, ...] = (
    TextClaim("case2_step", "pi-paper", "overshoot_pct", 20.0, "text of Case 2"),
    TextClaim("case2_step", "pi-paper", "settling_time_s", 0.25, "text of Case 2"),
    TextClaim("case2_step", "ptsmc", "settling_time_s", 0.05, "text of Case 2"),
    TextClaim("case2_step", "ptasmsc-v2", "settling_time_s", 0.03, "text of Case 2, Fig. 5"),
    TextClaim("case2_step", "ptasmsc-v2", "overshoot_pct", 0.0, "abstract, conclusions, Fig. 5"),
    TextClaim("case4_load_step", "ptasmsc-v2", "speed_drop_pct", 0.04, "Fig. 7 caption, conclusions"),
    TextClaim("case4_load_step", "ptasmsc-v2", "recovery_time_s", 0.01, "Fig. 7 caption, conclusions"),
)


TABLE4_C1: tuple[float, float] = (464.0, 60.0)
"""Table 3/4 gain c1 = c4 (1/s) of (V1, V2), as printed."""
TABLE4_C1_RATIO = 7.8
"""Table 4: "7.8× reduction" of c1 from V1 to V2."""
TABLE4_BOUNDARY = (0.010, 0.020)
"""Case 1 text: boundary layer 1/μ from 0.010 to 0.020 rad/s ("2× wider")."""
TABLE4_EPS_RATIO = 10.0
"""Table 4: "10× increase" of ε."""
D_MAX = 1000.0
"""The paper's d_max (rad/s²) in the reaching condition ε >= d_max (Case 1 text)."""
