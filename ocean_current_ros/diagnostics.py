"""The node's health as ROS tools read it (issue 21): one ``diagnostic_msgs/DiagnosticStatus``
on ``/diagnostics`` once a second, made from the node's ``~/status`` and the one before it.
No rclpy here beyond the messages: tested without ``rclpy.init()``.

Levels, over the last second (the counts' growth since the previous report):

* ERROR: the database cannot be read (``database_fault``), or data a pose needed could not be
  read (``errors`` grew): vehicles are getting no current for a fault of the data;
* WARN: poses dropped from a full queue, poses whose tile was not read in time, tile reads
  that failed (or tiles waiting for a retry), poses outside the data, poses refused for a
  stamp of 0 under ``use_sim_time``;
* OK otherwise.
"""

from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

# (status key, why it warns when it grew)
_WARN_GROWTH = (("poses_dropped", "poses dropped from a full queue"),
                ("poses_tile_not_ready", "poses whose tile was not read in time"),
                ("poses_outside", "poses outside the data"),
                ("poses_unstamped", "poses stamped 0 under use_sim_time"))
_VEHICLE_KEYS = ("poses_received", "currents_published", "poses_outside", "errors",
                 "poses_tile_not_ready", "poses_unstamped")


def _grew(now: dict, before: dict | None, key: str) -> int:
    return int(now.get(key) or 0) - int((before or {}).get(key) or 0)


def _tiles(status: dict) -> dict:
    return status.get("tiles") or {}


def health(status: dict, before: dict | None) -> tuple[int, str]:
    """(level, message) of ``status`` (the node's ``status()``), ``before`` the one reported
    a second earlier (None at the first report: every count counts)."""
    errors = []
    if status.get("database_fault"):
        errors.append(status["database_fault"])
    if _grew(status, before, "errors") > 0:
        errors.append(f"{_grew(status, before, 'errors')} poses' data could not be read: "
                      f"{status.get('last_error', '')}")
    if errors:
        return DiagnosticStatus.ERROR, "; ".join(errors)
    warns = [f"{_grew(status, before, key)} {words}" for key, words in _WARN_GROWTH
             if _grew(status, before, key) > 0]
    failed = _grew(_tiles(status), _tiles(before or {}), "read_failures")
    if failed > 0:
        warns.append(f"{failed} tile reads failed")
    if _tiles(status).get("tiles_retrying"):
        warns.append(f"{_tiles(status)['tiles_retrying']} tiles waiting for a retry")
    if warns:
        return DiagnosticStatus.WARN, "; ".join(warns)
    return DiagnosticStatus.OK, "serving"


def diagnostic_status(status: dict, before: dict | None, name: str) -> DiagnosticStatus:
    """The node's DiagnosticStatus: ``name`` the node's, hardware_id the database, the level
    and message of :func:`health`, and key-values: database, time, method, the counts (and
    each vehicle's), tiles not ready, read failures."""
    level, message = health(status, before)
    database = status.get("database", "")
    db = ", ".join(database) if isinstance(database, (list, tuple)) else str(database)
    values = [("database", db), ("time", str(status.get("time", ""))),
              ("method", str(status.get("method", ""))),
              ("use_sim_time", str(status.get("use_sim_time", False)).lower())]
    values += [(k, str(status.get(k, 0))) for k in (
        "poses_received", "currents_published", "poses_outside", "errors", "poses_dropped",
        "poses_queued", "poses_tile_not_ready", "poses_unstamped")]
    tiles = _tiles(status)
    values += [("tile_read_failures", str(tiles.get("read_failures", 0))),
               ("tiles_retrying", str(tiles.get("tiles_retrying", 0)))]
    for vehicle, counts in (status.get("vehicles") or {}).items():
        values += [(f"{vehicle}: {k}", str(counts.get(k, 0))) for k in _VEHICLE_KEYS]
    return DiagnosticStatus(level=level, name=name, message=message, hardware_id=db,
                            values=[KeyValue(key=k, value=v) for k, v in values])


def diagnostic_array(status: dict, before: dict | None, name: str, stamp: object
                     ) -> DiagnosticArray:
    """The ``/diagnostics`` message: the one status, stamped ``stamp`` (the node's clock)."""
    msg = DiagnosticArray(status=[diagnostic_status(status, before, name)])
    msg.header.stamp = stamp
    return msg


__all__ = ["diagnostic_array", "diagnostic_status", "health"]
