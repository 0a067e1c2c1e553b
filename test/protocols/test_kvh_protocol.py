"""KVH DSP-1750/1760 normal-mode frames: CRC against a published frame, decoding, fuzzing."""

from __future__ import annotations

import math
import random
import struct
from collections.abc import Callable

import pytest
from fuzz_harness import build_stream, feed_in_chunks, seeded

from nfs_ros.errors import ProtocolError
from nfs_ros.protocols import kvh

# A frame captured from a KVH device, published with its CRC in a public Python FOG tool
# (docs/protocols.md): header, 3 gyro floats, 12 bytes, status 0x77, sequence 0x47, temp 20.
PUBLISHED_FRAME = bytes.fromhex(
    "fe81ff55bc646c1e3c3ff9813b3c1e78bc065fb7bb2fbd793f7e980077470014168d8b1d"
)


def test_crc_matches_the_published_device_frame() -> None:
    assert kvh.crc32_mpeg2(PUBLISHED_FRAME[:32]) == int.from_bytes(PUBLISHED_FRAME[32:], "big")


def test_crc_matches_the_crc32_mpeg2_check_value() -> None:
    # The catalogue check value of CRC-32/MPEG-2 over "123456789".
    assert kvh.crc32_mpeg2(b"123456789") == 0x0376E6E7


def test_crc_equals_a_bitwise_reference_implementation() -> None:
    def bitwise(data: bytes) -> int:
        crc = 0xFFFFFFFF
        for byte in data:
            crc ^= byte << 24
            for _ in range(8):
                crc = (crc << 1) ^ 0x04C11DB7 if crc & 0x80000000 else crc << 1
                crc &= 0xFFFFFFFF
        return crc

    r = random.Random(1)
    for n in (0, 1, 5, 32, 100):
        data = bytes(r.randrange(256) for _ in range(n))
        assert kvh.crc32_mpeg2(data) == bitwise(data)


def test_published_frame_decodes_to_its_fields() -> None:
    frame = kvh.decode_frame(PUBLISHED_FRAME)
    expected = struct.unpack(">3f", PUBLISHED_FRAME[4:16])
    assert frame.gyro == expected
    assert (frame.status, frame.sequence, frame.temperature) == (0x77, 0x47, 0x14)
    assert all(frame.axis_valid(axis) for axis in (0, 1, 2))


def test_encode_decode_round_trip_and_status_bits() -> None:
    raw = kvh.encode_frame((1.0, -2.5, 3.25), sequence=127, status=0b100, temperature=-40)
    frame = kvh.decode_frame(raw)
    assert frame.gyro == (1.0, -2.5, 3.25)
    assert frame.sequence == 127 and frame.temperature == -40
    assert frame.axis_valid(2) and not frame.axis_valid(0) and not frame.axis_valid(1)


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda f: f[:35], "36 bytes"),
        (lambda f: b"\x00" + f[1:], "header"),
        (lambda f: f[:10] + bytes([f[10] ^ 1]) + f[11:], "CRC"),
    ],
)
def test_decode_frame_rejects_bad_frames(mutate: Callable[[bytes], bytes], message: str) -> None:
    with pytest.raises(ProtocolError, match=message):
        kvh.decode_frame(mutate(PUBLISHED_FRAME))


def test_rate_conversion_rate_and_delta_formats() -> None:
    raw = kvh.encode_frame((0.0, 0.0, 0.5), sequence=0)
    frame = kvh.decode_frame(raw)
    rate = kvh.KvhOutputConfig(rotation_format=kvh.RotationFormat.RATE)
    delta_deg = kvh.KvhOutputConfig(
        rotation_format=kvh.RotationFormat.DELTA,
        rotation_units=kvh.RotationUnits.DEG,
        data_rate_hz=500,
    )
    assert rate.rate(frame) == 0.5
    assert delta_deg.rate(frame) == pytest.approx(math.radians(0.5) * 500)
    assert delta_deg.field_value(delta_deg.rate(frame)) == pytest.approx(0.5)


def test_invalid_axis_gives_nan_rate() -> None:
    frame = kvh.decode_frame(kvh.encode_frame((0.0, 0.0, 1.0), sequence=3, status=0x03))
    assert math.isnan(kvh.KvhOutputConfig().rate(frame))


def test_output_config_refuses_unknown_data_rate() -> None:
    with pytest.raises(ProtocolError, match="data rate"):
        kvh.KvhOutputConfig(data_rate_hz=999)


def test_commands_encode_and_parse() -> None:
    seq = kvh.configuration_sequence(kvh.KvhOutputConfig(data_rate_hz=250))
    assert seq[0] == b"=config,1\r\n" and seq[-1] == b"=config,0\r\n"
    parsed = kvh.parse_commands(line.rstrip(b"\r\n") for line in seq)
    assert [(c.name, c.values) for c in parsed] == [
        ("config", ("1",)),
        ("rotfmt", ("RATE",)),
        ("rotunits", ("RAD",)),
        ("dr", ("250",)),
        ("config", ("0",)),
    ]
    with pytest.raises(ProtocolError):
        kvh.command("dr", "1,2")


def test_sequence_gaps_are_counted_as_lost_samples() -> None:
    dec = kvh.KvhDecoder()
    seqs = [120, 121, 122, 125, 126, 127, 0, 1, 5]
    frames = dec.feed(b"".join(kvh.encode_frame((0.0, 0.0, 0.0), sequence=s) for s in seqs))
    assert [f.sequence for f in frames] == seqs
    assert dec.sequence_gaps == 2
    assert dec.lost_samples == 2 + 3


def test_decoder_finds_frame_hidden_behind_a_false_header() -> None:
    good = kvh.encode_frame((0.0, 0.0, 1.0), sequence=9)
    stream = kvh.HEADER + b"\x01\x02" + good
    dec = kvh.KvhDecoder()
    assert dec.feed(stream) == [kvh.decode_frame(good)]
    assert dec.crc_errors == 1


def _frames(n: int, rng: random.Random) -> list[bytes]:
    return [
        kvh.encode_frame(
            (rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-1, 1)), sequence=i % 128
        )
        for i in range(n)
    ]


def test_fuzz_random_bytes_never_yield_a_frame() -> None:
    rng = seeded()
    dec = kvh.KvhDecoder()
    # random bytes with many headers sprinkled in, so the CRC path is exercised too
    data = bytearray(rng.randbytes(200_000))
    for _ in range(2000):
        p = rng.randrange(len(data) - 4)
        data[p : p + 4] = kvh.HEADER
    assert feed_in_chunks(rng, dec.feed, bytes(data)) == []
    assert dec.crc_errors >= 1000


@pytest.mark.parametrize("flips", [1, 2, 3])
def test_fuzz_mixed_stream_recovers_every_intact_frame(flips: int) -> None:
    rng = seeded()
    frames = _frames(3000, rng)

    def garbage(r: random.Random) -> bytes:
        junk = r.randbytes(r.randint(1, 80))
        return junk + (kvh.HEADER[: r.randint(0, 4)] if r.random() < 0.5 else b"")

    stream, intact = build_stream(rng, frames, max_truncate=35, flips=flips, garbage=garbage)
    dec = kvh.KvhDecoder()
    got = feed_in_chunks(rng, dec.feed, stream)
    assert got == [kvh.decode_frame(frames[i]) for i in intact]
    assert dec.frames == len(intact)
