"""AgileX protocol V2: what the 0x211 system-state frame's error bytes and control mode mean, per model.

``error_code`` is bytes 4-5 of 0x211 read as one big-endian uint16 (byte 4 high), as ugv_sdk
decodes it.  Scout, Tracer and Bunker (Scout v1.3.0 and Tracer v1.2 manuals, tables 3.1-3.2) put
their bits in byte 4 and reserve byte 5; Hunter uses both bytes (westonrobot's hunter_protocol.h,
FAULT_*: warnings in byte 4, faults in byte 5).  ugv_sdk's own masks (0x0001/0x0002/0x0004)
disagree with its decode order and are not used.  A *warning* is reported and docking goes on; a
*fault* stops it.  Bits a map does not name are faults: an unknown bit is not safe to ignore.
"""

from __future__ import annotations

from dataclasses import dataclass

WARNING, FAULT = "warning", "fault"

_SCOUT = {
    0x0100: ("under-voltage fault", FAULT),
    0x0200: ("under-voltage warning", WARNING),
    0x0400: ("RC link lost", WARNING),  # no RC transmitter in use while docking: not a reason to stop
}
_HUNTER = {
    0x0100: ("CAN checksum error", FAULT),
    0x0200: ("motor driver over-temperature warning", WARNING),
    0x0400: ("motor over-current warning", WARNING),
    0x0800: ("under-voltage warning", WARNING),
    0x1000: ("RC link lost", WARNING),
    0x0001: ("under-voltage fault", FAULT),
    0x0002: ("over-voltage fault", FAULT),
    0x0004: ("motor 1 communication fault", FAULT),
    0x0008: ("motor 2 communication fault", FAULT),
    0x0010: ("motor 3 communication fault", FAULT),
    0x0020: ("motor 4 communication fault", FAULT),
    0x0040: ("motor driver over-temperature fault", FAULT),
    0x0080: ("motor over-current fault", FAULT),
}
ERROR_BITS = {"scout": _SCOUT, "tracer": _SCOUT, "bunker": _SCOUT, "hunter": _HUNTER}
# 0x441 "clear all": Scout-family code 0 (1-4 clear one motor); Hunter 0xFF (clears non-severe faults)
CLEAR_ALL = {"scout": 0x00, "tracer": 0x00, "bunker": 0x00, "hunter": 0xFF}

CAN_MODE = 1
CONTROL_MODES = {0: "standby", 1: "CAN", 2: "UART", 3: "RC has priority"}
VEHICLE_STATES = {0: "", 1: "e-stop", 2: "exception"}


@dataclass
class ErrorReport:
    warnings: list[str]
    faults: list[str]


def decode_errors(model: str, code: int) -> ErrorReport:
    """Name each set bit of ``code`` by ``model``'s map, split into warnings and faults."""
    known = ERROR_BITS[model]
    rep = ErrorReport([], [])
    for bit in (*range(8, 16), *range(8)):  # byte 4's bits 0-7, then byte 5's
        mask = 1 << bit
        if not code & mask:
            continue
        name, kind = known.get(mask, (f"unknown error bit (byte {4 if bit >= 8 else 5} bit {bit % 8})", FAULT))
        (rep.warnings if kind == WARNING else rep.faults).append(name)
    return rep


def mode_fault(mode: int) -> str:
    """The named fault for a control mode other than CAN ("" in CAN mode)."""
    if mode == CAN_MODE:
        return ""
    name = CONTROL_MODES.get(mode, f"control mode {mode}")
    return f"{name} (control mode {mode}, CAN commands ignored)"


def fault_mask(model: str) -> int:
    """All bits that stop the base in ``model``'s map, unknown bits included."""
    return 0xFFFF & ~sum(m for m, (_, kind) in ERROR_BITS[model].items() if kind == WARNING)
