"""Physical limits that bound what any speed controller can show on this drive.

Every number is computed from the actual settings (``DriveCfg``), the motor (``MotorPars``, the
paper's Table 2) and the scenario; nothing is typed in. The limits (IMPLEMENTATION-NOTES,
"Physical limits"):

- **start-up under the current limit**: with |i_q| <= I_max the fastest change from ω0 to ω1
  against viscous friction and a load T_L takes
  t = ∫ J dω / (±K_t I_max − Bω − T_L) = (J/B)·ln((u − Bω0 − T_L)/(u − Bω1 − T_L)), u = ±K_t I_max;
  a settling time must at least reach the edge of the settling band, a 10-90 % rise time must
  cover 80 % of the step. The simple form J·Δω/(K_t I_max − Bω_final) (friction at the final
  speed throughout) is shown beside it; it is slightly *longer* than the exact integral.
- **speed drop after a load step**: a controller that does not know T_L cannot change the torque
  before the load has been sampled and a new voltage applied. In this firmware the load step lands
  on a speed-loop sample instant; the first sample that sees it is one speed period T_speed later,
  the voltage computed there acts one tick T_s later still (the PWM register takes effect next
  period), and i_q can then rise no faster than the inverter's voltage headroom allows,
  di_q/dt <= (V_dc/√3 − R i_q − ω_e ψ_f)/L. Until the torque matches the load the rotor
  decelerates at up to T_L/J, so Δω >= (T_L/J)·t_d with
  t_d,hard = T_speed + T_s + t_slew/2 (the aligned step of the scenarios) and
  t_d,min = T_s + t_slew/2 (a load arriving just before a sample; any arrival phase).
  A linear loop that commands only the needed current follows its current loop's first-order lag
  instead: t_d,lin = T_speed (sampling) + T_s (computation) + T_s/2 (zero-order hold) + 1/α_c.
- **cogging ripple**: a torque A_n·sin(n θ_e) at speed ω has the frequency n·p·ω (rad/s); inertia
  alone turns it into a speed ripple of amplitude A_n/(J·n·p·ω). A speed loop far slower than
  that frequency can neither reduce nor much increase it.
- **linear estimates** for the PI baselines (ideal current loop with the drive's current-loop lag
  and 1.5-tick delay): the phase lag of T_e behind a sinusoidal load, and the true-speed standard
  deviation caused by white speed-measurement noise, σ_ω² = (σ_n²/f_s)·∫|T(j2πf)|² df.
"""

from __future__ import annotations

import math
from collections.abc import Collection
from dataclasses import dataclass

import numpy as np

from firmware_sim.config import DriveCfg
from firmware_sim.control.presets import PiPars, speed_controller
from firmware_sim.plant.motor import MotorPars
from host.scenario import Scenario, base_load_torque, param_factors, speed_reference

_EV_TOL = 1e-9


@dataclass(frozen=True, slots=True)
class Bound:
    """One computed limit or estimate for a scenario.

    kind: "lower" (no controller can show less), "upper" (none can show more), "estimate" (what a
    named linear controller should show) or "info" (a number that explains the others).
    metric is the metric key the bound constrains (None for info), controller the controller an
    estimate is for (None: any).
    """

    case: str
    key: str
    label: str
    value: float
    unit: str
    kind: str
    formula: str
    metric: str | None = None
    controller: str | None = None


# ------------------------------------------------------------------------------------ primitives

def accel_time(motor: MotorPars, torque_nm: float, w0: float, w1: float, load_nm: float = 0.0,
               J: float | None = None) -> float:
    """Time (s) for ω to go from w0 to w1 under a constant motor torque (N·m), J dω/dt = T − Bω − T_L.

    Exact integral; inf if the net torque does not push ω towards w1 all the way.
    """
    J = motor.J if J is None else J
    B = motor.B
    a0 = torque_nm - load_nm - B * w0
    a1 = torque_nm - load_nm - B * w1
    if w1 == w0:
        return 0.0
    direction = math.copysign(1.0, w1 - w0)
    if a0 * direction <= 0 or a1 * direction <= 0:
        return math.inf
    if B == 0:
        return J * (w1 - w0) / a0
    return J / B * math.log(a0 / a1)


