#!/usr/bin/env python3
"""Golden datagrams of the valve-box protocol (docs/valvebox.md), made with nothing but
Python's struct and zlib, as a lab's own tool or a firmware test would make them.
crates/hw/tests/valvebox_wire.rs checks softctl's encoder against these bytes.

    python3 crates/hw/tests/valvebox_golden.py
"""
import struct
import zlib


def seal(body: bytes) -> bytes:
    return body + struct.pack("<I", zlib.crc32(body) & 0xFFFFFFFF)


# command: magic, version, flags (ARM = 0x01), seq, timestamp µs, 3 set-points kPa
command = seal(struct.pack("<2sBBIQ3f", b"VC", 1, 0x01, 7, 123_456, 120.0, 0.5, 241.0))
# status: magic, version, state (ARMED = 1), echo, box_seq, status flags (CLAMPED = 0x04),
# fault, reserved, box time µs, 3 measured kPa, 3 applied kPa
status = seal(
    struct.pack(
        "<2sBBIIBBHQ3f3f",
        b"VS", 1, 1, 7, 99, 0x04, 0, 0, 2_000_000,
        118.25, -1.5, 0.0,
        120.0, 0.5, 200.0,
    )
)
assert len(command) == 32 and len(status) == 52
assert zlib.crc32(b"123456789") == 0xCBF43926
print("command", command.hex())
print("status ", status.hex())

# version 2, four channels: the header as version 1 but version 2, then the command's
# channels byte (16), three reserved zero bytes, 4 set-points; the status's channels byte
# (14) and one reserved zero byte, then 4 measured and 4 applied
command4 = seal(
    struct.pack("<2sBBIQB3x4f", b"VC", 2, 0x01, 7, 123_456, 4, 120.0, 0.5, 241.0, 12.25)
)
status4 = seal(
    struct.pack(
        "<2sBBIIBBBxQ4f4f",
        b"VS", 2, 1, 7, 99, 0x04, 0, 4, 2_000_000,
        118.25, -1.5, 0.0, 12.0,
        120.0, 0.5, 200.0, 12.25,
    )
)
# one channel, and eight
command1 = seal(struct.pack("<2sBBIQB3xf", b"VC", 2, 0x02, 1, 2, 1, 0.0))
status8 = seal(
    struct.pack(
        "<2sBBIIBBBxQ8f8f",
        b"VS", 2, 0, 1, 2, 0x00, 0, 8, 3,
        *[float(k) for k in range(8)],
        *[0.0] * 8,
    )
)
assert len(command4) == 24 + 4 * 4 and len(status4) == 28 + 8 * 4
assert len(command1) == 28 and len(status8) == 92
print("command4", command4.hex())
print("status4 ", status4.hex())
print("command1", command1.hex())
print("status8 ", status8.hex())
