#!/usr/bin/env bash
# Builds the Cortex-M images of the firmware core and their size reports.
#
#   scripts/deploy-build.sh [BOARD...]     (default: all four)
#   BOARD = mps2-an386 | mps2-an500 | stm32f405 | stm32h743
#
# For each board, into target/deploy/<board>/:
#   vf-golden.elf / .bin / .hex   the golden-scenario + timing image (profile `deploy`:
#                                 fat LTO, one codegen unit, panic = abort, opt-level 3)
#   size.txt, size.json           flash (.vector_table + .text + .rodata + .data), static RAM
#                                 (.data + .bss + .uninit), and — where QEMU can run the
#                                 board — the stack high-water marks measured by painting
#                                 the stack (cortex-m-rt `paint-stack`) and scanning it after
#                                 the golden run
#   qemu.log                      the image's semihosting output (QEMU boards)
#   vf-pil.elf                    (QEMU boards) the processor-in-the-loop image: the node on the
#                                 board's UART0, driven by host-sim's SYNC through the serial
#                                 bridge (`host-sim run --firmware-target qemu:<board>`,
#                                 docs/deploy.md, Processor in the loop); built, not run, here
#   vf-nopanic.elf                the link-time no-panic check: its link fails if a panic
#                                 path survives in the code that takes untrusted input
#                                 (Controller::step, the upload decoders and table builders,
#                                 Node::receive and Node::tick; see src/nopanic.rs)
#   nopanic-sites.txt             only when that link fails on a panic: the panic call sites
#                                 with their inline chains, from a `nopanic-diagnose` build
#                                 (scripts/nopanic-sites.py)
#
# Cortex-M4F boards build for the plain thumbv7em-none-eabihf baseline (it already has the
# M4F's single-precision FPU; `-C target-cpu=cortex-m4` was measured at 11 % MORE
# instructions per tick: 54,200 vs 48,720 at 16 experts). Cortex-M7 boards build with
# -C target-cpu=cortex-m7 (double-precision FPU: an M7 image hangs on an M4). Each CPU has
# its own target directory so the two never rebuild each other.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD
TRIPLE=thumbv7em-none-eabihf
PROFILE=${DEPLOY_PROFILE:-deploy}

need_tools() {
  rustup target list --installed | grep -qx "$TRIPLE" || rustup target add "$TRIPLE"
  local missing=()
  command -v qemu-system-arm >/dev/null || missing+=(qemu-system-arm)
  command -v arm-none-eabi-objcopy >/dev/null || missing+=(binutils-arm-none-eabi)
  if [ ${#missing[@]} -gt 0 ]; then
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq && apt-get install -y -qq "${missing[@]}" >/dev/null
  fi
}

cpu_of() {
  case "$1" in
    mps2-an386 | stm32f405) echo cortex-m4 ;;
    mps2-an500 | stm32h743) echo cortex-m7 ;;
    *) echo "unknown board: $1" >&2; exit 2 ;;
  esac
}

qemu_machine_of() {
  case "$1" in
    mps2-an386) echo mps2-an386 ;;
    mps2-an500) echo mps2-an500 ;;
    # stm32f405: QEMU's netduinoplus2 is an STM32F405, but this image printed nothing there
    # within 300 s (not investigated: possibly the CCM RAM that holds .bss here); the code is
    # that of mps2-an386, whose stack figures apply.
    *) echo "" ;;
  esac
}

rustflags_of() {
  case "$(cpu_of "$1")" in
    cortex-m4) echo "" ;;
    cortex-m7) echo "-C target-cpu=cortex-m7" ;;
  esac
}

# The images a board gets: the PIL image only where QEMU runs it (the MPS2 UART0 and BOOT word).
bins_of() {
  case "$1" in
    mps2-an386 | mps2-an500) echo "--bin vf-golden --bin vf-pil" ;;
    *) echo "--bin vf-golden" ;;
  esac
}

