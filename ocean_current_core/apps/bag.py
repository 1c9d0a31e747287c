"""``ocean-current bag-summary``: what a recorded bag holds, read with ``rosbags`` (no ROS)."""

from __future__ import annotations

import json
import math
import argparse
import os
from typing import Any

import numpy as np

from ..errors import InputFileError

CURRENT_TYPE = "geometry_msgs/msg/TwistStamped"
POSE_TYPE = "geometry_msgs/msg/PoseStamped"


def read_bag(path: str) -> dict:
    """Currents and poses of a rosbag2: arrays of stamps (s), receive times (s), values."""
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import ReaderError
    from pathlib import Path

    if os.path.isfile(path):
        raise InputFileError(f"{path} is a file; a rosbag2 bag is a directory holding "
                             "metadata.yaml and its storage files (.mcap or .db3): give the "
                             "directory")
    if not os.path.isdir(path):
        raise InputFileError(f"{path}: no such bag directory (a rosbag2 bag is a directory "
                             "holding metadata.yaml and .mcap or .db3 files)")
    out: dict[str, Any] = {"topics": {}, "currents": [], "poses": []}
    try:
        with AnyReader([Path(path)]) as reader:
            for c in reader.connections:
                out["topics"][c.topic] = {"type": c.msgtype, "count": c.msgcount}
            for conn, t, raw in reader.messages():
                msg: Any = reader.deserialize(raw, conn.msgtype)
                stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
                if conn.msgtype == CURRENT_TYPE:
                    lin = msg.twist.linear
                    out["currents"].append((stamp, t * 1e-9, lin.x, lin.y, lin.z,
                                            msg.header.frame_id))
                elif conn.msgtype == POSE_TYPE:
                    p = msg.pose.position
                    out["poses"].append((stamp, t * 1e-9, p.x, p.y, p.z))
    except (ReaderError, OSError, KeyError, ValueError) as exc:
        raise InputFileError(f"{path}: not a readable rosbag2 ({exc})") from None
    return out


def summarise(path: str) -> dict:
    data = read_bag(path)
    cur = data["currents"]
    speeds = np.array([math.hypot(c[2], c[3]) for c in cur])
    span = (min(c[1] for c in cur + data["poses"]), max(c[1] for c in cur + data["poses"])) \
        if cur or data["poses"] else (None, None)
    return {
        "bag": path, "topics": data["topics"], "poses": len(data["poses"]),
        "currents": len(cur),
        "duration_s": (span[1] - span[0]) if span[0] is not None else 0.0,
        "mean_speed_m_s": float(speeds.mean()) if speeds.size else None,
        "max_speed_m_s": float(speeds.max()) if speeds.size else None,
        "frame_ids": sorted({c[5] for c in cur}),
    }


def plot(path: str, out_png: str) -> str:
    """Trajectory coloured by current speed, and speed over time."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data = read_bag(path)
    poses = {round(p[0], 9): p for p in data["poses"]}
    cur = data["currents"]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 5))
    matched = [(poses[round(c[0], 9)], c) for c in cur if round(c[0], 9) in poses]
    if matched:
        e = [m[0][2] / 1e3 for m in matched]
        n = [m[0][3] / 1e3 for m in matched]
        sp = [math.hypot(m[1][2], m[1][3]) for m in matched]
        sc = ax1.scatter(e, n, c=sp, s=6, cmap="viridis")
        fig.colorbar(sc, ax=ax1, label="current speed (m/s)")
        step = max(1, len(matched) // 40)
        ax1.quiver(e[::step], n[::step], [m[1][2] for m in matched][::step],
                   [m[1][3] for m in matched][::step], color="tab:red", width=0.003)
    ax1.set_xlabel("x: east of the deployment point (km)")
    ax1.set_ylabel("y: north of the deployment point (km)")
    ax1.set_title("Vehicle track, coloured by the current it met")
    ax1.set_aspect("equal", adjustable="datalim")
    if cur:
        t0 = cur[0][0]
        ax2.plot([c[0] - t0 for c in cur], [math.hypot(c[2], c[3]) for c in cur], lw=1)
    ax2.set_xlabel("time since the first current (s)")
    ax2.set_ylabel("current speed (m/s)")
    ax2.set_title(f"Current along the trajectory ({len(cur)} messages)")
    ax2.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(out_png, dpi=100)
    plt.close(fig)
    return out_png


def main(a: argparse.Namespace) -> int:
    s = summarise(a.bag)
    if a.plot:
        from .outputs import staged_file
        with staged_file(a.plot, "--plot") as tmp:  # written aside, renamed
            plot(a.bag, tmp)
        s["plot"] = a.plot
    if a.json:
        print(json.dumps(s, indent=2))
    else:
        print(f"bag {s['bag']}: {s['duration_s']:.1f} s")
        for t, d in s["topics"].items():
            print(f"  {t}  {d['type']}  {d['count']} messages")
        if s["currents"]:
            print(f"  currents {s['currents']}, poses {s['poses']}; speed mean "
                  f"{s['mean_speed_m_s']:.4f} m/s, max {s['max_speed_m_s']:.4f} m/s")
        if a.plot:
            print(f"  plot: {a.plot}")
    return 0
