"""What each part of the compiled tick costs: copies of ``run_ticks`` with one part replaced, timed on the bench's case.

Every jitted kernel the tick calls is compiled again from its source (``inspect.getsource``) into one namespace,
with a text substitution applied to the kernel a variant names, so a variant is the real tick minus (or with a
cheap stand-in for) one part. The stand-ins keep the dynamics close (polynomial cos/sin, a crude Euler current
step, a clipped proportional speed law) but not equal: a variant's results are NOT the drive's, only its time.
The transcendental stand-ins (``fake_*``) cost something too, so "transcendental" rows are a lower bound.
Also timed: the base tick under other settings (logging, noise, encoder, speed loop every 10th tick).

Variants are compiled without the disk cache (a few seconds each), then timed in interleaved rounds on fresh
drives (ptasmsc-v2, float32, 200 rad/s step, ``N`` ticks in one call, as ``pmsm-drive bench``'s one-call figure).
Prints the median (and min) µs per tick of each and its difference to the base.

    .venv/bin/python benchmarks/tick_ablation.py [--rounds 7] [variant ...]
"""

from __future__ import annotations

import argparse
import inspect
import math
import statistics
import sys
import time
from pathlib import Path

import numba
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import firmware_sim.control.observer as observer
import firmware_sim.control.pi as pi
import firmware_sim.control.smc as smc
import firmware_sim.control.transforms as transforms
import firmware_sim.mcu.rng as rng
import firmware_sim.mcu.sensors as sensors
import firmware_sim.mcu.tick as tick
import firmware_sim.plant.inverter as inverter
import firmware_sim.plant.model as model
from firmware_sim.config import DriveCfg
from firmware_sim.drive import Drive, NoiseCfg
from firmware_sim.mcu.layout import INPUT_COLUMNS, LOG_COLUMNS

MODULES = [rng, sensors, transforms, pi, observer, smc, model, inverter, tick]
CONTROLLER = "ptasmsc-v2"
N = 50_000
_NO_INPUTS = np.zeros((0, len(INPUT_COLUMNS)))
_NO_LOG = np.zeros((0, len(LOG_COLUMNS)))


def fake_cos(x):
    F = type(x)
    y = x - F(6.283185307179586) * np.floor(x * F(0.15915494309189535) + F(0.5))
    y2 = y * y
    return F(1.0) + y2 * (F(-0.5) + y2 * (F(1 / 24) + y2 * (F(-1 / 720) + y2 * (F(1 / 40320) + y2 * F(-1 / 3628800)))))


def fake_sin(x):
    F = type(x)
    y = x - F(6.283185307179586) * np.floor(x * F(0.15915494309189535) + F(0.5))
    y2 = y * y
    return y * (F(1.0) + y2 * (F(-1 / 6) + y2 * (F(1 / 120) + y2 * (F(-1 / 5040) + y2 * (F(1 / 362880)
                                                                                      + y2 * F(-1 / 39916800))))))


def fake_exp(x):
    F = type(x)
    n = np.floor(x * F(1.4426950408889634) + F(0.5))
    r = x - n * F(0.6931471805599453)
    p = F(1.0) + r * (F(1.0) + r * (F(0.5) + r * (F(1 / 6) + r * (F(1 / 24) + r * (F(1 / 120) + r * F(1 / 720))))))
    return p * F(math.ldexp(1.0, int(n)))


def fake_tanh(x):
    F = type(x)
    if x > F(9.0):
        return F(1.0)
    if x < F(-9.0):
        return F(-1.0)
    x2 = x * x
    return (x * (F(135135.0) + x2 * (F(17325.0) + x2 * (F(378.0) + x2)))
            / (F(135135.0) + x2 * (F(62370.0) + x2 * (F(3150.0) + x2 * F(28.0)))))


