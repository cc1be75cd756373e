"""The predefined-time property of the law itself, in continuous time.

Ideal closed loop (paper Section 3.2): i_q = i_q*, no current limit, no sampling, nominal plant, so
F cancels and, with σ the s-integral and s = e + σ,

    de/dt = −(c1 e + c2 P(e) + c4 s + c5 P(s) + ε tanh(μ s)),   dσ/dt = c1 e + c2 P(e).

Integrated with scipy's implicit Radau method (adaptive step), independent of the project's own
integrators. The claim checked: e(t) enters a small band and stays in it before T_p1 + T_p2, for
initial errors from 0.1 to 1000 rad/s of either sign.

Note: this is the law, not the drive. A loop sampled at 10 kHz cannot follow the law's gain at
large errors (for V1 at e = 1000 rad/s, d(c2·P)/de is about 1.6e6 1/s, so T_s·gain >> 2 and the
unclipped discrete loop would be unstable); in the drive the current limit clips i_q* there and
the s-integral is frozen, which the drive-level tests cover.
"""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from firmware_sim.control.presets import PTASMSC_V1, PTASMSC_V2, PTSMC
from firmware_sim.control.smc import power_term

BAND_RAD_S = 0.01


def _closed_loop(pars):
    c1, c2, c4, c5 = pars.gain_values()
    args = (pars.k, pars.delta, pars.nu, pars.mu, pars.beta1, pars.beta2, pars.b, pars.dual_gain)

    def rhs(_t, x):
        e, sigma = x
        s = e + sigma
        reach = c1 * e + c2 * power_term(e, *args)
        return [-(reach + c4 * s + c5 * power_term(s, *args) + pars.eps * np.tanh(pars.mu * s)), reach]

    return rhs


@pytest.mark.parametrize("pars", [PTASMSC_V1, PTASMSC_V2, PTSMC], ids=["ptasmsc-v1", "ptasmsc-v2", "ptsmc"])
@pytest.mark.parametrize("e0", [0.1, 1.0, 10.0, 100.0, 1000.0, 10000.0, -0.1, -50.0, -1000.0])
def test_error_enters_and_stays_in_band_before_predefined_time(pars, e0):
    T_p = pars.T_p1 + pars.T_p2
    horizon = 2.0 * T_p
    sol = solve_ivp(_closed_loop(pars), (0.0, horizon), [e0, 0.0], method="Radau", rtol=1e-8, atol=1e-10,
                    dense_output=True, max_step=T_p / 200)
    assert sol.success, sol.message
    t = np.linspace(0.0, horizon, 20001)
    e = sol.sol(t)[0]
    outside = np.nonzero(np.abs(e) > BAND_RAD_S)[0]
    t_enter = t[outside[-1] + 1] if outside.size else 0.0
    assert t_enter < T_p, f"e0 = {e0}: |e| <= {BAND_RAD_S} only from {t_enter:.4f} s, T_p = {T_p} s"
