"""Zaber ASCII protocol (rotary stages such as X-RSW), both directions.

Pure code (no rclpy, no serial). Sources in docs/protocols.md. A message is one line of ASCII:

    command  ``/d a [id] command words[:CC]\\n``          e.g. ``/1 1 move abs 1000``
    reply    ``@nn a [id] fl bbbb ww data[:CC]\\r\\n``    e.g. ``@01 1 OK BUSY -- 0``
    info     ``#nn a [id] text[:CC]\\r\\n``
    alert    ``!nn a bbbb ww[:CC]\\r\\n``                  sent when a move ends, with comm.alert 1

``fl`` is OK or RJ (the reason is then the data: BADDATA, BADCOMMAND, ...), ``bbbb`` BUSY or IDLE,
``ww`` the highest-priority warning flag or ``--``. The optional checksum ``CC`` (two hex digits,
enabled by ``comm.checksum 1``) is the two's complement of the 8-bit sum of every byte between the
message-type character and the colon, so that sum + CC ≡ 0 (mod 256).
"""

from __future__ import annotations

from dataclasses import dataclass

from nfs_ros.errors import ProtocolError

MAX_LINE = 256
#: Warning flags that mean the last motion failed (F* faults, plus limit errors).
FAULT_FLAGS = frozenset({"FD", "FQ", "FS", "FT", "FB", "FP", "FE", "WL"})
#: Meaning of the flags the turntable driver reports.
WARNING_TEXT = {
    "--": "no warning",
    "FD": "driver disabled (overheating)",
    "FQ": "encoder error",
    "FS": "stalled and stopped",
    "FT": "excessive twist",
    "FB": "stream bounds error",
    "FP": "interpolated path deviation",
    "FE": "limit error",
    "WH": "device not homed",
    "WL": "unexpected limit trigger",
    "WV": "voltage out of range",
    "WT": "controller temperature high",
    "WM": "displaced when stationary",
    "WR": "no reference position (not homed)",
    "NC": "manual control",
    "NI": "command interrupted",
    "ND": "stream discontinuity",
    "NU": "setting update pending",
    "NJ": "joystick calibrating",
}


def lrc(payload: str) -> int:
    """The Zaber checksum of ``payload`` (the text between the type character and the colon)."""
    return (-sum(payload.encode("ascii"))) & 0xFF


def _with_checksum(kind: str, payload: str, use_checksum: bool) -> str:
    return f"{kind}{payload}:{lrc(payload):02X}" if use_checksum else f"{kind}{payload}"


def _check_words(words: str) -> None:
    if not words.isascii() or not words.isprintable() or any(c in words for c in "/@#!:\\"):
        raise ProtocolError(f"Zaber message text {words!r} holds a reserved or non-printable char")


def format_command(
    device: int,
    axis: int,
    words: str,
    *,
    message_id: int | None = None,
    checksum: bool = True,
) -> bytes:
    """Encode a command line, e.g. ``format_command(1, 1, "move abs 1000")``.

    Raises:
        ProtocolError: address, axis or id out of range, or a reserved character in ``words``.
    """
    if not 0 <= device <= 99 or not 0 <= axis <= 9:
        raise ProtocolError(f"Zaber device {device} / axis {axis} out of range")
    if message_id is not None and not 0 <= message_id <= 99:
        raise ProtocolError(f"Zaber message id {message_id} outside 0..99")
    _check_words(words)
    ident = "" if message_id is None else f" {message_id}"
    payload = f"{device} {axis}{ident} {words}".rstrip()
    return (_with_checksum("/", payload, checksum) + "\n").encode("ascii")


@dataclass(frozen=True, slots=True)
class ZaberReply:
    """A reply (``@``) or an alert (``!``, flag empty).

    Attributes:
        kind: "@" reply or "!" alert.
        device: address of the device.
        axis: 0 = whole device, else the axis.
        message_id: echoed id or None.
        flag: "OK" or "RJ" ("" for alerts).
        busy: True when the status is BUSY.
        warning: two-letter warning flag, "--" when none.
        data: the data words (the rejection reason when flag is RJ).
    """

    kind: str
    device: int
    axis: int
    message_id: int | None
    flag: str
    busy: bool
    warning: str
    data: str

    @property
    def rejected(self) -> bool:
        """True for an RJ reply."""
        return self.flag == "RJ"

    @property
    def fault(self) -> bool:
        """True when the warning flag says the last motion failed."""
        return self.warning in FAULT_FLAGS


