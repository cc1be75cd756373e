"""Plain-text rendering of metrics for the terminal."""

from __future__ import annotations

from collections.abc import Mapping

UNITS = {
    "overshoot_pct": "%", "rise_time_s": "s", "settling_time_s": "s", "speed_drop_rad_s": "rad/s",
    "speed_drop_pct": "%", "recovery_time_s": "s", "iq_peak_a": "A", "iq_ripple_pp_a": "A",
    "speed_ripple_pp_rad_s": "rad/s", "tracking_std_rad_s": "rad/s", "iae": "rad", "phase_lag_deg": "deg",
    "iq_thd_pct": "%", "torque_ripple_pct": "%",
}


def format_value(value: float | None) -> str:
    """A metric value with 4 significant digits, or a dash where it does not apply."""
    return "—" if value is None else f"{value:.4g}"


def metrics_table(metrics: Mapping[str, float | None]) -> str:
    """Two aligned columns, metric and value with unit; metrics that do not apply are left out."""
    rows = [(k, format_value(v), UNITS.get(k, "")) for k, v in metrics.items() if v is not None]
    width = max((len(k) for k, _, _ in rows), default=0)
    return "\n".join(f"  {k:<{width}}  {v} {u}" for k, v, u in rows)
