#!/bin/sh
# Runs INSIDE the vcan VM (busybox ash), called by .ci/run through ../shared/vcan-vm/vcan-vm.sh.
# Arguments: ATTACKER_TEST_BINARY
# The keyless attacker (tests/tests/attacker.rs) on vcan0: a lockstep trial against
# vf-firmware, restarted once, with 10,000 forged frames of every authenticated kind and
# 2,000 replays sent into it; the test checks from the firmware's counters that none was
# accepted and each was counted.
. "$(dirname "$0")/vm-lib.sh"
usage_or_exit $# 1 "ATTACKER_TEST_BINARY"
require_vcan0
echo "== keyless attacker on vcan0 =="
VF_TEST_CAN=vcan0 "$1" --test-threads 1 --nocapture
