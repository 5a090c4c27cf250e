#!/usr/bin/env bash
# Builds the Nucleo-H743ZI firmware (firmware/nucleo-h743, binary vf-nucleo-h743) and its size
# report.
#
#   scripts/board-build.sh
#
# Into target/board/nucleo-h743/:
#   vf-nucleo-h743.elf / .bin / .hex   the release image (workspace release profile: fat LTO,
#                                      one codegen unit, panic = abort, opt-level 3), built from
#                                      inside firmware/nucleo-h743 so that its
#                                      .cargo/config.toml applies (target thumbv7em-none-eabihf,
#                                      -C target-cpu=cortex-m7, flip-link, -Tlink.x -Tdefmt.x)
#   size.txt, size.json                flash (.vector_table + .text + .rodata + .data) and static
#                                      RAM per memory region of memory.x (DTCM: .data + .bss +
#                                      .uninit; AXI SRAM: .axisram), the room left for the stack,
#                                      the largest stack frame in the image, and the no-panic link
#   sections.txt                       `size -A` of the ELF
#   nopanic.log, nopanic-sites.txt     the link-time no-panic check (feature nopanic-check): it
#                                      fails while embassy-stm32 keeps panic paths (see
#                                      docs/board-nucleo-h743.md); the sites are listed with
#                                      their inline chains (scripts/nopanic-sites.py)
#
# Fails when the build fails, or when any RAM region the image uses has less than 25 % of
# its size free (HEADROOM_MIN_PERCENT). Nothing here runs on hardware: flashing is
# `cargo run --release` in firmware/nucleo-h743 with a board attached.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD
TRIPLE=thumbv7em-none-eabihf
HEADROOM_MIN_PERCENT=${HEADROOM_MIN_PERCENT:-25}
crate=firmware/nucleo-h743
out=$root/target/board/nucleo-h743
elf=$root/target/$TRIPLE/release/vf-nucleo-h743

need_tools() {
  rustup target list --installed | grep -qx "$TRIPLE" || rustup target add "$TRIPLE"
  command -v flip-link >/dev/null || cargo install flip-link --locked
  if ! command -v arm-none-eabi-objcopy >/dev/null; then
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq && apt-get install -y -qq binutils-arm-none-eabi >/dev/null
  fi
}

# The crate's .cargo/config.toml carries the target's rustflags; RUSTFLAGS would replace them
# and CARGO_TARGET_*_RUSTFLAGS would add a second -Tlink.x ("region 'FLASH' already defined").
build() {
  (cd "$crate" &&
    env -u RUSTFLAGS -u CARGO_ENCODED_RUSTFLAGS -u CARGO_TARGET_THUMBV7EM_NONE_EABIHF_RUSTFLAGS \
      -u CARGO_BUILD_TARGET -u CARGO_TARGET_DIR \
      cargo build -q --release "$@")
}

