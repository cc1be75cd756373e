"""One run of a sweep: the scenario and drive settings for a run's inputs, simulated, as a table row.

Rows are plain dicts (``run``, ``controller``, ``plant``, the inputs, the 14 metrics, ``status``,
``fault``, ``error``) so that they travel between processes and Dask workers cheaply. A run that
faults (a drive trip) or diverges (the plant state stops being finite) is a row like any other; its
metrics are those of the series up to the end (fault) or None (diverged).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from functools import lru_cache
from typing import TYPE_CHECKING, Any

from firmware_sim.core.faults import FAULT_NAMES
from host.analysis.metrics import METRIC_KEYS
from host.errors import HostError
from host.scenario import Noise, ParamShift, Scenario, load_scenario
from host.sweep.space import PLANT_KEYS, Space, validate_inputs

if TYPE_CHECKING:
    from host.sweep.batch import SetupCache

DRIVE_KEYS: tuple[str, ...] = ("encoder_counts", "adc_bits", "current_limit_a", "speed_loop_divider")
"""Keys that are DriveCfg settings of the same name."""

STATUSES: tuple[str, ...] = ("ok", "fault", "diverged", "invalid")
"""Row status: ran to the end; the drive tripped (``fault`` names the trip); the plant diverged; the
drawn inputs were outside a key's range or the drive refused the settings (``error`` says why)."""


@dataclass(frozen=True, slots=True)
class SweepSpec:
    """Everything a worker needs to run any run of a sweep (small and picklable)."""

    scenario_path: str
    controllers: tuple[str, ...]
    space: Space

    @property
    def n_rows(self) -> int:
        """Rows of the sweep: controllers × plants."""
        return len(self.controllers) * self.space.n_runs

    def row_target(self, k: int) -> tuple[str, int]:
        """(controller, plant index) of row k; rows are ordered by plant, then controller, so every
        controller sees the same plants and a partial sweep compares controllers fairly."""
        if not 0 <= k < self.n_rows:
            raise HostError(f"run {k} is not in this sweep (0..{self.n_rows - 1})")
        plant, c = divmod(k, len(self.controllers))
        return self.controllers[c], plant


@lru_cache(maxsize=16)
def _scenario(path: str) -> Scenario:
    return load_scenario(path)


def check_applicable(sc: Scenario, keys: Sequence[str]) -> None:
    """HostError if a key varies something the scenario does not have (a load it has no step for ...)."""
    if "load_step_nm" in keys and not sc.load_steps:
        raise HostError(f"key load_step_nm: scenario {sc.name} has no load steps")
    if "sine_amplitude_nm" in keys and sc.sine_load is None:
        raise HostError(f"key sine_amplitude_nm: scenario {sc.name} has no sinusoidal load")
    if "load_scale" in keys and not sc.load_steps and sc.sine_load is None:
        raise HostError(f"key load_scale: scenario {sc.name} has no load")


def apply_inputs(sc: Scenario, values: Mapping[str, float]) -> tuple[Scenario, dict[str, object]]:
    """The scenario and DriveCfg overrides of a run with these inputs (keys of host.sweep.space.KEYS)."""
    factors = {k: float(values[k]) for k in PLANT_KEYS if k in values}
    if factors:
        base = ParamShift(t_s=0.0, **factors)
        shifts = (base, *(replace(s, **{k: getattr(s, k) * factors.get(k, 1.0) for k in PLANT_KEYS})
                          for s in sc.param_shifts))
        sc = replace(sc, param_shifts=shifts)
    scale = float(values.get("load_scale", 1.0))
    steps = sc.load_steps
    if "load_step_nm" in values:
        steps = tuple(replace(s, torque_nm=float(values["load_step_nm"])) for s in steps)
    if "load_scale" in values:
        steps = tuple(replace(s, torque_nm=s.torque_nm * scale) for s in steps)
    sine = sc.sine_load
    if sine is not None and "sine_amplitude_nm" in values:
        sine = replace(sine, amplitude_nm=float(values["sine_amplitude_nm"]))
    if sine is not None and "load_scale" in values:
        sine = replace(sine, amplitude_nm=sine.amplitude_nm * scale, offset_nm=sine.offset_nm * scale)
    noise = Noise(float(values.get("speed_noise_std", sc.noise.speed_std_rad_s)),
                  float(values.get("current_noise_std", sc.noise.current_std_a)),
                  int(values.get("noise_seed", sc.noise.seed)))
    sc = replace(sc, load_steps=steps, sine_load=sine, noise=noise)
    overrides: dict[str, object] = {}
    for key in DRIVE_KEYS:
        if key in values:
            v = values[key]
            overrides[key] = int(v) if key in ("encoder_counts", "adc_bits", "speed_loop_divider") else float(v)
    return sc, overrides


