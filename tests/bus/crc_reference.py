"""The independent CRC the codec is checked by: written here from the standard's parameters,
apart from crccheck and from hil.bus.e2e. A module of its own, so that what needs it (the vcan
tier too) does not import a test module and, through it, hypothesis."""

from __future__ import annotations


def crc8_j1850_bitwise(data: bytes) -> int:
    """SAE J1850 CRC-8, one bit at a time: poly 0x1D, init 0xFF, no reflection, xorout 0xFF."""
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF
