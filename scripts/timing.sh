#!/usr/bin/env bash
# Worst-case loop timing of the firmware core: prints a table, writes target/timing.json.
#
#   scripts/timing.sh [--no-host] [--no-realtime] [--duration S]
#
# 1. Instructions per tick, MAXIMUM over the sweep of firmware/src/sweep.rs (6 variants of
#    pose / expert layout / table position / target, 40 measured ticks each, camera frames
#    every 10th tick) for 1 / 4 / 16 / 32 vision experts, all fixtures on:
#    - host x86-64: callgrind, one profile dump per tick (exact, deterministic);
#    - Cortex-M4F (mps2-an386) and Cortex-M7 (mps2-an500) images under QEMU with
#      `-icount shift=0`: SysTick counts per tick × instructions per count (calibrated in the
#      image with 4,000 nops: 40 on mps2), resolution one count = 40 instructions.
#    Both "max" (any tick) and "max, no frame" (ticks without a camera frame) are reported.
# 2. Cycle/time estimates: cycles = instructions × CPI, stated below, at 168 MHz (STM32F405)
#    and 480 MHz (STM32H743).
# 3. The host fixed-rate 1 kHz loop: `vf-firmware --mode realtime` for --duration seconds
#    (default 10): wake-up latency p50/p99/p99.9/max, deadline misses, SCHED_FIFO granted.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD
host=1 realtime=1 duration=10
while [ $# -gt 0 ]; do
  case "$1" in
    --no-host) host=0 ;;
    --no-realtime) realtime=0 ;;
    --duration) duration=$2; shift ;;
    *) echo "usage: $0 [--no-host] [--no-realtime] [--duration S]" >&2; exit 2 ;;
  esac
  shift
done

# CPI assumptions of the estimates (see docs/deploy.md for the reasoning).
CPI_M4=1.25  # Cortex-M4F @168 MHz: single-issue; loads 2 cycles, VDIV/VSQRT 14, taken branches
             # 2-4, flash wait states hidden by the ART accelerator on straight-line code.
CPI_M7=1.0   # Cortex-M7 @480 MHz: dual-issue (best case ~0.6), code and data in TCM/cache;
             # 1.0 leaves room for divides, branch mispredicts and cache misses.

tmp=$(mktemp -d); trap 'rm -rf "$tmp"' EXIT
mkdir -p target

if [ "$host" = 1 ]; then
  command -v valgrind >/dev/null || { apt-get update -qq && apt-get install -y -qq valgrind >/dev/null; }
  cargo build --release -q -p firmware --example sweep_count
  for n in 1 4 16 32; do
    d="$tmp/cg$n"; mkdir -p "$d"
    valgrind --tool=callgrind --collect-atstart=no --toggle-collect='*measured_tick*' \
      --dump-after='sweep_count::measured_tick' --dump-instr=no --compress-strings=no \
      --callgrind-out-file="$d/cg.out" target/release/examples/sweep_count "$n" \
      >"$d/stdout" 2>"$d/valgrind.log"
  done
fi

# The Cortex-M images (built like scripts/deploy-build.sh; QEMU boards only).
"$root/scripts/deploy-build.sh" mps2-an386 mps2-an500 >"$tmp/deploy.log" || {
  cat "$tmp/deploy.log" >&2; echo "FAIL: scripts/deploy-build.sh" >&2; exit 1
}
cp target/deploy/mps2-an386/qemu.log "$tmp/m4.log"
cp target/deploy/mps2-an500/qemu.log "$tmp/m7.log"

if [ "$realtime" = 1 ]; then
  cargo build --release -q -p firmware-linux --bin vf-firmware
  # A fresh key: the loop verifies nothing here (no sender), but the firmware needs one.
  ( umask 077 && head -c 16 /dev/urandom | od -An -tx1 | tr -d ' \n' >"$tmp/vf.key" && echo >>"$tmp/vf.key" )
  target/release/vf-firmware --mode realtime --duration "$duration" --idle-timeout 0 \
    --key "$tmp/vf.key" --timing-out target/realtime.json >"$tmp/rt.log" 2>&1 || true
fi

python3 - "$tmp" "$host" "$realtime" "$duration" "$CPI_M4" "$CPI_M7" <<'PY'
import glob, json, os, re, sys
tmp, host, realtime, duration, cpi4, cpi7 = sys.argv[1:]
cpi4, cpi7 = float(cpi4), float(cpi7)
counts = [1, 4, 16, 32]
out = {"sweep": "firmware/src/sweep.rs: 6 variants x 40 measured ticks, frame every 10th tick",
       "instructions_per_tick": {}, "estimates": {}, "assumptions": {}}

def host_counts(n):
    d = os.path.join(tmp, f"cg{n}")
    meta = open(os.path.join(d, "stdout")).read()
    frames = set(int(x) for x in re.search(r"frame_ticks=([0-9,]*)", meta).group(1).split(",") if x)
    per = []
    for f in glob.glob(os.path.join(d, "cg.out.*")):
        text = open(f).read()
        m = re.search(r"^part: *(\d+)", text, re.M)
        t = re.search(r"^totals: *(\d+)", text, re.M) or re.search(r"^summary: *(\d+)", text, re.M)
        if "Trigger: Program termination" in text or not m or not t:
            continue
        per.append((int(m.group(1)), int(t.group(1))))
    per.sort()
    vals = [v for _, v in per]
    nf = [v for i, v in enumerate(vals) if i not in frames]
    return {"ticks": len(vals), "max": max(vals), "max_noframe": max(nf),
            "mean": round(sum(vals) / len(vals))}

