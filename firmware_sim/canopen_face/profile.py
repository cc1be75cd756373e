"""CiA 402 velocity-mode functions of the face: the profile-velocity ramp and the statusword bits.

Pure functions (units: rad/s, rad/s², s). The core runs the state machine, the halt / quick-stop /
fault-reaction ramps and the limits; this module adds what the CiA 402 modes need on top:

- profile velocity (PV, mode 3): the target velocity 0x60FF is reached on a ramp of the profile
  acceleration 0x6083 (|v| rising) or deceleration 0x6084 (|v| falling); the ramp's slope goes to the
  core as the velocity setpoint's rate, so the sliding-mode controllers get its feed-forward;
- cyclic synchronous velocity (CSV, mode 9): the target goes to the core as it is, with the rate the
  master gives in 0x2002;
- cyclic synchronous torque (CST, mode 10): the target torque 0x6071 goes to the core's torque mode
  (speed controller bypassed, i_q* = T*/K̂_t, limited by 0x6072 and the current limit).

Statusword (0x6041) bits: 0-3, 5, 6 from the state; 4 voltage enabled (ready to switch on and every
state after it, fault reaction included); 7 warning (a communication error is present); 9 remote
(always: the controlword is processed in every NMT state that has SDO); 10 target reached; 11
internal limit active; 12 PV: speed = 0 (|v| ≤ 0x606F for 0x6070), CSV: drive follows the command
value (operation enabled, not halted), CST likewise; 13 PV: max slippage error (never), CSV and CST:
reserved (0). In CST bit 10 is set while the target torque is applied unlimited and bit 11 while
|0x6071| exceeds 0x6072.
"""

from __future__ import annotations

MODE_PV = 3
MODE_CSV = 9
MODE_CST = 10
SUPPORTED_MODES = (MODE_PV, MODE_CSV, MODE_CST)

SW_VOLTAGE_ENABLED = 1 << 4
SW_WARNING = 1 << 7
SW_REMOTE = 1 << 9
SW_TARGET_REACHED = 1 << 10
SW_INTERNAL_LIMIT = 1 << 11
SW_OMS_12 = 1 << 12


def profile_step(demand: float, target: float, accel: float, decel: float, dt: float) -> tuple[float, float]:
    """(slope, demand after ``dt``) of the PV ramp from ``demand`` toward ``target``.

    ``decel`` applies while |demand| falls, ``accel`` while it rises; a ramp through zero stops at
    zero for the rest of its step, then accelerates. The step that reaches its end point ends on it.
    """
    gap = target - demand
    if gap == 0.0:
        return 0.0, demand
    toward_zero = demand != 0.0 and (gap < 0.0) == (demand > 0.0)
    end, rate = (target if target * demand >= 0.0 else 0.0, decel) if toward_zero else (target, accel)
    step = end - demand
    if abs(step) <= rate * dt:
        return step / dt, end
    slope = rate if step > 0 else -rate
    return slope, demand + slope * dt


def statusword_bits(core_word: int, *, voltage: bool, warning: bool, target_reached: bool, internal_limit: bool,
                    oms12: bool) -> int:
    """The full statusword from the core's state bits and the face's flags."""
    word = core_word & ~(SW_TARGET_REACHED | SW_INTERNAL_LIMIT)
    word |= SW_REMOTE
    if voltage:
        word |= SW_VOLTAGE_ENABLED
    if warning:
        word |= SW_WARNING
    if target_reached:
        word |= SW_TARGET_REACHED
    if internal_limit:
        word |= SW_INTERNAL_LIMIT
    if oms12:
        word |= SW_OMS_12
    return word