def run_inputs(spec: SweepSpec, k: int) -> tuple[str, int, dict[str, float], Scenario, dict[str, object]]:
    """Controller, plant index, inputs, scenario and drive overrides of row k."""
    controller, plant = spec.row_target(k)
    values = spec.space.inputs(plant)
    sc, overrides = apply_inputs(_scenario(spec.scenario_path), values)
    return controller, plant, values, sc, overrides


def _row(k: int, controller: str, plant: int, values: Mapping[str, float]) -> dict[str, Any]:
    return {"run": k, "controller": controller, "plant": plant, **values}


def _finish(row: dict[str, Any], metrics: Mapping[str, float | None] | None, status: str, fault: str = "",
            error: str = "") -> dict[str, Any]:
    metrics = metrics or {}
    row.update({key: metrics.get(key) for key in METRIC_KEYS})
    row.update({"status": status, "fault": fault, "error": error})
    return row


def _fault_name(code: int) -> str:
    return FAULT_NAMES[code] if code < len(FAULT_NAMES) else str(code)


class RowsBatch:
    """Rows of one batch of a sweep in three steps: set up (here, Python), :meth:`run` (the compiled
    batch calls, host.sweep.batch: ticks, then metrics; the GIL is released meanwhile) and :meth:`rows` (a
    dict per run, Python).

    ``run_rows`` does the three in a row; ``host.sweep.engine.run_local`` overlaps one batch's :meth:`run`
    with the set-up and :meth:`rows` of its neighbours, and passes every batch the same ``cache``
    (:class:`host.sweep.batch.SetupCache`). Never raises for a run that faults, diverges or has bad inputs.
    """

    def __init__(self, spec: SweepSpec, rows: Sequence[int], cache: SetupCache | None = None) -> None:
        from host.sweep.batch import Batch

        self._out: list[dict[str, Any]] = []
        self._todo: list[dict[str, Any]] = []
        items: list[tuple[Scenario, str, dict[str, object]]] = []
        for k in rows:
            controller, plant, values, sc, overrides = run_inputs(spec, k)
            row = _row(k, controller, plant, values)
            self._out.append(row)
            reason = validate_inputs({key: values[key] for key in spec.space.keys})
            if reason is not None:
                _finish(row, None, "invalid", error=reason)
            else:
                self._todo.append(row)
                items.append((sc, controller, overrides))
        self._batch = Batch(items, cache)

    def run(self, in_parallel: bool = True) -> RowsBatch:
        """Run the batch's drives (compiled; on numba's threads, or on the calling thread alone:
        :meth:`host.sweep.batch.Batch.run`)."""
        self._batch.run(in_parallel)
        return self

    def rows(self) -> list[dict[str, Any]]:
        """The batch's rows, in order (after :meth:`run`)."""
        for row, res in zip(self._todo, self._batch.results(), strict=True):
            if res.diverged:
                _finish(row, None, "diverged", "PlantDiverged", res.error)
            elif res.metrics is None:
                _finish(row, None, "invalid", error=res.error)
            elif res.fault:
                _finish(row, res.metrics, "fault", _fault_name(res.fault))
            else:
                _finish(row, res.metrics, "ok")
        return self._out


def run_rows(spec: SweepSpec, rows: Sequence[int]) -> list[dict[str, Any]]:
    """Rows ``rows`` of the sweep, in order (one batch: every valid run in one compiled batch call per
    scenario segment, host.sweep.batch). Never raises for a run that faults, diverges or has bad inputs."""
    return RowsBatch(spec, rows).run().rows()


def is_number(value: object) -> bool:
    """A finite float or int (not None, not bool)."""
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