def min_step_time(motor: MotorPars, i_max: float, w0: float, w1: float, load_nm: float = 0.0) -> float:
    """Fastest change of speed w0 -> w1 (s) with |i_q| <= i_max (the current-limited minimum)."""
    torque = math.copysign(motor.K_t * i_max, w1 - w0)
    return accel_time(motor, torque, w0, w1, load_nm)


def simple_step_time(motor: MotorPars, i_max: float, w0: float, w1: float) -> float:
    """The simple formula J·|Δω| / (K_t·I_max − B·|ω_final|) (friction at the final speed throughout)."""
    return motor.J * abs(w1 - w0) / (motor.K_t * i_max - motor.B * abs(w1))


def steady_voltage(motor: MotorPars, omega: float, i_q: float) -> float:
    """Stator voltage magnitude (V) at speed ω (rad/s) with i_d = 0 and current i_q (A), steady state."""
    w_e = motor.n_p * omega
    v_q = motor.R_s * i_q + w_e * motor.psi_f
    v_d = -w_e * motor.L * i_q
    return math.hypot(v_d, v_q)


def current_slew_time(motor: MotorPars, cfg: DriveCfg, omega: float, i_q0: float, delta_i: float) -> float:
    """Shortest time (s) to raise i_q by delta_i from i_q0 at speed ω with |v| <= V_dc/√3.

    di_q/dt = (v_q − R i_q − ω_e ψ_f)/L with v_q <= sqrt(V_max² − v_d²); the headroom at the start is
    the largest, so using it gives a lower bound on the time.
    """
    v_max = cfg.v_dc_v / math.sqrt(3.0)
    w_e = motor.n_p * omega
    v_d = -w_e * motor.L * i_q0
    if abs(v_d) >= v_max:
        return math.inf
    headroom = math.sqrt(v_max**2 - v_d**2) - (motor.R_s * i_q0 + w_e * motor.psi_f)
    if headroom <= 0:
        return math.inf
    return motor.L * abs(delta_i) / headroom


@dataclass(frozen=True, slots=True)
class LoopDelay:
    """Delays (s) between a load step and the torque answering it, for this drive."""

    T_s: float
    T_speed: float
    current_lag: float
    slew: float

    @property
    def hard_aligned(self) -> float:
        """Load on a speed-loop sample instant (the scenarios): T_speed + T_s + t_slew/2."""
        return self.T_speed + self.T_s + self.slew / 2.0

    @property
    def hard_min(self) -> float:
        """Any arrival phase: T_s + t_slew/2."""
        return self.T_s + self.slew / 2.0

    @property
    def linear(self) -> float:
        """Linear current loop: T_speed + T_s + T_s/2 + 1/α_c."""
        return self.T_speed + self.T_s + self.T_s / 2.0 + self.current_lag


def loop_delay(motor: MotorPars, cfg: DriveCfg, omega: float, load_before: float, load_after: float) -> LoopDelay:
    """The :class:`LoopDelay` of a load step from load_before to load_after (N·m) at speed ω (rad/s)."""
    i0 = (load_before + motor.B * omega) / motor.K_t
    di = (load_after - load_before) / motor.K_t
    return LoopDelay(T_s=cfg.T_s, T_speed=cfg.T_s * cfg.speed_loop_divider,
                     current_lag=1.0 / cfg.current_bandwidth, slew=current_slew_time(motor, cfg, omega, i0, di))


def min_load_drop(motor: MotorPars, load_step_nm: float, delay_s: float, J: float | None = None) -> float:
    """(T_L/J)·t_d (rad/s): the speed lost before the torque can answer a load step."""
    return abs(load_step_nm) / (motor.J if J is None else J) * delay_s


