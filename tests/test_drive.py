"""The drive as a whole: float32 state, presets, protections, sensors, long runs, divergence."""

import numba
import numpy as np
import pytest

from firmware_sim.config import DriveCfg
from firmware_sim.drive import Drive
from firmware_sim.errors import ConfigError, SimulationDivergedError, UnknownControllerError
from firmware_sim.mcu import layout
from firmware_sim.mcu.sensors import adc_sample, encoder_count, encoder_speed


def _step(controller="ptasmsc-v2", n=6000, ref=200.0, **cfg):
    d = Drive(cfg=DriveCfg(**cfg), controller=controller)
    d.enable()
    return d, d.run(n, ref, log=True)


def _overshoot_and_settling(log, ref=200.0, band=0.02):
    t, w = log[:, 0], log[:, 2]
    outside = np.nonzero(np.abs(w - ref) > band * ref)[0]
    return (w.max() - ref) / ref * 100, t[outside[-1] + 1]


def test_firmware_state_is_float32_by_default_and_float64_on_request():
    assert all(Drive().fw_state.dtype[name] == np.float32 for name in ("omega", "speed_int", "v_alpha", "int_q"))
    assert Drive(cfg=DriveCfg(precision="float64")).fw_state.dtype["speed_int"] == np.float64


def test_compiled_firmware_kernels_compute_in_float32():
    """Every firmware kernel compiled for float32 inputs returns float32 (no silent promotion)."""
    from firmware_sim.control import pi, smc, transforms
    from firmware_sim.mcu import sensors

    _step(n=50)  # compiles the tick and everything it calls for float32
    f = np.float32(1.0)
    pi.pi_output(f, f, f)
    pi.pi_integrate_back_calculation(f, f, f, f, f, f, f)
    pi.speed_pi_step(f, f, f, f, f, f, True, f)
    sensors.adc_sample(f, f, f)
    kernels = [pi.pi_output, pi.pi_integrate_back_calculation, pi.speed_pi_step, sensors.adc_sample,
               transforms.park, smc.power_term]
    for kernel in kernels:
        for sig in kernel.nopython_signatures:
            if sig.args[0] != numba.float32:
                continue
            ret = sig.return_type
            types = ret.types if hasattr(ret, "types") else (ret,)
            assert all(t == numba.float32 for t in types), f"{kernel.__name__}: {sig}"


def test_pi_paper_preset_reproduces_the_papers_baseline():
    """The paper's PI: about 19 % overshoot and about 0.13 s settling (2 % band) on the 200 rad/s step."""
    _, log = _step("pi-paper", n=6000)
    overshoot, settling = _overshoot_and_settling(log)
    assert 17.0 < overshoot < 21.0
    assert 0.11 < settling < 0.15


def test_every_controller_reaches_the_reference_without_fault():
    for name in ("pi-paper", "pi", "ptsmc", "ptasmsc-v1", "ptasmsc-v2"):
        d, log = _step(name, n=6000)
        assert d.fault == 0
        assert log[-1, 2] == pytest.approx(200.0, abs=0.05), name
        assert np.abs(log[:, 6]).max() <= 35.0 + 1e-4, name  # current limit respected


def test_unknown_controller_is_a_clear_error():
    with pytest.raises(UnknownControllerError, match="unknown controller 'lqr'; choose one of: pi-paper"):
        Drive(controller="lqr")


def test_bad_drive_settings_are_rejected():
    with pytest.raises(ConfigError, match="tick_hz"):
        DriveCfg(tick_hz=0)
    with pytest.raises(ConfigError, match="precision"):
        DriveCfg(precision="float16")
    with pytest.raises(ConfigError, match="dc_link_min_v < v_dc_v < dc_link_max_v"):
        DriveCfg(v_dc_v=500.0)


@pytest.mark.parametrize("cfg, code", [
    ({"overcurrent_trip_a": 10.0}, layout.FAULT_OVER_CURRENT),
    ({"overspeed_trip_rad_s": 100.0}, layout.FAULT_OVER_SPEED),
])
def test_protections_trip_and_open_the_bridge(cfg, code):
    d, log = _step(n=3000, **cfg)
    assert d.fault == code
    assert not d.enabled
    assert log[-1, 5] == 0.0 and log[-1, 6] == 0.0  # i_q and i_q* zero after the trip


def test_dc_link_faults():
    d = Drive()
    d.enable()
    d.set_dc_link(100.0)
    d.run(2, 0.0)
    assert d.fault == layout.FAULT_DC_LINK_UNDER_VOLTAGE
    d.clear_fault()
    d.set_dc_link(480.0)
    d.enable()
    d.run(2, 0.0)
    assert d.fault == layout.FAULT_DC_LINK_OVER_VOLTAGE


def test_adc_quantises_and_clips():
    lsb = 120.0 / 4096
    assert adc_sample(1.0, lsb, 60.0) == pytest.approx(round(1.0 / lsb) * lsb)
    assert adc_sample(75.0, lsb, 60.0) == pytest.approx(60.0)
    assert adc_sample(0.123, 0.0, 60.0) == 0.123