@dataclass(frozen=True, slots=True)
class ZaberInfo:
    """An info message (``#``), e.g. one line of a multi-line answer."""

    device: int
    axis: int
    message_id: int | None
    text: str


@dataclass(frozen=True, slots=True)
class ZaberCommand:
    """A parsed command line (device side)."""

    device: int
    axis: int
    message_id: int | None
    words: tuple[str, ...]


def format_reply(
    device: int,
    axis: int,
    *,
    flag: str = "OK",
    busy: bool = False,
    warning: str = "--",
    data: str = "0",
    message_id: int | None = None,
    checksum: bool = True,
    alert: bool = False,
) -> bytes:
    """Encode a reply (or with ``alert=True`` an alert) line, as a device sends it.

    Raises:
        ProtocolError: a field is malformed.
    """
    if (
        flag not in ("OK", "RJ")
        or len(warning) != 2
        or not 0 <= device <= 99
        or not 0 <= axis <= 9
    ):
        raise ProtocolError(f"Zaber reply fields {flag!r} {warning!r} {device} {axis} malformed")
    _check_words(data)
    ident = "" if message_id is None else f" {message_id}"
    status = "BUSY" if busy else "IDLE"
    if alert:
        payload = f"{device:02d} {axis} {status} {warning}"
        kind = "!"
    else:
        payload = f"{device:02d} {axis}{ident} {flag} {status} {warning} {data}"
        kind = "@"
    return (_with_checksum(kind, payload, checksum) + "\r\n").encode("ascii")


def format_info(device: int, axis: int, text: str, *, checksum: bool = True) -> bytes:
    """Encode an info (``#``) line."""
    _check_words(text)
    return (_with_checksum("#", f"{device:02d} {axis} {text}", checksum) + "\r\n").encode("ascii")


def _split_checksum(body: str, require_checksum: bool) -> str:
    if ":" in body:
        payload, _, cc = body.rpartition(":")
        if len(cc) != 2 or any(c not in "0123456789ABCDEF" for c in cc):
            raise ProtocolError(f"Zaber checksum field {cc!r} is not two upper-case hex digits")
        if int(cc, 16) != lrc(payload):
            raise ProtocolError(
                f"Zaber checksum {cc} wrong for {payload!r} (want {lrc(payload):02X})"
            )
        return payload
    if require_checksum:
        raise ProtocolError(f"Zaber message {body!r} has no checksum")
    return body


def _int_field(text: str, what: str, lo: int, hi: int) -> int:
    if not text.isdigit() or not lo <= int(text) <= hi:
        raise ProtocolError(f"Zaber {what} field {text!r} not an integer in {lo}..{hi}")
    return int(text)


def parse_line(line: str, *, require_checksum: bool = False) -> ZaberReply | ZaberInfo:
    """Parse one device-to-host line (without CR LF).

    Raises:
        ProtocolError: unknown type character, wrong field, or checksum mismatch.
    """
    if not line or line[0] not in "@#!":
        raise ProtocolError(f"Zaber line {line[:40]!r} does not start with @, # or !")
    kind = line[0]
    payload = _split_checksum(line[1:], require_checksum)
    words = payload.split(" ")
    if len(words) < 2:
        raise ProtocolError(f"Zaber line {line!r} too short")
    device = _int_field(words[0], "device", 0, 99)
    axis = _int_field(words[1], "axis", 0, 9)
    rest = words[2:]
    message_id: int | None = None
    if kind != "!" and rest and rest[0].isdigit():
        message_id = _int_field(rest[0], "message id", 0, 99)
        rest = rest[1:]
    if kind == "#":
        return ZaberInfo(device, axis, message_id, " ".join(rest))
    if kind == "@":
        if len(rest) < 4:
            raise ProtocolError(f"Zaber reply {line!r} lacks flag, status, warning or data")
        flag, status, warning, data = rest[0], rest[1], rest[2], " ".join(rest[3:])
    else:
        if len(rest) < 2:
            raise ProtocolError(f"Zaber alert {line!r} lacks status or warning")
        flag, status, warning, data = "", rest[0], rest[1], ""
    if kind == "@" and flag not in ("OK", "RJ"):
        raise ProtocolError(f"Zaber reply flag {flag!r} is not OK or RJ")
    if status not in ("BUSY", "IDLE"):
        raise ProtocolError(f"Zaber status {status!r} is not BUSY or IDLE")
    if len(warning) != 2 or not (warning == "--" or (warning.isalpha() and warning.isupper())):
        raise ProtocolError(f"Zaber warning flag {warning!r} malformed")
    return ZaberReply(kind, device, axis, message_id, flag, status == "BUSY", warning, data)


