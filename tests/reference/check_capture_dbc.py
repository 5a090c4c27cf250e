#!/usr/bin/env python3
"""Decodes the cyclic frames of a candump capture with cantools and docs/vf.dbc.

Used by .ci/run on the capture taken inside the vcan VM (candump -L vcan0): every frame
whose identifier the DBC describes and whose length matches the DBC message is decoded with
cantools; frames of those identifiers with another length are the malformed frames the test
injects on purpose and are counted separately, per message. Fails when nothing decodes, when
a frame of the right identifier and length does not decode (or decodes to non-finite
values), or when more than `--max-wrong-length N` frames (default 0) have a DBC identifier
and another length: the malformed-frame run injects a known few, while a sender and a DBC
that disagree on a length (SYNC is 20 bytes with its SecOC trailer, Status 48) show as
thousands of them.

    pip install cantools
    python3 tests/reference/check_capture_dbc.py capture.log [--max-wrong-length N]
"""
import math
import pathlib
import sys

import cantools

ROOT = pathlib.Path(__file__).resolve().parents[2]
DBC = ROOT / "docs" / "vf.dbc"


def parse(line: str):
    # (1700000000.123456) vcan0 123#DEADBEEF   or   123##1DEADBEEF (FD, flags nibble)
    parts = line.split()
    if len(parts) != 3:
        raise ValueError(f"not a candump -L line: {line!r}")
    ident, _, data = parts[2].partition("#")
    fd = data.startswith("#")
    if fd:
        data = data[2:]  # '#' and the flags nibble
    return int(ident, 16), bytes.fromhex(data), fd


def main() -> int:
    args = sys.argv[1:]
    max_wrong = 0
    if len(args) == 3 and args[1] == "--max-wrong-length" and args[2].isdigit():
        max_wrong = int(args[2])
        args = args[:1]
    if len(args) != 1:
        print(__doc__)
        return 2
    db = cantools.database.load_file(DBC)
    by_id = {m.frame_id: m for m in db.messages}
    decoded, wrong_len, failed = {}, {}, []
    with open(args[0], encoding="ascii") as f:
        for n, line in enumerate(f, 1):
            if not line.strip():
                continue
            ident, data, _fd = parse(line)
            msg = by_id.get(ident)
            if msg is None:
                continue
            if len(data) != msg.length:
                key = f"{msg.name} ({len(data)} B, DBC {msg.length} B)"
                wrong_len[key] = wrong_len.get(key, 0) + 1
                continue
            try:
                sig = msg.decode(data, decode_choices=False)
            except Exception as e:  # noqa: BLE001 - report every decode failure
                failed.append((n, msg.name, str(e)))
                continue
            if not all(math.isfinite(float(v)) for v in sig.values()):
                failed.append((n, msg.name, "non-finite signal"))
                continue
            decoded[msg.name] = decoded.get(msg.name, 0) + 1
    wrong = sum(wrong_len.values())
    print({"decoded": decoded, "wrong_length_rejected": wrong_len, "failed": failed[:10]})
    if failed or not decoded:
        print("check_capture_dbc: FAILED", file=sys.stderr)
        return 1
    if wrong > max_wrong:
        print(
            f"check_capture_dbc: FAILED: {wrong} frames of DBC identifiers with another length "
            f"(more than --max-wrong-length {max_wrong}): sender and docs/vf.dbc disagree?",
            file=sys.stderr,
        )
        return 1
    total = sum(decoded.values())
    print(f"check_capture_dbc: {total} cyclic frames decoded with cantools")
    return 0


if __name__ == "__main__":
    sys.exit(main())
