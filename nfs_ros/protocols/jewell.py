"""Dual-axis MEMS inclinometer: the Jewell Instruments DMH series binary protocol (RS-232/422).

Pure code (no rclpy, no serial). Several MEMS inclinometer lines share this "0x68" framing; we
follow the Jewell "MEMS Communication Manual" as implemented by the BLAST-TNG / TIM balloon
flight code (docs/protocols.md). Every message::

    0     identifier 0x68
    1     length: bytes from here to the end, checksum excluded (0x0D for an angle report)
    2     device address
    3     command; a reply sets bit 7 (0x04 read angles -> 0x84)
    4..   data
    last  checksum: sum of bytes 1 .. last-1, low 8 bits

An angle report (14 bytes) carries X, Y and temperature, each 3 bytes of packed BCD
``S X X . X X X``: the high nibble of the first byte is the sign (0 positive, 1 negative), then
five decimal digits, value ±99.999 (degrees, °C). X and Y are the elevations of the sensor's x
and y axes above the horizontal; :func:`tilt_from_axis_angles` turns them into REP-103 roll and
pitch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from nfs_ros.errors import ProtocolError

IDENTIFIER = 0x68
CMD_READ_ANGLES = 0x04  # request both angles; reply 0x84
CMD_SET_BAUD = 0x0B
CMD_SET_DATA_MODE = 0x0C  # 0x00 answer on request only, 0x01 automatic output at 5 Hz
CMD_SET_ADDRESS = 0x0F
REPLY_BIT = 0x80
ANGLE_REPORT_LEN = 14
#: Automatic-output codes of CMD_SET_DATA_MODE. 0 and 1 (5 Hz) are confirmed by the source; the
#: others follow the usual table of this protocol family (unconfirmed, see docs/protocols.md).
DATA_MODE_RATES_HZ = {0: 0.0, 1: 5.0, 2: 10.0, 3: 20.0, 4: 25.0, 5: 50.0, 6: 100.0}
MAX_ANGLE = 99.999
_MAX_BODY = 32  # longest data we encode
#: (command byte, length byte) of every message this protocol defines; anything else is garbage.
KNOWN_MESSAGES = frozenset(
    {
        (CMD_READ_ANGLES, 0x04),
        (CMD_READ_ANGLES | REPLY_BIT, 0x0D),
        *((c, 0x05) for c in (CMD_SET_BAUD, CMD_SET_DATA_MODE, CMD_SET_ADDRESS)),
        *((c | REPLY_BIT, 0x05) for c in (CMD_SET_BAUD, CMD_SET_DATA_MODE, CMD_SET_ADDRESS)),
    }
)


def checksum(message_without_checksum: bytes) -> int:
    """Sum of every byte after the identifier, low 8 bits."""
    return sum(message_without_checksum[1:]) & 0xFF


def encode_message(address: int, cmd: int, data: bytes = b"") -> bytes:
    """Build a message (command or reply) with its length byte and checksum.

    Raises:
        ProtocolError: address, command or data length out of range.
    """
    if not (0 <= address <= 0xFF and 0 <= cmd <= 0xFF) or len(data) > _MAX_BODY - 3:
        raise ProtocolError(f"inclinometer message address {address}, command {cmd} out of range")
    body = bytes((IDENTIFIER, 4 + len(data), address, cmd)) + data
    return body + bytes((checksum(body),))


def encode_bcd(value: float) -> bytes:
    """Encode ±XX.XXX as 3 bytes of signed packed BCD.

    Raises:
        ProtocolError: NaN, inf, or |value| > 99.999.
    """
    if not math.isfinite(value) or abs(value) > MAX_ANGLE + 5e-4:
        raise ProtocolError(f"inclinometer value {value} not finite within ±{MAX_ANGLE}")
    digits = f"{round(abs(value) * 1000):05d}"
    if len(digits) > 5:
        raise ProtocolError(f"inclinometer value {value} does not fit 5 BCD digits")
    nibbles = [1 if value < 0 and digits != "00000" else 0, *(int(c) for c in digits)]
    return bytes(
        (nibbles[0] << 4 | nibbles[1], nibbles[2] << 4 | nibbles[3], nibbles[4] << 4 | nibbles[5])
    )


def decode_bcd(field: bytes) -> float:
    """Decode 3 bytes of signed packed BCD.

    Raises:
        ProtocolError: a nibble is not a decimal digit or the sign nibble is not 0 or 1.
    """
    nibbles = [n for b in field for n in (b >> 4, b & 0x0F)]
    if len(nibbles) != 6 or nibbles[0] > 1 or any(n > 9 for n in nibbles[1:]):
        raise ProtocolError(f"inclinometer BCD field {field.hex()} is not valid BCD")
    value = int("".join(str(n) for n in nibbles[1:])) / 1000.0
    return -value if nibbles[0] else value


@dataclass(frozen=True, slots=True)
class AngleReport:
    """One angle report.

    Attributes:
        address: device address.
        x_deg: elevation of the sensor's x axis, degrees.
        y_deg: elevation of the sensor's y axis, degrees.
        temperature_c: °C.
    """

    address: int
    x_deg: float
    y_deg: float
    temperature_c: float


def encode_angle_report(address: int, x_deg: float, y_deg: float, temperature_c: float) -> bytes:
    """Build the 14-byte 0x84 angle report."""
    data = encode_bcd(x_deg) + encode_bcd(y_deg) + encode_bcd(temperature_c)
    return encode_message(address, CMD_READ_ANGLES | REPLY_BIT, data)


@dataclass(frozen=True, slots=True)
class Message:
    """Any checksum-valid message that is not an angle report (command, or reply to a command)."""

    address: int
    command: int
    data: bytes


class JewellDecoder:
    """Streaming decoder for both directions: angle reports and other messages.

    Resynchronises on the identifier after garbage; a candidate whose (command, length) pair is not
    one the protocol defines, or that fails its checksum or (for an angle report) its BCD check, is
    dropped and the search restarts one byte later, so no corrupt
    message is accepted and an intact one behind garbage is still found.

    Attributes:
        frames: messages returned.
        checksum_errors: candidates whose checksum or BCD content was wrong.
        discarded_bytes: bytes skipped while searching for the identifier.
    """

    def __init__(self) -> None:
        self._buffer = bytearray()
        self.frames = 0
        self.checksum_errors = 0
        self.discarded_bytes = 0

    def feed(self, data: bytes) -> list[AngleReport | Message]:
        """Append ``data`` and return every complete valid message, in order."""
        buf = self._buffer
        buf += data
        out: list[AngleReport | Message] = []
        pos = 0
        while True:
            start = buf.find(IDENTIFIER, pos)
            if start < 0:
                self.discarded_bytes += len(buf) - pos
                pos = len(buf)
                break
            self.discarded_bytes += start - pos
            if len(buf) - start < 4:
                pos = start
                break
            length = buf[start + 1]
            if (buf[start + 3], length) not in KNOWN_MESSAGES:
                self.checksum_errors += 1
                pos = start + 1
                continue
            total = length + 1
            if len(buf) - start < total:
                pos = start
                break
            msg = bytes(buf[start : start + total])
            parsed = self._parse(msg)
            if parsed is None:
                self.checksum_errors += 1
                pos = start + 1
                continue
            out.append(parsed)
            pos = start + total
        del buf[:pos]
        self.frames += len(out)
        return out

    @staticmethod
    def _parse(msg: bytes) -> AngleReport | Message | None:
        if checksum(msg[:-1]) != msg[-1]:
            return None
        address, cmd = msg[2], msg[3]
        if cmd == CMD_READ_ANGLES | REPLY_BIT and len(msg) == ANGLE_REPORT_LEN:
            try:
                x, y, t = (decode_bcd(msg[i : i + 3]) for i in (4, 7, 10))
            except ProtocolError:
                return None
            return AngleReport(address, x, y, t)
        return Message(address, cmd, msg[4:-1])


def tilt_from_axis_angles(x_deg: float, y_deg: float) -> tuple[float, float]:
    """REP-103 (roll, pitch) in rad from the elevations of the x and y axes.

    With roll φ about x and pitch θ about y (ZYX), the x axis's elevation is −θ and the y axis's is
    asin(sin φ·cos θ).

    Raises:
        ProtocolError: the two elevations are geometrically impossible together.
    """
    pitch = -math.radians(x_deg)
    s = math.sin(math.radians(y_deg)) / math.cos(pitch)
    if not -1.0 <= s <= 1.0:
        raise ProtocolError(f"inclinometer angles x={x_deg}°, y={y_deg}° are inconsistent")
    return math.asin(s), pitch


def axis_angles_from_tilt(roll: float, pitch: float) -> tuple[float, float]:
    """Inverse of :func:`tilt_from_axis_angles`: (x_deg, y_deg) from roll and pitch in rad."""
    return -math.degrees(pitch), math.degrees(math.asin(math.sin(roll) * math.cos(pitch)))