def parse_command(line: str, *, require_checksum: bool = False) -> ZaberCommand:
    """Parse one host-to-device line (without its line ending), as the device would.

    Raises:
        ProtocolError: no leading '/', bad address, or checksum mismatch.
    """
    if not line.startswith("/"):
        raise ProtocolError(f"Zaber command {line[:40]!r} does not start with '/'")
    payload = _split_checksum(line[1:].rstrip("\r"), require_checksum)
    words = payload.split()
    device = axis = 0
    message_id: int | None = None
    if words and words[0].isdigit():
        device = _int_field(words.pop(0), "device", 0, 99)
        if words and words[0].isdigit():
            axis = _int_field(words.pop(0), "axis", 0, 9)
            if words and words[0].isdigit():
                message_id = _int_field(words.pop(0), "message id", 0, 99)
    return ZaberCommand(device, axis, message_id, tuple(words))


class LineDecoder:
    """Split a byte stream into lines that start with one of ``starts`` and parse them.

    Bytes before a start character are garbage and skipped; a line longer than MAX_LINE, not ASCII,
    or failing its parse (checksum included) is counted and dropped. Lines end at LF (CR stripped).

    Attributes:
        frames: lines accepted.
        checksum_errors: lines rejected by the parser (checksum or field errors).
        discarded_bytes: bytes skipped outside lines, or in over-long lines.
    """

    def __init__(self, starts: str, *, require_checksum: bool = False) -> None:
        self._starts = starts.encode("ascii")
        self._require = require_checksum
        self._buffer = bytearray()
        self.frames = 0
        self.checksum_errors = 0
        self.discarded_bytes = 0

    def _lines(self, data: bytes) -> list[str]:
        buf = self._buffer
        buf += data
        lines: list[str] = []
        pos = 0
        while True:
            # find the next start character
            start = -1
            for i in range(pos, len(buf)):
                if buf[i] in self._starts:
                    start = i
                    break
            if start < 0:
                self.discarded_bytes += len(buf) - pos
                pos = len(buf)
                break
            self.discarded_bytes += start - pos
            # a new start character inside the line means the line was cut: resync there
            end = -1
            for i in range(start + 1, min(len(buf), start + MAX_LINE + 1)):
                c = buf[i]
                if c == 0x0A:
                    end = i
                    break
                if c in self._starts:
                    break
            else:
                if len(buf) - start <= MAX_LINE:
                    pos = start  # incomplete: wait for more
                    break
            if end < 0:
                self.checksum_errors += 1
                pos = start + 1
                continue
            raw = bytes(buf[start:end]).rstrip(b"\r")
            pos = end + 1
            try:
                lines.append(raw.decode("ascii"))
            except UnicodeDecodeError:
                self.checksum_errors += 1
        del buf[:pos]
        return lines


class ReplyDecoder(LineDecoder):
    """Host side: replies, info and alerts from the device."""

    def __init__(self, *, require_checksum: bool = False) -> None:
        super().__init__("@#!", require_checksum=require_checksum)

    def feed(self, data: bytes) -> list[ZaberReply | ZaberInfo]:
        """Append ``data`` and return every complete valid message."""
        out: list[ZaberReply | ZaberInfo] = []
        for line in self._lines(data):
            try:
                out.append(parse_line(line, require_checksum=self._require))
            except ProtocolError:
                self.checksum_errors += 1
        self.frames += len(out)
        return out


class CommandDecoder(LineDecoder):
    """Device side: command lines from the host."""

    def __init__(self, *, require_checksum: bool = False) -> None:
        super().__init__("/", require_checksum=require_checksum)

    def feed(self, data: bytes) -> list[ZaberCommand]:
        """Append ``data`` and return every complete valid command."""
        out: list[ZaberCommand] = []
        for line in self._lines(data):
            try:
                out.append(parse_command(line, require_checksum=self._require))
            except ProtocolError:
                self.checksum_errors += 1
        self.frames += len(out)
        return out