def cogging_amplitudes(motor: MotorPars, omega: float, harmonics) -> list[tuple[int, float, float, float]]:
    """Per harmonic (order n, amplitude A_n (N·m), frequency (Hz), speed-ripple amplitude A_n/(J n p ω))."""
    out = []
    for n, a in harmonics:
        w_h = n * motor.n_p * abs(omega)
        out.append((n, a, w_h / (2 * math.pi), a / (motor.J * w_h) if w_h > 0 else math.inf))
    return out


def cogging_needed(motor: MotorPars, omega: float, ripple_pp: float, order: int) -> float:
    """6th- (order) harmonic cogging amplitude (N·m) that inertia alone turns into ripple_pp (rad/s p-p)."""
    return ripple_pp / 2.0 * motor.J * order * motor.n_p * abs(omega)


# ------------------------------------------------------------------------------- linear PI models

def _pi_loop(pi: PiPars, motor: MotorPars, cfg: DriveCfg, s: np.ndarray, J: float):
    """Loop pieces at complex frequencies s: controller C, current path G_i, plant 1/(Js + B)."""
    C = pi.kp + pi.ki / s
    delay = 1.5 * cfg.T_s  # one-tick computation + zero-order hold
    G_i = cfg.current_bandwidth / (s + cfg.current_bandwidth) * np.exp(-s * delay)
    P = 1.0 / (J * s + motor.B)
    return C, G_i, P


def pi_phase_lag_deg(pi: PiPars, motor: MotorPars, cfg: DriveCfg, freq_hz: float, J: float | None = None) -> float:
    """Phase (deg) of T_e behind a sinusoidal load T_L at freq_hz for a linear PI loop."""
    s = np.array([2j * math.pi * freq_hz])
    C, G_i, P = _pi_loop(pi, motor, cfg, s, motor.J if J is None else J)
    L = motor.K_t * C * G_i * P
    te_over_tl = (L / (1.0 + L))[0]
    return float(-math.degrees(np.angle(te_over_tl)))


def pi_ripple_pp(pi: PiPars, motor: MotorPars, cfg: DriveCfg, amplitude_nm: float, freq_hz: float) -> float:
    """Speed ripple p-p (rad/s) of a linear PI loop under a sinusoidal load of the given amplitude."""
    s = np.array([2j * math.pi * freq_hz])
    C, G_i, P = _pi_loop(pi, motor, cfg, s, motor.J)
    L = motor.K_t * C * G_i * P
    return float(2.0 * abs(amplitude_nm) * abs((P / (1.0 + L))[0]))


def pi_noise_std(pi: PiPars, motor: MotorPars, cfg: DriveCfg, sigma: float, J: float | None = None) -> float:
    """True-speed std (rad/s) caused by white speed-measurement noise of std σ sampled at the speed rate."""
    f_s = cfg.tick_hz / cfg.speed_loop_divider
    f = np.linspace(0.05, f_s / 2.0, 200_001)
    C, G_i, P = _pi_loop(pi, motor, cfg, 2j * math.pi * f, motor.J if J is None else J)
    L = motor.K_t * C * G_i * P
    T2 = np.abs(L / (1.0 + L)) ** 2
    var = sigma**2 / f_s * 2.0 * float(np.sum((T2[1:] + T2[:-1]) / 2.0 * np.diff(f)))
    return math.sqrt(var)


# ---------------------------------------------------------------------------------- per scenario

def _ref_before(sc: Scenario, t: float) -> float:
    return float(speed_reference(sc, np.array([t - _EV_TOL]))[0][0])


def _target_at(sc: Scenario, t: float) -> float:
    for ev in sc.speed:
        if abs(ev.t_s - t) < _EV_TOL:
            return ev.target_rad_s
    return float(speed_reference(sc, np.array([t]))[0][0])


