#!/usr/bin/env python3
"""Cross-checks docs/vf.dbc against the Rust codec.

The Rust test `write_dbc_fixture` (shared/tests/wire.rs) encodes cyclic frames with
`shared::wire::codec` and writes them, with the signal values they carry, to
shared/tests/data/dbc_frames.json. This script decodes every frame with cantools and the
DBC, asserts each signal equals the Rust value exactly (f32 values are exact in JSON), and
re-encodes the values with cantools to assert the very same bytes come out. It also checks
the DBC's frame lengths and signal placement against the fixed layouts of docs/protocol.md
(`shared::wire::layout`): every signal little-endian (but SYNC's MAC, a big-endian u32 of
its 4 bytes), no two overlapping, together covering exactly the used bytes of the frame (the
fields and the end-to-end CRC-16 from offset 0; for SYNC also the 5-byte SecOC trailer that
ends the frame, `fv` and `mac`), torques as signed 16-bit signals of factor 0.01 N·m.
Independently of the Rust crates it recomputes each frame's end-to-end CRC-16/IBM-3740 (over
the identifier, 2 bytes LE, and the bytes before the CRC field) with a bitwise
implementation and checks that the padding after it is zero; and for SYNC it recomputes the
MAC, AES-128-CMAC over the identifier (2 bytes LE), the bytes before the trailer and the
freshness value boot ‖ epoch ‖ counter (u32 LE each) truncated to 4 bytes, with its own AES
(checked against FIPS-197 and RFC 4493), from the key, boot, epoch and counter the fixture
records.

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

# (frame length, offset of the 2-byte CRC, offset of the SecOC trailer or None) of each fixed
# layout: the fields `0..crc`, the CRC, zero padding up to the trailer (or the end), the
# 5-byte trailer (freshness byte, 4-byte MAC) ending the frame of an authenticated kind.
LAYOUT = {
    "SYNC": (20, 12, 15),
    "TORQUE_CMD_REMOTE": (20, 18, None),
    "TORQUE_CMD_INPUT": (20, 18, None),
    "JOINT_STATE_REMOTE": (64, 62, None),
    "JOINT_STATE_INPUT": (64, 62, None),
    **{f"STATUS_{n}": (48, 35, None) for n in ("CONTROLLER", "REMOTEDRIVES", "INPUTDRIVES", "PERCEPTION", "HOST")},
}
TRAILER_LEN = 5


def used_bytes(name: str) -> set:
    length, crc, trailer = LAYOUT[name]
    used = set(range(crc + 2))
    if trailer is not None:
        assert trailer + TRAILER_LEN == length, name
        used |= set(range(trailer, length))
    return used


def padding(name: str) -> range:
    length, crc, trailer = LAYOUT[name]
    return range(crc + 2, length if trailer is None else trailer)


# --- AES-128 (FIPS-197) and CMAC (RFC 4493 / NIST SP 800-38B), independent of the Rust crates.


def _xtime(a: int) -> int:
    return ((a << 1) ^ 0x1B) & 0xFF if a & 0x80 else a << 1


def _gmul(a: int, b: int) -> int:
    r = 0
    while b:
        if b & 1:
            r ^= a
        a, b = _xtime(a), b >> 1
    return r


def _sbox() -> list:
    box = []
    for x in range(256):
        inv = next((y for y in range(1, 256) if _gmul(x, y) == 1), 0)
        s = inv
        for i in range(1, 5):
            s ^= ((inv << i) | (inv >> (8 - i))) & 0xFF
        box.append(s ^ 0x63)
    return box


SBOX = _sbox()


def aes128_encrypt(key: bytes, block: bytes) -> bytes:
    assert len(key) == 16 and len(block) == 16
    w = [list(key[4 * i:4 * i + 4]) for i in range(4)]
    rcon = 1
    for i in range(4, 44):
        t = list(w[i - 1])
        if i % 4 == 0:
            t = [SBOX[b] for b in t[1:] + t[:1]]
            t[0] ^= rcon
            rcon = _xtime(rcon)
        w.append([a ^ b for a, b in zip(w[i - 4], t)])
    keys = [sum(w[4 * r:4 * r + 4], []) for r in range(11)]
    s = [a ^ b for a, b in zip(block, keys[0])]  # byte r + 4c is row r, column c
    for rnd in range(1, 11):
        s = [SBOX[b] for b in s]
        s = [s[(r + 4 * ((c + r) % 4))] for c in range(4) for r in range(4)]
        if rnd < 10:
            m = []
            for c in range(4):
                a = s[4 * c:4 * c + 4]
                m += [
                    _gmul(a[0], 2) ^ _gmul(a[1], 3) ^ a[2] ^ a[3],
                    a[0] ^ _gmul(a[1], 2) ^ _gmul(a[2], 3) ^ a[3],
                    a[0] ^ a[1] ^ _gmul(a[2], 2) ^ _gmul(a[3], 3),
                    _gmul(a[0], 3) ^ a[1] ^ a[2] ^ _gmul(a[3], 2),
                ]
            s = m
        s = [a ^ b for a, b in zip(s, keys[rnd])]
    return bytes(s)


def aes_cmac(key: bytes, msg: bytes) -> bytes:
    def dbl(b: bytes) -> bytes:
        n = (int.from_bytes(b, "big") << 1) ^ (0x87 if b[0] & 0x80 else 0)
        return (n & (1 << 128) - 1).to_bytes(16, "big")

    k1 = dbl(aes128_encrypt(key, bytes(16)))
    k2 = dbl(k1)
    blocks = [msg[i:i + 16] for i in range(0, len(msg), 16)] or [b""]
    last = blocks[-1]
    if len(last) == 16:
        last = bytes(a ^ b for a, b in zip(last, k1))
    else:
        last = bytes(a ^ b for a, b in zip(last + b"\x80" + bytes(15 - len(last)), k2))
    x = bytes(16)
    for b in blocks[:-1] + [last]:
        x = aes128_encrypt(key, bytes(a ^ b for a, b in zip(x, b)))
    return x


def check_aes() -> None:
    fips = aes128_encrypt(bytes(range(16)), bytes.fromhex("00112233445566778899aabbccddeeff"))
    assert fips.hex() == "69c4e0d86a7b0430d8cdb78070b4c55a", fips.hex()
    key = bytes.fromhex("2b7e151628aed2a6abf7158809cf4f3c")
    msg = bytes.fromhex(
        "6bc1bee22e409f96e93d7e117393172aae2d8a571e03ac9c9eb76fac45af8e51"
        "30c81c46a35ce411e5fbc1191a0a52eff69f2445df4f9b17ad2b417be66c3710"
    )
    for n, want in [
        (0, "bb1d6929e95937287fa37d129b756746"),
        (16, "070a16b46b4d4144f79bdd9dd04a287c"),
        (40, "dfa66747de9ae63030ca32611497c827"),
        (64, "51f0bebf7e3b9d92fc49741779363cfe"),
    ]:
        got = aes_cmac(key, msg[:n]).hex()
        assert got == want, ("RFC 4493", n, got)


def check_secoc(msg, frame_id: int, data: bytes, want: dict, auth: dict) -> None:
    """The trailer of an authenticated frame: freshness byte and truncated AES-128-CMAC."""
    _, _, at = LAYOUT[msg.name]
    key = bytes.fromhex(auth["key"])
    counter = auth["counter"]
    fresh = b"".join(v.to_bytes(4, "little") for v in (auth["boot"], auth["epoch"], counter))
    mac = aes_cmac(key, frame_id.to_bytes(2, "little") + data[:at] + fresh)[:4]
    assert data[at] == counter & 0xFF == want["fv"], (msg.name, "freshness byte")
    assert data[at + 1:] == mac, (msg.name, "MAC", data[at + 1:].hex(), mac.hex())
    assert int.from_bytes(mac, "big") == want["mac"], (msg.name, "mac signal")
    sig = msg.get_signal_by_name("mac")
    assert (sig.byte_order, sig.start, sig.length) == ("big_endian", 8 * (at + 1) + 7, 32), (msg.name, "mac signal")
    fv = msg.get_signal_by_name("fv")
    assert (fv.byte_order, fv.start, fv.length) == ("little_endian", 8 * at, 8), (msg.name, "fv signal")


def crc16_ibm_3740(data: bytes) -> int:
    """CRC-16/IBM-3740 (CCITT-FALSE): poly 0x1021, init 0xFFFF, not reflected, xorout 0."""
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


def check_e2e(msg, frame_id: int, data: bytes, crc_signal: int) -> None:
    _, at, _ = LAYOUT[msg.name]
    crc = msg.get_signal_by_name("crc")
    assert (crc.start, crc.length, crc.is_signed) == (8 * at, 16, False), (msg.name, "crc signal")
    want = crc16_ibm_3740(frame_id.to_bytes(2, "little") + data[:at])
    assert int.from_bytes(data[at:at + 2], "little") == want == crc_signal, (msg.name, hex(want))
    pad = padding(msg.name)
    assert not any(data[pad.start:pad.stop]), (msg.name, "non-zero padding")


def signal_bits(msg, sig) -> set:
    if sig.byte_order == "little_endian":
        return set(range(sig.start, sig.start + sig.length))
    # Big-endian (Motorola): only the MAC, whole bytes, start bit = bit 7 of its first byte.
    assert sig.name == "mac", (msg.name, sig.name, "big-endian")
    assert sig.start % 8 == 7 and sig.length % 8 == 0, (msg.name, sig.name)
    first = sig.start // 8
    return set(range(8 * first, 8 * (first + sig.length // 8)))


def check_layout(msg) -> None:
    length, _, _ = LAYOUT[msg.name]
    assert msg.length == length, (msg.name, "length", msg.length, length)
    bits = set()
    for sig in msg.signals:
        span = signal_bits(msg, sig)
        assert not bits & span, (msg.name, sig.name, "overlaps")
        bits |= span
        if sig.name.startswith("tau"):
            assert (sig.length, sig.is_signed, sig.scale, sig.is_float) == (16, True, 0.01, False), (msg.name, sig.name)
    want = {8 * b + i for b in used_bytes(msg.name) for i in range(8)}
    assert bits == want, (msg.name, "signals do not tile the used bytes", sorted(used_bytes(msg.name)))


def main() -> int:
    assert crc16_ibm_3740(b"123456789") == 0x29B1
    check_aes()
    db = cantools.database.load_file(str(DBC), strict=True)
    assert {m.name for m in db.messages} == set(LAYOUT), sorted({m.name for m in db.messages} ^ set(LAYOUT))
    for m in db.messages:
        check_layout(m)
    frames = json.loads(FIXTURE.read_text())["frames"]
    seen, authenticated = set(), 0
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
        if LAYOUT[msg.name][2] is not None:
            assert "secoc" in f, (msg.name, "an authenticated frame without its key and freshness")
            check_secoc(msg, f["id"], data, want, f["secoc"])
            authenticated += 1
        else:
            assert "secoc" not in f, msg.name
        again = msg.encode(want, scaling=True, padding=False, strict=True)
        assert again == data, (msg.name, again.hex(), data.hex())
        seen.add(msg.name)
    missing = {m.name for m in db.messages} - seen
    assert not missing, f"no fixture frame for {sorted(missing)}"
    assert authenticated, "no authenticated frame in the fixture"
    print(
        f"check_dbc: {len(frames)} frames, {len(seen)} messages decode and re-encode identically; "
        f"{authenticated} SecOC MACs recomputed"
    )
    print(f"{len(frames)} passed, 0 failed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
