#!/bin/sh
# Runs INSIDE the vcan VM (busybox ash), called by .ci/run through ../shared/vcan-vm/vcan-vm.sh:
#   "$vm" --share "$root" --timeout 300 -- "$root/scripts/busoff-inside.sh" \
#       "$root/target/vmtest/vf-firmware" "$root/target/vmtest/drive_feeder" "$root/target/busoff" \
#       "$root/target/busoff.key"
# The firmware's reaction to its bus going away: vf-firmware in realtime mode on vcan0 for 4 s,
# fed by drive_feeder (both arms' joint states, answering each torque command), with vcan0 set
# down ~1 s after the firmware started and up again ~1 s later. The process must ride out the
# outage (keep ticking in its safe state, not exit) and carry on when the link is back. Writes
# OUT_DIR/timing.json (the firmware's report), firmware.log, feeder.json (the feeder's summary)
# and feeder.log; scripts/check-busoff.py checks them outside the VM. Exits non-zero when a
# process or an `ip` command failed; the checks themselves are the checker's.
. "$(dirname "$0")/vm-lib.sh"
usage_or_exit $# 4 "VF_FIRMWARE DRIVE_FEEDER OUT_DIR KEY_FILE"
fw=$1
feeder=$2
out=$3
require_vcan0
mkdir -p "$out"
rm -f "$out/timing.json" "$out/firmware.log" "$out/feeder.json" "$out/feeder.log"
rc=0
# The key file arrives through the share (whose mode bits the guest may show otherwise):
# a private copy.
cp "$4" /tmp/vf.key && chmod 600 /tmp/vf.key
"$fw" --can vcan0 --mode realtime --duration 4 --timing-out "$out/timing.json" --key /tmp/vf.key \
  2> "$out/firmware.log" &
fw_pid=$!
"$feeder" vcan0 6 > "$out/feeder.json" 2> "$out/feeder.log" &
feeder_pid=$!
# The 1 s before the outage count from the firmware's loop start (its start-up line), not from
# the fork: under TCG the start-up alone can take most of a second.
i=0
until grep -q 'mode on socketcan:vcan0' "$out/firmware.log" 2>/dev/null; do
  i=$((i + 1))
  if [ $i -gt 100 ]; then
    echo "FAIL: vf-firmware did not start within 10 s" >&2
    rc=1
    break
  fi
  sleep 0.1
done
sleep 1
echo "== $(date +%T) ip link set vcan0 down =="
ip link set vcan0 down || rc=$?
sleep 1
echo "== $(date +%T) ip link set vcan0 up =="
ip link set vcan0 up || rc=$?
fw_rc=0
wait "$fw_pid" || fw_rc=$?
echo "== vf-firmware exited with $fw_rc =="
feeder_rc=0
wait "$feeder_pid" || feeder_rc=$?
echo "== drive_feeder exited with $feeder_rc =="
[ "$fw_rc" -eq 0 ] || rc=$fw_rc
[ "$feeder_rc" -eq 0 ] || rc=$feeder_rc
echo "-- firmware.log --"
cat "$out/firmware.log"
echo "-- feeder.log --"
cat "$out/feeder.log"
echo "-- feeder.json --"
cat "$out/feeder.json"
exit $rc