def case_bounds(sc: Scenario, cfg: DriveCfg, motor: MotorPars | None = None,
                one_sided: Collection[tuple[str, str]] = ()) -> list[Bound]:
    """Every bound and estimate that applies to the scenario's metric windows.

    one_sided: (controller, metric) pairs whose paper value is only a bound ("< x"), so it cannot
    be used as a value in a consistency bound.
    """
    motor = motor or MotorPars()
    out: list[Bound] = []
    i_max = cfg.current_limit_a
    v_max = cfg.v_dc_v / math.sqrt(3.0)
    for w in sc.windows:
        if w.event == "speed_step" and w.event_t_s is not None:
            out += _step_bounds(sc, w, motor, i_max, v_max)
        elif w.event == "load_step" and w.event_t_s is not None:
            out += _load_bounds(sc, w, cfg, motor)
        elif w.event == "cogging" and sc.cogging is not None:
            out += _cogging_bounds(sc, w, motor)
        elif w.event == "sine_load" and sc.sine_load is not None:
            out += _sine_bounds(sc, cfg, motor, one_sided)
    if sc.noise.speed_std_rad_s > 0:
        out += _noise_bounds(sc, cfg, motor)
    return out


def _step_bounds(sc, w, motor, i_max, v_max) -> list[Bound]:
    ev = w.event_t_s
    w0, w1 = _ref_before(sc, ev), _target_at(sc, ev)
    d = w1 - w0
    if d == 0:
        return []
    band = w.settling_band_pct / 100.0 * abs(d)
    edge = w1 - math.copysign(band, d)
    load = float(base_load_torque(sc, np.array([ev]))[0])
    t_full = min_step_time(motor, i_max, w0, w1, load)
    t_band = min_step_time(motor, i_max, w0, edge, load)
    t_rise = accel_time(motor, math.copysign(motor.K_t * i_max, d), w0 + 0.1 * d, w0 + 0.9 * d, load)
    t_simple = simple_step_time(motor, i_max, w0, w1)
    v_top = steady_voltage(motor, max(abs(w0), abs(w1)), i_max)
    tag = f"{w0:g}→{w1:g} rad/s"
    jb = f"J={motor.J:g} kg·m², B={motor.B:g} N·m·s/rad, K_t={motor.K_t:.4f} N·m/A, I_max={i_max:g} A"
    return [
        Bound(sc.name, "t_min_full", f"minimum time {tag} under the current limit (exact integral)", t_full, "s",
              "info", f"(J/B)·ln((K_t I_max − Bω0)/(K_t I_max − Bω1)); {jb}"),
        Bound(sc.name, "t_min_simple", f"simple formula J·Δω/(K_t I_max − B ω_final), {tag}", t_simple, "s",
              "info", "friction at the final speed throughout (slightly longer than the exact integral)"),
        Bound(sc.name, "t_min_settle", f"minimum settling time {tag} (reach the ±{w.settling_band_pct:g} % band "
              f"edge {edge:g} rad/s)", t_band, "s", "lower", "exact integral to the band edge",
              metric="settling_time_s"),
        Bound(sc.name, "t_min_rise", f"minimum 10-90 % rise time {tag}", t_rise, "s", "lower",
              "exact integral from 10 % to 90 % of the step", metric="rise_time_s"),
        Bound(sc.name, "top_speed", "no-load top speed without field weakening, V_dc/√3 / (p ψ_f)",
              v_max / (motor.n_p * motor.psi_f), "rad/s", "info", "back-EMF equal to the inverter's voltage limit; "
              "an overshoot cannot go beyond it"),
        Bound(sc.name, "v_top", f"voltage needed at I_max and {max(abs(w0), abs(w1)):g} rad/s (limit "
              f"V_dc/√3 = {v_max:.1f} V)", v_top, "V", "info",
              "√((R I + ω_e ψ_f)² + (ω_e L I)²); " + ("below the limit: the current, not the voltage, bounds the step"
                                                     if v_top <= v_max else
                                                     "ABOVE the limit: the voltage, not the current, bounds the step")),
    ]


