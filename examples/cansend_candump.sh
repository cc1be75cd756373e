#!/usr/bin/env bash
# Bring a drive up and hold 100 rad/s with can-utils only (cansend, candump): what a shell session on a
# real drive does. Needs a SocketCAN interface with the drive on it:
#
#     pmsm-drive --interface socketcan --channel vcan0 --node-id 1 &
#     examples/cansend_candump.sh vcan0 out/     # exit 0: the drive reached OPERATION_ENABLED and held it
#
# Frames of node 1 (docs/protocol.md): Command 0x022, SpeedSetpoint 0x023, Heartbeat 0x021 (byte 0 low
# nibble = CiA 402 state, 4 = OPERATION_ENABLED). Every host frame is E2E protected (byte 0 CRC-8, byte 1
# low nibble a counter 0..14 per message), so the payloads below are listed for each counter value; a test
# (tests/test_examples.py) checks them against the drive's codec.
set -euo pipefail
CHANNEL=${1:-vcan0}
OUT=${2:-.}
mkdir -p "$OUT"
LOG="$OUT/cansend_candump.log"

SHUTDOWN=7F00060000000000      # Command, counter 0: controlword 0x0006
SWITCH_ON=6401070000000000     # Command, counter 1: controlword 0x0007
ENABLE=(33000F0000000000 6E010F0000000000 89020F0000000000 D4030F0000000000 5A040F0000000000 07050F0000000000 E0060F0000000000 BD070F0000000000 E1080F0000000000 BC090F0000000000 5B0A0F0000000000 060B0F0000000000 880C0F0000000000 D50D0F0000000000 320E0F0000000000)        # Command, counter 2..14,0,1..: controlword 0x000F, index = counter
SETPOINT=(C400A08601000000 9901A08601000000 7E02A08601000000 2303A08601000000 AD04A08601000000 F005A08601000000 1706A08601000000 4A07A08601000000 1608A08601000000 4B09A08601000000 AC0AA08601000000 F10BA08601000000 7F0CA08601000000 220DA08601000000 C50EA08601000000)    # SpeedSetpoint 100 rad/s, index = counter
QUICK_STOP=(7A00020000000000 2701020000000000 C002020000000000 9D03020000000000 1304020000000000 4E05020000000000 A906020000000000 F407020000000000 A808020000000000 F509020000000000 120A020000000000 4F0B020000000000 C10C020000000000 9C0D020000000000 7B0E020000000000)  # Command: controlword 0x0002, index = counter

candump -L "$CHANNEL" > "$LOG" &
CANDUMP=$!
trap 'kill "$CANDUMP" 2>/dev/null || true' EXIT
sleep 0.2

cansend "$CHANNEL" "022#$SHUTDOWN"
sleep 0.02
cansend "$CHANNEL" "022#$SWITCH_ON"
sleep 0.02
cmd=2 sp=0
for i in $(seq 1 150); do          # 150 x ~10 ms: the drive's 100 ms watchdog stays fed
    cansend "$CHANNEL" "023#${SETPOINT[$sp]}"
    sp=$(( (sp + 1) % 15 ))
    if (( i % 5 == 1 )); then
        cansend "$CHANNEL" "022#${ENABLE[$cmd]}"
        cmd=$(( (cmd + 1) % 15 ))
    fi
    sleep 0.01
done
cansend "$CHANNEL" "022#${QUICK_STOP[$cmd]}"
sleep 0.3
kill "$CANDUMP"; wait "$CANDUMP" 2>/dev/null || true
trap - EXIT

# Heartbeats of node 1 in OPERATION_ENABLED, then the state after the quick stop
enabled=$(grep -c " 021#[0-9A-F]4" "$LOG" || true)
last=$(grep " 021#" "$LOG" | tail -n 1 | sed -E 's/.*021#.(.).*/\1/')
echo "heartbeats in OPERATION_ENABLED: $enabled; last state: $last; log: $LOG"
[ "$enabled" -ge 2 ] && [ "$last" != "4" ]
