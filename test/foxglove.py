"""Reading a bag as Foxglove's tools do: ``mcap``'s readers with CRC validation, every message
decoded by ``mcap-ros2-support`` from the schema stored in the file; counts against the summary
and metadata.yaml. Shared by test/bag and the live-fix system test."""

from __future__ import annotations

from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

import yaml
from mcap.reader import NonSeekingReader, SeekingReader
from mcap_ros2.decoder import DecoderFactory


def foxglove_read(bag: Path) -> tuple[dict[str, int], dict[str, list[Any]]]:
    """Every message of the bag decoded from the file's own schemas; asserts the counts.

    Checks: each .mcap file of metadata.yaml opens with a footer and summary; every chunk CRC
    and the data-section CRC validate (where written); every message decodes; the message
    counts per topic equal the summary's statistics and metadata.yaml's
    ``topics_with_message_count`` and ``message_count``.

    Returns:
        Messages per topic, and the decoded messages per topic (in file order).
    """
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    counts: Counter[str] = Counter()
    decoded: dict[str, list[Any]] = defaultdict(list)
    for name in info["relative_file_paths"]:
        with (bag / name).open("rb") as f:
            summary = SeekingReader(f, validate_crcs=True).get_summary()
            assert summary is not None and summary.statistics is not None, f"{name}: no summary"
            f.seek(0)
            reader = NonSeekingReader(f, validate_crcs=True, decoder_factories=[DecoderFactory()])
            file_counts: Counter[int] = Counter()
            for schema, channel, _message, msg in reader.iter_decoded_messages():
                assert schema is not None and schema.encoding == "ros2msg"
                assert channel.message_encoding == "cdr"
                assert type(msg).__name__ == schema.name.rsplit("/", 1)[-1]
                file_counts[channel.id] += 1
                counts[channel.topic] += 1
                decoded[channel.topic].append(msg)
            stats = {k: v for k, v in summary.statistics.channel_message_counts.items() if v}
            assert dict(file_counts) == stats, f"{name}: statistics {stats} != {file_counts}"
    listed = {
        t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]
    }
    assert {k: v for k, v in listed.items() if v} == dict(counts), "metadata.yaml counts"
    assert info["message_count"] == sum(counts.values())
    return dict(counts), dict(decoded)
