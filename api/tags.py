"""The OpenAPI tags (with their descriptions) and the versioned path prefix."""

from __future__ import annotations

__all__ = ["API_PREFIX", "TAGS"]

# Every route is served under /v1 (the documented paths) and, as an undocumented alias,
# without the prefix, so clients written before the prefix keep working.
API_PREFIX = "/v1"

TAGS = [
    {"name": "health", "description": "Liveness and the graph's size; needs no token."},
    {"name": "frames", "description": "Named frames: create, describe, list, remove."},
    {"name": "transforms", "description": "Edges parent -> child holding T_parent_child: "
     "static values or time-stamped samples; one at a time or in atomic batches."},
    {"name": "lookup", "description": "T_target_source composed along the graph, at a time "
     "or the latest common one, optionally waiting for missing data."},
    {"name": "geometry", "description": "Points, vectors, planes, projection and "
     "back-projection between frames; JSON or .npy bodies."},
    {"name": "ros", "description": "ROS interoperability: tf2_msgs/TFMessage in (rosbridge "
     "JSON), geometry_msgs/TransformStamped out."},
    {"name": "graph", "description": "The whole graph: node-link JSON, Graphviz DOT, and the "
     "loop consistency report of redundant calibrations."},
    {"name": "metrics", "description": "Prometheus metrics of the service."},
    {"name": "robots", "description": "Robots from URDF: links as frames, joints driven by "
     "joint states (what robot_state_publisher does)."},
]
