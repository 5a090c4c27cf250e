#!/bin/sh
# Runs INSIDE the vcan VM (busybox ash), through ../shared/vcan-vm/vcan-vm.sh:
#   "$vm" --share "$root" --timeout 900 -- "$root/scripts/sim-vcan-inside.sh" \
#       "$root/target/vmtest/host-sim" "$root/target/vmtest/vf-firmware" "$root/target/sim-vcan"
# One seeded CubeSat trial of `host-sim run` against the firmware on real SocketCAN (vcan0),
# with both fixtures on (`multimodal`): the live pipelines render camera frames for the vision
# experts and learn the trajectory table, so the firmware's whole fixture path is exercised on
# the real bus, not only the plain teleoperation of `none`. Rendering is the trial's largest
# cost (host CPU to insertion: 16.5 s at the default 30 Hz, 8.7 s at 5 Hz) and TCG multiplies
# it, so the camera runs at 5 Hz (seed 8 still inserts into F within tolerance, at 11.9 s
# simulated); the 15 s limit bounds a trial that goes wrong. The report is checked outside the VM by
# scripts/check-sim-report.py --fixtures multimodal --inserted.
. "$(dirname "$0")/vm-lib.sh"
usage_or_exit $# 3 "HOST_SIM VF_FIRMWARE OUT_DIR"
sim=$1
fw=$2
out=$3
require_vcan0
mkdir -p "$out"
start=$(date +%s)
"$sim" run --can vcan0 --firmware "$fw" --seed 8 --fixtures multimodal --camera-hz 5 \
  --max-time 15 --out "$out" --quiet
rc=$?
echo "host-sim multimodal trial: exit $rc after $(($(date +%s) - start)) s in the VM"
exit $rc
