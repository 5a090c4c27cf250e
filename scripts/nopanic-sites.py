#!/usr/bin/env python3
"""Lists the panic call sites left in a `vf-nopanic` diagnosis build (feature
`nopanic-diagnose`, whose panic handler links): `scripts/nopanic-sites.py ELF`.

The real check (`nopanic-check`) only says *that* a panic survives LTO: its link fails on the
undefined `__vf_tick_can_panic`. This finds *where*: every branch into one of core's panic
entry points (`core::panicking::*`, the slice/str index and length failures, `unwrap`/`expect`
failures, `RefCell` borrow failures), with the inline chain of the call site from
addr2line -i, innermost first. Fat LTO inlines nearly everything into `main`, so the chain,
not the enclosing symbol, names the code to fix. Calls between the panic entry points
themselves are not listed. Exit status 0 when there is none, 1 otherwise."""
import os
import re
import subprocess
import sys

PANIC_ENTRY = re.compile(
    r"^core::(panicking::|slice::.*fail|str::.*fail|option::.*fail|option::expect_failed"
    r"|result::unwrap_failed|cell::panic_)"
)


def main() -> int:
    elf = sys.argv[1]
    dis = subprocess.run(
        ["arm-none-eabi-objdump", "-d", "--no-show-raw-insn", "-C", elf],
        capture_output=True, text=True, check=True,
    ).stdout
    sites, func = [], None
    for line in dis.splitlines():
        m = re.match(r"^[0-9a-f]+ <(.*)>:$", line)
        if m:
            func = m.group(1)
            continue
        # A branch to the start of a symbol (`bl 4abe4 <core::panicking::panic_fmt>`).
        m = re.search(r"\s(b\S*)\s+[0-9a-f]+ <([^>+]*)>", line)
        if m and PANIC_ENTRY.match(m.group(2)) and not PANIC_ENTRY.match(func or ""):
            sites.append((int(line.split(":")[0], 16), m.group(2)))
    if not sites:
        print("no panic call sites")
        return 0
    out = subprocess.run(
        ["arm-none-eabi-addr2line", "-f", "-i", "-C", "-a", "-e", elf],
        input="\n".join(f"{a:#010x}" for a, _ in sites) + "\n",
        capture_output=True, text=True, check=True,
    ).stdout
    # addr2line prints the address, then (function, file:line) pairs of the inline chain.
    root = os.getcwd() + "/"
    chains, cur, pending = [], [], None
    for l in out.splitlines():
        if l.startswith("0x"):
            cur = []
            chains.append(cur)
        elif pending is None:
            pending = l
        else:
            cur.append(f"{pending}  ({l.replace(root, '')})")
            pending = None
    print(f"{len(sites)} panic call site(s):")
    for (addr, target), chain in zip(sites, chains):
        print(f"{addr:#x} -> {target}")
        for c in chain:
            print(f"      {c}")
    return 1


if __name__ == "__main__":
    sys.exit(main())
