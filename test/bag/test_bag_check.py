"""`./nfs replay --check`: the regression gate over many bags in one process."""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
from pathlib import Path
from typing import Any

import pytest

from nfs_ros.bag.check import MISMATCH, OK, check_bag, find_bags
from nfs_ros.bag.provenance import RECORDING_KEY
from nfs_ros.bag.reader import read_bag, read_raw
from nfs_ros.bag.recorder import BagRecorder
from nfs_ros.bag.synthetic import SyntheticFix, tactical_gyro, write_synthetic_bag
from nfs_ros.bag.typestore import NORTH_FIX_TYPE, nfs_typestore
from nfs_ros.cli.main import main
from nfs_ros.core.config import OrchestratorConfig


def _rewrite(src: Path, dst: Path, change: dict[str, float]) -> None:
    """A copy of ``src`` whose recorded NorthFix has the fields in ``change`` multiplied."""
    ts: Any = nfs_typestore()
    info, messages = read_raw(src)
    custom = {k: v for k, v in read_bag(src).custom_data.items() if k != RECORDING_KEY}
    with BagRecorder(dst, custom_data=custom) as bag:
        for name, topic in info.items():
            bag.add_topic(name, topic.msgtype, qos=list(topic.qos))
        for log, topic_name, data in messages:
            if info[topic_name].msgtype == NORTH_FIX_TYPE:
                msg = ts.deserialize_cdr(data, NORTH_FIX_TYPE)
                fields = {k: getattr(msg, k) * factor for k, factor in change.items()}
                data = bytes(ts.serialize_cdr(dataclasses.replace(msg, **fields), NORTH_FIX_TYPE))
            bag.write(topic_name, data, log)


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("check")
    gyro = tactical_gyro(40.0)
    four = SyntheticFix("four_position", 1.0, math.radians(45.0), 8.0, gyro, seed=1)
    params = OrchestratorConfig.from_mapping({"settle_time": 2.0, "tilt.sigma_deg": 0.05})
    write_synthetic_bag(root / "a_good", four, params=params)
    sym = SyntheticFix("symmetric_two_position", 4.0, math.radians(-30.0), 8.0, gyro, seed=2)
    write_synthetic_bag(root / "nested" / "b_good", sym, compress=True)
    _rewrite(root / "a_good", root / "c_noise_changed", {"variance_noise": 1 + 1e-7})
    _rewrite(root / "a_good", root / "d_turned", {"azimuth": 1 + 1e-8})
    shutil.copytree(root / "nested" / "b_good", root / "e_cut")
    mcap = next((root / "e_cut").glob("*.mcap"))
    with mcap.open("r+b") as f:
        f.truncate(mcap.stat().st_size // 2)
    write_synthetic_bag(root / "f_foreign", four, recorder="rosbags")
    return root


def test_folder_gives_one_verdict_per_bag_and_fails(
    folder: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["replay", "--check", "--json", str(folder)]) == 1
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    status = {Path(x["bag"]).name: x["status"] for x in lines}
    assert status == {
        "a_good": "ok",
        "b_good": "ok",
        "c_noise_changed": "mismatch",
        "d_turned": "mismatch",
        "e_cut": "error",
        "f_foreign": "no-fix",
    }
    by_name = {Path(x["bag"]).name: x for x in lines}
    changed = by_name["c_noise_changed"]
    assert "variance_noise off by" in changed["message"] and "azimuth" not in changed["message"]
    # every term against itself (not against the total): the 1e-7 put into it, as it is
    assert changed["differences"]["variance_noise"]["relative"] == pytest.approx(1e-7, 1e-3)
    assert set(changed["differences"]) >= {"azimuth", "variance", "variance_tilt"}
    assert by_name["d_turned"]["message"].startswith("azimuth off by")
    assert (
        "no MCAP footer" in by_name["e_cut"]["message"]
        or "truncated" in (by_name["e_cut"]["message"])
    )
    assert by_name["a_good"]["params_source"].startswith("recorded in the bag")


def test_good_bags_pass_and_the_tolerance_is_an_option(
    folder: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    good = [str(folder / "a_good"), str(folder / "nested" / "b_good")]
    assert main(["replay", "--check", *good]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].split() == ["status", "worst", "rel", "quantity", "time", "bag"]
    assert out[-1].startswith("2 bags in ") and "2 ok" in out[-1]
    changed = str(folder / "c_noise_changed")
    assert main(["replay", "--check", changed, "--tolerance", "1e-6"]) == 0
    assert main(["replay", "--check", changed]) == 1
    capsys.readouterr()
    # two worker processes: the same verdicts, in the same order
    assert main(["replay", "--check", "--json", "--jobs", "2", *good, changed]) == 1
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [(Path(x["bag"]).name, x["status"]) for x in lines] == [
        ("a_good", "ok"), ("b_good", "ok"), ("c_noise_changed", "mismatch"),
    ]  # fmt: skip


def test_bags_are_found_at_any_depth_and_missing_ones_are_errors(folder: Path) -> None:
    names = [p.name for p in find_bags([folder])]
    assert names == ["a_good", "c_noise_changed", "d_turned", "e_cut", "f_foreign", "b_good"]
    missing = check_bag(folder / "absent")
    assert missing.status == "error" and "no such bag" in missing.message
    good = check_bag(folder / "a_good")
    assert good.status == OK and good.worst()[1] <= 1e-9
    # overriding a parameter the fix depends on is a mismatch, as it should be
    assert check_bag(folder / "a_good", overrides={"tilt.sigma_deg": 0.5}).status == MISMATCH
