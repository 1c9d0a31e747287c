"""Bags that survive their recorder: split into files of a bounded duration, each closed whole,
the bag's ``metadata.yaml`` rewritten at every split (``ros2 bag record --max-bag-duration``'s
layout), and ``ocean-current bag-repair`` for a bag whose recorder was killed.

rosbags' writer writes the MCAP footer and ``metadata.yaml`` only when it is closed, so a
recording killed mid-way would be unreadable. Here each split is written by a writer of its own
in a hidden directory (``.split-K/``); when the split's duration is reached (or at the end) that
writer is closed, its file moved into the bag as ``<bag>_K.mcap``, its own metadata kept in
``.splits/K.yaml``, and the bag's ``metadata.yaml`` rewritten (to a temporary file, renamed) to
list every closed split. A SIGKILL then loses at most the open split: every message up to the
last split is readable with rosbags (tested). ``bag-repair`` rebuilds ``metadata.yaml`` from
the kept split metadata (for a kill between moving a file and rewriting the list) and says what
the unfinished split held.
"""

from __future__ import annotations

import glob
import os
import shutil
from collections.abc import Sequence
from typing import Any

import yaml

from .errors import InputFileError

META = "metadata.yaml"


def _info(path: str) -> dict:
    with open(path) as fh:
        return yaml.safe_load(fh)["rosbag2_bagfile_information"]


def merge(infos: Sequence[dict]) -> dict:
    """One bag's metadata from the metadata of its closed splits (in order)."""
    full = [i for i in infos if i.get("message_count", 0) > 0] or list(infos[:1])
    base = dict(full[0])
    starts = [i["starting_time"]["nanoseconds_since_epoch"] for i in full]
    ends = [s + i["duration"]["nanoseconds"] for s, i in zip(starts, full)]
    base["starting_time"] = {"nanoseconds_since_epoch": min(starts)}
    base["duration"] = {"nanoseconds": max(ends) - min(starts)}
    base["message_count"] = sum(i["message_count"] for i in full)
    topics: dict[str, dict] = {}
    for i in full:
        for t in i.get("topics_with_message_count", []):
            name = t["topic_metadata"]["name"]
            if name in topics:
                topics[name]["message_count"] += t["message_count"]
            else:
                topics[name] = {"topic_metadata": t["topic_metadata"],
                                "message_count": t["message_count"]}
    base["topics_with_message_count"] = list(topics.values())
    base["relative_file_paths"] = [p for i in full for p in i["relative_file_paths"]]
    base["files"] = [f for i in full for f in i.get("files", [])]
    return base


def write_metadata(bag: str, info: dict) -> None:
    """``metadata.yaml`` of the bag, written aside and renamed into place."""
    tmp = os.path.join(bag, f".{META}.tmp")
    with open(tmp, "w") as fh:
        yaml.safe_dump({"rosbag2_bagfile_information": info}, fh, sort_keys=False)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, os.path.join(bag, META))


class SplitBagWriter:
    """A rosbag2 (MCAP) written in splits of at most ``max_duration_s`` of receive time each
    (0: one split, closed at the end). ``connection(topic, type)`` before the first write."""

    def __init__(self, bag: str, max_duration_s: float, typestore: Any) -> None:
        if os.path.exists(bag):
            raise InputFileError(f"{bag} exists already; a recording never overwrites")
        self.bag = bag
        self.name = os.path.basename(os.path.normpath(bag))
        self.max_ns = int(max_duration_s * 1e9)
        self.typestore = typestore
        self.topics: list[tuple[str, str]] = []
        self.k = -1
        self.writer: Any = None
        self.conns: list[Any] = []
        self.split_start: int | None = None
        self.closed_splits = 0
        os.makedirs(os.path.join(bag, ".splits"))

    def connection(self, topic: str, msgtype: str) -> int:
        """Register a topic; returns its index for :meth:`write`."""
        self.topics.append((topic, msgtype))
        if self.writer is not None:
            self.conns.append(self.writer.add_connection(topic, msgtype,
                                                         typestore=self.typestore))
        return len(self.topics) - 1

    def _open(self) -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer
        self.k += 1
        self.writer = Writer(os.path.join(self.bag, f".split-{self.k}"), version=9,
                             storage_plugin=StoragePlugin.MCAP)
        self.writer.open()
        self.conns = [self.writer.add_connection(t, m, typestore=self.typestore)
                      for t, m in self.topics]
        self.split_start = None

    def write(self, index: int, timestamp_ns: int, data: bytes) -> None:
        """One serialized message, received at ``timestamp_ns``."""
        if self.writer is None:
            self._open()
        elif self.max_ns and self.split_start is not None and \
                timestamp_ns - self.split_start >= self.max_ns:
            self.split()
            self._open()
        if self.split_start is None:
            self.split_start = timestamp_ns
        self.writer.write(self.conns[index], timestamp_ns, data)

    def split(self) -> None:
        """Close the open split and add it to the bag's metadata."""
        if self.writer is None:
            return
        self.writer.close()
        self.writer = None
        d = os.path.join(self.bag, f".split-{self.k}")
        info = _info(os.path.join(d, META))
        renamed = []
        for rel in info["relative_file_paths"]:
            new = f"{self.name}_{self.k}.mcap"
            os.replace(os.path.join(d, rel), os.path.join(self.bag, new))
            renamed.append((rel, new))
        info["relative_file_paths"] = [n for _, n in renamed]
        for f in info.get("files", []):
            f["path"] = dict(renamed).get(f["path"], f["path"])
        with open(os.path.join(self.bag, ".splits", f"{self.k:06d}.yaml"), "w") as fh:
            yaml.safe_dump(info, fh, sort_keys=False)
        shutil.rmtree(d)
        write_metadata(self.bag, merge(kept(self.bag)))
        self.closed_splits += 1

    def close(self) -> None:
        """Close the last split (a bag with no message still gets one, empty)."""
        if self.writer is None and self.closed_splits == 0:
            self._open()
        self.split()


def kept(bag: str) -> list[dict]:
    """The kept metadata of the bag's closed splits whose files are there, in order."""
    out = []
    for path in sorted(glob.glob(os.path.join(bag, ".splits", "*.yaml"))):
        with open(path) as fh:
            info = yaml.safe_load(fh)
        if all(os.path.exists(os.path.join(bag, p)) for p in info["relative_file_paths"]):
            out.append(info)
    return out


def repair(bag: str) -> dict:
    """Rebuild ``metadata.yaml`` from the closed splits; report the unfinished one."""
    if not os.path.isdir(bag):
        raise InputFileError(f"{bag}: not a bag directory")
    infos = kept(bag)
    unfinished = sorted(glob.glob(os.path.join(bag, ".split-*")))
    lost = sum(os.path.getsize(f) for d in unfinished for f in glob.glob(os.path.join(d, "*"))
               if os.path.isfile(f))
    if not infos:
        raise InputFileError(f"{bag}: no closed split to rebuild the bag from "
                             f"({len(unfinished)} unfinished, {lost} bytes)")
    info = merge(infos)
    write_metadata(bag, info)
    return {"splits": len(infos), "messages": info["message_count"],
            "unfinished_splits": len(unfinished), "unfinished_bytes": lost}
