"""Jewell DMH "0x68" inclinometer protocol: BCD, checksum, tilt geometry, fuzzing."""

from __future__ import annotations

import math
import random

import pytest
from fuzz_harness import build_stream, feed_in_chunks, seeded

from nfs_ros.errors import ProtocolError
from nfs_ros.protocols import jewell


def test_bcd_round_trip_and_sign() -> None:
    for value in (0.0, 1.234, -1.234, 12.345, -99.999, 0.001, -0.001):
        assert jewell.decode_bcd(jewell.encode_bcd(value)) == pytest.approx(value)
    assert jewell.encode_bcd(-12.345) == bytes((0x11, 0x23, 0x45))
    assert jewell.encode_bcd(12.345) == bytes((0x01, 0x23, 0x45))


@pytest.mark.parametrize("value", [math.nan, math.inf, 100.5, -120.0])
def test_bcd_refuses_unrepresentable_values(value: float) -> None:
    with pytest.raises(ProtocolError):
        jewell.encode_bcd(value)


def test_bcd_refuses_non_decimal_nibbles() -> None:
    with pytest.raises(ProtocolError, match="BCD"):
        jewell.decode_bcd(bytes((0x0A, 0x00, 0x00)))
    with pytest.raises(ProtocolError, match="BCD"):
        jewell.decode_bcd(bytes((0x20, 0x00, 0x00)))


def test_command_bytes_match_the_documented_layout() -> None:
    # continuous 5 Hz output for address 1: 68 05 01 0C 01, checksum = 05+01+0C+01 = 0x13
    assert jewell.encode_message(1, jewell.CMD_SET_DATA_MODE, b"\x01") == bytes.fromhex(
        "6805010c0113"
    )


def test_angle_report_layout_and_decoding() -> None:
    raw = jewell.encode_angle_report(1, -1.5, 0.25, 23.5)
    assert len(raw) == jewell.ANGLE_REPORT_LEN
    assert raw[:4] == bytes((0x68, 0x0D, 0x01, 0x84))
    assert raw[-1] == sum(raw[1:-1]) & 0xFF
    (report,) = jewell.JewellDecoder().feed(raw)
    assert report == jewell.AngleReport(1, -1.5, 0.25, 23.5)


def test_tilt_geometry_round_trip() -> None:
    for roll, pitch in ((0.0, 0.0), (0.01, -0.02), (-0.3, 0.2)):
        x, y = jewell.axis_angles_from_tilt(roll, pitch)
        assert jewell.tilt_from_axis_angles(x, y) == pytest.approx((roll, pitch), abs=1e-12)
    # x axis nose up by 1 degree is a negative pitch (REP-103)
    assert jewell.tilt_from_axis_angles(1.0, 0.0)[1] == pytest.approx(-math.radians(1.0))


def test_decoder_returns_acknowledgements_as_messages() -> None:
    ack = jewell.encode_message(1, jewell.CMD_SET_DATA_MODE | jewell.REPLY_BIT, b"\x01")
    (msg,) = jewell.JewellDecoder().feed(ack)
    assert msg == jewell.Message(1, 0x8C, b"\x01")


def _reports(n: int, rng: random.Random) -> list[bytes]:
    return [
        jewell.encode_angle_report(
            1,
            round(rng.uniform(-30, 30), 3),
            round(rng.uniform(-30, 30), 3),
            round(rng.uniform(-20, 60), 3),
        )
        for _ in range(n)
    ]


def test_fuzz_random_bytes_never_yield_an_angle_report() -> None:
    rng = seeded()
    dec = jewell.JewellDecoder()
    data = bytearray(rng.randbytes(200_000))
    for _ in range(2000):  # plenty of plausible headers
        p = rng.randrange(len(data) - 4)
        data[p : p + 4] = bytes((0x68, 0x0D, 0x01, 0x84))
    got = feed_in_chunks(rng, dec.feed, bytes(data))
    assert [m for m in got if isinstance(m, jewell.AngleReport)] == []
    assert dec.checksum_errors >= 1000


def test_fuzz_mixed_stream_recovers_every_intact_report() -> None:
    rng = seeded()
    frames = _reports(3000, rng)

    def garbage(r: random.Random) -> bytes:
        return r.randbytes(r.randint(1, 40))

    # The 8-bit sum detects every single-bit error; a message truncated after 12 or 13 bytes can be
    # completed by the next message's first bytes with chance 1/256 (a limit of the protocol, see
    # docs/protocols.md), so truncation here stops at 11 bytes, where the next length byte (0x0D)
    # always lands on a BCD digit and is rejected.
    stream, intact = build_stream(rng, frames, max_truncate=11, flips=1, garbage=garbage)
    dec = jewell.JewellDecoder()
    got = [m for m in feed_in_chunks(rng, dec.feed, stream) if isinstance(m, jewell.AngleReport)]
    expected = [jewell.JewellDecoder().feed(frames[i])[0] for i in intact]
    assert got == expected
