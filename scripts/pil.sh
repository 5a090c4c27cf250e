#!/usr/bin/env bash
# Processor-in-the-loop acceptance check (docs/deploy.md, Processor in the loop): one seeded
# trial against the PIL image `vf-pil` under QEMU and the same seed against `vf-firmware`;
# the two report.json must agree on the outcome and on the hash of every TorqueCommand the
# arms received, every tick on the image must be within the sweep's bound and its stack within
# the stack bound (scripts/cortex-m-bounds.sh). Prints the PIL timing summary (worst tick's
# instructions, p99.9, which tick and what it contained).
#
#   scripts/pil.sh                 (mps2-an386, CubeSat multimodal, seed 3, 2 simulated s)
#   PIL_BOARD=mps2-an500 PIL_SEED=7 PIL_MAX_TIME=60 scripts/pil.sh
#   PIL_SCENARIO=pick-place PIL_MAX_TIME=10 scripts/pil.sh    (guides, co-manipulation)
#   PIL_RECORD=results/pil/NAME scripts/pil.sh   (also keeps both reports and the timing)
#
# Builds what it needs: host-sim and vf-firmware (profile vmtest, as the CI's VM steps), the
# vf-pil image (profile deploy, the command of scripts/deploy-build.sh, into
# target/deploy/<board>/vf-pil.elf). Output in target/pil/<board>/{process,qemu}/.
# Runtime on this 2-core machine, warm builds, 2 simulated seconds: about 20-25 s at load 1.5-2
# (the PIL trial 13-22 s over four UART lanes), up to 4 min 40 s at load 6 (the UART link
# dominates and slows down with the load). PIL_MAX_TIME=60 runs seed 3's whole insertion.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD
board=${PIL_BOARD:-mps2-an386}
seed=${PIL_SEED:-3}
max_time=${PIL_MAX_TIME:-2}
scenario=${PIL_SCENARIO:-cubesat}
record=${PIL_RECORD:-}
TRIPLE=thumbv7em-none-eabihf

case "$board" in
  mps2-an386) cpu=cm4; rustflags="" ;;
  mps2-an500) cpu=cm7; rustflags="-C target-cpu=cortex-m7" ;;
  *) echo "PIL_BOARD must be mps2-an386 or mps2-an500, not $board" >&2; exit 2 ;;
esac
if ! command -v qemu-system-arm >/dev/null; then
  if [ "$(id -u)" = 0 ]; then
    DEBIAN_FRONTEND=noninteractive apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq qemu-system-arm >/dev/null
  else
    echo "qemu-system-arm is missing (Debian: apt-get install qemu-system-arm)" >&2
    exit 1
  fi
fi
rustup target list --installed | grep -qx "$TRIPLE" || rustup target add "$TRIPLE"

echo "== build (host-sim, vf-firmware: vmtest; vf-pil for $board: deploy)"
cargo build -q --profile vmtest -p host-sim -p firmware-linux
CARGO_TARGET_DIR="$root/target/$cpu" CARGO_TARGET_THUMBV7EM_NONE_EABIHF_RUSTFLAGS="$rustflags" \
  cargo build -q -p firmware-cortex-m --bin vf-pil --target "$TRIPLE" --profile deploy \
    --no-default-features --features "$board"
mkdir -p "target/deploy/$board"
cp "target/$cpu/$TRIPLE/deploy/vf-pil" "target/deploy/$board/vf-pil.elf"

out="$root/target/pil/$board"
rm -rf "$out"
mkdir -p "$out"
case "$scenario" in
  cubesat) fixtures=(--fixtures multimodal) ;;
  pick-place) fixtures=() ;;
  *) echo "PIL_SCENARIO must be cubesat or pick-place, not $scenario" >&2; exit 2 ;;
esac
sim=(target/vmtest/host-sim run --scenario "$scenario" "${fixtures[@]}" --seed "$seed"
  --max-time "$max_time" --quiet)

echo "== $scenario, seed $seed, $max_time s, against vf-firmware"
t0=$(date +%s.%N)
"${sim[@]}" --firmware target/vmtest/vf-firmware --out "$out/process" >"$out/process.txt"
t1=$(date +%s.%N)
echo "== $scenario, seed $seed, $max_time s, against vf-pil on qemu:$board"
"${sim[@]}" --firmware-target "qemu:$board" --out "$out/qemu" >"$out/qemu.txt"
t2=$(date +%s.%N)

