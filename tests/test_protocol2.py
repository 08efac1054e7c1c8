"""Dynamixel Protocol 2.0 codec against the ROBOTIS e-manual examples."""

import pytest

from vdock.drivers.servo import protocol2 as p2

# (packet without CRC, expected CRC bytes as on the wire), from protocol2.md
VECTORS = [
    ("FFFFFD0001030001", "194E"),  # ping
    ("FFFFFD000107005500060426", "655D"),  # ping status
    ("FFFFFD000107000284000400", "1D15"),  # read present position
    ("FFFFFD000108005500A6000000", "8CC0"),  # read status
    ("FFFFFD0001090003740000020000", "CA89"),  # write goal position 512
    ("FFFFFD000104005500", "A10C"),  # OK status
]


@pytest.mark.parametrize("body,crc", VECTORS)
def test_crc_examples(body, crc):
    v = p2.crc16(bytes.fromhex(body))
    assert bytes([v & 0xFF, v >> 8]).hex().upper() == crc


def test_crc_check_value():
    assert p2.crc16(b"123456789") == 0xFEE8  # CRC-16/BUYPASS


def test_built_packets_match_the_manual():
    assert p2.packet(1, p2.PING).hex().upper() == "FFFFFD0001030001194E"
    assert p2.packet(0xFE, p2.PING).hex().upper().endswith("3142")  # broadcast ping
    assert p2.packet(1, p2.REBOOT).hex().upper().endswith("2F4E")
    sync = bytes([116, 0, 4, 0, 1]) + p2.u32(150) + bytes([2]) + p2.u32(170)
    assert p2.packet(0xFE, 0x83, sync).hex().upper().endswith("8287")  # sync write 150 / 170
    assert p2.packet(1, p2.WRITE, p2.u16(116) + p2.u32(512)).hex().upper() == "FFFFFD0001090003740000020000CA89"


def test_byte_stuffing_round_trip():
    params = b"\x10\xff\xff\xfd\x20"
    pkt = p2.packet(3, p2.WRITE, params)
    assert b"\xff\xff\xfd\xfd" in pkt[7:]  # stuffed
    (dxl, inst, got), rest = p2.parse(pkt)
    assert (dxl, inst, got, rest) == (3, p2.WRITE, params, b"")


def test_parse_status_and_errors():
    st, rest = p2.parse_status(b"\x00\x13" + p2.status_packet(1, 0x84, b"\x01") + b"\xff")
    assert st.dxl_id == 1 and st.alert and st.error_text() == "data range error" and rest == b"\xff"
    bad = bytearray(p2.status_packet(1, 0))
    bad[-1] ^= 1
    with pytest.raises(p2.PacketError, match="CRC"):
        p2.parse_status(bytes(bad))
    partial = p2.status_packet(1, 0)[:6]
    assert p2.parse_status(partial) == (None, partial)
