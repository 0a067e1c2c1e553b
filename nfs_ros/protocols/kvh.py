"""KVH DSP-1750 / DSP-1760 fiber-optic gyro: the binary "normal mode" message, ASCII commands.

Pure code (no rclpy, no serial): bytes in, typed frames or typed errors out. Sources and the
layout are in docs/protocols.md. The 36-byte frame, big-endian::

    0..3    header FE 81 FF 55
    4..15   three IEEE-754 float32 gyro values x, y, z (rate or incremental angle, per
            ``=rotfmt``); the single-axis DSP-1760 puts its axis in the third (z)
    16..27  three float32 accelerometers (DSP-1750) or reserved (DSP-1760)
    28      status, bit i set = gyro axis i valid (bit 0 x, bit 1 y, bit 2 z)
    29      sequence number 0..127, +1 per frame
    30..31  int16 temperature (whole degrees, or hundredths with ``=tempunits,C_100``)
    32..35  CRC-32/MPEG-2 (poly 0x04C11DB7, init 0xFFFFFFFF, not reflected, no final xor) of bytes
            0..31
"""

from __future__ import annotations

import enum
import math
import struct
import zlib
from collections.abc import Iterable
from dataclasses import dataclass

from nfs_ros.errors import ProtocolError

HEADER = b"\xfe\x81\xff\x55"
FRAME_LEN = 36
SEQUENCE_MODULUS = 128
#: Frames the device marks invalid after any configuration command (KVH manual; ESA-PRL driver).
INVALID_FRAMES_AFTER_CONFIG = 2
#: Data rates the ``=dr`` command accepts, Hz.
DATA_RATES_HZ = (1, 5, 10, 25, 50, 100, 250, 500, 750, 1000)

_BODY = struct.Struct(">3f12sBBh")
_CRC = struct.Struct(">I")
# Bit-reversal of every byte value: CRC-32/MPEG-2 is the bit-mirror image of zlib's reflected
# CRC-32, so zlib's C code checks it without a Python loop (see crc32_mpeg2).
_REVERSE = bytes(int(f"{i:08b}"[::-1], 2) for i in range(256))


class RotationFormat(enum.Enum):
    """What the gyro fields hold (the device's ``=rotfmt``)."""

    RATE = "RATE"  # angular rate
    DELTA = "DELTA"  # incremental angle since the previous frame


class RotationUnits(enum.Enum):
    """Angle unit of the gyro fields (the device's ``=rotunits``)."""

    RAD = "RAD"
    DEG = "DEG"


def crc32_mpeg2(data: bytes) -> int:
    """CRC-32/MPEG-2 of ``data``: poly 0x04C11DB7, init 0xFFFFFFFF, not reflected, no final xor.

    Computed as the bit-mirror of zlib's reflected CRC-32 over bit-reversed bytes (C speed).

    Args:
        data: the bytes to check.

    Returns:
        The CRC as an unsigned 32-bit integer (check value of b"123456789" is 0x0376E6E7).
    """
    reflected = zlib.crc32(data.translate(_REVERSE)) ^ 0xFFFFFFFF
    return int.from_bytes(reflected.to_bytes(4, "little").translate(_REVERSE), "big")


@dataclass(frozen=True, slots=True)
class KvhFrame:
    """One decoded normal-mode message.

    Attributes:
        gyro: (x, y, z) as sent: rate or incremental angle in the configured unit.
        accel: the 12 accelerometer (DSP-1750) or reserved (DSP-1760) bytes, raw.
        status: status byte, bit i = gyro axis i valid.
        sequence: 0..127.
        temperature: raw int16 temperature field.
    """

    gyro: tuple[float, float, float]
    accel: bytes
    status: int
    sequence: int
    temperature: int

    def axis_valid(self, axis: int) -> bool:
        """True when the status bit of gyro ``axis`` (0..2) is set and its value is finite."""
        return bool(self.status >> axis & 1) and math.isfinite(self.gyro[axis])