def fake_log(x):
    F = type(x)
    m, e = math.frexp(x)
    m = F(m)
    t = (m - F(1.0)) / (m + F(1.0))
    t2 = t * t
    return F(0.6931471805599453) * F(e) + F(2.0) * t * (F(1.0) + t2 * (F(1 / 3) + t2 * (F(1 / 5) + t2 * F(1 / 7))))


FAKES = {f.__name__: f for f in (fake_cos, fake_sin, fake_exp, fake_tanh, fake_log)}

# variant: (kernel, text, replacement) substitutions
VARIANTS: dict[str, list[tuple[str, str, str]]] = {
    "base": [],
    "f64 cos/sin of the sampling angle (polynomial)": [
        ("run_ticks", "cos_e = np.cos(theta_e_true)", "cos_e = fake_cos(theta_e_true)"),
        ("run_ticks", "sin_e = np.sin(theta_e_true)", "sin_e = fake_sin(theta_e_true)")],
    "f32 park + inverse park cos/sin (polynomial)": [
        ("park", "np.cos(theta_e), np.sin(theta_e)", "fake_cos(theta_e), fake_sin(theta_e)"),
        ("inverse_park", "np.cos(theta_e), np.sin(theta_e)", "fake_cos(theta_e), fake_sin(theta_e)")],
    "exact step: cos/sin(phi) (polynomial)": [
        ("dq_current_step_pre", "np.cos(phi)", "fake_cos(phi)"),
        ("dq_current_step_pre", "np.sin(phi)", "fake_sin(phi)")],
    "exact step: dq_current_step (crude Euler)": [
        ("_advance_exact_pre", "dq_current_step_pre(ps.i_d, ps.i_q, v_d, v_q, n_p * w_mid, w0, h, a, decay,\n"
         "                                                              a2, inv_R, g_im, half_h2)",
         "(ps.i_d + 1e-3 * (v_d - pp.R_s * ps.i_d), ps.i_q + 1e-3 * (v_q - pp.R_s * ps.i_q - n_p * w_mid * pp.psi_f),"
         " 0.0, 0.0, ps.i_q, 0.0)")],
    "exact step: end load torque": [("_advance_exact_pre", "T_L1 = load_torque(", "T_L1 = T_L0 + 0.0 * load_torque(")],
    "SMC: tanh/log/exp (rational/polynomial)": [
        ("switching_exponent", "np.tanh(nu * y)", "fake_tanh(nu * y)"),
        ("power_magnitude", "np.log(a)", "fake_log(a)"),
        ("power_magnitude", "np.exp(p * log_a)", "fake_exp(p * log_a)"),
        ("power_magnitude", "np.exp(b * log_a)", "fake_exp(b * log_a)"),
        ("power_term", "np.tanh(mu * x)", "fake_tanh(mu * x)"),
        ("smc_speed_step", "np.tanh(mu * s)", "fake_tanh(mu * s)")],
    "SMC speed step (clipped P+I law)": [
        ("speed_loop", "fs.i_q_ref, fs.speed_int, fs.s = smc_speed_step(",
         "fs.i_q_ref = min(fp.i_max, max(-fp.i_max, fp.gain_to_current * (fp.c4 * (e + fs.speed_int))))\n"
         "        fs.speed_int += fp.c1 * e * fp.T_speed\n        fs.s = e\n        _unused = (")],
    "ADC quantisation": [("adc_sample", "return np.floor(i / lsb + F(0.5)) * lsb", "return i")],
    "angle wrap of the sampled angle": [
        ("run_ticks", "theta_e = wrap_angle(F(pp.n_p * theta_m - two_pi * np.floor(pp.n_p * theta_m / two_pi)))",
         "theta_e = F(pp.n_p * theta_m)")],
    "protections": [("firmware_tick", "fs.fault = check_protections(fp, fs.i_d, fs.i_q, omega, v_dc)",
                     "fs.fault = FAULT_NONE")],
    "speed divider modulo": [("firmware_tick", "fs.div_count = (fs.div_count + 1) % fp.speed_divider",
                              "fs.div_count = 0")],
    "plant voltage limit": [("run_ticks", "v_alpha, v_beta = limit_magnitude(ps.v_alpha, ps.v_beta, v_limit)",
                             "v_alpha, v_beta = ps.v_alpha, ps.v_beta")],
    "divergence check": [("run_ticks",
                          "if not (np.isfinite(ps.omega) and np.isfinite(ps.i_d) and np.isfinite(ps.i_q)):",
                          "if False:")],
}
VARIANTS["all transcendentals (stand-ins)"] = [c for k in VARIANTS if "polynomial" in k or "rational" in k
                                              for c in VARIANTS[k]]
