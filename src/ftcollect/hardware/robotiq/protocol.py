"""The Robotiq FT 300's serial protocol, byte for byte: Modbus RTU to start its data stream,
then 16-byte frames at 100 Hz.

Serial line: 19200 baud, 8 data bits, no parity, 1 stop bit; the sensor is Modbus slave 9.
Writing 0x0200 into holding register 410 (Modbus function 0x06, "write single register")
starts the stream; the sensor echoes the request, then sends one frame a sample:

    0x20 0x4E, int16 Fx Fy Fz [N/100], int16 Tx Ty Tz [Nm/1000] (little-endian),
    CRC-16/MODBUS of the first 14 bytes (little-endian)

A run of 0xFF bytes for about half a second (50 of them) stops it. A Modbus RTU request is
slave, function, register (big-endian), value (big-endian), CRC-16/MODBUS (little-endian).

Sources: Robotiq, "FT 300 Force Torque Sensor instruction manual", sections "Modbus RTU"
and "Data stream"; Robotiq's FT 300 development package (C sample: rq_sensor_com.c, the
stream frame's header and scaling); the CRC is Modbus's (Modbus over Serial Line
Specification V1.02, section 6.2.2: polynomial 0xA001 reflected, initial value 0xFFFF).
"""

from __future__ import annotations

import struct

import numpy as np

from ftcollect.errors import SensorError

BAUDRATE = 19200
SLAVE = 9
STREAM_REGISTER = 410
STREAM_VALUE = 0x0200
HEADER = b"\x20\x4e"
FRAME_SIZE = 16
STOP = b"\xff" * 50
WRITE_SINGLE_REGISTER = 0x06
FORCE_LSB = 0.01                  # N per count
TORQUE_LSB = 0.001                # Nm per count
_VALUES = struct.Struct("<6h")


def crc16(data: bytes) -> int:
    """CRC-16/MODBUS."""
    crc = 0xFFFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0xA001 if crc & 1 else crc >> 1
    return crc


def with_crc(body: bytes) -> bytes:
    return body + struct.pack("<H", crc16(body))


def write_register(register: int, value: int, slave: int = SLAVE) -> bytes:
    """A Modbus RTU 'write single register' request (the sensor answers with the same bytes)."""
    return with_crc(struct.pack(">BBHH", slave, WRITE_SINGLE_REGISTER, register, value))


START = write_register(STREAM_REGISTER, STREAM_VALUE)


def parse_write_register(data: bytes) -> tuple[int, int, int]:
    """(slave, register, value) of a write-single-register request; SensorError otherwise."""
    if len(data) != 8:
        raise SensorError(f"a Modbus write-single-register request is 8 bytes, this one {len(data)}")
    if crc16(data[:6]) != struct.unpack("<H", data[6:])[0]:
        raise SensorError("Modbus request with a wrong CRC")
    slave, function, register, value = struct.unpack(">BBHH", data[:6])
    if function != WRITE_SINGLE_REGISTER:
        raise SensorError(f"Modbus function 0x{function:02x}, not write single register (0x06)")
    return slave, register, value


def encode_frame(wrench: np.ndarray) -> bytes:
    """Fx Fy Fz [N], Tx Ty Tz [Nm] -> one stream frame (rounded and saturated to int16)."""
    w = np.asarray(wrench, dtype=float)
    counts = np.clip(np.rint(np.concatenate([w[:3] / FORCE_LSB, w[3:] / TORQUE_LSB])), -32768, 32767)
    return with_crc(HEADER + _VALUES.pack(*(int(c) for c in counts)))


def decode_frame(frame: bytes) -> np.ndarray:
    """One stream frame -> Fx Fy Fz [N], Tx Ty Tz [Nm]; SensorError on a bad header or CRC."""
    if len(frame) != FRAME_SIZE or frame[:2] != HEADER:
        raise SensorError(f"an FT 300 frame is {FRAME_SIZE} bytes starting 20 4e, this one "
                          f"{len(frame)} starting {frame[:2].hex(' ')}")
    if crc16(frame[:14]) != struct.unpack("<H", frame[14:])[0]:
        raise SensorError("FT 300 frame with a wrong CRC")
    v = np.array(_VALUES.unpack(frame[2:14]), dtype=float)
    return np.concatenate([v[:3] * FORCE_LSB, v[3:] * TORQUE_LSB])


class FrameReader:
    """Stream frames out of the bytes as they arrive: a frame whose CRC fails is counted
    (`crc_errors`) and the reader finds the next header; bytes before a header are counted
    (`skipped`)."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self.crc_errors = 0
        self.skipped = 0

    def feed(self, data: bytes) -> list[np.ndarray]:
        self._buf += data
        out: list[np.ndarray] = []
        while True:
            at = self._buf.find(HEADER)
            if at < 0:
                keep = 1 if self._buf.endswith(HEADER[:1]) else 0
                self.skipped += len(self._buf) - keep
                del self._buf[:len(self._buf) - keep]
                return out
            if at:
                self.skipped += at
                del self._buf[:at]
            if len(self._buf) < FRAME_SIZE:
                return out
            frame = bytes(self._buf[:FRAME_SIZE])
            try:
                out.append(decode_frame(frame))
            except SensorError:
                self.crc_errors += 1
                del self._buf[:1]               # resynchronise on the next header
                continue
            del self._buf[:FRAME_SIZE]
