#!/usr/bin/env bash
# Processor-in-the-loop acceptance check (docs/pil.md): one seeded, short CubeSat multimodal
# trial against the PIL image `vf-pil` under QEMU and the same seed against `vf-firmware`;
# the two report.json must agree on the outcome (success, failure, time, attempts, …) and
# on the hash of every TorqueCommand the arms received. Prints the PIL timing summary (worst
# tick's instructions, p99.9, which tick and what it contained).
#
#   scripts/pil.sh                        (board mps2-an386, seed 3, 2 simulated seconds)
#   PIL_BOARD=mps2-an500 PIL_SEED=7 PIL_MAX_TIME=2 scripts/pil.sh
#
# Builds what it needs: host-sim and vf-firmware (profile vmtest, as the CI's VM steps), the
# vf-pil image (profile deploy, the command of scripts/deploy-build.sh, into
# target/deploy/<board>/vf-pil.elf). Output in target/pil/<board>/{process,qemu}/.
# Runtime on this 2-core machine, warm builds, 2 simulated seconds: about 20 s at load 1.5 (the PIL
# trial 13 s over four UART lanes), up to 4 min 40 s at load 6 (the UART link dominates and
# slows down with the load: docs/pil.md). PIL_MAX_TIME=60 runs seed 3's whole insertion (77 s).
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD
board=${PIL_BOARD:-mps2-an386}
seed=${PIL_SEED:-3}
max_time=${PIL_MAX_TIME:-2}
TRIPLE=thumbv7em-none-eabihf

case "$board" in
  mps2-an386) cpu=cm4; rustflags="" ;;
  mps2-an500) cpu=cm7; rustflags="-C target-cpu=cortex-m7" ;;
  *) echo "PIL_BOARD must be mps2-an386 or mps2-an500, not $board" >&2; exit 2 ;;
esac
command -v qemu-system-arm >/dev/null || {
  echo "qemu-system-arm is missing (Debian: apt-get install qemu-system-arm)" >&2
  exit 1
}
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
sim=(target/vmtest/host-sim run --scenario cubesat --fixtures multimodal --seed "$seed"
  --max-time "$max_time" --quiet)

echo "== seed $seed, $max_time s, against vf-firmware"
t0=$(date +%s.%N)
"${sim[@]}" --firmware target/vmtest/vf-firmware --out "$out/process" >"$out/process.txt"
t1=$(date +%s.%N)
echo "== seed $seed, $max_time s, against vf-pil on qemu:$board"
"${sim[@]}" --firmware-target "qemu:$board" --out "$out/qemu" >"$out/qemu.txt"
t2=$(date +%s.%N)

python3 - "$out" "$board" "$t0" "$t1" "$t2" <<'PY'
import json, sys
out, board, t0, t1, t2 = sys.argv[1], sys.argv[2], *map(float, sys.argv[3:])
a = json.load(open(f"{out}/process/report.json"))
b = json.load(open(f"{out}/qemu/report.json"))
keys = ["success", "inserted", "inserted_connector", "failure", "within_tolerance",
        "manipulation_time_s", "attempts", "sim_time_s", "ticks", "position_error_mm",
        "angle_error_deg", "max_vf_force_n", "max_contact_force_n", "torque_hash",
        "torque_commands", "commands_other_tick", "tick_resends", "aborted"]
bad = [k for k in keys if a.get(k) != b.get(k)]
for k in keys:
    print(f"  {k:22} {str(a.get(k)):>22} {str(b.get(k)):>22}{'   <-- differs' if k in bad else ''}")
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
if bad:
    print(f"FAIL: the two targets differ in {bad}", file=sys.stderr)
    sys.exit(1)
if not t.get("complete"):
    print("FAIL: the PIL image did not print its summary", file=sys.stderr)
    sys.exit(1)
print(f"PIL: qemu:{board} and vf-firmware agree (outcome and torque hash {b['torque_hash']})")
PY
