"""PTASMSC / PTSMC law: gains of the notes, constraints, the power term against its formula."""

import math

import numba
import numpy as np
import pytest

from firmware_sim.control.presets import PTASMSC_V1, PTASMSC_V2, PTSMC
from firmware_sim.control.smc import (
    TANH_IS_ONE_F32,
    TANH_IS_ONE_F64,
    SmcPars,
    paper_table_gains,
    power_term,
    predefined_time_gains,
    saturating_tanh,
    smc_speed_step,
    switching_exponent,
)
from firmware_sim.errors import ConfigError


def test_gains_from_the_equations_match_the_notes():
    c1, c2 = predefined_time_gains(1.2, 0.5, 0.05)
    assert (round(c1, 1), round(c2, 1)) == (488.3, 122.1)
    c1, c2 = predefined_time_gains(1.1, 0.8, 0.08)
    assert (round(c1, 2), round(c2, 2)) == (73.24, 18.31)


def test_paper_table_gains_match_table_3_within_rounding():
    assert paper_table_gains(1.2, 0.5, 0.05)[0] == pytest.approx(464, abs=0.5)
    assert paper_table_gains(1.1, 0.8, 0.08)[0] == pytest.approx(60, abs=0.6)
    ratio_eq = predefined_time_gains(1.2, 0.5, 0.05)[0] / predefined_time_gains(1.1, 0.8, 0.08)[0]
    assert ratio_eq == pytest.approx(6.67, abs=0.01)  # the "7.8x reduction" is 6.67x by the equations


def test_preset_gain_source_switch():
    eq = PTASMSC_V2.gain_values()
    table = SmcPars(**{**_fields(PTASMSC_V2), "gains": "paper-table"}).gain_values()
    assert eq[0] == pytest.approx(73.24, abs=0.01) and eq[2] == eq[0]
    assert table[0] == pytest.approx(59.5, abs=0.1) and table[1] == pytest.approx(table[0] / 4)


def _fields(p: SmcPars) -> dict:
    return {name: getattr(p, name) for name in SmcPars.__slots__}


@pytest.mark.parametrize("change, fragment", [
    ({"k": 0.9}, "1 <= k < 2"), ({"k": 2.0}, "1 <= k < 2"),
    ({"delta": 0.0}, "0 < δ < 1"), ({"delta": 1.0}, "0 < δ < 1"),
    ({"k": 1.45, "delta": 0.8}, "2k < 2 + δ"),
    ({"T_p1": 0.0}, "T_p1 > 0"), ({"T_p2": -1.0}, "T_p2 > 0"),
    ({"beta1": 1.1, "beta2": 1.5}, "β1 > β2 > 1"), ({"beta2": 1.0}, "β1 > β2 > 1"),
    ({"b": 0.0}, "0 < b < 1"), ({"b": 1.0}, "0 < b < 1"),
    ({"b": 0.39999, "k": 1.1, "delta": 0.8, "beta1": 1.5}, None),
    ({"b": 0.45}, "b < 2k − 1 − δ"),
    ({"mu": 0.0}, "μ > 0"), ({"eps": -1.0}, "ε >= 0"), ({"gains": "table"}, "gains is"),
])
def test_each_constraint_violation_is_rejected_with_its_name_and_value(change, fragment):
    kwargs = {**_fields(PTASMSC_V2), **change}
    if fragment is None:
        SmcPars(**kwargs)
        return
    with pytest.raises(ConfigError) as info:
        SmcPars(**kwargs)
    assert fragment in str(info.value)
    for value in change.values():
        if isinstance(value, float) and fragment not in ("2k < 2 + δ",):
            assert f"{value}" in str(info.value) or fragment == "b < 2k − 1 − δ"


def _power_reference(x, k, delta, nu, mu, beta1, beta2, b, dual):
    """Eq. 15's term written directly from the paper (with the notes' resolutions)."""
    a = abs(x)
    if a == 0:
        return 0.0
    sigma = math.tanh(nu * (a - 1)) if nu > 0 else float(np.sign(a - 1))
    h = beta1 * a**b + beta2 / a**b if dual else 2.0
    return a ** (2 * k - 1 + delta * sigma) * h * math.tanh(mu * x)


@pytest.mark.parametrize("pars", [PTASMSC_V1, PTASMSC_V2, PTSMC], ids=["v1", "v2", "ptsmc"])
@pytest.mark.parametrize("x", [-1000.0, -3.0, -1.0, -0.2, -1e-6, 0.0, 1e-6, 0.05, 0.9999, 1.0, 2.5, 200.0])
def test_power_term_matches_the_equation(pars, x):
    args = (pars.k, pars.delta, pars.nu, pars.mu, pars.beta1, pars.beta2, pars.b, pars.dual_gain)
    expected = _power_reference(x, *args)
    assert power_term(x, *args) == pytest.approx(expected, rel=1e-12, abs=1e-300)
    got32 = power_term(*(np.float32(v) for v in (x, *args[:-1])), pars.dual_gain)
    assert got32 == pytest.approx(expected, rel=2e-5, abs=1e-6)


def test_power_term_is_finite_and_zero_at_zero_error():
    for pars in (PTASMSC_V1, PTASMSC_V2):
        args = (pars.k, pars.delta, pars.nu, pars.mu, pars.beta1, pars.beta2, pars.b, True)
        assert power_term(0.0, *args) == 0.0
        assert abs(power_term(1e-30, *args)) < 1e-20