def test_encoder_count_and_wrap_safe_speed():
    assert encoder_count(0.0, 4096) == 0
    assert encoder_count(2 * np.pi - 1e-12, 4096) == 4095
    assert encoder_speed(5, 4090, 4096, 1e-3) == pytest.approx(11 * 2 * np.pi / 4096 / 1e-3)
    assert encoder_speed(4090, 5, 4096, 1e-3) == pytest.approx(-11 * 2 * np.pi / 4096 / 1e-3)


def test_drive_with_an_encoder_tracks_within_its_resolution():
    counts = 2**17
    d, log = _step(n=6000, encoder_counts=counts, speed_loop_divider=10)
    resolution = 2 * np.pi / counts / (10 * 1e-4)
    assert d.fault == 0
    assert abs(log[-2000:, 2].mean() - 200.0) < resolution


def test_long_run_keeps_angles_wrapped_and_tracking():
    d = Drive(controller="pi")
    d.enable()
    d.run(300_000, 250.0)  # 30 s at 250 rad/s: about 1200 mechanical revolutions
    assert 0.0 <= d.firmware_value("theta_e") < 2 * np.pi
    assert 0.0 <= d.plant_value("theta_m") < 2 * np.pi
    log = d.run(1000, 250.0, log=True)
    assert np.abs(log[:, 2] - 250.0).max() < 0.01


def test_divergence_raises_instead_of_returning_garbage():
    d = Drive()
    d.enable()
    d.plant_params[0]["L"] = 0.0  # a broken plant: di/dt = x/0
    with pytest.raises(SimulationDivergedError, match="not finite"):
        d.run(100, 200.0)


def test_per_tick_inputs_must_have_the_right_shape():
    with pytest.raises(ConfigError, match=r"shape \(10,\)"):
        Drive().run(10, np.zeros(5))


def test_noise_stream_does_not_depend_on_how_the_run_is_sliced():
    from firmware_sim.drive import NoiseCfg

    logs = []
    for chunks in ((1000,), (10,) * 100, (7, 993)):
        d = Drive()
        d.set_noise(NoiseCfg(speed_std=1.2, current_std=0.1, seed=3))
        d.enable()
        logs.append(np.concatenate([d.run(n, 100.0, log=True) for n in chunks]))
    assert np.array_equal(logs[0], logs[1]) and np.array_equal(logs[0], logs[2])
    assert np.std(logs[0][:, 3] - logs[0][:, 2]) == pytest.approx(1.2, rel=0.1)


def test_scalar_reference_is_interpolated_per_tick_with_its_rate():
    """run(n, ω*, dω*/dt) with scalars: tick k sees ω* + dω*/dt·k·T_s, and the rate stays the feed-forward."""
    k = np.arange(50)
    ramp = 10.0 + 2000.0 * k * 1e-4
    logs = []
    for ref, rate in ((10.0, 2000.0), (ramp, np.full(50, 2000.0)), (ramp, np.zeros(50))):
        d = Drive()  # PTASMSC: its law uses the feed-forward
        d.enable()
        logs.append(d.run(50, ref, rate, log=True))
    assert np.allclose(logs[0][:, 1], ramp, rtol=0, atol=1e-12)
    assert np.array_equal(logs[0], logs[1])  # the same ticks as the reference given per tick
    assert not np.array_equal(logs[0][:, 6], logs[2][:, 6])  # ... with the rate still fed forward
    d = Drive()
    d.enable()
    assert np.all(d.run(20, 7.0, log=True)[:, 1] == 7.0)  # a zero rate holds the scalar


@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_direct_compiled_call_gives_the_dispatchers_ticks(precision):
    """After its first call a drive calls the compiled tick directly; the ticks are the dispatcher's."""
    from firmware_sim.mcu.tick import run_ticks

    logs = []
    for direct in (True, False):
        d = Drive(cfg=DriveCfg(precision=precision))
        if not direct:
            d._run_ticks = run_ticks  # numba's dispatcher on every call
        d.enable()
        logs.append(np.concatenate([d.run(10, 150.0, 500.0, 0.5, log=True) for _ in range(30)]
                                   + [d.run(20, np.full(20, 160.0), 0.0, np.zeros(20), log=True)]))
        if direct:
            assert d._run_ticks is not run_ticks and d._run_ticks != d._first_run_ticks
    assert np.array_equal(logs[0], logs[1])


def test_integer_and_numpy_scalar_inputs_are_numbers():
    logs = []
    for ref, rate, load in ((100, 0, 1), (100.0, 0.0, 1.0), (np.float32(100.0), np.int64(0), np.float64(1.0))):
        d = Drive()
        d.enable()
        logs.append(d.run(30, ref, rate, load, log=True))
    assert np.array_equal(logs[0], logs[1]) and np.array_equal(logs[0], logs[2])


def test_noise_is_numpys_default_rng_stream_drawn_inside_the_loop():
    """Per tick one (speed, i_a, i_b) triple of np.random.default_rng(seed).standard_normal, as before the
    generator moved into the compiled loop."""
    from firmware_sim.drive import NoiseCfg

    d = Drive()
    d.set_noise(NoiseCfg(speed_std=1.2, current_std=0.1, seed=11))
    d.enable()
    log = np.concatenate([d.run(n, 100.0, log=True) for n in (3, 250, 747)])
    draws = np.random.default_rng(11).standard_normal((1000, 3))
    assert np.allclose(log[:, 3] - log[:, 2], 1.2 * draws[:, 0], rtol=0, atol=1e-9)