def encode_frame(
    gyro: tuple[float, float, float],
    *,
    sequence: int,
    status: int = 0x77,
    temperature: int = 25,
    accel: bytes = bytes(12),
) -> bytes:
    """Build one 36-byte normal-mode message (for the simulated device and tests).

    Raises:
        ProtocolError: a field is out of its range.
    """
    if not 0 <= sequence < SEQUENCE_MODULUS:
        raise ProtocolError(f"KVH sequence {sequence} outside 0..127")
    if not 0 <= status <= 0xFF or not -32768 <= temperature <= 32767 or len(accel) != 12:
        raise ProtocolError("KVH status, temperature or accelerometer field out of range")
    body = HEADER + _BODY.pack(*gyro, accel, status, sequence, temperature)
    return body + _CRC.pack(crc32_mpeg2(body))


def decode_frame(frame: bytes) -> KvhFrame:
    """Decode exactly one 36-byte message.

    Raises:
        ProtocolError: wrong length, wrong header or CRC mismatch.
    """
    if len(frame) != FRAME_LEN:
        raise ProtocolError(f"KVH frame must be {FRAME_LEN} bytes, got {len(frame)}")
    if frame[:4] != HEADER:
        raise ProtocolError(f"KVH frame header {frame[:4].hex()} is not fe81ff55")
    # The CRC over the whole frame (CRC appended big-endian) leaves residue 0 iff it matches.
    if zlib.crc32(frame.translate(_REVERSE)) != 0xFFFFFFFF:
        raise ProtocolError(
            f"KVH CRC mismatch: frame says {frame[32:].hex()}, computed "
            f"{crc32_mpeg2(frame[:32]):08x}"
        )
    x, y, z, accel, status, sequence, temperature = _BODY.unpack_from(frame, 4)
    if sequence >= SEQUENCE_MODULUS:
        raise ProtocolError(f"KVH sequence {sequence} outside 0..127")
    return KvhFrame((x, y, z), accel, status, sequence, temperature)


class KvhDecoder:
    """Streaming decoder: feed it any chunks of the byte stream, get the intact frames back.

    It resynchronises on the header after garbage or a corrupt frame (a frame that fails its CRC is
    dropped and the search restarts one byte after its header, so a real frame hidden inside it is
    still
    found). It never accepts a frame that fails its CRC. Counters:

    Attributes:
        frames: intact frames returned.
        crc_errors: header found but the CRC failed.
        discarded_bytes: bytes skipped while searching for a header.
        sequence_gaps: times the sequence number did not follow its predecessor.
        lost_samples: frames missing according to the sequence numbers (modulo 128).
    """

    def __init__(self) -> None:
        self._buffer = bytearray()
        self._last_sequence: int | None = None
        self.frames = 0
        self.crc_errors = 0
        self.discarded_bytes = 0
        self.sequence_gaps = 0
        self.lost_samples = 0

    def reset_sequence(self) -> None:
        """Forget the last sequence number (after a reconnect: that gap is not counted as loss)."""
        self._last_sequence = None

    def feed(self, data: bytes) -> list[KvhFrame]:
        """Append ``data`` and return every complete intact frame, in order."""
        buf = self._buffer
        buf += data
        out: list[KvhFrame] = []
        pos = 0
        end = len(buf)
        while True:
            start = buf.find(HEADER, pos)
            if start < 0:
                # Keep a possible partial header at the end.
                keep = 0
                for k in (3, 2, 1):
                    if end - pos >= k and buf[end - k : end] == HEADER[:k]:
                        keep = k
                        break
                self.discarded_bytes += end - pos - keep
                pos = end - keep
                break
            self.discarded_bytes += start - pos
            if end - start < FRAME_LEN:
                pos = start
                break
            frame = bytes(buf[start : start + FRAME_LEN])
            if zlib.crc32(frame.translate(_REVERSE)) != 0xFFFFFFFF:
                self.crc_errors += 1
                pos = start + 1
                continue
            x, y, z, accel, status, sequence, temperature = _BODY.unpack_from(frame, 4)
            if sequence >= SEQUENCE_MODULUS:
                # Only a broken sender puts this in a CRC-valid frame: treat it as corrupt.
                self.crc_errors += 1
                pos = start + 1
                continue
            self._track_sequence(sequence)
            out.append(KvhFrame((x, y, z), accel, status, sequence, temperature))
            pos = start + FRAME_LEN
        del buf[:pos]
        self.frames += len(out)
        return out

    def _track_sequence(self, sequence: int) -> None:
        last = self._last_sequence
        if last is not None:
            missing = (sequence - last - 1) % SEQUENCE_MODULUS
            if missing:
                self.sequence_gaps += 1
                self.lost_samples += missing
        self._last_sequence = sequence


