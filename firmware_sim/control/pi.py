"""PI controller kernels: the current loops (with voltage-limit back-calculation) and the speed PI."""

from __future__ import annotations

from firmware_sim._jit import jit


@jit
def pi_output(err, integ, kp):
    """Unlimited PI output before feed-forward: kp·err + integ (units of the output)."""
    return kp * err + integ


@jit
def pi_integrate_back_calculation(integ, err, u_unlimited, u_realised, kp, ki, T_s):
    """Advance a PI integrator by one period T_s (s), correcting with the realised output.

    ``integ + ki·T_s·(err + (u_realised - u_unlimited)/kp)``: when the output limiter is inactive
    this is the plain integral; when it clips, the integrator is pulled back so that it does not
    wind up (anti-windup from the realised voltage, as motulator's PI does).
    """
    return integ + ki * T_s * (err + (u_realised - u_unlimited) / kp)


@jit
def speed_pi_step(err, integ, kp, ki, T_s, i_max, anti_windup, i_ff):
    """One speed-PI period. Returns (i_q* clipped to ±i_max (A), new integrator (A)).

    err is ω* − ω (rad/s), kp in A·s/rad, ki in A/rad, i_ff a feed-forward current (A) added before
    the clip (the load observer's T̂_L/K̂_t; 0 for the plain PI). With ``anti_windup`` the integrator is frozen
    while the output is clipped in the direction err would push it further (conditional
    integration); without it the integrator always integrates (the paper's baseline behaviour).
    """
    F = type(err)
    u = kp * err + integ + i_ff
    clipped = u
    if clipped > i_max:
        clipped = i_max
    elif clipped < -i_max:
        clipped = -i_max
    deepening = (u > i_max and err > F(0.0)) or (u < -i_max and err < F(0.0))
    if not (anti_windup and deepening):
        integ = integ + ki * T_s * err
    return clipped, integ
