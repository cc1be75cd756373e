"""What a sweep varies: the keys, their distributions (``--vary``) and grids (``--grid``), and per-run inputs.

A *key* names one input of a run (a plant factor, a load, a noise level, a sensor or drive setting);
:data:`KEYS` lists them with what they change. ``--vary KEY=DIST`` draws the key for every run
(Monte Carlo); ``--grid KEY=v1,v2,...`` takes the full factorial of all grid keys. Both may be mixed:
the grid points are repeated ``--runs`` times, and each repetition draws the ``--vary`` keys afresh.

Run K's draws come from ``numpy.random.default_rng(SeedSequence([seed, K]))`` and nothing else, so a
run's inputs do not depend on how many workers there are or how runs are batched.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from host.errors import HostError


@dataclass(frozen=True, slots=True)
class KeyInfo:
    """One sweepable input: what it is (with its unit), whether it is a whole number, and its lower bound."""

    description: str
    integer: bool = False
    minimum: float = 0.0
    strict: bool = True  # value must be > minimum (else >= minimum)


PLANT_KEYS: tuple[str, ...] = ("R_s", "L", "psi_f", "J", "B")
"""Factors on the true plant's parameters (1 = Table 2), from t = 0; the scenario's own param_shifts
are applied on top (their factors are multiplied by these)."""

KEYS: dict[str, KeyInfo] = {
    **{k: KeyInfo(f"factor on the true plant's {k} (1 = nominal; the firmware keeps the nominal model)")
       for k in PLANT_KEYS},
    "load_scale": KeyInfo("factor on every load of the scenario: load steps, sine offset and amplitude",
                          minimum=0.0, strict=False),
    "load_step_nm": KeyInfo("torque (N·m) of every load step of the scenario (replaces the scenario's)",
                            minimum=-math.inf),
    "sine_amplitude_nm": KeyInfo("amplitude (N·m) of the scenario's sinusoidal load", minimum=0.0, strict=False),
    "speed_noise_std": KeyInfo("speed measurement noise standard deviation (rad/s)", minimum=0.0, strict=False),
    "current_noise_std": KeyInfo("phase-current measurement noise standard deviation (A)", minimum=0.0,
                                 strict=False),
    "noise_seed": KeyInfo("seed of the drive's noise generator (default: drawn per run)", integer=True,
                          minimum=0.0, strict=False),
    "encoder_counts": KeyInfo("encoder counts per revolution (0 = ideal)", integer=True, minimum=0.0,
                              strict=False),
    "adc_bits": KeyInfo("phase-current ADC resolution (bits; 0 = ideal)", integer=True, minimum=0.0,
                        strict=False),
    "current_limit_a": KeyInfo("q-axis current reference limit (A)"),
    "speed_loop_divider": KeyInfo("speed loop runs every this many 10 kHz ticks (1 = 10 kHz, 10 = 1 kHz)",
                                  integer=True, minimum=1.0, strict=False),
}
"""Every key ``--vary`` and ``--grid`` accept."""

DISTRIBUTIONS: dict[str, str] = {
    "uniform": "uniform:a:b (a <= b)",
    "normal": "normal:mu:sigma (sigma >= 0)",
    "lognormal": "lognormal:mu:sigma (of log(x); sigma >= 0)",
    "choice": "choice:v1,v2,... (equally likely)",
}
"""Distribution forms ``--vary`` accepts."""


@dataclass(frozen=True, slots=True)
class Dist:
    """A distribution of one key: kind (a :data:`DISTRIBUTIONS` key) and its parameters."""

    kind: str
    params: tuple[float, ...]

    def draw(self, rng: np.random.Generator) -> float:
        """One value."""
        if self.kind == "uniform":
            return float(rng.uniform(self.params[0], self.params[1]))
        if self.kind == "normal":
            return float(rng.normal(self.params[0], self.params[1]))
        if self.kind == "lognormal":
            return float(rng.lognormal(self.params[0], self.params[1]))
        return float(self.params[int(rng.integers(len(self.params)))])


def _allowed_keys() -> str:
    return ", ".join(KEYS)


def _split(text: str, option: str) -> tuple[str, str]:
    key, sep, value = text.partition("=")
    key = key.strip()
    if not sep or not key or not value.strip():
        raise HostError(f"{option} {text!r}: expected KEY=VALUE; keys: {_allowed_keys()}")
    if key not in KEYS:
        raise HostError(f"{option} {text!r}: unknown key {key!r}; allowed keys: {_allowed_keys()}")
    return key, value.strip()


def _number(text: str, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise HostError(f"{what}: {text!r} is not a number") from None
    if not math.isfinite(value):
        raise HostError(f"{what}: {text!r} is not a finite number")
    return value


def check_value(key: str, value: float, what: str) -> float:
    """``value`` if it is allowed for ``key``, else HostError naming the key and the allowed range."""
    info = KEYS[key]
    if info.integer and value != int(value):
        raise HostError(f"{what}: {key} must be a whole number, got {value:g}")
    ok = value > info.minimum if info.strict else value >= info.minimum
    if not ok:
        rel = ">" if info.strict else ">="
        raise HostError(f"{what}: {key} must be {rel} {info.minimum:g} ({info.description}), got {value:g}")
    return float(int(value)) if info.integer else value


def parse_vary(text: str) -> tuple[str, Dist]:
    """``KEY=DIST`` → (key, distribution); HostError naming the key and the allowed forms if it is bad."""
    key, spec = _split(text, "--vary")
    what = f"--vary {text!r}"
    kind, _, rest = spec.partition(":")
    if kind not in DISTRIBUTIONS:
        raise HostError(f"{what}: unknown distribution {kind!r} for {key}; allowed: "
                        + "; ".join(DISTRIBUTIONS.values()))
    parts = rest.split(",") if kind == "choice" else rest.split(":")
    if not rest or any(not p.strip() for p in parts):
        raise HostError(f"{what}: {key}: expected {DISTRIBUTIONS[kind]}")
    values = tuple(_number(p.strip(), f"{what}: {key}") for p in parts)
    if kind == "choice":
        return key, Dist(kind, tuple(check_value(key, v, what) for v in values))
    if len(values) != 2:
        raise HostError(f"{what}: {key}: expected {DISTRIBUTIONS[kind]}, got {len(values)} parameters")
    a, b = values
    if kind == "uniform":
        if a > b:
            raise HostError(f"{what}: {key}: uniform needs a <= b, got {a:g} > {b:g}")
        check_value(key, a, what)
        check_value(key, b, what)
        if KEYS[key].integer:
            raise HostError(f"{what}: {key} is a whole number: use choice:v1,v2,...")
    elif b < 0:
        raise HostError(f"{what}: {key}: sigma must be >= 0, got {b:g}")
    elif KEYS[key].integer:
        raise HostError(f"{what}: {key} is a whole number: use choice:v1,v2,...")
    elif kind == "normal" and KEYS[key].minimum > -math.inf:
        # a normal can fall below the key's minimum; such a draw is recorded as a failed run with its reason
        pass
    return key, Dist(kind, values)


def parse_grid(text: str) -> tuple[str, tuple[float, ...]]:
    """``KEY=v1,v2,...`` → (key, values); HostError naming the key if it is bad."""
    key, spec = _split(text, "--grid")
    what = f"--grid {text!r}"
    parts = spec.split(",")
    if any(not p.strip() for p in parts):
        raise HostError(f"{what}: {key}: expected v1,v2,... (numbers separated by commas)")
    return key, tuple(check_value(key, _number(p.strip(), f"{what}: {key}"), what) for p in parts)


@dataclass(frozen=True, slots=True)
class Space:
    """The inputs of a sweep: grid keys (full factorial), varied keys, repetitions and the seed."""

    grid: tuple[tuple[str, tuple[float, ...]], ...] = ()
    vary: tuple[tuple[str, Dist], ...] = ()
    runs: int = 1
    seed: int = 0

    @classmethod
    def from_options(cls, vary: Sequence[str], grid: Sequence[str], runs: int, seed: int) -> Space:
        """Parse the command line's ``--vary`` and ``--grid`` options; a key may appear only once."""
        if runs < 1:
            raise HostError(f"--runs must be >= 1, got {runs}")
        if seed < 0:
            raise HostError(f"--seed must be >= 0, got {seed}")
        g = [parse_grid(x) for x in grid]
        v = [parse_vary(x) for x in vary]
        seen: set[str] = set()
        for key in [k for k, _ in g] + [k for k, _ in v]:
            if key in seen:
                raise HostError(f"key {key} is given more than once in --vary/--grid")
            seen.add(key)
        return cls(tuple(g), tuple(v), runs, seed)

    @property
    def keys(self) -> tuple[str, ...]:
        """Varied keys, grid keys first."""
        return tuple(k for k, _ in self.grid) + tuple(k for k, _ in self.vary)

    @property
    def n_points(self) -> int:
        """Number of grid points (1 without a grid)."""
        return math.prod(len(vals) for _, vals in self.grid)

    @property
    def n_runs(self) -> int:
        """Plants per controller: grid points × runs."""
        return self.n_points * self.runs

    def inputs(self, k: int) -> dict[str, float]:
        """Inputs of run k (0 <= k < n_runs), plus ``noise_seed`` (drawn unless a key sets it); whole-number
        keys are ints.

        Raises HostError if a draw falls outside the key's allowed range (the caller records it).
        """
        if not 0 <= k < self.n_runs:
            raise HostError(f"run {k} is not in this sweep (0..{self.n_runs - 1})")
        rng = np.random.default_rng(np.random.SeedSequence([self.seed, k]))
        point = k // self.runs
        values: dict[str, float] = {}
        if self.grid:
            combo = next(itertools.islice(itertools.product(*(vals for _, vals in self.grid)), point, None))
            values.update(zip((key for key, _ in self.grid), combo, strict=True))
        noise_seed = int(rng.integers(2**32))
        for key, dist in self.vary:
            values[key] = dist.draw(rng)
        values.setdefault("noise_seed", noise_seed)
        return {k: int(v) if KEYS[k].integer else v for k, v in values.items()}


def validate_inputs(values: Mapping[str, float]) -> str | None:
    """Why these drawn inputs are not a valid run (a draw outside a key's range), or None."""
    for key, value in values.items():
        try:
            check_value(key, value, "drawn value")
        except HostError as exc:
            return str(exc)
    return None
