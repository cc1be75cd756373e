"""``pmsm-host run --protocol canopen``: one scenario through both faces and ``simulate`` (lockstep).

The CANopen master (the ``canopen`` package) and the DBC supervisor send the same setpoints at the same
slices and read telemetry of the same resolution, so their metrics agree exactly; against ``simulate``
(10 kHz, exact) they agree within the telemetry resolution. ``pmsm-host analyze`` of the CANopen log
gives the run's metrics again.
"""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest
from conftest import PMSM_HOST, SCENARIOS

from host.analysis.evaluate import evaluate
from host.scenario import load_scenario
from host.simulate import simulate

SCENARIO = "case4_load_step"  # a speed step and a bench load step
CONTROLLER = "ptasmsc-v2"
QW, QI = 1e-3, 1e-2  # telemetry resolution: speed (rad/s), current (A)


def _run(tmp_path, protocol: str) -> dict:
    out = tmp_path / protocol
    proc = subprocess.run([str(PMSM_HOST), "run", str(SCENARIOS / f"{SCENARIO}.toml"), "--controller", CONTROLLER,
                           "--protocol", protocol, "--json", "--out", str(out)],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    return {"metrics": json.loads(proc.stdout.strip().splitlines()[-1])["metrics"], "out": out}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("canopen_runs")
    return {p: _run(tmp, p) for p in ("canopen", "dbc")}


def test_both_faces_give_the_same_metrics(runs):
    co, dbc = runs["canopen"]["metrics"], runs["dbc"]["metrics"]
    assert co.keys() == dbc.keys()
    for key in co:
        assert co[key] == pytest.approx(dbc[key], abs=1e-9), key


def test_canopen_run_matches_simulate_within_telemetry_resolution(runs):
    sc = load_scenario(SCENARIOS / f"{SCENARIO}.toml")
    sim = simulate(sc, CONTROLLER)
    idx = np.arange(10, len(sim.series["t"]), 10)  # the simulator's ticks at the slice ends (1 ms telemetry)
    reference = evaluate(sc, {k: np.asarray(v)[idx] for k, v in sim.series.items()})
    tol = {"overshoot_pct": 0.01, "rise_time_s": 1e-3, "settling_time_s": 1e-3, "recovery_time_s": 1e-3,
           "speed_drop_rad_s": QW, "speed_drop_pct": 0.01, "iq_peak_a": QI, "iq_ripple_pp_a": 2 * QI,
           "speed_ripple_pp_rad_s": 2 * QW, "tracking_std_rad_s": QW, "iae": QW * sc.duration_s}
    got = runs["canopen"]["metrics"]
    checked = 0
    for key, value in got.items():
        if value is None or reference[key] is None:
            assert value is None and reference[key] is None, key  # the same metrics are defined
            continue
        assert value == pytest.approx(reference[key], abs=tol[key] + 1e-9), key
        checked += 1
    assert checked >= 5 and got["speed_drop_rad_s"] is not None  # the bench's load step came through


def test_analyze_reads_the_canopen_log(runs):
    log = runs["canopen"]["out"] / "run.log"
    meta = json.loads((log.parent / "run.log.meta.json").read_text())
    assert meta["protocol"] == "canopen" and meta["complete"]
    proc = subprocess.run([str(PMSM_HOST), "analyze", str(log), "--json", "--out", str(log.parent / "an")],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout.strip().splitlines()[-1])["metrics"] == runs["canopen"]["metrics"]


def test_canopen_log_holds_the_services_a_master_uses(runs):
    import can

    ids = [m.arbitration_id for m in can.LogReader(str(runs["canopen"]["out"] / "run.log"))]
    for cob in (0x000, 0x080, 0x601, 0x581, 0x201, 0x401, 0x181, 0x281, 0x381, 0x701):
        assert cob in ids, hex(cob)


def test_run_refuses_a_node_id_outside_canopen(tmp_path):
    proc = subprocess.run([str(PMSM_HOST), "run", str(SCENARIOS / f"{SCENARIO}.toml"), "--protocol", "canopen",
                           "--node-id", "128", "--out", str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert proc.returncode != 0 and "1..127" in proc.stderr and "Traceback" not in proc.stderr


def test_realtime_run_against_a_realtime_drive(tmp_path, runs):
    """Real-time pacing on both sides (SYNC every slice on the wall clock): the run completes and the step
    response is the lockstep one up to the jitter of a loaded machine."""
    import threading
    import uuid

    import can

    from firmware_sim.can_node.pacing import PacingCfg, serve
    from firmware_sim.canopen_face.face import CanopenFace
    from firmware_sim.config import DriveCfg
    from firmware_sim.drive import Drive
    from host.canopen_master import run_scenario

    channel = f"pmsm-co-rt-{uuid.uuid4().hex}"
    node_bus, host_bus = can.Bus(interface="virtual", channel=channel), can.Bus(interface="virtual", channel=channel)
    face = CanopenFace.for_drive(node_bus, Drive(cfg=DriveCfg(), controller=CONTROLLER), 1)
    stop = threading.Event()
    thread = threading.Thread(target=serve, args=(face, PacingCfg(mode="realtime"), stop), daemon=True)
    thread.start()
    try:
        sc = load_scenario(SCENARIOS / f"{SCENARIO}.toml")
        result = run_scenario(sc, CONTROLLER, "equations", tmp_path / "rt.log", bus=host_bus, channel=channel,
                              pacing="realtime")
    finally:
        stop.set()
        thread.join(timeout=5)
        node_bus.shutdown()
    lockstep = runs["canopen"]["metrics"]
    assert result.metrics["rise_time_s"] == pytest.approx(lockstep["rise_time_s"], abs=5e-3)
    assert result.metrics["iq_peak_a"] == pytest.approx(lockstep["iq_peak_a"], abs=1.0)
