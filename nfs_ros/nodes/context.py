"""The rclpy context and namespace every nfs_ros process starts from (light: a client that
only talks to a running system imports this, not the nodes)."""

from __future__ import annotations

import rclpy
from rclpy.context import Context

DEFAULT_NAMESPACE = "nfs"


def init_context(domain_id: int | None = None) -> Context:
    """A fresh initialised rclpy Context (optionally on a given domain)."""
    context = Context()
    if domain_id is None:
        rclpy.init(context=context)
    else:
        rclpy.init(context=context, domain_id=domain_id)
    return context
