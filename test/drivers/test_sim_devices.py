"""The simulated devices speak their protocols on real ptys (read with pyserial, as a driver)."""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import serial

from nfs_ros.core.units import EARTH_RATE
from nfs_ros.protocols import jewell, kvh, zaber
from nfs_ros.sim.rig import SimRig
from nfs_ros.sim.world import SimParams


@pytest.fixture
def rig(tmp_path: Path) -> Iterator[SimRig]:
    params = SimParams(azimuth_deg=60.0, latitude_deg=40.0, base_roll_deg=0.5, gyro__grade="ideal")
    with SimRig(params, tmp_path) as r:
        yield r


def _read_frames(port: serial.SerialBase, dec: kvh.KvhDecoder, n: int) -> list[kvh.KvhFrame]:
    frames: list[kvh.KvhFrame] = []
    deadline = time.monotonic() + 10
    while len(frames) < n and time.monotonic() < deadline:
        frames += dec.feed(port.read(4096))
    return frames


def _marked(frames: list[kvh.KvhFrame], after: int) -> bool:
    """Two invalid frames (the reconfiguration's mark) followed by ``after`` frames or more."""
    valid = "".join("v" if f.axis_valid(2) else "i" for f in frames)
    return "ii" in valid and len(valid) - valid.index("ii") - 2 >= after


def test_gyro_streams_earth_rate_and_obeys_configuration(rig: SimRig) -> None:
    with serial.serial_for_url(rig.gyro.path, timeout=0.05) as port:
        port.reset_input_buffer()
        dec = kvh.KvhDecoder()
        frames = _read_frames(port, dec, 200)
        assert len(frames) >= 200 and dec.crc_errors == 0
        # a roll of the base keeps the axis (its x) horizontal at θ = 0: Ω·cos φ·cos γ0
        want = EARTH_RATE * math.cos(math.radians(40)) * math.cos(math.radians(60))
        rates = [kvh.KvhOutputConfig().rate(f) for f in frames if f.axis_valid(2)]
        assert sum(rates) / len(rates) == pytest.approx(want, rel=1e-6)

        out = kvh.KvhOutputConfig(rotation_format=kvh.RotationFormat.DELTA, data_rate_hz=100)
        for cmd in kvh.configuration_sequence(out):
            port.write(cmd)
        # what follows: old RATE frames still in the pty (as many as the reader lags behind:
        # 27 in a loaded CI run), exactly two invalid frames, then DELTA frames
        frames = _read_frames(port, dec, 30)
        deadline = time.monotonic() + 10
        while not _marked(frames, 10) and time.monotonic() < deadline:
            frames += _read_frames(port, dec, 10)
        assert rig.gyro.output == out
        valid = "".join("v" if f.axis_valid(2) else "i" for f in frames)
        assert valid.count("i") == 2 and "ii" in valid
        after = frames[valid.index("ii") + 2 :]
        assert len(after) >= 10
        assert sum(out.rate(f) for f in after) / len(after) == pytest.approx(want, rel=1e-5)


def test_inclinometer_answers_queries_with_the_platform_tilt(rig: SimRig) -> None:
    with serial.serial_for_url(rig.inclinometer.path, timeout=0.05) as port:
        port.write(jewell.encode_message(1, jewell.CMD_READ_ANGLES))
        dec = jewell.JewellDecoder()
        got: list[jewell.AngleReport] = []
        deadline = time.monotonic() + 5
        while not got and time.monotonic() < deadline:
            got = [m for m in dec.feed(port.read(64)) if isinstance(m, jewell.AngleReport)]
        roll, pitch = jewell.tilt_from_axis_angles(got[0].x_deg, got[0].y_deg)
        assert roll == pytest.approx(math.radians(0.5), abs=math.radians(0.02))
        assert pitch == pytest.approx(0.0, abs=math.radians(0.02))


def _ask(port: serial.SerialBase, dec: zaber.ReplyDecoder, words: str) -> zaber.ZaberReply:
    port.write(zaber.format_command(1, 1, words))
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline:
        for msg in dec.feed(port.read(256)):
            if isinstance(msg, zaber.ZaberReply):
                return msg
    raise AssertionError(f"no reply to {words!r}")


def test_turntable_moves_at_finite_rate_and_stalls_on_request(rig: SimRig) -> None:
    cpr = rig.turntable.counts_per_rev
    with serial.serial_for_url(rig.turntable.path, timeout=0.02) as port:
        dec = zaber.ReplyDecoder(require_checksum=True)
        target = cpr // 36  # 10 degrees
        t0 = time.monotonic()
        first = _ask(port, dec, f"move abs {target}")
        assert first.flag == "OK" and first.busy
        pos = abs(int(_ask(port, dec, "get pos").data))
        # not there instantly: never ahead of the rate limit, however late this reply came
        max_rate = math.radians(rig.world.params.turntable__max_rate_deg_per_s)
        assert pos <= max_rate * (time.monotonic() - t0) / (2 * math.pi) * cpr + 1
        deadline = time.monotonic() + 5
        while _ask(port, dec, "").busy and time.monotonic() < deadline:
            time.sleep(0.02)
        assert int(_ask(port, dec, "get pos").data) == pytest.approx(target, abs=cpr * 1e-4)
        assert _ask(port, dec, "move abs 999999999").rejected
        assert _ask(port, dec, "fly").data == "BADCOMMAND"

        rig.world.set_stalled(True)
        _ask(port, dec, "move rel 10000")
        time.sleep(0.3)
        reply = _ask(port, dec, "get pos")
        assert reply.busy and int(reply.data) == pytest.approx(target, abs=cpr * 1e-4)
