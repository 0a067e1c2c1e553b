"""The bumps bench's machinery: bumped dwells are cut and extended, replay cuts the same."""

from __future__ import annotations

from nfs_ros.bench import bumps


def test_a_bumped_fix_is_extended_replays_identically_and_holds_its_sigma() -> None:
    config = bumps._setting().config()
    cut, uncut, same, lost = bumps.one_fix("four_position", 3, bumps.BUMPS, config)
    assert not cut.failure and not uncut.failure
    assert same  # the recording in one piece: the same dwells, bit for bit
    assert lost >= bumps.BUMPS * 2 * config.disturbance_chunk_time  # each bump cut with margins
    assert abs(cut.z) < 5.0
    assert uncut.sigma_deg > 5.0 * cut.sigma_deg  # the bumps left in: an honest but poor fix
