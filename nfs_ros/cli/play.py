"""`./nfs play BAG [--rate X] [--topics T ...] [--domain-id N]`: publish a bag into a graph."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of `nfs play`."""
    parser.add_argument("bag", type=Path, help="rosbag2 bag directory (or a bare .mcap file)")
    parser.add_argument("--rate", type=float, default=1.0, help="speed factor (default 1)")
    parser.add_argument("--topics", nargs="+", metavar="T", help="only these topics")
    parser.add_argument("--domain-id", type=int, help="ROS domain id (default: ROS_DOMAIN_ID)")
    parser.add_argument(
        "--delay", type=float, default=0.5, help="s to wait for discovery before playing"
    )
    parser.add_argument(
        "--allow-truncated", action="store_true", help="play a killed recording up to its end"
    )


def run(args: argparse.Namespace) -> int:
    """Play the bag on its own rclpy context; print what was published."""
    import rclpy
    from rclpy.context import Context

    from nfs_ros.bag.player import play

    context = Context()
    if args.domain_id is None:
        rclpy.init(context=context)
    else:
        rclpy.init(context=context, domain_id=args.domain_id)
    try:
        stats = play(
            args.bag,
            context=context,
            rate=args.rate,
            topics=args.topics,
            delay=args.delay,
            allow_truncated=args.allow_truncated,
        )
    finally:
        rclpy.try_shutdown(context=context)
    total = sum(stats.published.values())
    print(
        f"played {total} messages on {len(stats.published)} topics in {stats.duration:.2f} s "
        f"(bag {stats.bag_duration:.2f} s, rate {args.rate:g}, "
        f"latest message {stats.max_lateness * 1e3:.1f} ms behind schedule)"
    )
    for topic, count in sorted(stats.published.items()):
        print(f"  {topic}: {count}")
    return 0
