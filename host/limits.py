"""A scenario checked against what the bus can carry (the DBC's signal ranges) and what the drive
accepts (its limits, read over CAN), before a drive is brought up: a value out of range fails with
the scenario key, instead of an encode error mid-run or a setpoint the drive silently refuses.
"""

from __future__ import annotations

from collections.abc import Iterator

from host.errors import ScenarioError
from host.scenario import Scenario

COGGING_ORDERS = {6: "Harmonic6Amp", 12: "Harmonic12Amp"}
"""Cogging harmonics the bench's BenchCogging frame carries."""


def _values(sc: Scenario) -> Iterator[tuple[str, str, str, float]]:
    """(scenario key, message, signal, value) for every value the supervisor puts on the bus."""
    prev = 0.0
    for i, ev in enumerate(sc.speed):
        yield f"speed[{i}].target_rad_s", "SpeedSetpoint", "SpeedRef", ev.target_rad_s
        if ev.ramp_s > 0:
            yield f"speed[{i}].ramp_s", "SpeedSetpoint", "AccelFeedForward", (ev.target_rad_s - prev) / ev.ramp_s
        prev = ev.target_rad_s
    offset = sc.sine_load.offset_nm if sc.sine_load is not None else 0.0
    for i, st in enumerate(sc.load_steps):
        yield f"load.steps[{i}].torque_nm", "BenchLoad", "LoadTorque", st.torque_nm
        if offset:
            yield f"load.steps[{i}].torque_nm", "BenchLoad", "LoadTorque", st.torque_nm + offset
    if sc.sine_load is not None:
        yield "load.sine.offset_nm", "BenchLoad", "LoadTorque", offset
        yield "load.sine.amplitude_nm", "BenchLoad", "SineAmplitude", sc.sine_load.amplitude_nm
        yield "load.sine.freq_hz", "BenchLoad", "SineFrequency", sc.sine_load.freq_hz
    if sc.cogging is not None:
        for i, (order, amp) in enumerate(sc.cogging.amplitudes_nm):
            if order not in COGGING_ORDERS:
                raise ScenarioError(sc.path, f"cogging.harmonics[{i}].order",
                                    f"harmonic {order} cannot be sent to the bench over CAN (BenchCogging "
                                    f"carries orders {', '.join(map(str, COGGING_ORDERS))})")
            yield f"cogging.harmonics[{i}].amplitude_nm", "BenchCogging", COGGING_ORDERS[order], amp
    for i, sh in enumerate(sc.param_shifts):
        for field, signal in (("R_s", "RsFactor"), ("L", "LFactor"), ("psi_f", "PsiFactor"), ("J", "JFactor"),
                              ("B", "BFactor")):
            yield f"param_shifts[{i}].{field}", "BenchPlantShift", signal, getattr(sh, field)
    yield "noise.speed_std_rad_s", "BenchNoise", "SpeedStd", sc.noise.speed_std_rad_s
    yield "noise.current_std_a", "BenchNoise", "CurrentStd", sc.noise.current_std_a
    yield "noise.seed", "BenchNoise", "Seed", float(sc.noise.seed)


def check_bus_ranges(sc: Scenario, codec: object) -> None:
    """ScenarioError naming the key of the first value outside its DBC signal's [minimum, maximum].

    ``codec`` is a :class:`firmware_sim.can_node.database.Codec` (its ``message(name)`` is cantools').
    """
    for key, message, signal, value in _values(sc):
        sig = codec.message(message).get_signal_by_name(signal)  # type: ignore[attr-defined]
        lo, hi = sig.minimum, sig.maximum
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            raise ScenarioError(sc.path, key, f"{value:g} {sig.unit or ''} is outside the range of {message}."
                                f"{signal} in the DBC ({lo:g} to {hi:g})".replace("  ", " "))


def check_drive_limits(sc: Scenario, speed_limit_rad_s: float) -> None:
    """ScenarioError naming the key of a speed target beyond the drive's speed limit (read over CAN)."""
    for i, ev in enumerate(sc.speed):
        if abs(ev.target_rad_s) > speed_limit_rad_s + 1e-6:
            raise ScenarioError(sc.path, f"speed[{i}].target_rad_s",
                                f"{ev.target_rad_s:g} rad/s is beyond the drive's speed limit "
                                f"{speed_limit_rad_s:g} rad/s (parameter speed_limit_rad_s); the drive would "
                                "refuse the setpoint")
