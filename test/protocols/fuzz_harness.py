"""A shared fuzz harness for the streaming decoders (seeded, so a failure reproduces).

The module name is unique across test directories, so `from fuzz_harness import ...` is
unambiguous.
"""

from __future__ import annotations

import random
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any


@dataclass
class FuzzResult:
    sent_intact: list[Any]
    accepted: list[Any]


def build_stream(
    rng: random.Random,
    frames: Sequence[bytes],
    *,
    max_truncate: int,
    flips: int,
    garbage: Callable[[random.Random], bytes],
) -> tuple[bytes, list[int]]:
    """Interleave intact, truncated and bit-flipped copies of ``frames`` with garbage.

    Returns the stream and the indices of the frames sent intact, in order.
    """
    out = bytearray()
    intact: list[int] = []
    for i, frame in enumerate(frames):
        roll = rng.random()
        if roll < 0.15:
            out += garbage(rng)
        roll = rng.random()
        if roll < 0.6:
            out += frame
            intact.append(i)
        elif roll < 0.8:
            cut = rng.randint(1, min(max_truncate, len(frame) - 1))
            out += frame[:cut]
        else:
            bad = bytearray(frame)
            for pos in rng.sample(range(len(bad)), flips):
                bad[pos] ^= 1 << rng.randrange(8)
            out += bad
    return bytes(out), intact


def feed_in_chunks(
    rng: random.Random, feed: Callable[[bytes], list[Any]], data: bytes
) -> list[Any]:
    """Feed ``data`` in random-size chunks (1 byte up to 4 kB) and collect the output."""
    got: list[Any] = []
    pos = 0
    while pos < len(data):
        n = rng.choice((1, 2, 7, 35, 36, 37, 100, 4096))
        got += feed(data[pos : pos + n])
        pos += n
    return got


def seeded() -> random.Random:
    """The fuzz tests' random source: fixed seed, so a failure reproduces."""
    return random.Random(20261213)