# The bounds of the sweep (scripts/cortex-m-bounds.sh): every tick of the trial must be within
# the 16-expert camera-frame tick's bound, and the image's stack within the stack bound.
. scripts/cortex-m-bounds.sh
python3 - "$out" "$board" "$t0" "$t1" "$t2" "$BOUND_16_FRAME" "$STACK_BOUND" <<'PY'
import json, sys
out, board = sys.argv[1], sys.argv[2]
t0, t1, t2 = map(float, sys.argv[3:6])
tick_bound, stack_bound = map(int, sys.argv[6:8])
a = json.load(open(f"{out}/process/report.json"))
b = json.load(open(f"{out}/qemu/report.json"))
common = ["sim_time_s", "ticks", "torque_hash", "torque_commands", "commands_other_tick",
          "tick_resends", "aborted"]
if a.get("scenario") == "pick-place":
    keys = ["completed", "failure", "total_time_s", "disc_times_s", "collisions",
            "collision_events", "replans", "max_guide_force_n", "mean_guide_weight",
            "guide_decisions", "events"] + common
else:
    keys = ["success", "inserted", "inserted_connector", "failure", "within_tolerance",
            "manipulation_time_s", "attempts", "position_error_mm", "angle_error_deg",
            "max_vf_force_n", "max_contact_force_n"] + common
bad = [k for k in keys if a.get(k) != b.get(k)]
for k in keys:
    va, vb = str(a.get(k)), str(b.get(k))
    if len(va) > 22:
        va = vb = f"({len(va)} chars)" if va == vb else va[:22]
    print(f"  {k:22} {va:>22} {vb:>22}{'   <-- differs' if k in bad else ''}")
t = json.load(open(f"{out}/qemu/pil-timing.json"))
tick, rx, w = t["tick"], t["receive"], t["tick"]["worst"]
print(f"wall time: vf-firmware {t1 - t0:.1f} s, vf-pil on qemu:{board} {t2 - t1:.1f} s")
br = t["bridge"]
print(f"UART: {br['to_target_bytes']} bytes to the target, {br['from_target_bytes']} back, "
      f"{br['bad_packets']} bad packets; {t['to_target_bytes_per_s']:.0f} B/s averaged over the run")
print(f"Node::tick on {board}: max {tick['max']} instructions, p99.9 {tick['p999']}, "
      f"p99 {tick['p99']}, median {tick['p50']} over {tick['n']} ticks")
print(f"  worst tick {w.get('tick')}: camera frame {'yes' if w.get('camera_frame') else 'no'} "
      f"({w.get('vision_frames', 0)} expert fragments), {w.get('experts', 0)} experts, "
      f"vision {w.get('vision_active')}, trajectory {w.get('trajectory_active')}, "
      f"guides {w.get('guides_active')}, upload committed {w.get('commits', 0)}, safe {w.get('safe')}")
rw = rx["worst"]
print(f"receive work between two ticks: max {rx['max']} instructions (before tick {rw.get('tick')}: "
      f"{rw.get('frames')} frames, {rw.get('commits', 0)} upload commits), p99.9 {rx['p999']}, "
      f"median {rx['p50']}")
stack = t.get("stack_bytes")
print(f"peak stack of vf-pil: {stack} bytes (bound {stack_bound}); worst tick {tick['max']} "
      f"instructions (bound {tick_bound}, the sweep's 16-expert camera-frame tick)")
if bad:
    print(f"FAIL: the two targets differ in {bad}", file=sys.stderr)
    sys.exit(1)
if tick["max"] > tick_bound:
    print(f"FAIL: a tick of the trial took {tick['max']} instructions, above {tick_bound}",
          file=sys.stderr)
    sys.exit(1)
if stack is None or stack > stack_bound:
    print(f"FAIL: stack {stack} above {stack_bound} (or not reported)", file=sys.stderr)
    sys.exit(1)
if not t.get("complete"):
    print("FAIL: the PIL image did not print its summary", file=sys.stderr)
    sys.exit(1)
print(f"PIL: qemu:{board} and vf-firmware agree (outcome and torque hash {b['torque_hash']})")
PY
if [ -n "$record" ]; then
  mkdir -p "$record/process" "$record/qemu"
  cp "$out/process/report.json" "$record/process/"
  cp "$out/qemu/report.json" "$out/qemu/pil-timing.json" "$record/qemu/"
  echo "records in $record"
fi
