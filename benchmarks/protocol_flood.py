"""A real-time drive under a CAN flood from another OS process (issue 8 item 10): prints figures.

Three processes on python-can's ``udp_multicast`` in a private network namespace (``unshare -rn``,
only ``lo``; nothing leaves the machine): ``pmsm-drive --pacing realtime --no-bench``, a flooder sending
frames with the drive's Command id and a wrong E2E CRC plus frames of another node at ``--rate``
frames/s (default: a 1 Mbit/s bus at full load, 1e6/135 ≈ 7407 frames/s), and a host that enables the
drive, feeds it for 2 s, then falls silent. Printed: the flood rate reached, drive time per wall second
while fed (TelemetryTime), the drive's 32-bit counters (DiagRequest after the flood), the states seen
and the Emergency after the silence.

    .venv/bin/python benchmarks/protocol_flood.py [--rate FRAMES_PER_S]

All three are Python processes: on a machine with fewer than ~2 free cores the figures measure the
machine (udp_multicast costs every process ~40 µs per received frame), not the drive's receive FIFO.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

from firmware_sim.testing import netns

REPO = Path(__file__).resolve().parents[1]
BIN = REPO / ".venv" / "bin"
GROUP = "239.74.163.2"

FLOOD = r"""
import sys, time, can
from firmware_sim.can_node.database import Codec
bus = can.Bus(interface="udp_multicast", channel=sys.argv[1])
good = Codec(1).encode("Command", Controlword=6)
bad = bytearray(good.data); bad[0] ^= 0xFF
frames = [can.Message(arbitration_id=good.arbitration_id, data=bytes(bad), is_extended_id=False),
          can.Message(arbitration_id=2 << 5 | 0x03, data=bytes(8), is_extended_id=False)]
rate = float(sys.argv[2]); sent = 0; t0 = time.monotonic()
while time.monotonic() - t0 < float(sys.argv[3]):
    while sent < rate * (time.monotonic() - t0):
        bus.send(frames[sent & 1]); sent += 1
    time.sleep(0.0005)
print(sent / (time.monotonic() - t0))
"""

HOST = r"""
import json, sys, time, can
from firmware_sim.can_node.database import Codec, FrameError
bus = can.Bus(interface="udp_multicast", channel=sys.argv[1])
codec = Codec(1)
ids = {codec.frame_id(n): n for n in ("TelemetryTime", "Emergency", "DiagResponse", "Heartbeat")}
seen = {"time": [], "emergency": None, "diag": {}, "states": []}
def pump(until):
    while (left := until - time.monotonic()) > 0:
        m = bus.recv(timeout=min(left, 0.005))
        if m is None or m.arbitration_id not in ids:
            continue
        d = codec.decode(m, e2e=False)
        if d.name == "TelemetryTime":
            seen["time"].append((time.monotonic(), d.signals["DriveTimeUs"] * 1e-6))
        elif d.name == "Emergency" and seen["emergency"] is None:
            seen["emergency"] = d.signals
        elif d.name == "DiagResponse":
            seen["diag"][int(d.signals["Index"])] = int(d.signals["Value"])
        elif d.name == "Heartbeat":
            seen["states"].append(int(d.signals["State"]))
bus.send(codec.encode("SpeedSetpoint", SpeedRef=50.0, AccelFeedForward=0))
for cw in (6, 7, 15):
    bus.send(codec.encode("Command", Controlword=cw)); pump(time.monotonic() + 0.02)
t_start = time.monotonic(); k = 0
while time.monotonic() - t_start < float(sys.argv[2]):
    bus.send(codec.encode("SpeedSetpoint", SpeedRef=50.0, AccelFeedForward=0))
    if k % 5 == 0:
        bus.send(codec.encode("Command", Controlword=15))
    k += 1
    pump(time.monotonic() + 0.01)
fed = seen["time"][-1] if seen["time"] else None
states_fed = list(seen["states"])
t_quiet = time.monotonic()
pump(t_quiet + 3.0)  # silence: the watchdog has to trip
for index in (0x0100, 0x0106, 0x0004, 0x0005):  # after the flood (it lasts 6 s): UDP drops nothing now
    for _ in range(3):
        if index not in seen["diag"]:
            bus.send(codec.encode("DiagRequest", Index=index)); pump(time.monotonic() + 0.2)
window = [(w, d) for w, d in seen["time"] if t_start + 0.2 <= w <= t_start + float(sys.argv[2])]
print(json.dumps({"drive_per_wall": (window[-1][1] - window[0][1]) / (window[-1][0] - window[0][0]),
                  "emergency": seen["emergency"], "diag": seen["diag"], "fed_drive_time": fed[1] if fed else None,
                  "last_time": seen["time"][-1][1] if seen["time"] else None,
                  "states_fed": sorted(set(states_fed)),
                  "states_after": sorted(set(seen["states"][len(states_fed):]))}))
"""

SCRIPT = netns.PROLOGUE + r"""
timeout -s TERM 120 "$BIN/pmsm-drive" --interface udp_multicast --channel "$GROUP" --pacing realtime --no-bench \
    2> "$WORK/drive.err" &
DRIVE=$!
for _ in $(seq 1 600); do grep -q "pmsm-drive: node" "$WORK/drive.err" && break; sleep 0.05; done
"$BIN/python" -c "$FLOOD" "$GROUP" "$RATE" 4.5 > "$WORK/flood.out" &
FLOODER=$!
sleep 0.3
"$BIN/python" -c "$HOST" "$GROUP" 2 > "$WORK/host.out" 2> "$WORK/host.err"
echo $? > "$WORK/host.rc"
wait $FLOODER
kill -INT $DRIVE; wait $DRIVE; echo $? > "$WORK/drive.rc"
"""


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rate", type=float, default=1_000_000 / 135, help="flood frames per second")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        env = {**os.environ, "BIN": str(BIN), "GROUP": GROUP, "WORK": tmp, "FLOOD": FLOOD, "HOST": HOST,
               "RATE": f"{args.rate:.0f}"}
        proc = netns.run_script(SCRIPT, env, work, 240)
        if proc.returncode != 0 or (work / "host.rc").read_text().strip() != "0":
            print(f"failed ({proc.returncode}): {proc.stderr}{(work / 'host.err').read_text()}", file=sys.stderr)
            return 1
        got = json.loads((work / "host.out").read_text())
        flood_rate = float((work / "flood.out").read_text().split()[-1])
    diag = {int(k): v for k, v in got["diag"].items()}
    print(f"flood {flood_rate:.0f} frames/s; drive time per wall second while fed {got['drive_per_wall']:.3f}")
    print(f"drive counters: crc-rejected {diag.get(0x0100)}, FIFO overruns {diag.get(0x0106)}, "
          f"late slices {diag.get(0x0004)}, slices {diag.get(0x0005)}")
    print(f"states while fed {got['states_fed']}, after the silence {got['states_after']}; "
          f"emergency {got['emergency']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
