"""Zaber ASCII protocol: formatting, checksum, parsing both directions, fuzzing."""

from __future__ import annotations

import random

import pytest
from fuzz_harness import build_stream, feed_in_chunks, seeded

from nfs_ros.errors import ProtocolError
from nfs_ros.protocols import zaber


def test_command_format_without_and_with_checksum() -> None:
    assert zaber.format_command(1, 1, "move abs 1000", checksum=False) == b"/1 1 move abs 1000\n"
    line = zaber.format_command(1, 1, "get pos")
    text = line.decode().rstrip("\n")
    payload, cc = text[1:].split(":")
    assert payload == "1 1 get pos"
    assert (sum(payload.encode()) + int(cc, 16)) % 256 == 0


def test_reply_round_trip() -> None:
    raw = zaber.format_reply(1, 1, busy=True, warning="FS", data="-1234")
    reply = zaber.parse_line(raw.decode().rstrip("\r\n"), require_checksum=True)
    assert reply == zaber.ZaberReply("@", 1, 1, None, "OK", True, "FS", "-1234")
    assert reply.fault and not reply.rejected


def test_parse_typical_replies_from_the_manual_format() -> None:
    r = zaber.parse_line("@01 1 RJ IDLE -- BADDATA")
    assert isinstance(r, zaber.ZaberReply)
    assert r.rejected and r.data == "BADDATA" and not r.busy
    a = zaber.parse_line("!01 1 IDLE --")
    assert isinstance(a, zaber.ZaberReply) and a.kind == "!" and not a.busy
    i = zaber.parse_line("#01 1 some info")
    assert isinstance(i, zaber.ZaberInfo) and i.text == "some info"
    m = zaber.parse_line("@01 1 12 OK IDLE WR 0")
    assert isinstance(m, zaber.ZaberReply) and m.message_id == 12 and m.warning == "WR"


@pytest.mark.parametrize(
    "line",
    [
        "",
        "x01 1 OK IDLE -- 0",
        "@01 1 OK IDLE",
        "@01 1 MAYBE IDLE -- 0",
        "@01 1 OK LAZY -- 0",
        "@1x 1 OK IDLE -- 0",
        "@01 1 OK IDLE -- 0:00",
        "@01 1 OK IDLE -- 0:zz",
    ],
)
def test_parse_refuses_malformed_lines(line: str) -> None:
    with pytest.raises(ProtocolError):
        zaber.parse_line(line)


def test_require_checksum_refuses_plain_lines() -> None:
    with pytest.raises(ProtocolError, match="no checksum"):
        zaber.parse_line("@01 1 OK IDLE -- 0", require_checksum=True)


def test_command_parse_device_side() -> None:
    cmd = zaber.parse_command("/1 1 move rel -500:" + f"{zaber.lrc('1 1 move rel -500'):02X}")
    assert cmd == zaber.ZaberCommand(1, 1, None, ("move", "rel", "-500"))
    assert zaber.parse_command("/").words == ()
    with pytest.raises(ProtocolError):
        zaber.parse_command("/1 1 get pos:00")


def test_command_refuses_reserved_characters() -> None:
    with pytest.raises(ProtocolError):
        zaber.format_command(1, 1, "move abs 1:2")
    with pytest.raises(ProtocolError):
        zaber.format_command(1, 10, "home")


def _replies(n: int, rng: random.Random) -> list[bytes]:
    return [
        zaber.format_reply(
            1,
            1,
            busy=rng.random() < 0.5,
            warning=rng.choice(["--", "FS", "WR", "NI"]),
            data=str(rng.randint(-(10**7), 10**7)),
        )
        for _ in range(n)
    ]


def test_fuzz_random_bytes_never_yield_a_reply() -> None:
    rng = seeded()
    dec = zaber.ReplyDecoder(require_checksum=True)
    data = bytearray(rng.randbytes(100_000))
    for _ in range(1000):
        p = rng.randrange(len(data) - 12)
        data[p : p + 12] = b"@01 1 OK IDL"
    assert feed_in_chunks(rng, dec.feed, bytes(data)) == []


def test_fuzz_mixed_stream_recovers_every_intact_reply() -> None:
    rng = seeded()
    frames = _replies(2000, rng)

    def garbage(r: random.Random) -> bytes:
        return r.randbytes(r.randint(1, 30))

    stream, intact = build_stream(rng, frames, max_truncate=40, flips=1, garbage=garbage)
    dec = zaber.ReplyDecoder(require_checksum=True)
    got = feed_in_chunks(rng, dec.feed, stream)
    expected = [zaber.parse_line(frames[i].decode().rstrip("\r\n")) for i in intact]
    assert got == expected
