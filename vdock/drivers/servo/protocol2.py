"""ROBOTIS Dynamixel Protocol 2.0 packets: CRC-16, byte stuffing, instruction and
status packets (shared/design/protocols.md, from the ROBOTIS e-manual)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

HEADER = b"\xff\xff\xfd\x00"
PING, READ, WRITE, REBOOT, STATUS = 0x01, 0x02, 0x03, 0x08, 0x55
ERROR_BITS = {1: "result fail", 2: "instruction error", 3: "CRC error", 4: "data range error",
              5: "data length error", 6: "data limit error", 7: "access error"}


def _table() -> list[int]:
    t = []
    for i in range(256):
        c = i << 8
        for _ in range(8):
            c = ((c << 1) ^ 0x8005) if c & 0x8000 else (c << 1)
        t.append(c & 0xFFFF)
    return t


_T = _table()


def crc16(data: bytes, crc: int = 0) -> int:
    """CRC-16/BUYPASS (poly 0x8005, init 0, no reflection), as ROBOTIS's updateCRC."""
    for b in data:
        crc = ((crc << 8) ^ _T[((crc >> 8) ^ b) & 0xFF]) & 0xFFFF
    return crc


def stuff(body: bytes) -> bytes:
    """Insert 0xFD after every FF FF FD in the instruction/params part."""
    out = bytearray()
    for b in body:
        out.append(b)
        if len(out) >= 3 and out[-3:] == b"\xff\xff\xfd":
            out.append(0xFD)
    return bytes(out)


def unstuff(body: bytes) -> bytes:
    out = bytearray()
    i = 0
    while i < len(body):
        out.append(body[i])
        if len(out) >= 3 and out[-3:] == b"\xff\xff\xfd" and i + 1 < len(body) and body[i + 1] == 0xFD:
            i += 1  # drop the stuffed byte
        i += 1
    return bytes(out)


def packet(dxl_id: int, inst: int, params: bytes = b"") -> bytes:
    """An instruction (or status) packet with stuffing, length and CRC."""
    body = stuff(bytes([inst]) + params)
    n = len(body) + 2
    head = HEADER + bytes([dxl_id & 0xFF, n & 0xFF, n >> 8])
    crc = crc16(head + body)
    return head + body + bytes([crc & 0xFF, crc >> 8])


def status_packet(dxl_id: int, error: int, params: bytes = b"") -> bytes:
    return packet(dxl_id, STATUS, bytes([error]) + params)


@dataclass
class Status:
    dxl_id: int
    error: int
    params: bytes

    @property
    def alert(self) -> bool:
        return bool(self.error & 0x80)

    def error_text(self) -> str:
        code = self.error & 0x7F
        return ERROR_BITS.get(code, f"error {code}") if code else ""


class PacketError(Exception):
    pass


def parse(buf: bytes) -> tuple[Optional[tuple[int, int, bytes]], bytes]:
    """Find the first complete packet in ``buf``.

    Returns ((id, instruction, params), rest) or (None, buf-to-keep).  Raises
    PacketError on a bad CRC (after dropping the packet).
    """
    i = buf.find(HEADER)
    if i < 0:
        return None, buf[-3:]  # keep a possible partial header
    buf = buf[i:]
    if len(buf) < 7:
        return None, buf
    n = buf[5] | (buf[6] << 8)
    total = 7 + n
    if n < 3 or n > 1024:
        raise PacketError(f"bad length {n}")
    if len(buf) < total:
        return None, buf
    pkt, rest = buf[:total], buf[total:]
    crc = pkt[-2] | (pkt[-1] << 8)
    if crc16(pkt[:-2]) != crc:
        raise PacketError("bad CRC")
    body = unstuff(pkt[7:-2])
    return (pkt[4], body[0], body[1:]), rest


def parse_status(buf: bytes) -> tuple[Optional[Status], bytes]:
    p, rest = parse(buf)
    if p is None:
        return None, rest
    dxl_id, inst, params = p
    if inst != STATUS or len(params) < 1:
        raise PacketError(f"not a status packet (instruction 0x{inst:02x})")
    return Status(dxl_id, params[0], params[1:]), rest


def u16(v: int) -> bytes:
    return bytes([v & 0xFF, (v >> 8) & 0xFF])


def u32(v: int) -> bytes:
    v &= 0xFFFFFFFF
    return bytes([v & 0xFF, (v >> 8) & 0xFF, (v >> 16) & 0xFF, (v >> 24) & 0xFF])


def s32(b: bytes) -> int:
    v = b[0] | (b[1] << 8) | (b[2] << 16) | (b[3] << 24)
    return v - (1 << 32) if v & 0x80000000 else v
