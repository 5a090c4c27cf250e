#!/usr/bin/env python3
"""Cross-checks docs/vf.dbc against the Rust codec.

The Rust test `write_dbc_fixture` (shared/tests/wire.rs) encodes cyclic frames with
`shared::wire::codec` and writes them, with the signal values they carry, to
shared/tests/data/dbc_frames.json. This script decodes every frame with cantools and the
DBC, asserts each signal equals the Rust value exactly (f32 values are exact in JSON), and
re-encodes the values with cantools to assert the very same bytes come out. It also checks
the DBC's frame lengths and signal placement against the fixed layouts of docs/protocol.md
(`shared::wire::layout`): every signal little-endian, no two overlapping, together covering
exactly the used bytes `0..used` of the frame (the end-to-end CRC-16 included), torques as
signed 16-bit signals of factor 0.01 N·m. Independently of the Rust `crc` crate it recomputes
each frame's end-to-end CRC-16/IBM-3740 (over the identifier, 2 bytes LE, and the bytes
before the CRC field) with a bitwise implementation and checks that the padding after it is
zero.

    cargo test -p shared --test wire write_dbc_fixture
    pip install cantools
    python3 tests/reference/check_dbc.py
"""
import json
import pathlib
import sys

import cantools

ROOT = pathlib.Path(__file__).resolve().parents[2]
DBC = ROOT / "docs" / "vf.dbc"
FIXTURE = ROOT / "shared" / "tests" / "data" / "dbc_frames.json"

# (frame length, bytes used from offset 0) of each fixed layout; the used bytes end with the
# 2-byte CRC, the rest (SYNC only) is zero padding.
LAYOUT = {
    "SYNC": (16, 14),
    "TORQUE_CMD_REMOTE": (20, 20),
    "TORQUE_CMD_INPUT": (20, 20),
    "JOINT_STATE_REMOTE": (64, 64),
    "JOINT_STATE_INPUT": (64, 64),
    **{f"STATUS_{n}": (32, 31) for n in ("CONTROLLER", "REMOTEDRIVES", "INPUTDRIVES", "PERCEPTION", "HOST")},
}


def crc16_ibm_3740(data: bytes) -> int:
    """CRC-16/IBM-3740 (CCITT-FALSE): poly 0x1021, init 0xFFFF, not reflected, xorout 0."""
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


def check_e2e(msg, frame_id: int, data: bytes, crc_signal: int) -> None:
    _, used = LAYOUT[msg.name]
    at = used - 2
    crc = msg.get_signal_by_name("crc")
    assert (crc.start, crc.length, crc.is_signed) == (8 * at, 16, False), (msg.name, "crc signal")
    want = crc16_ibm_3740(frame_id.to_bytes(2, "little") + data[:at])
    assert int.from_bytes(data[at:used], "little") == want == crc_signal, (msg.name, hex(want))
    assert not any(data[used:]), (msg.name, "non-zero padding")


def check_layout(msg) -> None:
    length, used = LAYOUT[msg.name]
    assert msg.length == length, (msg.name, "length", msg.length, length)
    bits = set()
    for sig in msg.signals:
        assert sig.byte_order == "little_endian", (msg.name, sig.name)
        span = set(range(sig.start, sig.start + sig.length))
        assert not bits & span, (msg.name, sig.name, "overlaps")
        bits |= span
        if sig.name.startswith("tau"):
            assert (sig.length, sig.is_signed, sig.scale, sig.is_float) == (16, True, 0.01, False), (msg.name, sig.name)
    assert bits == set(range(8 * used)), (msg.name, "signals do not tile bytes 0..%d" % used)


def main() -> int:
    assert crc16_ibm_3740(b"123456789") == 0x29B1
    db = cantools.database.load_file(str(DBC), strict=True)
    assert {m.name for m in db.messages} == set(LAYOUT), sorted({m.name for m in db.messages} ^ set(LAYOUT))
    for m in db.messages:
        check_layout(m)
    frames = json.loads(FIXTURE.read_text())["frames"]
    seen = set()
    for f in frames:
        data = bytes.fromhex(f["data"])
        msg = db.get_message_by_frame_id(f["id"])
        assert msg.is_fd == f["fd"], (msg.name, "FD flag")
        assert msg.length == len(data), (msg.name, msg.length, len(data))
        got = msg.decode(data, decode_choices=False)
        want = f["signals"]
        assert set(got) == set(want), (msg.name, sorted(set(got) ^ set(want)))
        for name, value in want.items():
            assert got[name] == value, (msg.name, name, got[name], value)
        check_e2e(msg, f["id"], data, want["crc"])
        again = msg.encode(want, scaling=True, padding=False, strict=True)
        assert again == data, (msg.name, again.hex(), data.hex())
        seen.add(msg.name)
    missing = {m.name for m in db.messages} - seen
    assert not missing, f"no fixture frame for {sorted(missing)}"
    print(f"check_dbc: {len(frames)} frames, {len(seen)} messages decode and re-encode identically")
    print(f"{len(frames)} passed, 0 failed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