def _load_bounds(sc, w, cfg, motor) -> list[Bound]:
    ev = w.event_t_s
    omega = abs(float(speed_reference(sc, np.array([ev]))[0][0]))
    before, after = (float(x) for x in base_load_torque(sc, np.array([ev - _EV_TOL, ev])))
    step = after - before
    J = motor.J * param_factors(sc, ev)["J"]
    d = loop_delay(motor, cfg, omega, before, after)
    us = 1e6
    parts = (f"T_s {d.T_s * us:g} µs + t_slew/2 {d.slew / 2 * us:.1f} µs; t_slew = L·ΔI/(V_dc/√3 − R i_q − ω_e ψ_f) "
             f"= {d.slew * us:.1f} µs for ΔI = {step / motor.K_t:.2f} A at {omega:g} rad/s")
    rate = abs(step) / J
    i_after = (after + motor.B * omega) / motor.K_t
    return [
        Bound(sc.name, "decel_rate", f"deceleration T_L/J of a {step:g} N·m step", rate, "rad/s²", "info",
              f"{rate / 1000:.3g} rad/s per ms of delay"),
        Bound(sc.name, "td_min", "delay t_d,min = T_s + t_slew/2 (any arrival phase)", d.hard_min * us, "µs",
              "info", parts),
        Bound(sc.name, "drop_min", "minimum speed drop (T_L/J)·t_d,min (any controller without load feedforward)",
              min_load_drop(motor, step, d.hard_min, J), "rad/s", "lower", f"{rate:.4g} rad/s² × "
              f"{d.hard_min * us:.1f} µs", metric="speed_drop_rad_s"),
        Bound(sc.name, "drop_min_pct", f"minimum speed drop ratio on the {omega:g} rad/s base",
              min_load_drop(motor, step, d.hard_min, J) / omega * 100.0, "%", "lower", "drop_min / ω*",
              metric="speed_drop_pct"),
        Bound(sc.name, "drop_aligned", "minimum drop for a step on a sample instant (the scenarios), "
              "t_d = T_speed + T_s + t_slew/2", min_load_drop(motor, step, d.hard_aligned, J), "rad/s", "info",
              f"t_d = {d.T_speed * us:g} + {d.T_s * us:g} + {d.slew / 2 * us:.1f} = {d.hard_aligned * us:.1f} µs"),
        Bound(sc.name, "drop_linear", "drop of a linear loop, t_d = T_speed + T_s + T_s/2 + 1/α_c",
              min_load_drop(motor, step, d.linear, J), "rad/s", "info",
              f"t_d = {d.T_speed * us:g} + {d.T_s * us:g} + {d.T_s / 2 * us:g} + {d.current_lag * us:g} = "
              f"{d.linear * us:.0f} µs"),
        Bound(sc.name, "iq_after", "i_q needed after the load step (T_L + Bω)/K_t", i_after, "A", "info",
              f"{after:g} N·m + {motor.B * omega:.2f} N·m friction"),
    ]


def ripple_from_lag(motor: MotorPars, amplitude_nm: float, freq_hz: float, lag_deg: float) -> float:
    """Smallest speed ripple p-p (rad/s) consistent with T_e lagging a sinusoidal load by lag_deg.

    The fundamentals obey (jωJ + B)·Ω1 = T_e1 − T_L1; with T_e1 = M·T_L1·e^(−jφ),
    |T_L1 − T_e1| >= A·sin φ for any M (φ < 90°), and a signal's peak-to-peak is at least π/2 × its
    fundamental amplitude (a square wave is the extreme).
    """
    w = 2.0 * math.pi * freq_hz
    phi = math.radians(min(abs(lag_deg), 90.0))
    return math.pi / 2.0 * abs(amplitude_nm) * math.sin(phi) / abs(complex(motor.B, w * motor.J))