def qemu_counts(log):
    text = open(log).read()
    ipc = int(re.search(r"instr_per_count_milli=(\d+)", text).group(1)) / 1000.0
    res = {}
    for n in counts:
        rows = [tuple(map(int, m)) for m in re.findall(
            rf"^sweep n={n} v=\d+ ticks=(\d+) max_counts=(\d+) max_noframe_counts=(\d+) mean_counts=(\d+)",
            text, re.M)]
        res[n] = {"ticks": sum(r[0] for r in rows),
                  "max": round(max(r[1] for r in rows) * ipc),
                  "max_noframe": round(max(r[2] for r in rows) * ipc),
                  "mean": round(sum(r[3] * r[0] for r in rows) / sum(r[0] for r in rows) * ipc)}
    golden = re.search(r"^golden .*(MATCH|MISMATCH)$", text, re.M)
    return ipc, res, golden.group(1) if golden else None

table = {}
if host == "1":
    table["host x86-64 (callgrind)"] = {n: host_counts(n) for n in counts}
ipc4, m4, g4 = qemu_counts(os.path.join(tmp, "m4.log"))
ipc7, m7, g7 = qemu_counts(os.path.join(tmp, "m7.log"))
table["Cortex-M4F (QEMU mps2-an386, -icount)"] = m4
table["Cortex-M7 (QEMU mps2-an500, -icount)"] = m7
out["instructions_per_tick"] = {k: {str(n): v for n, v in t.items()} for k, t in table.items()}
out["qemu"] = {"resolution_instructions": {"m4f": ipc4, "m7": ipc7},
               "golden_m4f": g4, "golden_m7": g7}
est = {}
for n in counts:
    i4, i7 = m4[n], m7[n]
    est[str(n)] = {
        "m4f_168mhz_us_max": round(i4["max"] * cpi4 / 168, 1),
        "m4f_168mhz_us_max_noframe": round(i4["max_noframe"] * cpi4 / 168, 1),
        "m7_480mhz_us_max": round(i7["max"] * cpi7 / 480, 1),
        "m7_480mhz_us_max_noframe": round(i7["max_noframe"] * cpi7 / 480, 1),
    }
out["estimates"] = est
out["assumptions"] = {
    "m4f": f"STM32F405 @168 MHz, cycles = QEMU instructions x CPI {cpi4} (single issue; loads 2 "
           "cycles, VDIV/VSQRT 14, taken branches 2-4; flash wait states hidden by the ART "
           "accelerator; no interrupts during the tick)",
    "m7": f"STM32H743 @480 MHz, cycles = QEMU instructions x CPI {cpi7} (dual issue would give "
          "~0.6; code in ITCM/I-cache, data in DTCM; 1.0 covers divides and mispredicts)",
    "qemu": "-icount shift=0: 1 instruction = 1 ns of virtual time; SysTick on the 25 MHz "
            "processor clock counts once per 40 instructions (calibrated in the image)",
}

if realtime == "1":
    try:
        rt = json.load(open("target/realtime.json"))
    except Exception as e:  # noqa: BLE001
        rt = {"error": f"no realtime report: {e}"}
    out["host_realtime_1khz"] = {"duration_s": float(duration), "report": rt}

json.dump(out, open("target/timing.json", "w"), indent=2)

def fmt(x):
    return f"{x:,}"
print("Instructions per tick, maximum over the sweep (max | max without a camera frame | mean)")
print(f"{'platform':40} " + " ".join(f"{str(n)+' experts':>26}" for n in counts))
for k, t in table.items():
    print(f"{k:40} " + " ".join(f"{fmt(t[n]['max'])+' | '+fmt(t[n]['max_noframe'])+' | '+fmt(t[n]['mean']):>26}" for n in counts))
print()
print("Estimated time per tick, µs (max | max without a frame)")
print(f"{'M4F @168 MHz, CPI '+str(cpi4):40} " + " ".join(f"{str(est[str(n)]['m4f_168mhz_us_max'])+' | '+str(est[str(n)]['m4f_168mhz_us_max_noframe']):>26}" for n in counts))
print(f"{'M7 @480 MHz, CPI '+str(cpi7):40} " + " ".join(f"{str(est[str(n)]['m7_480mhz_us_max'])+' | '+str(est[str(n)]['m7_480mhz_us_max_noframe']):>26}" for n in counts))
print(f"QEMU resolution: {ipc4:g} instructions (M4F), {ipc7:g} (M7); golden hash on M4F: {g4}, M7: {g7}")
if realtime == "1":
    rt = out["host_realtime_1khz"]["report"]
    print()
    print(f"Host 1 kHz loop, {duration} s:")
    print(json.dumps(rt, indent=1)[:3000])
print("\nwritten: target/timing.json")
PY
