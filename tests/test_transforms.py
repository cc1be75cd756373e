"""Clarke/Park kernels: round trips, known values, float32 stays float32."""

import numpy as np
import pytest

from firmware_sim.control.transforms import (
    clarke,
    inverse_clarke,
    inverse_park,
    limit_magnitude,
    park,
    wrap_angle,
)

RNG = np.random.default_rng(1)


@pytest.mark.parametrize("dtype, tol", [(np.float32, 2e-5), (np.float64, 1e-12)])
def test_park_clarke_round_trip(dtype, tol):
    for i_d, i_q, theta in RNG.uniform([-50, -50, -10], [50, 50, 10], size=(200, 3)):
        i_d, i_q, theta = dtype(i_d), dtype(i_q), dtype(theta)
        alpha, beta = inverse_park(i_d, i_q, theta)
        i_a, i_b = inverse_clarke(alpha, beta)
        back_d, back_q = park(*clarke(dtype(i_a), dtype(i_b)), theta)
        assert back_d == pytest.approx(float(i_d), abs=tol * 50)
        assert back_q == pytest.approx(float(i_q), abs=tol * 50)


def test_clarke_of_balanced_three_phase_is_a_rotating_vector():
    amplitude, theta = 10.0, 0.7
    i_a = amplitude * np.cos(theta)
    i_b = amplitude * np.cos(theta - 2 * np.pi / 3)
    alpha, beta = clarke(i_a, i_b)
    assert alpha == pytest.approx(amplitude * np.cos(theta))
    assert beta == pytest.approx(amplitude * np.sin(theta))
    d, q = park(alpha, beta, theta)
    assert (d, q) == pytest.approx((amplitude, 0.0), abs=1e-12)


def test_float32_inputs_give_float32_outputs():
    """A float64 literal inside a kernel would silently promote: the compiled signature shows it."""
    import numba

    x = np.float32(1.5)
    for kernel, args in [(clarke, (x, x)), (inverse_clarke, (x, x)), (park, (x, x, x)),
                         (inverse_park, (x, x, x)), (wrap_angle, (x,)), (limit_magnitude, (x, x, x))]:
        kernel(*args)
        sig = next(s for s in kernel.nopython_signatures if all(a == numba.float32 for a in s.args))
        ret = sig.return_type
        types = ret.types if hasattr(ret, "types") else (ret,)
        assert all(t == numba.float32 for t in types), f"{kernel.__name__} returns {ret}"


def test_wrap_angle_keeps_range_and_value():
    for theta in (-1e4, -7.0, -1e-9, 0.0, 3.0, 2 * np.pi, 1e5):
        w = wrap_angle(theta)
        assert 0.0 <= w < 2 * np.pi
        assert np.cos(w) == pytest.approx(np.cos(theta), abs=1e-9)
    assert 0.0 <= wrap_angle(np.float32(-1e-8)) < np.float32(2 * np.pi)


def test_limit_magnitude_scales_only_long_vectors():
    assert limit_magnitude(3.0, 4.0, 10.0) == (3.0, 4.0)
    x, y = limit_magnitude(30.0, 40.0, 10.0)
    assert (x, y) == pytest.approx((6.0, 8.0))