# cargo build for one board; prints the target dir.
build_board() {
  local board=$1 cpu tdir
  cpu=$(cpu_of "$board")
  tdir="$root/target/${cpu/cortex-/c}"
  # shellcheck disable=SC2046
  CARGO_TARGET_DIR="$tdir" \
  CARGO_TARGET_THUMBV7EM_NONE_EABIHF_RUSTFLAGS="$(rustflags_of "$board")" \
    cargo build -q -p firmware-cortex-m $(bins_of "$board") --target "$TRIPLE" --profile "$PROFILE" \
      --no-default-features --features "$board" >&2
  echo "$tdir/$TRIPLE/$PROFILE"
}

# build_nopanic BOARD [FEATURE]: FEATURE nopanic-check (the check, default) or
# nopanic-diagnose (a panic handler that links, to list the call sites).
build_nopanic() {
  local board=$1 feature=${2:-nopanic-check} cpu tdir
  cpu=$(cpu_of "$board")
  tdir="$root/target/${cpu/cortex-/c}"
  CARGO_TARGET_DIR="$tdir" \
  CARGO_TARGET_THUMBV7EM_NONE_EABIHF_RUSTFLAGS="$(rustflags_of "$board")" \
    cargo build -q -p firmware-cortex-m --bin vf-nopanic --target "$TRIPLE" --profile "$PROFILE" \
      --no-default-features --features "$board,$feature"
}

# Section sizes in bytes from `size -A`.
section() { awk -v s="$2" '$1 == s { print $2; f = 1 } END { if (!f) print 0 }' "$1"; }

