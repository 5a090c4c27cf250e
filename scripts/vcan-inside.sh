#!/bin/sh
# Runs INSIDE the vcan VM (busybox ash), called by .ci/run through ../shared/vcan-vm/vcan-vm.sh.
# Arguments: CAPTURE_FILE LOCKSTEP_TEST_BINARY SOCKETCAN_TEST_BINARY
#  0. the SocketCAN backend's own test (shared/host/tests/socketcan.rs) with vcan required, so
#     it fails instead of skipping, before the capture starts (its frames are not the firmware's);
#  1. the clean 10,000-tick run and the malformed-frame run (cansend) on vcan0, with candump
#     capturing into the VM's RAM (a large socket buffer, so the capture itself drops nothing),
#     copied to CAPTURE_FILE afterwards;
#  2. the fault-injection run, not captured (its corrupted frames are meant to be rejected).
# Every step runs even when an earlier one failed; the exit status is non-zero if any failed.
. "$(dirname "$0")/vm-lib.sh"
usage_or_exit $# 3 "CAPTURE_FILE LOCKSTEP_TEST_BINARY SOCKETCAN_TEST_BINARY"
cap=$1
t=$2
s=$3
require_vcan0
rc=0
echo "== SocketCAN backend test on vcan0 (vcan required) =="
VF_TEST_CAN=vcan0 "$s" --test-threads 1 --nocapture || rc=$?
candump -L -r 16777216 vcan0 > /tmp/capture.log &
cd_pid=$!
sleep 0.3
echo "== clean + malformed runs on vcan0 (captured) =="
VF_TEST_CAN=vcan0 VF_TEST_CANSEND=1 "$t" --test-threads 1 --nocapture ten_thousand malformed || rc=$?
sleep 0.5
kill "$cd_pid" 2>/dev/null
wait "$cd_pid" 2>/dev/null
cp /tmp/capture.log "$cap"
echo "capture: $(wc -l < "$cap") frames"
echo "== fault-injection run on vcan0 =="
VF_TEST_CAN=vcan0 "$t" --test-threads 1 --nocapture faults || rc=$?
exit $rc