SETUPS = {  # the base tick under other settings: (cfg, noise, log)
    "base + log": (DriveCfg(), None, True),
    "base + noise": (DriveCfg(), NoiseCfg(0.1, 0.05, 1), False),
    "base + encoder 4096": (DriveCfg(encoder_counts=4096), None, False),
    "base, speed loop every 10th tick": (DriveCfg(speed_loop_divider=10), None, False),
}


def build(changes):
    """run_ticks compiled again (no cache) from the sources of every kernel, with ``changes`` applied."""
    ns: dict = {}
    for m in MODULES:
        ns.update(vars(m))
    jit = numba.njit(error_model="numpy", fastmath=False)
    ns.update({k: jit(f) for k, f in FAKES.items()})
    ns["jit"] = jit
    ns["_jit_inline"] = numba.njit(error_model="numpy", fastmath=False, inline="always")
    ns["math"] = math
    used = set()
    for m in MODULES:
        for name, obj in list(vars(m).items()):
            if isinstance(obj, numba.core.registry.CPUDispatcher) and obj.py_func.__module__ == m.__name__:
                src = inspect.getsource(obj.py_func)
                for fn, old, new in changes:
                    if fn == name:
                        if old not in src:
                            raise SystemExit(f"variant text not found in {fn}: {old!r}")
                        src = src.replace(old, new)
                        used.add((fn, old))
                exec(compile(src, f"<ablation {name}>", "exec"), ns)
    missing = [c for c in changes if (c[0], c[1]) not in used]
    if missing:
        raise SystemExit(f"kernels not found: {missing}")
    return ns["run_ticks"]


def time_once(run, cfg, noise, log):
    d = Drive(cfg=cfg, controller=CONTROLLER)
    if noise is not None:
        d.set_noise(noise)
    d.run(1, 0.0)
    d.enable()
    out = np.empty((N, len(LOG_COLUMNS))) if log else _NO_LOG
    t0 = time.perf_counter_ns()
    run(N, d.record, 200.0, 0.0, 0.0, _NO_INPUTS, out)
    return (time.perf_counter_ns() - t0) / N * 1e-3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("names", nargs="*", help="variants / setups (default: all)")
    args = ap.parse_args()
    names = args.names or [*VARIANTS, *SETUPS]
    default = (DriveCfg(), None, False)
    runs = {}
    base = build([])
    for n in ["base", *names]:
        runs[n] = (build(VARIANTS[n]) if n in VARIANTS else base, *(SETUPS.get(n, default)))
        time_once(*runs[n])  # compile
    times: dict[str, list[float]] = {n: [] for n in runs}
    for _ in range(args.rounds):
        for n, r in runs.items():
            times[n] += [time_once(*r) for _ in range(3)]
    b = statistics.median(times["base"])
    print(f"{CONTROLLER}, float32, exact plant, average inverter; {N} ticks per call; median of {3 * args.rounds}")
    print(f"{'variant':52s} {'µs/tick':>8s} {'min':>8s} {'Δ vs base':>10s}")
    for n, t in times.items():
        med = statistics.median(t)
        print(f"{n:52s} {med:8.4f} {min(t):8.4f} {med - b:+10.4f}")


if __name__ == "__main__":
    main()