main() {
  need_tools
  mkdir -p "$out"
  echo "== nucleo-h743 (STM32H743ZI, cortex-m7): release build" >&2
  build
  cp "$elf" "$out/vf-nucleo-h743.elf"
  arm-none-eabi-objcopy -O binary "$elf" "$out/vf-nucleo-h743.bin"
  arm-none-eabi-objcopy -O ihex "$elf" "$out/vf-nucleo-h743.hex"
  arm-none-eabi-size -A "$elf" >"$out/sections.txt"
  arm-none-eabi-objdump -d --no-show-raw-insn -C "$elf" >"$out/disassembly.txt"

  # The link-time no-panic check: expected to fail (embassy's panic paths); where, listed.
  local nopanic
  if build --features nopanic-check 2>"$out/nopanic.log"; then
    nopanic="linked: no panic path in the image"
    rm -f "$out/nopanic-sites.txt"
    # The check's build replaced the ELF: rebuild the real one (a relink).
    build
  elif grep -q __vf_board_can_panic "$out/nopanic.log"; then
    build
    scripts/nopanic-sites.py "$elf" >"$out/nopanic-sites.txt" || true
    nopanic="FAILED as documented: $(head -1 "$out/nopanic-sites.txt") (list: nopanic-sites.txt)"
  else
    echo "the no-panic build failed for another reason: $out/nopanic.log" >&2
    cat "$out/nopanic.log" >&2
    exit 1
  fi

  local rc=0
  python3 - "$out" "$crate/memory.x" "$HEADROOM_MIN_PERCENT" "$nopanic" <<'PY' || rc=$?
import json, re, sys
out, memx, headroom_min, nopanic = sys.argv[1], sys.argv[2], float(sys.argv[3]), sys.argv[4]

def size_k(s):
    total = 0
    for term in s.replace(" ", "").split("+"):
        neg = term.split("-")
        def one(t):
            m = re.fullmatch(r"(0x[0-9a-fA-F]+|\d+)([KM]?)", t)
            v = int(m.group(1), 0)
            return v * {"": 1, "K": 1024, "M": 1024 * 1024}[m.group(2)]
        v = one(neg[0]) - sum(one(t) for t in neg[1:])
        total += v
    return total

text = re.sub(r"/\*.*?\*/", "", open(memx).read(), flags=re.S)
regions = {}
for m in re.finditer(r"(\w+)\s*:\s*ORIGIN\s*=\s*(0x[0-9a-fA-F]+)\s*,\s*LENGTH\s*=\s*([^\n]+)", text):
    regions[m.group(1)] = (int(m.group(2), 16), size_k(m.group(3).strip()))

sections = {}
for line in open(f"{out}/sections.txt"):
    p = line.split()
    if len(p) == 3 and p[0].startswith(".") and p[1].isdigit():
        sections[p[0]] = (int(p[1]), int(p[2]))

flash_parts = [".vector_table", ".text", ".rodata", ".data"]
flash = sum(sections.get(s, (0, 0))[0] for s in flash_parts)
ram_sections = [".data", ".bss", ".uninit", ".axisram"]
used = {}
for s in ram_sections:
    size, addr = sections.get(s, (0, 0))
    if size == 0:
        continue
    for name, (org, length) in regions.items():
        if name in ("FLASH", "KEY"):
            continue
        if org <= addr < org + length:
            used.setdefault(name, {"sections": {}, "bytes": 0, "size": length})
            used[name]["sections"][s] = size
            used[name]["bytes"] += size

# The largest single stack frame (sub sp, #N) and its function.
frame, frame_fn, func = 0, "?", "?"
for line in open(f"{out}/disassembly.txt"):
    m = re.match(r"^[0-9a-f]+ <(.*)>:$", line)
    if m:
        func = m.group(1)
        continue
    m = re.search(r"\ssub(?:\.w)?\s+sp, (?:sp, )?#(\d+)", line)
    if m and int(m.group(1)) > frame:
        frame, frame_fn = int(m.group(1)), func

names = {"RAM": "DTCM", "AXISRAM": "AXI SRAM"}
ok = True
lines = [
    "board            nucleo-h743 (STM32H743ZI, cortex-m7, profile release)",
    f"flash            {flash} bytes of {regions['FLASH'][1]}  ("
    + " + ".join(f"{s} {sections.get(s, (0, 0))[0]}" for s in flash_parts) + ")",
]
ram_total = 0
for name, u in used.items():
    free = u["size"] - u["bytes"]
    pct = 100.0 * free / u["size"]
    ram_total += u["bytes"]
    verdict = "ok" if pct >= headroom_min else f"FAIL (< {headroom_min:g} %)"
    ok &= pct >= headroom_min
    parts = " + ".join(f"{s} {b}" for s, b in u["sections"].items())
    lines.append(
        f"RAM {names.get(name, name):9s}    {u['bytes']} bytes of {u['size']}  ({parts}); "
        f"headroom {pct:.1f} % {verdict}"
    )
stack_room = used.get("RAM", {"size": regions["RAM"][1], "bytes": 0})
stack_room = stack_room["size"] - stack_room["bytes"]
lines += [
    f"static RAM       {ram_total} bytes",
    f"stack room       {stack_room} bytes (DTCM below the statics, flip-link)",
    f"largest frame    {frame} bytes ({frame_fn[:80]})",
    f".bin             {__import__('os').path.getsize(f'{out}/vf-nucleo-h743.bin')} bytes",
    f"no-panic link    {nopanic}",
]
open(f"{out}/size.txt", "w").write("\n".join(lines) + "\n")
print("\n".join(lines))
json.dump({
    "board": "nucleo-h743",
    "flash_bytes": flash,
    "flash_sections": {s: sections.get(s, (0, 0))[0] for s in flash_parts},
    "static_ram_bytes": ram_total,
    "ram_regions": {names.get(n, n): {"used_bytes": u["bytes"], "size_bytes": u["size"],
                                      "sections": u["sections"],
                                      "headroom_percent": round(100.0 * (u["size"] - u["bytes"]) / u["size"], 2)}
                    for n, u in used.items()},
    "headroom_min_percent": headroom_min,
    "stack_room_bytes": stack_room,
    "largest_stack_frame_bytes": frame,
    "largest_stack_frame_fn": frame_fn,
    "nopanic": nopanic,
}, open(f"{out}/size.json", "w"), indent=2)
sys.exit(0 if ok else 1)
PY
  rm -f "$out/disassembly.txt"
  if [ "$rc" -ne 0 ]; then
    echo "RAM headroom below ${HEADROOM_MIN_PERCENT} % in a region (size.txt)" >&2
  fi
  return "$rc"
}

main "$@"