main() {
  local failed=0
  need_tools
  local boards=("$@")
  [ ${#boards[@]} -gt 0 ] || boards=(mps2-an386 mps2-an500 stm32f405 stm32h743)
  for board in "${boards[@]}"; do
    echo "== $board ($(cpu_of "$board"))"
    local out="$root/target/deploy/$board" dir elf
    mkdir -p "$out"
    dir=$(build_board "$board")
    elf="$out/vf-golden.elf"
    cp "$dir/vf-golden" "$elf"
    arm-none-eabi-objcopy -O binary "$elf" "$out/vf-golden.bin"
    arm-none-eabi-objcopy -O ihex "$elf" "$out/vf-golden.hex"
    arm-none-eabi-size -A "$elf" >"$out/sections.txt"
    if [ -f "$dir/vf-pil" ] && [[ "$(bins_of "$board")" == *vf-pil* ]]; then
      cp "$dir/vf-pil" "$out/vf-pil.elf"
    fi
    local vt tx ro da bs un flash ram
    vt=$(section "$out/sections.txt" .vector_table)
    tx=$(section "$out/sections.txt" .text)
    ro=$(section "$out/sections.txt" .rodata)
    da=$(section "$out/sections.txt" .data)
    bs=$(section "$out/sections.txt" .bss)
    un=$(section "$out/sections.txt" .uninit)
    flash=$((vt + tx + ro + da))
    ram=$((da + bs + un))

    local machine stack_setup="" stack_golden="" stack_tick="" stack_total="" golden=""
    machine=$(qemu_machine_of "$board")
    if [ -n "$machine" ]; then
      # ~10 s on an idle machine; the limit only catches a hung image (a run took more than
      # 300 s at load average 15 on this shared 2-core VM).
      # Provisioning, as on a device: a fresh key written at the key section's address
      # (firmware/cortex-m/src/key.rs; the image itself carries no key).
      local key_addr
      key_addr=$(arm-none-eabi-nm "$elf" | awk '$3 == "__vf_key" { print "0x" $1 }')
      head -c 16 /dev/urandom >"$out/key.bin"
      timeout 900 qemu-system-arm -M "$machine" -nographic \
        -semihosting-config enable=on,target=native -icount shift=0 \
        ${key_addr:+-device loader,file="$out/key.bin",addr="$key_addr",force-raw=on} \
        -kernel "$elf" >"$out/qemu.log" 2>&1 || true
      stack_tick=$(sed -n 's/^stack tick_used=\([0-9]*\).*/\1/p' "$out/qemu.log")
      stack_setup=$(sed -n 's/^stack setup_used=\([0-9]*\).*/\1/p' "$out/qemu.log")
      stack_golden=$(sed -n 's/^stack .*golden_used=\([0-9]*\).*/\1/p' "$out/qemu.log")
      stack_total=$(sed -n 's/^stack .*total_used=\([0-9]*\).*/\1/p' "$out/qemu.log")
      golden=$(sed -n 's/^golden ticks=.* \(MATCH\|MISMATCH\)$/\1/p' "$out/qemu.log")
    fi

    local nopanic=linked
    rm -f "$out/nopanic-sites.txt"
    if build_nopanic "$board" 2>"$out/nopanic.log"; then
      cp "$dir/vf-nopanic" "$out/vf-nopanic.elf"
    elif grep -q __vf_tick_can_panic "$out/nopanic.log"; then
      # Where: the same image with a panic handler that links, its call sites listed.
      if build_nopanic "$board" nopanic-diagnose 2>>"$out/nopanic.log"; then
        scripts/nopanic-sites.py "$dir/vf-nopanic" >"$out/nopanic-sites.txt" || true
        cat "$out/nopanic-sites.txt" >&2
      fi
      nopanic="FAILED (a panic path survives: the call sites are in $out/nopanic-sites.txt)"
      failed=1
    else
      # Not the check's symbol: a compile error or a memory region that overflowed.
      nopanic="FAILED (the build failed, not on a panic path: $out/nopanic.log)"
      failed=1
    fi
    if [ -n "$machine" ] && [ "$golden" != MATCH ]; then failed=1; fi

    {
      echo "board            $board ($(cpu_of "$board"), profile $PROFILE)"
      echo "flash            $flash bytes  (.vector_table $vt + .text $tx + .rodata $ro + .data $da)"
      echo "static RAM       $ram bytes  (.data $da + .bss $bs + .uninit $un)"
      echo ".bin             $(stat -c %s "$out/vf-golden.bin") bytes"
      if [ -n "$machine" ]; then
        echo "stack, one tick  ${stack_tick:-?} bytes  (deepest Controller::step, painted and scanned)"
        echo "stack, golden    ${stack_golden:-?} bytes  (whole golden run: main + replay + ticks)"
        echo "stack, setup     ${stack_setup:-?} bytes  (boot: the node built in place in its static, once)"
        echo "stack, peak      ${stack_total:-?} bytes  (highest of setup, golden run, timing sweep, authentication cost)"
        echo "golden (QEMU $machine)  ${golden:-no result: see qemu.log}"
      else
        echo "stack            not measured here (no QEMU run of this board): same code and CPU as $( [ "$(cpu_of "$board")" = cortex-m4 ] && echo mps2-an386 || echo mps2-an500 ), whose figures apply"
      fi
      echo "no-panic link    $nopanic"
    } | tee "$out/size.txt"
    python3 - "$out" "$board" "$flash" "$ram" "${stack_tick:-}" "${stack_setup:-}" \
      "${stack_golden:-}" "${stack_total:-}" "${golden:-}" "$nopanic" <<'PY'
import json, sys
out, board, flash, ram, st, ss, sg, sa, golden, nopanic = sys.argv[1:]
num = lambda s: int(s) if s else None
json.dump({"board": board, "flash_bytes": int(flash), "static_ram_bytes": int(ram),
           "stack_tick_bytes": num(st), "stack_setup_bytes": num(ss),
           "stack_golden_bytes": num(sg), "stack_total_bytes": num(sa),
           "golden": golden or None, "nopanic": nopanic},
          open(f"{out}/size.json", "w"), indent=2)
PY
  done
  return $failed
}

main "$@"
