#!/usr/bin/env python3
"""UART throughput of the PIL link (docs/deploy.md, Processor in the loop): how fast QEMU's CMSDK APB UART0 takes bytes
from the host socket into the vf-pil image.

Starts the image as the bridge does (-icount shift=0, UART0 on a Unix socket), waits for its
`pil-ready` line, sends N valid 64-byte CAN FD frames as serial packets (76 bytes each on the
wire) and the end marker, and times until the image's `pil-end` line, which it prints only
after it has read every byte. The frames are unsigned, so the node drops them at once (the
cost is the UART, not the node).

    scripts/pil-uart-throughput.py target/deploy/mps2-an386/vf-pil.elf [N] [board] [lanes]

`lanes` (1-4, default 1): the host's bytes striped over UARTs 0..lanes-1, byte i on UART
i mod lanes, as the bridge does (`shared_host::serial_bridge::Lanes`).
"""
import os
import shutil
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time


def crc32c(b):
    c = 0xFFFFFFFF
    for x in b:
        c ^= x
        for _ in range(8):
            c = (c >> 1) ^ 0x82F63B78 if c & 1 else c >> 1
    return c ^ 0xFFFFFFFF


def cobs(b):
    out, blk = bytearray(), bytearray()
    for x in b:
        if x == 0:
            out.append(len(blk) + 1)
            out += blk
            blk = bytearray()
        else:
            blk.append(x)
            if len(blk) == 254:
                out.append(255)
                out += blk
                blk = bytearray()
    out.append(len(blk) + 1)
    out += blk
    return bytes(out)


def packet(flags, ident, data):
    raw = bytes([flags]) + struct.pack("<I", ident) + bytes([len(data)]) + data
    return cobs(raw + struct.pack("<I", crc32c(raw))) + b"\0"


def main():
    elf = sys.argv[1]
    n = int(sys.argv[2]) if len(sys.argv) > 2 else 2000
    board = sys.argv[3] if len(sys.argv) > 3 else "mps2-an386"
    lanes = int(sys.argv[4]) if len(sys.argv) > 4 else 1
    d = tempfile.mkdtemp(prefix="vf-pil-tp-")
    listeners, args = [], []
    for k in range(lanes):
        path = os.path.join(d, f"uart{k}.sock")
        ls = socket.socket(socket.AF_UNIX)
        ls.bind(path)
        ls.listen(1)
        listeners.append(ls)
        args += ["-chardev", f"socket,id=u{k},path={path}", "-serial", f"chardev:u{k}"]
    q = subprocess.Popen(
        ["qemu-system-arm", "-M", board, "-nographic", "-monitor", "none",
         "-icount", "shift=0", "-semihosting-config", "enable=on,target=native",
         "-kernel", elf, *args,
         "-device", "loader,addr=0x003FE000,data=1,data-len=4",
         "-device", f"loader,addr=0x003FE004,data={lanes},data-len=4"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    conns = [ls.accept()[0] for ls in listeners]
    c = conns[0]
    threading.Thread(target=lambda: [None for _ in iter(lambda: c.recv(65536), b"")],
                     daemon=True).start()
    for line in q.stdout:
        if line.startswith("pil-ready"):
            break
    frame = packet(2, 0x123, bytes(range(1, 65)))
    data = frame * n + packet(0x80, 1, b"")
    t0 = time.monotonic()
    for k in range(lanes):
        threading.Thread(target=conns[k].sendall, args=(data[k::lanes],), daemon=True).start()
    end = ""
    for line in q.stdout:
        if line.startswith("pil-end"):
            end = line.strip()
            break
    dt = time.monotonic() - t0
    q.wait(timeout=120)
    shutil.rmtree(d, ignore_errors=True)
    print(end)
    print(f"{board}, {lanes} lane(s): {len(data)} bytes ({n} packets of {len(frame)} bytes) in {dt:.2f} s: "
          f"{len(data) / dt:.0f} B/s, {n / dt:.0f} frames/s")


if __name__ == "__main__":
    main()
