#!/usr/bin/env bash
# Run a command in a fresh network namespace with only loopback up, where we are root and
# `unshare` works; otherwise run it as it is. ROS discovery is limited to localhost either way
# (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, set by the Makefile and the tests).
set -euo pipefail
if [ "$(id -u)" = 0 ] && command -v unshare >/dev/null 2>&1 && command -v ip >/dev/null 2>&1 \
   && unshare -n true 2>/dev/null; then
  exec unshare -n bash -c 'ip link set lo up && exec "$@"' isolated "$@"
fi
exec "$@"