def _sine_bounds(sc, cfg, motor, one_sided) -> list[Bound]:
    sine = sc.sine_load
    out = []
    for name in ("pi-paper", "pi"):
        pi = speed_controller(name, motor, cfg)
        assert isinstance(pi, PiPars)
        lag = pi_phase_lag_deg(pi, motor, cfg, sine.freq_hz)
        out.append(Bound(sc.name, f"pi_lag_{name}", f"phase lag of a linear PI ({name}) at {sine.freq_hz:g} Hz",
                         lag, "deg", "estimate",
                         "−arg(L/(1+L)), L = K_t·C(s)·G_i(s)/(Js+B), G_i = α_c/(s+α_c)·e^(−1.5 T_s s)",
                         metric="phase_lag_deg", controller=name))
        out.append(Bound(sc.name, f"pi_ripple_{name}", f"speed ripple p-p of a linear PI ({name})",
                         pi_ripple_pp(pi, motor, cfg, sine.amplitude_nm, sine.freq_hz), "rad/s", "estimate",
                         "2·A·|P/(1+L)|, P = 1/(Js+B)", metric="speed_ripple_pp_rad_s", controller=name))
    for ctrl, claims in sc.paper.items():
        lag = claims.get("phase_lag_deg")
        if lag is None or (ctrl, "phase_lag_deg") in one_sided:
            continue
        need = ripple_from_lag(motor, sine.amplitude_nm, sine.freq_hz, lag)
        out.append(Bound(sc.name, f"lag_ripple_{ctrl}", f"speed ripple p-p implied by the paper's own "
                         f"{lag:g}° lag of T_e behind T_L ({ctrl})", need, "rad/s", "lower",
                         f"(π/2)·A·sin φ/|jωJ + B| with A = {sine.amplitude_nm:g} N·m, f = {sine.freq_hz:g} Hz "
                         "(T_e lagging T_L by φ leaves at least A·sin φ of load torque unbalanced)",
                         metric="speed_ripple_pp_rad_s", controller=ctrl))
    return out


def _cogging_bounds(sc, w, motor) -> list[Bound]:
    omega = abs(float(speed_reference(sc, np.array([w.t_start_s]))[0][0]))
    amps = cogging_amplitudes(motor, omega, sc.cogging.amplitudes_nm)
    out = [Bound(sc.name, f"cog_{n}", f"speed-ripple amplitude of the {n}th harmonic ({a:g} N·m at {f:.0f} Hz)",
                 r, "rad/s", "info", f"A_n/(J·n·p·ω) = {a:g}/({motor.J:g}·{n}·{motor.n_p}·{omega:g})")
           for n, a, f, r in amps]
    pp = 2.0 * sum(r for *_, r in amps)
    out.append(Bound(sc.name, "cog_pp", "speed ripple p-p from the cogging, inertia alone", pp, "rad/s", "info",
                     "2·Σ A_n/(J·n·p·ω) (all harmonics in phase)", metric="speed_ripple_pp_rad_s"))
    return out


def _noise_bounds(sc, cfg, motor) -> list[Bound]:
    out = []
    t_end = max((w.t_end_s for w in sc.windows), default=sc.duration_s)
    J = motor.J * param_factors(sc, t_end)["J"]
    sigma = sc.noise.speed_std_rad_s
    for name in ("pi-paper", "pi"):
        pi = speed_controller(name, motor, cfg)
        assert isinstance(pi, PiPars)
        std = pi_noise_std(pi, motor, cfg, sigma, J)
        out.append(Bound(sc.name, f"pi_noise_{name}", f"true-speed std of a linear PI ({name}) from σ = "
                         f"{sigma:.3g} rad/s speed noise (J ×{J / motor.J:g})", std, "rad/s", "estimate",
                         "σ·sqrt(∫|T(j2πf)|² df / f_s), T = L/(1+L)", metric="tracking_std_rad_s", controller=name))
    return out