@dataclass(frozen=True, slots=True)
class KvhOutputConfig:
    """How to turn the gyro field into a rate in rad/s.

    Attributes:
        rotation_format: RATE or DELTA (``=rotfmt``).
        rotation_units: RAD or DEG (``=rotunits``).
        data_rate_hz: frames per second (``=dr``); needed to turn an incremental angle into a rate.
        axis: which gyro field carries the sensitive axis (2 for the single-axis DSP-1760).
        scale_factor: nominal scale factor applied after unit conversion (1.0 = none).
    """

    rotation_format: RotationFormat = RotationFormat.RATE
    rotation_units: RotationUnits = RotationUnits.RAD
    data_rate_hz: int = 1000
    axis: int = 2
    scale_factor: float = 1.0

    def __post_init__(self) -> None:
        if self.data_rate_hz not in DATA_RATES_HZ:
            raise ProtocolError(f"KVH data rate {self.data_rate_hz} Hz not one of {DATA_RATES_HZ}")
        if self.axis not in (0, 1, 2):
            raise ProtocolError(f"KVH gyro axis {self.axis} not 0, 1 or 2")
        if not math.isfinite(self.scale_factor) or self.scale_factor <= 0.0:
            raise ProtocolError(f"KVH scale factor {self.scale_factor} must be finite and > 0")

    def rate(self, frame: KvhFrame) -> float:
        """Rate about the sensitive axis, rad/s (NaN when the axis is flagged invalid)."""
        if not frame.axis_valid(self.axis):
            return math.nan
        value = frame.gyro[self.axis]
        if self.rotation_units is RotationUnits.DEG:
            value = math.radians(value)
        if self.rotation_format is RotationFormat.DELTA:
            value *= self.data_rate_hz
        return value * self.scale_factor

    def field_value(self, rate: float) -> float:
        """Inverse of :meth:`rate` with a valid axis: what the device sends for ``rate`` rad/s."""
        value = rate / self.scale_factor
        if self.rotation_format is RotationFormat.DELTA:
            value /= self.data_rate_hz
        if self.rotation_units is RotationUnits.DEG:
            value = math.degrees(value)
        return value


# ---- ASCII configuration commands ("=name,value\r\n"), as in KVH's manual and public drivers ----


def command(name: str, *values: object) -> bytes:
    """Encode a configuration command, e.g. ``command("dr", 1000)`` -> ``b"=dr,1000\\r\\n"``.

    Raises:
        ProtocolError: the name or a value contains a separator or control character.
    """
    parts = [name, *(str(v) for v in values)]
    for part in parts:
        if not part or any(c in part for c in ",=\r\n") or not part.isprintable():
            raise ProtocolError(f"KVH command field {part!r} is empty or holds a separator")
    return ("=" + ",".join(parts) + "\r\n").encode("ascii")


def configuration_sequence(config: KvhOutputConfig) -> list[bytes]:
    """The commands that put a device into ``config``: enter config mode, set, leave it."""
    return [
        command("config", 1),
        command("rotfmt", config.rotation_format.value),
        command("rotunits", config.rotation_units.value),
        command("dr", config.data_rate_hz),
        command("config", 0),
    ]


@dataclass(frozen=True, slots=True)
class KvhCommand:
    """A parsed configuration command (device side)."""

    name: str
    values: tuple[str, ...]


def parse_commands(lines: Iterable[bytes]) -> list[KvhCommand]:
    """Parse command lines (without their line ending) as the device would.

    Raises:
        ProtocolError: a line does not start with '=' or is not ASCII.
    """
    out = []
    for line in lines:
        try:
            text = line.decode("ascii").strip()
        except UnicodeDecodeError as exc:
            raise ProtocolError(f"KVH command {line!r} is not ASCII") from exc
        if not text.startswith("=") or len(text) < 2:
            raise ProtocolError(f"KVH command {text!r} does not start with '='")
        name, *values = text[1:].split(",")
        out.append(KvhCommand(name.lower(), tuple(v.strip() for v in values)))
    return out