def test_switching_exponent_branches():
    assert switching_exponent(2.0, 1.1, 0.8, 0.0) == pytest.approx(2.2 - 1 + 0.8)
    assert switching_exponent(0.5, 1.1, 0.8, 0.0) == pytest.approx(2.2 - 1 - 0.8)
    assert switching_exponent(1.0, 1.1, 0.8, 0.0) == pytest.approx(1.2)
    assert switching_exponent(1.05, 1.1, 0.8, 10.0) == pytest.approx(1.2 + 0.8 * math.tanh(0.5))


def _step(e, sigma, pars, i_max=35.0, T_s=1e-4, ff=0.0, g=0.003 / 1.0962):
    c1, c2, c4, c5 = pars.gain_values()
    return smc_speed_step(e, sigma, ff, c1, c2, c4, c5, pars.eps, pars.k, pars.delta, pars.nu, pars.mu,
                          pars.beta1, pars.beta2, pars.b, pars.dual_gain, T_s, g, i_max)


def test_law_output_clips_and_stops_integrating_while_saturated():
    i_ref, sigma, s = _step(200.0, 0.0, PTASMSC_V2)
    assert i_ref == 35.0 and sigma == 0.0 and s == 200.0
    i_ref, sigma, _ = _step(-200.0, 0.0, PTASMSC_V2)
    assert i_ref == -35.0 and sigma == 0.0
    # unsaturated: integrates c1·e + c2·P(e) over T_s
    i_ref, sigma, _ = _step(0.01, 0.0, PTASMSC_V2)
    c1, c2, _, _ = PTASMSC_V2.gain_values()
    p = PTASMSC_V2
    assert abs(i_ref) < 35.0
    assert sigma == pytest.approx(1e-4 * (c1 * 0.01 + c2 * _power_reference(
        0.01, p.k, p.delta, p.nu, p.mu, p.beta1, p.beta2, p.b, True)))


def test_law_equals_eq17_when_unsaturated():
    p = PTASMSC_V1
    c1, c2, c4, c5 = p.gain_values()
    e, sigma, ff = 0.003, -0.001, 12.0
    s = e + sigma
    args = (p.k, p.delta, p.nu, p.mu, p.beta1, p.beta2, p.b, True)
    u = (ff + c1 * e + c2 * _power_reference(e, *args) + c4 * s + c5 * _power_reference(s, *args)
         + p.eps * math.tanh(p.mu * s))
    i_ref, _, s_out = _step(e, sigma, p, ff=ff, i_max=1e9)
    assert s_out == pytest.approx(s)
    assert i_ref == pytest.approx(0.003 / 1.0962 * u, rel=1e-12)


def test_law_stays_float32():
    f = np.float32
    p = PTASMSC_V2
    c1, c2, c4, c5 = p.gain_values()
    smc_speed_step(*(f(v) for v in (1.0, 0.0, 0.0, c1, c2, c4, c5, p.eps, p.k, p.delta, p.nu, p.mu, p.beta1,
                                     p.beta2, p.b)), True, f(1e-4), f(0.0027), f(35.0))
    power_term(*(f(v) for v in (0.5, p.k, p.delta, p.nu, p.mu, p.beta1, p.beta2, p.b)), True)
    switching_exponent(f(0.5), f(p.k), f(p.delta), f(p.nu))
    for kernel in (smc_speed_step, power_term, switching_exponent):
        sigs = [s for s in kernel.nopython_signatures if s.args and s.args[0] == numba.float32]
        assert sigs, kernel.__name__
        for sig in sigs:
            ret = sig.return_type
            types = ret.types if hasattr(ret, "types") else (ret,)
            assert all(t == numba.float32 for t in types), f"{kernel.__name__}: {sig}"


@numba.njit
def _tanh_mismatches(x):
    """Indices where saturating_tanh differs from the libm's tanh (compiled np.tanh), bit for bit."""
    bad = []
    for i in range(x.shape[0]):
        a = saturating_tanh(x[i])
        b = np.tanh(x[i])
        if a != b or np.signbit(a) != np.signbit(b):
            bad.append(i)
    return bad


@numba.njit
def _libm_tanh(x):
    return np.tanh(x)


def _floats32(lo, hi):
    """Every float32 in [lo, hi)."""
    bits = np.arange(np.float32(lo).view(np.int32), np.float32(hi).view(np.int32), dtype=np.int32)
    return bits.view(np.float32)


def test_saturating_tanh_is_the_libm_tanh_bit_for_bit():
    # every float32 of both signs from below the saturation point to beyond glibc's own cut (22), where
    # the shortcut takes over; one gap would be a different firmware
    x = _floats32(8.5, 32.0)
    assert x.size > 16_000_000
    for signed in (x, -x):
        assert _tanh_mismatches(signed) == []
    assert saturating_tanh(np.float32(TANH_IS_ONE_F32)) == np.float32(1.0)
    assert saturating_tanh(np.float32(-TANH_IS_ONE_F32)) == np.float32(-1.0)
    # the bounds are tight: a little below them the libm's tanh is not 1
    assert _libm_tanh(np.float32(9.0)) < np.float32(1.0) and _libm_tanh(19.0) < 1.0
    rng = np.random.default_rng(3)
    wide = np.concatenate([rng.uniform(-40, 40, 200_000), rng.uniform(18.5, 20.0, 200_000),
                           [0.0, -0.0, np.inf, -np.inf, TANH_IS_ONE_F64, 19.06]])
    assert _tanh_mismatches(wide.astype(np.float32)) == [] and _tanh_mismatches(wide) == []
    assert saturating_tanh(TANH_IS_ONE_F64) == 1.0
    assert math.isnan(saturating_tanh(np.float32(np.nan))) and math.isnan(saturating_tanh(np.nan))
