#!/bin/sh
# Runs INSIDE the vcan VM (busybox ash), called by .ci/run through ../shared/vcan-vm/vcan-vm.sh.
# Arguments: SOAK_TEST_BINARY TICKS
# The process soak (tests/tests/soak.rs) on vcan0: vf-firmware in lockstep behind its own
# fault injector for TICKS ticks; the test checks the states used, the slew bound, the uploads
# and the fault accounting in timing.json.
. "$(dirname "$0")/vm-lib.sh"
usage_or_exit $# 2 "SOAK_TEST_BINARY TICKS"
require_vcan0
echo "== process soak on vcan0, $2 ticks =="
VF_TEST_CAN=vcan0 VF_SOAK_TICKS=$2 VF_SOAK_WAIT_MS=20 "$1" --test-threads 1 --nocapture
