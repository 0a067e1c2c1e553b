"""The north finder's /diagnostics status: its state, the fix counters, the input streams."""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from nfs_interfaces.msg import NorthFix

from nfs_ros.orchestration.ports import Phase
from nfs_ros.orchestration.run import StreamStats

MEASURING = (Phase.SETTLING, Phase.MEASURING)


def north_finder_status(
    name: str,
    phase: Phase,
    last_failure: str,
    fixes_done: int,
    fixes_failed: int,
    streams: Mapping[str, StreamStats],
    last_fix: NorthFix | None,
    not_yet_received: Sequence[str] = (),
) -> DiagnosticStatus:
    """One DiagnosticStatus; advances the streams' rate windows. ``not_yet_received``: the
    required streams never seen (the orchestrator is not ready for a fix until they are)."""
    now = time.monotonic()
    for stats in streams.values():
        stats.roll_window(now)
    status = DiagnosticStatus(name=name, hardware_id="nfs")
    status.level = DiagnosticStatus.OK
    if phase is Phase.FAILED:
        status.level = DiagnosticStatus.WARN
        status.message = f"last fix failed: {last_failure}"
    elif phase in MEASURING:
        status.message = "measuring, do not move"
    elif phase is Phase.DISTURBED:
        status.message = "disturbed, extending the dwell: do not move"
    elif not_yet_received:
        status.message = f"not ready: waiting for {', '.join(not_yet_received)}"
    else:
        status.message = phase.label
    ready = "no: waiting for " + ", ".join(not_yet_received) if not_yet_received else "yes"
    values = [
        KeyValue(key="state", value=phase.label),
        KeyValue(key="ready", value=ready),
        KeyValue(key="fixes done", value=str(fixes_done)),
        KeyValue(key="fixes failed", value=str(fixes_failed)),
    ]
    for stream, stats in streams.items():
        silent = stats.silent_for(now)
        values.append(KeyValue(key=f"{stream} rate (Hz)", value=f"{stats.rate_hz:.1f}"))
        values.append(KeyValue(key=f"{stream} messages", value=str(stats.count)))
        values.append(
            KeyValue(key=f"{stream} lost in transport", value=str(stats.lost_in_transport))
        )
        values.append(
            KeyValue(
                key=f"{stream} silent (s)",
                value="never" if math.isinf(silent) else f"{silent:.2f}",
            )
        )
    if last_fix is not None:
        values.append(
            KeyValue(key="last azimuth (deg)", value=f"{math.degrees(last_fix.azimuth):.4f}")
        )
    status.values = values
    return status
