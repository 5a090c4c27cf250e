#!/usr/bin/env bash
# CI check of the Cortex-M4F image (called by .ci/run):
#   1. builds target/deploy/mps2-an386/ (scripts/deploy-build.sh), which runs the golden
#      scenario under `qemu-system-arm -M mps2-an386 -semihosting-config enable=on,target=native
#      -icount shift=0` and links the no-panic image (the build fails if a panic path survives
#      in the tick, the upload decoders or the CAN node: firmware/cortex-m/src/nopanic.rs;
#      the call sites are then in target/deploy/mps2-an386/nopanic-sites.txt);
#   2. checks the image's hash against the host's (`cargo run -p firmware --example golden --
#      hash`), bit for bit;
#   3. checks the maximum instructions per tick at 16 experts (steady ticks and camera-frame
#      ticks) against the bounds below: of the teleoperation sweep (the numbered variants,
#      `sweep n=16 v=0..5`), and separately of the variants with the library of guides
#      (`v=guides`, `v=comanipulation`). Under -icount the count is deterministic, so the only
#      way to fail is a change of code, compiler or QEMU version — not load.
set -euo pipefail
cd "$(dirname "$0")/.."

# The bounds: scripts/cortex-m-bounds.sh (shared with scripts/pil.sh).
. scripts/cortex-m-bounds.sh

scripts/deploy-build.sh mps2-an386
log=target/deploy/mps2-an386/qemu.log
cat target/deploy/mps2-an386/size.txt

target_hash=$(sed -n 's/^golden ticks=\([0-9]*\) hash=\(0x[0-9a-f]*\) .*/ticks=\1 hash=\2/p' "$log")
host_hash=$(cargo run -q -p firmware --example golden -- hash)
echo "golden on the host:       $host_hash"
echo "golden on the Cortex-M4F: $target_hash"
[ -n "$target_hash" ] && [ "$target_hash" = "$host_hash" ] || {
  echo "FAIL: the Cortex-M image and the host disagree (or the image did not finish: $log)" >&2
  exit 1
}

ipc=$(sed -n 's/.*instr_per_count_milli=\([0-9]*\).*/\1/p' "$log")
# max_of REGEX: the maxima (any tick, ticks without a camera frame) over the matching lines.
max_of() {
  awk -v ipc="$ipc" -v re="$1" '
  $0 ~ re {
    for (i = 1; i <= NF; i++) { split($i, kv, "="); v[kv[1]] = kv[2] }
    if (v["max_counts"] > m) m = v["max_counts"]
    if (v["max_noframe_counts"] > n) n = v["max_noframe_counts"]
  }
  END { printf "%d %d\n", m * ipc / 1000, n * ipc / 1000 }' "$log"
}
read -r max maxnf < <(max_of '^sweep n=16 v=[0-9]+ ')
echo "16 experts, M4F, max instructions per tick: $maxnf without a camera frame (bound $BOUND_16_NOFRAME), $max with one (bound $BOUND_16_FRAME)"
[ "$maxnf" -gt 0 ] && [ "$maxnf" -le "$BOUND_16_NOFRAME" ] && [ "$max" -le "$BOUND_16_FRAME" ] || {
  echo "FAIL: instruction count above the bound" >&2
  exit 1
}
read -r gmax gmaxnf < <(max_of '^sweep n=16 v=(guides|comanipulation) ')
echo "16 experts and 8 guides (teleoperation and co-manipulation), M4F, max instructions per tick: $gmaxnf without a camera frame (bound $BOUND_16_GUIDES_NOFRAME), $gmax with one and all guides re-uploaded (bound $BOUND_16_GUIDES_FRAME)"
[ "$gmaxnf" -gt 0 ] && [ "$gmaxnf" -le "$BOUND_16_GUIDES_NOFRAME" ] && [ "$gmax" -le "$BOUND_16_GUIDES_FRAME" ] || {
  echo "FAIL: instruction count of the guide tick above the bound" >&2
  exit 1
}
# Authentication (docs/security.md, docs/deploy.md): the node receiving the signed frames of a
# 16-expert camera-frame tick (37 frames) and ticking, with the key provisioned by QEMU's
# loader. Measured with rustc 1.95 / QEMU 7.2: 768,200 instructions to receive them, of which
# 694,960 are the AES-CMAC (RustCrypto `aes` fixslice, no AES hardware), 61,400 for the node's
# tick. The bound is 2 % above the receive figure.
# Peak stack of the whole image run (boot, golden run, sweep, authentication cost), painted
# and scanned under QEMU: deterministic, and the budget every target's stack is sized for.
stack_peak=$(sed -n 's/^stack .*total_used=\([0-9]*\).*/\1/p' "$log")
echo "peak stack of the M4F image: ${stack_peak:-?} bytes (bound $STACK_BOUND)"
[ -n "$stack_peak" ] && [ "$stack_peak" -le "$STACK_BOUND" ] || {
  echo "FAIL: stack peak above the bound (or not reported: $log)" >&2
  exit 1
}
sec=$(grep '^secoc ' "$log" || true)
[ -n "$sec" ] || { echo "FAIL: no authentication measurement in $log" >&2; exit 1; }
kv() { sed -n "s/.* $1=\([0-9]*\).*/\1/p" <<<"$sec"; }
grep -q 'key=provisioned' <<<"$sec" || { echo "FAIL: the image found no key: $sec" >&2; exit 1; }
rx=$(( $(kv receive_frame_counts) * ipc / 1000 ))
tick=$(( $(kv tick_frame_counts) * ipc / 1000 ))
mac=$(( ($(kv decode_verified_counts) - $(kv decode_unverified_counts)) * ipc / 1000 ))
echo "16 experts, M4F, camera-frame tick's $(kv frames) frames: receive $rx instructions (AES-CMAC $mac of it), node tick $tick; with authentication $((rx + tick)), without $((rx - mac + tick)) (receive bound $BOUND_16_FRAME_RECEIVE)"
[ "$(kv rejected)" = 0 ] && [ "$(kv accepted)" -gt 0 ] || { echo "FAIL: the node rejected signed frames: $sec" >&2; exit 1; }
[ "$rx" -le "$BOUND_16_FRAME_RECEIVE" ] || { echo "FAIL: receive above the bound" >&2; exit 1; }
echo "cortex-m: golden bit-identical, bounds hold, no panic path"
